-- Positioning noise of one archive day file (treadmap.linkage.day_noise).
-- Per person in time order, the second difference x[k-1] - 2 x[k] + x[k+1] of three sightings
-- taken at even intervals: a person standing, sitting or walking at a steady pace barely
-- changes it, so its spread is the sensor's. For independent errors of standard deviation s
-- per axis it is normal with variance 6 s^2, whose median absolute value is 0.6745 * sqrt(6) * s;
-- the median ignores the turns and starts where people's own motion shows.
-- A median needs far fewer triples than a day holds: the first $max_rows rows of the file are
-- read (whole persons in time order, as the archive stores a day), which keeps the window's
-- sort small.
-- $path: the day file; $max_rows: rows read; $max_span: the longest span of a triple kept (s);
-- $even: how unevenly its two intervals may differ, as a fraction of the span.
WITH head AS (
    SELECT person, t, x, y FROM read_parquet($path) LIMIT $max_rows
), s AS (
    SELECT x, y, epoch(t) AS ts,
           lag(x) OVER w AS xa, lag(y) OVER w AS ya, epoch(lag(t) OVER w) AS ta,
           lead(x) OVER w AS xb, lead(y) OVER w AS yb, epoch(lead(t) OVER w) AS tb
    FROM head
    WINDOW w AS (PARTITION BY person ORDER BY t)
)
SELECT median(abs(xa - 2 * x + xb)) AS mad_x,
       median(abs(ya - 2 * y + yb)) AS mad_y,
       count(*) AS triples
FROM s
WHERE ta IS NOT NULL AND tb IS NOT NULL
  AND tb - ta <= $max_span
  AND abs((ts - ta) - (tb - ts)) <= $even * (tb - ta)
