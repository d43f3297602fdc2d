-- Statements on the DuckDB state file (schemas/state.sql), one per '-- name:' section.

-- name: epoch_digest
SELECT digest FROM epochs WHERE epoch = $epoch;

-- name: delete_epoch_regions
DELETE FROM regions WHERE epoch = $epoch;

-- name: delete_epoch_doorways
DELETE FROM doorways WHERE epoch = $epoch;

-- name: delete_epoch_objects
DELETE FROM objects WHERE epoch = $epoch;

-- name: delete_epoch
DELETE FROM epochs WHERE epoch = $epoch;

-- name: insert_epoch
INSERT INTO epochs (epoch, valid_from, valid_to, digest, published, topology)
VALUES ($epoch, $valid_from, $valid_to, $digest, NULL, $topology);

-- name: insert_region
INSERT INTO regions VALUES (?, ?, ?, ?, ?, ?);

-- name: insert_doorway
INSERT INTO doorways VALUES (?, ?, ?, ?, ?, ?, ?, ?);

-- name: insert_object
INSERT INTO objects VALUES (?, ?, ?, ?, ?, ?);

-- name: mark_published
UPDATE epochs SET published = $digest WHERE epoch = $epoch AND digest = $digest;

-- name: list_epochs
SELECT epoch, valid_from, valid_to, digest, published = digest AS published, created
FROM epochs ORDER BY valid_to, epoch;

-- name: latest_topology
SELECT topology, epoch FROM epochs ORDER BY valid_to DESC, epoch DESC LIMIT 1;

-- name: epoch_topology
SELECT topology, epoch FROM epochs WHERE epoch = $epoch;
