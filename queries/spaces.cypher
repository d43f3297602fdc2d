// spaces — the spaces (rooms and corridors) of the current epoch.
// No parameters. Returns rows {id, label, kind, areaM2, x, y (centroid), doorways}, by id.
MATCH (:Current {name: 'world'})-[:IS]->(e:Epoch)<-[:IN_EPOCH]-(s:Space)
WHERE s.version = e.version
RETURN s.id AS id, s.label AS label, s.kind AS kind, s.areaM2 AS areaM2,
       s.centroid.x AS x, s.centroid.y AS y, COUNT { (s)-[:HAS_DOORWAY]->() } AS doorways
ORDER BY id
