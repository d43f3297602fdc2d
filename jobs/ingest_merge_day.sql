-- Merge new sightings of one UTC day into the day's archive file: existing rows first, so an
-- exact duplicate of (person, t) keeps the archived one; the result is sorted by (person, t) so
-- the nightly job can stream the day without a global re-sort.
-- Inputs: tables old_day and new_day with the archive columns (person, t, x, y, z, floor).
SELECT person, t, x, y, z, floor
FROM (
    SELECT *, row_number() OVER (PARTITION BY person, t ORDER BY src, ord) AS k
    FROM (
        SELECT person, t, x, y, z, floor, 0 AS src, row_number() OVER () AS ord FROM old_day
        UNION ALL
        SELECT person, t, x, y, z, floor, 1 AS src, ord FROM new_day
    )
)
WHERE k = 1
ORDER BY person, t
