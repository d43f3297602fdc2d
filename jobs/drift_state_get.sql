-- The hysteresis baseline and last observed epoch (at most one row).
SELECT baseline, last_epoch FROM drift_state LIMIT 1;
