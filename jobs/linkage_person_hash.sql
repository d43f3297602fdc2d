-- The 64-bit key of one person identifier as the linkage jobs compute it (hash(person)); its
-- low 6 bits are the person's bit in the pmask sketch. Parameter: the identifier.
SELECT hash(CAST(? AS VARCHAR)) AS pkey
