-- Store the hysteresis baseline ($1) and the last observed epoch ($2).
INSERT INTO drift_state (baseline, last_epoch) VALUES (?, ?);
