// can_reach — can one get from space $from to space $to in the current epoch? The shortest chain
// of spaces joined by doorways ((:Space)-[:CONNECTS_TO]-(:Space), either direction).
// Parameters: $from, $to (space ids, distinct). Returns one row {found, path (space ids), labels,
// doorways (doorway ids, one fewer than path), epochKey}; found is false when the spaces exist
// but are not connected; no row when either space does not exist.
// The epoch key is read once (see spaces.cypher).
MATCH (:Current {name: 'world'})-[:IS]->(e:Epoch)
WITH e.key AS key
MATCH (a:Space {key: key + ':' + $from}), (b:Space {key: key + ':' + $to})
OPTIONAL MATCH p = shortestPath((a)-[:CONNECTS_TO*]-(b))
RETURN p IS NOT NULL AS found,
       [n IN nodes(p) | n.id] AS path,
       [n IN nodes(p) | n.label] AS labels,
       [r IN relationships(p) | r.doorway] AS doorways,
       key AS epochKey
