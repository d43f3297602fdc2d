-- Mark exact duplicates of (person, t) among valid rows: the first occurrence (lowest row) wins.
-- Input: table valid_rows(row, person, t, ...). Output: the rows that are duplicates.
SELECT row, person, t
FROM (
    SELECT row, person, t,
           row_number() OVER (PARTITION BY person, t ORDER BY row) AS k
    FROM valid_rows
)
WHERE k > 1
ORDER BY row
