// dump — every node and relationship of the database with labels and properties (tests compare
// dumps before/after an operation; not for large graphs).
// No parameters. Returns rows {kind: 'node'|'rel', labels, props, start, end}, where start/end
// are the `key`, `id` or `name` of the endpoints of a relationship.
CALL () {
  MATCH (n)
  RETURN 'node' AS kind, labels(n) AS labels, properties(n) AS props, null AS start, null AS end
  UNION ALL
  MATCH (a)-[r]->(b)
  RETURN 'rel' AS kind, [type(r)] AS labels, properties(r) AS props,
         coalesce(a.key, a.id, a.name) AS start, coalesce(b.key, b.id, b.name) AS end
}
RETURN kind, labels, props, start, end
