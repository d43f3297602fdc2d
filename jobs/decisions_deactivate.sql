-- decisions_deactivate — withdraw one decision (kept for the record, no longer applied).
-- Parameter: id. Returns the id when it existed and was active.
UPDATE decisions SET active = FALSE WHERE id = ? AND active RETURNING id;
