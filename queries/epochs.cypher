// epochs — every published (complete) epoch, oldest first, with whether it is current.
// No parameters. Returns rows {epoch, validFrom, validTo, current, next}.
MATCH (e:Epoch) WHERE e.complete
OPTIONAL MATCH (c:Current {name: 'world'})-[:IS]->(e)
OPTIONAL MATCH (e)-[:NEXT]->(n:Epoch)
RETURN e.id AS epoch, e.validFrom AS validFrom, e.validTo AS validTo, c IS NOT NULL AS current,
       n.id AS next
ORDER BY e.validFrom, e.id
