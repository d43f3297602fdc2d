// publish_epoch_cleanup — delete one batch of element nodes of $epoch that belong neither to its
// live version nor to the one it replaced (e.previousVersion, kept for reads begun before the
// flip): older superseded content, or a write interrupted by a crash.
// Parameters: $epoch, $limit. Returns the number deleted (0 when done); run until it is 0.
MATCH (e:Epoch {id: $epoch})<-[:IN_EPOCH]-(n)
WHERE n.version <> e.version AND n.version <> coalesce(e.previousVersion, '') AND NOT n:Change
WITH n LIMIT $limit
DETACH DELETE n
RETURN count(*) AS deleted
