// changes_list — the (:Change) nodes of the world model, optionally of one epoch.
// Parameters: $epoch (an epoch id, or null for all). Returns rows {id, type, epoch,
// previousEpoch, message, subjects (JSON), detail (JSON), x, y} ordered by epoch and id.
MATCH (c:Change)-[:IN_EPOCH]->(e:Epoch)
WHERE $epoch IS NULL OR e.id = $epoch
OPTIONAL MATCH (c)-[:SINCE_EPOCH]->(p:Epoch)
RETURN c.id AS id, c.type AS type, e.id AS epoch, p.id AS previousEpoch, c.message AS message,
       c.subjects AS subjects, c.detail AS detail, c.position.x AS x, c.position.y AS y
ORDER BY epoch, id
