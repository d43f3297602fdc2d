-- Stream one archive day file to the linkage kernel (treadmap.linkage.day_votes).
-- The archive stores each day sorted by (person, t); DuckDB preserves that order for a scan
-- without ORDER BY (preserve_insertion_order), so no global re-sort is paid here. The kernel
-- checks the order and raises if a file is not sorted.
-- $path: the day file.
SELECT person,
       epoch_us(t) AS t_us,
       CAST(x AS DOUBLE) AS x,
       CAST(y AS DOUBLE) AS y,
       CAST(z AS DOUBLE) AS z
FROM read_parquet($path)
