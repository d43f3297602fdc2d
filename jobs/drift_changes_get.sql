-- Alerted change events, oldest first; all of them when the epoch parameter is NULL.
SELECT event FROM changes WHERE (? IS NULL OR epoch = ?) ORDER BY recorded_at, id;
