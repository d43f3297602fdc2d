// publish_epoch_commit — make a fully written epoch version live, in one transaction: the epoch's
// live version flips to $version, and when the epoch is not older than the current one (by
// validTo, then id) the (:Current {name:'world'}) pointer moves to it and it is chained after
// the previously current epoch by [:NEXT] (unless either is already chained). Publishing an
// older epoch (a late, pending one) completes it without making it current. The version it
// replaces becomes e.previousVersion: its content stays until the epoch is published again, so
// that a read which took the old version just before the flip still finds all of it.
// Parameters: $epoch, $version, $validFrom, $validTo, $counts (map), $digest, $publishedAt,
// $maxRadiusM (largest centroid-to-bbox-corner distance of a space: where_candidates uses it).
// Returns one row {epoch, previous, current}.
MATCH (e:Epoch {id: $epoch})
MERGE (cur:Current {name: 'world'})
WITH e, cur
OPTIONAL MATCH (cur)-[old:IS]->(prev:Epoch)
WITH e, cur, old, prev,
     prev IS NULL OR prev = e OR $validTo > prev.validTo
       OR ($validTo = prev.validTo AND $epoch >= prev.id) AS newest
FOREACH (_ IN CASE WHEN newest AND prev IS NOT NULL AND prev <> e
                    AND NOT EXISTS { (e)-[:NEXT]-() } AND NOT EXISTS { (prev)-[:NEXT]->() }
                   THEN [1] ELSE [] END | MERGE (prev)-[:NEXT]->(e))
FOREACH (_ IN CASE WHEN newest AND old IS NOT NULL AND prev <> e THEN [1] ELSE [] END |
         DELETE old)
FOREACH (_ IN CASE WHEN newest THEN [1] ELSE [] END | MERGE (cur)-[:IS]->(e))
SET e.previousVersion = CASE WHEN e.version IS NOT NULL AND e.version <> $version
                             THEN e.version ELSE e.previousVersion END
SET e.version = $version, e.key = $epoch + '#' + $version, e.complete = true,
    e.validFrom = $validFrom, e.validTo = $validTo, e.digest = $digest,
    e.publishedAt = $publishedAt, e.maxRadiusM = $maxRadiusM, e += $counts
RETURN e.id AS epoch, prev.id AS previous, newest AS current
