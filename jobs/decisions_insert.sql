-- decisions_insert — record one operator decision; returns its id.
-- Parameters (positional): kind, geometry (WKT), parts (JSON list of WKT), label, space_kind,
-- subject, epoch.
INSERT INTO decisions (kind, geometry, parts, label, space_kind, subject, epoch)
VALUES (?, ?, ?, ?, ?, ?, ?)
RETURNING id, strftime(created_at AT TIME ZONE 'UTC', '%Y-%m-%dT%H:%M:%SZ');
