// publish_paths — write one batch of backbone edges (:Waypoint)-[:PATH {lengthM, minClearanceM}]->
// (:Waypoint); parallel edges (both sides of a table) are kept apart by their `key`.
// Parameters: $prefix and $rows, lists [id, source, target (waypoint ids), lengthM,
//   minClearanceM, line (WKT or null)]. CREATEd: the version is written fresh (see
//   publish_epoch_purge).
UNWIND $rows AS row
MATCH (a:Waypoint {key: $prefix + ':' + row[1]}), (b:Waypoint {key: $prefix + ':' + row[2]})
CREATE (a)-[p:PATH {key: $prefix + ':' + row[0], lengthM: row[3], minClearanceM: row[4],
                   line: row[5]}]->(b)
RETURN count(p) AS written
