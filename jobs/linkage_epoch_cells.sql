-- Sum the daily occupancy tables of an epoch window. $files: daily cell Parquet files.
SELECT CAST(ix AS INTEGER) AS ix,
       CAST(iy AS INTEGER) AS iy,
       CAST(sum(sightings) AS BIGINT) AS sightings,
       sum(z_sum) AS z_sum,
       CAST(sum(z_count) AS BIGINT) AS z_count
FROM read_parquet($files)
GROUP BY ix, iy
ORDER BY ix, iy
