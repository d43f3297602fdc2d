-- Sum the daily vote tables of an epoch window (paper §4, Fig. 8: 27 days).
-- $files: list of daily edge Parquet files (ix, iy, dir, votes, persons, pmask).
-- Distinct persons over the window are estimated by linear counting on the OR of the daily
-- 64-bit person sketches, 64·ln(64/Z) with Z zero bits (saturating at 64·ln 64), clamped to
-- [largest daily count, sum of daily counts] — both of which are exact bounds.
WITH summed AS (
    SELECT ix, iy, dir,
           sum(votes) AS votes,
           sum(persons) AS psum,
           max(persons) AS pmax,
           bit_or(pmask) AS pmask
    FROM read_parquet($files)
    GROUP BY ix, iy, dir
), est AS (
    SELECT *, 64 - bit_count(pmask) AS zeros FROM summed
)
SELECT CAST(ix AS INTEGER) AS ix,
       CAST(iy AS INTEGER) AS iy,
       CAST(dir AS TINYINT) AS dir,
       CAST(votes AS BIGINT) AS votes,
       CAST(greatest(pmax, least(psum, CAST(round(
           CASE WHEN zeros = 0 THEN 64 * ln(64) ELSE 64 * ln(64.0 / zeros) END) AS BIGINT)))
           AS BIGINT) AS persons
FROM est
ORDER BY ix, iy, dir
