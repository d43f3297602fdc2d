// space_names — ids, labels and kinds of every space of the current epoch, with the key of the
// epoch version they hold for (the client resolves names locally until the key changes).
// No parameters. Returns rows {id, label, kind, epochKey}.
MATCH (:Current {name: 'world'})-[:IS]->(e:Epoch)<-[:IN_EPOCH]-(s:Space)
WHERE s.version = e.version
RETURN s.id AS id, s.label AS label, s.kind AS kind, e.key AS epochKey
