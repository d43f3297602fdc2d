// route_graph — the backbone graph of the current epoch (paper §5, Fig. 10) for routing: the
// waypoints and the PATH edges between them (weights lengthM). The client runs Dijkstra on it.
// No parameters. Returns one row {epoch, key, waypoints: [{id, x, y, space}], paths: [{source,
// target, lengthM, minClearanceM}], spaces: [{id, x, y}]}.
// The live version and key are read once (see spaces.cypher).
MATCH (:Current {name: 'world'})-[:IS]->(e:Epoch)
WITH e, e.version AS version, e.key AS key
CALL (e, version) {
  MATCH (w:Waypoint)-[:IN_EPOCH]->(e) WHERE w.version = version
  RETURN collect({id: w.id, x: w.position.x, y: w.position.y, space: w.space}) AS waypoints
}
CALL (e, version) {
  MATCH (a:Waypoint)-[:IN_EPOCH]->(e) WHERE a.version = version
  MATCH (a)-[p:PATH]->(b:Waypoint)
  RETURN collect({source: a.id, target: b.id, lengthM: p.lengthM,
                  minClearanceM: p.minClearanceM}) AS paths
}
CALL (e, version) {
  MATCH (s:Space)-[:IN_EPOCH]->(e) WHERE s.version = version
  RETURN collect({id: s.id, x: s.centroid.x, y: s.centroid.y}) AS spaces
}
RETURN e.id AS epoch, key, waypoints, paths, spaces
