// changes_record — write alerted drift events as (:Change) nodes linked to both epochs:
//   (:Change)-[:IN_EPOCH]->(:Epoch {id: epoch})            the epoch the change was confirmed in
//   (:Change)-[:SINCE_EPOCH]->(:Epoch {id: previousEpoch})  the epoch it was measured against
// Parameters: $rows, a list of maps {id, type, epoch, previousEpoch, message, subjects (JSON),
//   x, y (metres, may be null), detail (JSON)}. Rows whose epoch is not published are skipped.
// Idempotent: MERGE by change id. Returns the ids of the Change nodes written.
UNWIND $rows AS row
MATCH (e:Epoch {id: row.epoch})
OPTIONAL MATCH (p:Epoch {id: row.previousEpoch})
MERGE (c:Change {id: row.id})
SET c.type = row.type,
    c.epoch = row.epoch,
    c.previousEpoch = row.previousEpoch,
    c.message = row.message,
    c.subjects = row.subjects,
    c.detail = row.detail,
    c.position = CASE WHEN row.x IS NULL THEN null ELSE point({x: row.x, y: row.y}) END
MERGE (c)-[:IN_EPOCH]->(e)
FOREACH (_ IN CASE WHEN p IS NULL THEN [] ELSE [1] END | MERGE (c)-[:SINCE_EPOCH]->(p))
RETURN collect(c.id) AS written
