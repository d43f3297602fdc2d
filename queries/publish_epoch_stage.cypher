// publish_epoch_stage — create the Epoch node of a new epoch (not current, not complete) so that
// its elements can be written in batches before it is made current.
// Parameters: $epoch, $validFrom, $validTo (ISO dates).
MERGE (e:Epoch {id: $epoch})
ON CREATE SET e.complete = false, e.validFrom = $validFrom, e.validTo = $validTo
RETURN e.id AS id
