-- Order an in-memory sightings table for the linkage kernel (treadmap.linkage.prepare_sightings).
-- Input view sightings_in(person VARCHAR, t_us BIGINT, x, y, z DOUBLE, rownum BIGINT), rownum
-- being the row's position in the input file. Per person in time order, ties of (person, t) in
-- file order: the kernel keeps the first of such duplicates and skips the rest (a plain sort is
-- about 2.5x cheaper here than de-duplicating with row_number() OVER (PARTITION BY person, t)).
-- pkey is the person's 64-bit hash, the key the kernel uses (as in linkage_day_scan.sql).
SELECT person, hash(person) AS pkey, t_us, x, y, z
FROM sightings_in
ORDER BY person, t_us, rownum
