-- Stream one archive day file to the linkage kernel (treadmap.linkage.day_votes).
-- The archive stores each day sorted by (person, t); DuckDB preserves that order for a scan
-- without ORDER BY (preserve_insertion_order), so no global re-sort is paid here. The kernel
-- checks that each person's rows are contiguous and in time order and raises otherwise.
-- Persons go to the kernel as their 64-bit hash (pkey), which is much cheaper to hand over than
-- strings; t stays a timestamp[us] whose int64 microseconds are read without conversion.
-- $path: the day file.
SELECT hash(person) AS pkey,
       CAST(t AS TIMESTAMPTZ) AS t_us,
       CAST(x AS DOUBLE) AS x,
       CAST(y AS DOUBLE) AS y,
       CAST(z AS DOUBLE) AS z
FROM read_parquet($path)
