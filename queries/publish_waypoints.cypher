// publish_waypoints — write one batch of backbone waypoints (paper §5, Fig. 10).
// Parameters: $epoch, $version, $prefix, $validFrom, $validTo, and $rows, lists
//   [id, x, y, clearanceM, space (space id or null)]. Nodes MERGE by key; IN_EPOCH is CREATEd
//   (the version is written fresh: see publish_epoch_purge).
MATCH (e:Epoch {id: $epoch})
UNWIND $rows AS row
MERGE (w:Waypoint {key: $prefix + ':' + row[0]})
SET w.id = row[0], w.epoch = $epoch, w.version = $version,
    w.position = point({x: row[1], y: row[2]}), w.clearanceM = row[3], w.space = row[4]
CREATE (w)-[:IN_EPOCH {validFrom: $validFrom, validTo: $validTo}]->(e)
RETURN count(w) AS written
