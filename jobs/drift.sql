-- Statements on the drift tables (schemas/drift.sql), one per '-- name:' section.

-- name: state_get
-- The hysteresis baseline and last observed epoch (at most one row).
SELECT baseline, last_epoch FROM drift_state LIMIT 1;

-- name: pending_get
-- Pending differences from the baseline, in their stored order.
SELECT event, first_epoch, count, alerted FROM drift_pending ORDER BY ord;

-- name: state_clear
DELETE FROM drift_state;

-- name: pending_clear
DELETE FROM drift_pending;

-- name: state_put
INSERT INTO drift_state (baseline, last_epoch) VALUES (?, ?);

-- name: pending_put
INSERT INTO drift_pending (ord, event, first_epoch, count, alerted) VALUES (?, ?, ?, ?, ?);

-- name: changes_put
-- Record one alerted change event; the same event twice is kept once.
INSERT INTO changes (id, type, epoch, previous_epoch, event) VALUES (?, ?, ?, ?, ?)
ON CONFLICT (id) DO NOTHING;

-- name: changes_get
-- Alerted change events, oldest first; all of them when the epoch parameter is NULL.
SELECT event FROM changes WHERE (CAST(? AS VARCHAR) IS NULL OR epoch = ?) ORDER BY recorded_at, id;

-- name: changes_all
-- Every alerted change with its id, oldest first (the plugin delivers the ones it has not seen).
SELECT id, event, recorded_at FROM changes ORDER BY recorded_at, id;

-- name: changes_undelivered
SELECT id, event FROM changes WHERE NOT delivered ORDER BY recorded_at, id;

-- name: changes_mark_delivered
UPDATE changes SET delivered = true WHERE id = ?;

-- name: changes_ungraphed
SELECT id, event FROM changes WHERE NOT graphed ORDER BY recorded_at, id;

-- name: changes_mark_graphed
UPDATE changes SET graphed = true WHERE id = ?;
