// publish_doorways — write one batch of doorways with (:Space)-[:HAS_DOORWAY]->(:Doorway) for both
// spaces it joins and the derived (:Space)-[:CONNECTS_TO {doorway, widthM}]->(:Space).
// Parameters: $epoch, $version, $prefix, $validFrom, $validTo, and $rows, lists
//   [id, a, b (space ids), line (WKT), x, y (midpoint), widthM, clearanceM, confidence, flow].
// Idempotent (MERGE by key = $prefix + ':' + id).
MATCH (e:Epoch {id: $epoch})
UNWIND $rows AS row
MATCH (a:Space {key: $prefix + ':' + row[1]}), (b:Space {key: $prefix + ':' + row[2]})
MERGE (d:Doorway {key: $prefix + ':' + row[0]})
SET d.id = row[0], d.epoch = $epoch, d.version = $version, d.line = row[3],
    d.position = point({x: row[4], y: row[5]}), d.widthM = row[6], d.clearanceM = row[7],
    d.confidence = row[8], d.flow = row[9], d.spaces = [row[1], row[2]]
MERGE (d)-[r:IN_EPOCH]->(e)
SET r.validFrom = $validFrom, r.validTo = $validTo
MERGE (a)-[:HAS_DOORWAY]->(d)
MERGE (b)-[:HAS_DOORWAY]->(d)
MERGE (a)-[c:CONNECTS_TO {doorway: row[0]}]->(b)
SET c.widthM = row[6]
RETURN count(d) AS written
