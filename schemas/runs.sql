-- Refresh runs (treadmap.schedule.record_run): one row per `treadmap refresh`, scheduled or manual.
CREATE TABLE IF NOT EXISTS runs (
    id          VARCHAR PRIMARY KEY,
    started     TIMESTAMPTZ NOT NULL,
    ended       TIMESTAMPTZ,
    status      VARCHAR NOT NULL,     -- running | ok | failed | interrupted
    trigger     VARCHAR NOT NULL,     -- manual | schedule | plugin
    pid         INTEGER,
    host        VARCHAR,
    command     VARCHAR,
    days        INTEGER,              -- day partitions newly voted
    sightings   BIGINT,               -- sightings in those days
    epoch       VARCHAR,
    counts      VARCHAR,              -- JSON: regions, doorways, objects, waypoints, events...
    note        VARCHAR,
    error       VARCHAR
);
