// publish_paths — write one batch of backbone edges (:Waypoint)-[:PATH {lengthM, minClearanceM}]->
// (:Waypoint); parallel edges (both sides of a table) are kept apart by their `key`.
// Parameters: $prefix and $rows, lists [id, source, target (waypoint ids), lengthM,
//   minClearanceM, line (WKT or null)]. Idempotent (MERGE by key).
UNWIND $rows AS row
MATCH (a:Waypoint {key: $prefix + ':' + row[1]}), (b:Waypoint {key: $prefix + ':' + row[2]})
MERGE (a)-[p:PATH {key: $prefix + ':' + row[0]}]->(b)
SET p.lengthM = row[3], p.minClearanceM = row[4], p.line = row[5]
RETURN count(p) AS written
