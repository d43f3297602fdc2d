// publish_objects — write one batch of objects, (:Space)-[:CONTAINS]->(:Object) when the region
// is known. Parameters: $epoch, $version, $prefix, $validFrom, $validTo, and $rows, lists
//   [id, kind, polygon (WKT), x, y (centroid), sizeM [w, h], orientationDeg, meanHeightM,
//   space (space id or null)]. Nodes MERGE by key = $prefix + ':' + id; relationships are
//   CREATEd (the version is written fresh: see publish_epoch_purge).
MATCH (e:Epoch {id: $epoch})
UNWIND $rows AS row
MERGE (o:Object {key: $prefix + ':' + row[0]})
SET o.id = row[0], o.epoch = $epoch, o.version = $version, o.kind = row[1], o.polygon = row[2],
    o.position = point({x: row[3], y: row[4]}), o.sizeM = row[5], o.orientationDeg = row[6],
    o.meanHeightM = row[7], o.space = row[8]
CREATE (o)-[:IN_EPOCH {validFrom: $validFrom, validTo: $validTo}]->(e)
WITH o, row
OPTIONAL MATCH (s:Space {key: $prefix + ':' + row[8]})
FOREACH (_ IN CASE WHEN s IS NULL THEN [] ELSE [1] END | CREATE (s)-[:CONTAINS]->(o))
RETURN count(o) AS written
