-- Store one pending difference: order, event JSON, first epoch, count, alerted.
INSERT INTO drift_pending (ord, event, first_epoch, count, alerted) VALUES (?, ?, ?, ?, ?);
