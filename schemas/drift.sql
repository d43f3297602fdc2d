-- Drift between epochs (treadmap.drift): hysteresis state and alerted change events.
-- No person data: subjects are spaces, doorways and objects only.

CREATE TABLE IF NOT EXISTS drift_state (
    baseline    VARCHAR,            -- the epoch every new epoch is diffed against
    last_epoch  VARCHAR             -- the last epoch observed
);

CREATE TABLE IF NOT EXISTS drift_pending (
    ord          INTEGER NOT NULL,  -- order of the pending differences
    event        VARCHAR NOT NULL,  -- the latest ChangeEvent as JSON
    first_epoch  VARCHAR NOT NULL,  -- first epoch the difference was seen in
    count        INTEGER NOT NULL,  -- consecutive epochs it was seen in
    alerted      BOOLEAN NOT NULL   -- already delivered to the sinks
);

CREATE TABLE IF NOT EXISTS changes (
    id              VARCHAR PRIMARY KEY,  -- treadmap.drift.change_id
    type            VARCHAR NOT NULL,
    epoch           VARCHAR NOT NULL,
    previous_epoch  VARCHAR,              -- NULL for operational alerts
    event           VARCHAR NOT NULL,     -- the alert object as JSON
    recorded_at     TIMESTAMPTZ NOT NULL DEFAULT current_timestamp,
    delivered       BOOLEAN NOT NULL DEFAULT false,  -- handed to the alert sinks
    graphed         BOOLEAN NOT NULL DEFAULT false   -- written as a (:Change) node
);
