// epoch_elements — the full live content of one published epoch, for epoch_diff (drift) and for
// rebuilding a Topology from the graph.
// Parameters: $epoch (epoch id). Returns one row {epoch, validFrom, validTo, spaces, doorways,
// objects, waypoints, paths} (lists of maps) or no row for an unknown/incomplete epoch.
// The live version is read once (see spaces.cypher).
MATCH (e:Epoch {id: $epoch}) WHERE e.complete
WITH e, e.version AS version
CALL (e, version) {
  MATCH (s:Space)-[:IN_EPOCH]->(e) WHERE s.version = version
  RETURN collect(s {.id, .label, .kind, .areaM2, .confidence, .polygon, .stats}) AS spaces
}
CALL (e, version) {
  MATCH (d:Doorway)-[:IN_EPOCH]->(e) WHERE d.version = version
  RETURN collect(d {.id, .line, .widthM, .clearanceM, .confidence, .flow, .spaces,
                    x: d.position.x, y: d.position.y}) AS doorways
}
CALL (e, version) {
  MATCH (o:Object)-[:IN_EPOCH]->(e) WHERE o.version = version
  RETURN collect(o {.id, .kind, .polygon, .sizeM, .orientationDeg, .meanHeightM, .space,
                    x: o.position.x, y: o.position.y}) AS objects
}
CALL (e, version) {
  MATCH (w:Waypoint)-[:IN_EPOCH]->(e) WHERE w.version = version
  RETURN collect(w {.id, .clearanceM, .space, x: w.position.x, y: w.position.y}) AS waypoints
}
CALL (e, version) {
  MATCH (a:Waypoint)-[:IN_EPOCH]->(e) WHERE a.version = version
  MATCH (a)-[p:PATH]->(b:Waypoint)
  RETURN collect({key: p.key, source: a.id, target: b.id, lengthM: p.lengthM,
                  minClearanceM: p.minClearanceM, line: p.line}) AS paths
}
RETURN e.id AS epoch, e.validFrom AS validFrom, e.validTo AS validTo,
       spaces, doorways, objects, waypoints, paths
