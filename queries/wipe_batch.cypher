// wipe_batch — delete one batch of nodes (with their relationships) of the whole database.
// Used only by WorldClient.wipe() (tests, `treadmap neo4j wipe`). Parameters: $limit.
// Returns the number deleted; run until it is 0.
MATCH (n)
WITH n LIMIT $limit
DETACH DELETE n
RETURN count(*) AS deleted
