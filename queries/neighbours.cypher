// neighbours — the spaces adjacent to space $space in the current epoch through a doorway.
// Parameters: $space (space id). Returns rows {id, label, kind, doorway, widthM}, by id then
// doorway; no row for a space without doorways (or an unknown one: resolve it first).
// The epoch key is read once (see spaces.cypher).
MATCH (:Current {name: 'world'})-[:IS]->(e:Epoch)
WITH e.key AS key
MATCH (s:Space {key: key + ':' + $space})-[c:CONNECTS_TO]-(n:Space)
RETURN n.id AS id, n.label AS label, n.kind AS kind, c.doorway AS doorway, c.widthM AS widthM
ORDER BY id, doorway
