-- decisions_base_put — keep the undecided topology of an epoch (see schemas/decisions.sql).
-- Parameters: epoch, topology (JSON).
INSERT OR REPLACE INTO decision_bases (epoch, topology) VALUES (?, ?);
