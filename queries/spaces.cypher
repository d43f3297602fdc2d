// spaces — the spaces (rooms and corridors) of the current epoch.
// No parameters. Returns rows {id, label, kind, areaM2, x, y (centroid), doorways}, by id.
// The live version is read once, before the scan: a publish flipping it mid-query must not
// make later rows compare against the new version (Neo4j reads are read-committed).
MATCH (:Current {name: 'world'})-[:IS]->(e:Epoch)
WITH e, e.version AS version
MATCH (e)<-[:IN_EPOCH]-(s:Space)
WHERE s.version = version
RETURN s.id AS id, s.label AS label, s.kind AS kind, s.areaM2 AS areaM2,
       s.centroid.x AS x, s.centroid.y AS y, COUNT { (s)-[:HAS_DOORWAY]->() } AS doorways
ORDER BY id
