-- Forget the hysteresis state before writing the new one (inside a transaction).
DELETE FROM drift_state;
DELETE FROM drift_pending;
