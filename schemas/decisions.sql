-- decisions — operator decisions (paper §5: operators "assign semantics and confirm and merge the
-- correct partitions"), kept outside the graph in <state>/treadmap.duckdb and re-applied to every
-- later epoch by treadmap.operators.apply_decisions (regions matched by overlap, doorways by
-- position). Applied idempotently (CREATE ... IF NOT EXISTS) on every open.
--   kind      label | merge | split | door_confirm | door_reject
--   geometry  WKT of what was decided on: the region polygon (label, split), the union of the
--             merged regions (merge), the doorway midpoint POINT (door_*)
--   parts     JSON list of WKT: the member polygons (merge), the cut line (split), the doorway
--             line (door_*)
--   subject   the ids/names the operator typed, for display only (ids change between epochs)
CREATE SEQUENCE IF NOT EXISTS decisions_seq START 1;
CREATE TABLE IF NOT EXISTS decisions (
    id          BIGINT PRIMARY KEY DEFAULT nextval('decisions_seq'),
    kind        VARCHAR NOT NULL
                CHECK (kind IN ('label', 'merge', 'split', 'door_confirm', 'door_reject')),
    geometry    VARCHAR NOT NULL,
    parts       VARCHAR NOT NULL DEFAULT '[]',
    label       VARCHAR,
    space_kind  VARCHAR,
    subject     VARCHAR NOT NULL,
    epoch       VARCHAR,
    created_at  TIMESTAMPTZ NOT NULL DEFAULT current_timestamp,
    active      BOOLEAN NOT NULL DEFAULT TRUE
);
-- decision_bases — the topology of an epoch as the topology stage produced it, before any
-- decision was applied (JSON of treadmap.state.topology_json), so decisions made or withdrawn
-- later can be re-applied from scratch to the current epoch.
CREATE TABLE IF NOT EXISTS decision_bases (
    epoch     VARCHAR PRIMARY KEY,
    topology  VARCHAR NOT NULL,
    saved_at  TIMESTAMPTZ NOT NULL DEFAULT current_timestamp
);
