// publish_epoch_get — state of an epoch before publishing it.
// Parameters: $epoch (epoch id). Returns one row {version, complete, current} or no row when the
// epoch was never written.
MATCH (e:Epoch {id: $epoch})
OPTIONAL MATCH (c:Current {name: 'world'})-[:IS]->(e)
RETURN e.version AS version, coalesce(e.complete, false) AS complete, c IS NOT NULL AS current
