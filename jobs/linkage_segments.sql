-- LT segmentation and pair features (paper §4): the set part of the linkage rule.
-- Input view prepared(person VARCHAR, t_us BIGINT, x, y DOUBLE), already de-duplicated.
-- A "real gap" of the anchor rule is exactly a consecutive pair at least LT apart (the anchor
-- is never later than the previous sighting), so the rule runs independently on each segment
-- between such gaps. Per segment: sightings, span, path length along consecutive sightings and
-- the largest single step, which tell how much the LL gate will thin the links.
-- $lt_us: the Linkage Time in microseconds.
WITH pairs AS (
    SELECT person, t_us, x, y,
           t_us - lag(t_us) OVER w AS dt_us,
           sqrt(power(x - lag(x) OVER w, 2) + power(y - lag(y) OVER w, 2)) AS step_m
    FROM prepared
    WINDOW w AS (PARTITION BY person ORDER BY t_us)
), segs AS (
    SELECT *,
           sum(CASE WHEN dt_us IS NULL OR dt_us >= $lt_us THEN 1 ELSE 0 END)
               OVER (PARTITION BY person ORDER BY t_us ROWS UNBOUNDED PRECEDING) AS seg
    FROM pairs
)
SELECT person, seg,
       count(*) AS sightings,
       (max(t_us) - min(t_us)) / 1e6 AS span_s,
       coalesce(sum(step_m) FILTER (WHERE dt_us < $lt_us), 0.0) AS path_m,
       coalesce(max(step_m) FILTER (WHERE dt_us < $lt_us), 0.0) AS max_step_m
FROM segs
GROUP BY person, seg
ORDER BY person, seg
