-- Record one alerted change event; the same event twice is kept once.
INSERT INTO changes (id, type, epoch, previous_epoch, event) VALUES (?, ?, ?, ?, ?)
ON CONFLICT (id) DO NOTHING;
