// publish_epoch_commit — make a fully written epoch version current, in one transaction:
// the epoch's live version flips to $version, the (:Current {name:'world'}) pointer moves to it,
// and the epoch is chained after the previously current one by [:NEXT] (unless already chained).
// Parameters: $epoch, $version, $validFrom, $validTo, $counts (map), $digest, $publishedAt.
MATCH (e:Epoch {id: $epoch})
MERGE (cur:Current {name: 'world'})
WITH e, cur
OPTIONAL MATCH (cur)-[old:IS]->(prev:Epoch)
WITH e, cur, old, prev
FOREACH (_ IN CASE WHEN prev IS NOT NULL AND prev <> e
                    AND NOT EXISTS { (e)-[:NEXT]-() } AND NOT EXISTS { (prev)-[:NEXT]->() }
                   THEN [1] ELSE [] END | MERGE (prev)-[:NEXT]->(e))
FOREACH (_ IN CASE WHEN old IS NOT NULL AND prev <> e THEN [1] ELSE [] END | DELETE old)
MERGE (cur)-[:IS]->(e)
SET e.version = $version, e.key = $epoch + '#' + $version, e.complete = true,
    e.validFrom = $validFrom, e.validTo = $validTo, e.digest = $digest,
    e.publishedAt = $publishedAt, e += $counts
RETURN e.id AS epoch, prev.id AS previous
