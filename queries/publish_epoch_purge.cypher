// publish_epoch_purge — before writing version $version of epoch $epoch, delete one batch of
// what an interrupted earlier write of that same version left behind (never the live version:
// the client only writes a version that is neither live nor the kept previous one, which it
// reuses instead). Parameters: $epoch, $version, $limit.
// Returns the number deleted; run until it is 0.
MATCH (e:Epoch {id: $epoch})<-[:IN_EPOCH]-(n)
WHERE n.version = $version AND coalesce(e.version, '') <> $version
  AND coalesce(e.previousVersion, '') <> $version AND NOT n:Change
WITH n LIMIT $limit
DETACH DELETE n
RETURN count(*) AS deleted
