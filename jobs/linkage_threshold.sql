-- The Linkage Diagram threshold (paper §4: "assigning the linked state to the highest 60%").
-- Input view edges_in(ix, iy, dir, votes, persons). Edges with fewer than $min_persons persons
-- are dropped first (privacy option). With E remaining voted edges sorted by votes descending,
-- the cut is the votes of edge number ceil($keep · E); every edge with at least the cut is linked.
-- $keep is passed as a decimal string so ceil() is exact (0.7 · 10 = 7, not 7.000000000000001).
WITH kept AS (
    SELECT ix, iy, dir, votes, persons
    FROM edges_in
    WHERE votes > 0 AND persons >= $min_persons
), ranked AS (
    SELECT votes,
           row_number() OVER (ORDER BY votes DESC) AS rn,
           count(*) OVER () AS n
    FROM kept
), cut AS (
    SELECT coalesce(max(votes) FILTER (
               WHERE rn = CEIL(CAST($keep AS DECIMAL(38, 18)) * CAST(n AS DECIMAL(38, 0)))), 0) AS v
    FROM ranked
)
SELECT CAST(k.ix AS INTEGER) AS ix,
       CAST(k.iy AS INTEGER) AS iy,
       CAST(k.dir AS TINYINT) AS dir,
       CAST(k.votes AS BIGINT) AS votes,
       CAST(k.persons AS BIGINT) AS persons,
       k.votes >= cut.v AS linked
FROM kept AS k, cut
ORDER BY ix, iy, dir
