// publish_epoch_get — state of an epoch before publishing it.
// Parameters: $epoch (epoch id), $validTo. Returns one row {version, previousVersion, complete,
// current, newest} or no row when the epoch was never written; newest tells whether publishing
// it would make it current (it is not older than the current epoch, by validTo then id — the
// rule of publish_epoch_commit).
MATCH (e:Epoch {id: $epoch})
OPTIONAL MATCH (:Current {name: 'world'})-[:IS]->(prev:Epoch)
RETURN e.version AS version, e.previousVersion AS previousVersion,
       coalesce(e.complete, false) AS complete, prev = e AS current,
       prev IS NULL OR prev = e OR $validTo > prev.validTo
         OR ($validTo = prev.validTo AND $epoch >= prev.id) AS newest
