-- Walking directions (for the cell grid's angle, treadmap.linkage.walking_angle): the steps
-- between each person's consecutive sightings less than LT apart and 0.2-2 m long (walking,
-- not sitting jitter nor a jump), binned by heading modulo 90 degrees (a corridor walked both
-- ways and the corridors square to it fall in one bin) and weighted by their length.
-- Input view prepared(person VARCHAR, t_us BIGINT, x, y DOUBLE). $lt_us: LT in microseconds.
-- Output: bin (0-89, whole degrees anticlockwise from the x axis), metres walked in it, and
-- the sums of metres * cos(4 * heading) and * sin(4 * heading) for the mean heading modulo 90.
WITH steps AS (
    SELECT x - lag(x) OVER w AS dx,
           y - lag(y) OVER w AS dy,
           t_us - lag(t_us) OVER w AS dt_us
    FROM prepared
    WINDOW w AS (PARTITION BY person ORDER BY t_us)
), walked AS (
    SELECT dx, dy, sqrt(dx * dx + dy * dy) AS step_m
    FROM steps
    WHERE dt_us < $lt_us
)
SELECT CAST(floor(((degrees(atan2(dy, dx)) % 90.0) + 90.0) % 90.0) AS INTEGER) % 90 AS bin,
       sum(step_m) AS metres,
       sum(step_m * cos(4.0 * atan2(dy, dx))) AS c4,
       sum(step_m * sin(4.0 * atan2(dy, dx))) AS s4
FROM walked
WHERE step_m BETWEEN 0.2 AND 2.0
GROUP BY ALL
ORDER BY bin
