-- Order an in-memory sightings table for the linkage kernel (treadmap.linkage.prepare_sightings).
-- Input view sightings_in(person VARCHAR, t_us BIGINT, x, y, z DOUBLE, rownum BIGINT), rownum
-- being the row's position in the input file. Per person in time order; of duplicates of
-- (person, t) the first in file order is kept. pkey is the person's 64-bit hash, the key the
-- kernel uses (as in linkage_day_scan.sql).
SELECT person, hash(person) AS pkey, t_us, x, y, z
FROM sightings_in
QUALIFY row_number() OVER (PARTITION BY person, t_us ORDER BY rownum) = 1
ORDER BY person, t_us
