// resolve_spaces — find spaces of the current epoch by id or by label (case-insensitive).
// Parameters: $names (list of strings). Returns rows {name, id, label, kind}: one per match
// (an id match and label matches of the same name may both appear; none when nothing matches).
MATCH (:Current {name: 'world'})-[:IS]->(e:Epoch)
UNWIND $names AS name
CALL (e, name) {
  MATCH (s:Space {key: e.key + ':' + name})
  RETURN s
  UNION
  MATCH (s:Space)-[:IN_EPOCH]->(e)
  WHERE s.version = e.version AND toLower(s.label) = toLower(name)
  RETURN s
}
RETURN name, s.id AS id, s.label AS label, s.kind AS kind
ORDER BY name, id
