// space_names — ids, labels and kinds of every space of the current epoch, with the key of the
// epoch version they hold for (the client resolves names locally until the key changes).
// No parameters. Returns rows {id, label, kind, epochKey}.
// The live version and key are read once (see spaces.cypher).
MATCH (:Current {name: 'world'})-[:IS]->(e:Epoch)
WITH e, e.version AS version, e.key AS key
MATCH (e)<-[:IN_EPOCH]-(s:Space)
WHERE s.version = version
RETURN s.id AS id, s.label AS label, s.kind AS kind, key AS epochKey
