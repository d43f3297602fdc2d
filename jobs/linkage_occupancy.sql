-- The plain occupancy grid the paper compares against (Fig. 4): sightings per cell.
-- Input view prepared(person, t_us, x, y, z). Cells as treadmap.model.Grid.cell_of.
-- $ox, $oy: grid origin (m); $cell: cell size (m); $cos, $sin: of the grid's angle to the
-- positioning frame (1, 0 for cells along its axes).
SELECT CAST(floor(((x - $ox) * $cos + (y - $oy) * $sin) / $cell) AS INTEGER) AS ix,
       CAST(floor(((y - $oy) * $cos - (x - $ox) * $sin) / $cell) AS INTEGER) AS iy,
       count(*) AS sightings,
       coalesce(sum(z), 0.0) AS z_sum,
       count(z) AS z_count
FROM prepared
GROUP BY ALL
ORDER BY ix, iy
