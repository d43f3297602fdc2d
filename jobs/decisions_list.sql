-- decisions_list — operator decisions in the order they were made (the order they are applied).
-- Parameter: include_inactive (boolean).
SELECT id, kind, geometry, parts, label, space_kind, subject, epoch,
       strftime(created_at AT TIME ZONE 'UTC', '%Y-%m-%dT%H:%M:%SZ') AS created_at, active
FROM decisions
WHERE active OR ?
ORDER BY id;
