-- Statements on the runs table (schemas/runs.sql), one per '-- name:' section.

-- name: insert
INSERT INTO runs (id, started, status, trigger, pid, host, command)
VALUES ($id, $started, 'running', $trigger, $pid, $host, $command);

-- name: update
UPDATE runs SET status = $status, ended = $ended, days = $days, sightings = $sightings,
    epoch = $epoch, counts = $counts, note = $note, error = $error
WHERE id = $id;

-- name: running
SELECT id, pid, host FROM runs WHERE status = 'running' ORDER BY started;

-- name: interrupt
UPDATE runs SET status = 'interrupted', ended = $ended, error = $error WHERE id = $id;

-- name: last
SELECT id, started, ended, status, trigger, pid, host, days, sightings, epoch, counts, note, error
FROM runs ORDER BY started DESC, id DESC LIMIT $limit;
