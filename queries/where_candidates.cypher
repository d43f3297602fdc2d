// where_candidates — spaces of the current epoch whose bounding box holds point ($x, $y); the
// exact point-in-polygon test on the returned WKT is done by the client (shapely).
// Parameters: $x, $y (metres). Returns rows {id, label, kind, areaM2, polygon}, smallest first.
MATCH (:Current {name: 'world'})-[:IS]->(e:Epoch)<-[:IN_EPOCH]-(s:Space)
WHERE s.version = e.version AND s.minX <= $x <= s.maxX AND s.minY <= $y <= s.maxY
RETURN s.id AS id, s.label AS label, s.kind AS kind, s.areaM2 AS areaM2, s.polygon AS polygon
ORDER BY areaM2, id
