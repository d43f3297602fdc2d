// publish_doorways — write one batch of doorways with (:Space)-[:HAS_DOORWAY]->(:Doorway) for both
// spaces it joins and the derived (:Space)-[:CONNECTS_TO {doorway, widthM}]->(:Space).
// Parameters: $epoch, $version, $prefix, $validFrom, $validTo, and $rows, lists
//   [id, a, b (space ids), line (WKT), x, y (midpoint), widthM, clearanceM, confidence, flow].
// Nodes MERGE by key = $prefix + ':' + id; their relationships are CREATEd, as the version is
// written fresh (publish_epoch_purge removes what an interrupted write left of it first).
MATCH (e:Epoch {id: $epoch})
UNWIND $rows AS row
MATCH (a:Space {key: $prefix + ':' + row[1]}), (b:Space {key: $prefix + ':' + row[2]})
MERGE (d:Doorway {key: $prefix + ':' + row[0]})
SET d.id = row[0], d.epoch = $epoch, d.version = $version, d.line = row[3],
    d.position = point({x: row[4], y: row[5]}), d.widthM = row[6], d.clearanceM = row[7],
    d.confidence = row[8], d.flow = row[9], d.spaces = [row[1], row[2]]
CREATE (d)-[:IN_EPOCH {validFrom: $validFrom, validTo: $validTo}]->(e)
CREATE (a)-[:HAS_DOORWAY]->(d), (b)-[:HAS_DOORWAY]->(d),
       (a)-[:CONNECTS_TO {doorway: row[0], widthM: row[6]}]->(b)
RETURN count(d) AS written
