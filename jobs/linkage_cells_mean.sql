-- Occupancy cells with mean tag height (paper Fig. 4; z for tables, §5 Fig. 12).
-- Input view cells_in(ix, iy, sightings, z_sum, z_count).
SELECT CAST(ix AS INTEGER) AS ix,
       CAST(iy AS INTEGER) AS iy,
       CAST(sightings AS BIGINT) AS sightings,
       CASE WHEN z_count > 0 THEN z_sum / z_count ELSE CAST('NaN' AS DOUBLE) END AS z_mean
FROM cells_in
ORDER BY ix, iy
