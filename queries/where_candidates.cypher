// where_candidates — spaces of the current epoch whose bounding box holds point ($x, $y); the
// exact point-in-polygon test on the returned WKT is done by the client (shapely).
// Candidates come from the point index on Space.centroid: every space holding the point has its
// centroid within the epoch's maxRadiusM (largest centroid-to-bbox-corner distance) of it.
// Parameters: $x, $y (metres). Returns rows {id, label, kind, areaM2, polygon}, smallest first.
MATCH (:Current {name: 'world'})-[:IS]->(e:Epoch)
WITH e.id AS epoch, e.version AS version, coalesce(e.maxRadiusM, 1.0e9) + 0.001 AS r
MATCH (s:Space)
WHERE point.withinBBox(s.centroid, point({x: $x - r, y: $y - r}), point({x: $x + r, y: $y + r}))
  AND s.epoch = epoch AND s.version = version
  AND s.minX <= $x <= s.maxX AND s.minY <= $y <= s.maxY
RETURN s.id AS id, s.label AS label, s.kind AS kind, s.areaM2 AS areaM2, s.polygon AS polygon
ORDER BY areaM2, id
