// publish_spaces — write one batch of spaces (rooms/corridors) of a staged epoch version.
// Parameters: $epoch, $version, $prefix ("<epoch>#<version>"), $validFrom, $validTo, and $rows,
//   lists [id, kind, label, areaM2, confidence, polygon (WKT), cx, cy (centroid),
//   minX, minY, maxX, maxY, stats (JSON)] (lists, not maps: half the bytes on the wire).
// Nodes MERGE by key = $prefix + ':' + id; their relationships are CREATEd, as the version is
// written fresh (publish_epoch_purge removes what an interrupted write left of it first). Labels: :Space plus :Room or :Corridor.
MATCH (e:Epoch {id: $epoch})
UNWIND $rows AS row
MERGE (s:Space {key: $prefix + ':' + row[0]})
SET s.id = row[0], s.epoch = $epoch, s.version = $version, s.kind = row[1], s.label = row[2],
    s.areaM2 = row[3], s.confidence = row[4], s.polygon = row[5],
    s.centroid = point({x: row[6], y: row[7]}),
    s.minX = row[8], s.minY = row[9], s.maxX = row[10], s.maxY = row[11], s.stats = row[12]
FOREACH (_ IN CASE WHEN row[1] = 'room' THEN [1] ELSE [] END | SET s:Room)
FOREACH (_ IN CASE WHEN row[1] = 'corridor' THEN [1] ELSE [] END | SET s:Corridor)
CREATE (s)-[:IN_EPOCH {validFrom: $validFrom, validTo: $validTo}]->(e)
RETURN count(s) AS written
