// current_epoch — the current epoch of the world model.
// No parameters. Returns one row {epoch, key, validFrom, validTo, spaces, doorways, objects,
// waypoints, paths, publishedAt} or no row when nothing has been published yet.
MATCH (:Current {name: 'world'})-[:IS]->(e:Epoch)
RETURN e.id AS epoch, e.key AS key, e.validFrom AS validFrom, e.validTo AS validTo,
       e.spaces AS spaces, e.doorways AS doorways, e.objects AS objects,
       e.waypoints AS waypoints, e.paths AS paths, e.publishedAt AS publishedAt
