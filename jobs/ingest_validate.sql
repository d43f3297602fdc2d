-- Validate raw sightings (every field as text) against the sightings contract.
-- Input: table raw_rows(row BIGINT, person VARCHAR, t VARCHAR, x VARCHAR, y VARCHAR, z VARCHAR,
--        floor VARCHAR). Output: one row per input row with typed values and, for a bad row, the
-- reason and a detail naming the field. Times: epoch seconds, or ISO-8601 with a zone
-- (Z or +HH:MM); a time without a zone is ambiguous and refused.
WITH parsed AS (
    SELECT
        row,
        nullif(trim(person), '') AS person,
        nullif(trim(t), '') AS t_txt,
        nullif(trim(x), '') AS x_txt,
        nullif(trim(y), '') AS y_txt,
        nullif(trim(z), '') AS z_txt,
        nullif(trim(floor), '') AS floor,
        TRY_CAST(nullif(trim(t), '') AS DOUBLE) AS t_num,
        CASE WHEN regexp_matches(trim(t), '[0-9](Z|z|[+-][0-9]{2}(:?[0-9]{2})?)$')
             THEN TRY_CAST(trim(t) AS TIMESTAMPTZ) END AS t_iso,
        TRY_CAST(nullif(trim(x), '') AS DOUBLE) AS xd,
        TRY_CAST(nullif(trim(y), '') AS DOUBLE) AS yd,
        TRY_CAST(nullif(trim(z), '') AS DOUBLE) AS zd
    FROM raw_rows
),
judged AS (
    SELECT *,
        CASE
            WHEN person IS NULL THEN 'missing_value'
            WHEN t_txt IS NULL THEN 'missing_value'
            WHEN x_txt IS NULL OR y_txt IS NULL THEN 'missing_value'
            WHEN t_num IS NULL AND t_iso IS NULL AND regexp_matches(t_txt, '^[0-9]{4}-')
                 AND TRY_CAST(t_txt AS TIMESTAMP) IS NOT NULL THEN 'time_without_zone'
            WHEN t_num IS NULL AND t_iso IS NULL THEN 'unparsable_time'
            WHEN xd IS NULL OR yd IS NULL OR (z_txt IS NOT NULL AND zd IS NULL) THEN 'wrong_type'
            WHEN (t_num IS NOT NULL AND NOT isfinite(t_num)) OR NOT isfinite(xd) OR NOT isfinite(yd)
                 OR (zd IS NOT NULL AND NOT isfinite(zd)) THEN 'non_finite'
        END AS reason
    FROM parsed
)
SELECT
    row,
    person,
    CASE WHEN reason IS NULL THEN
        coalesce(CASE WHEN t_num IS NOT NULL THEN make_timestamptz(CAST(round(t_num * 1e6) AS BIGINT)) END, t_iso)
    END AS t,
    xd AS x,
    yd AS y,
    zd AS z,
    floor,
    reason,
    CASE reason
        WHEN 'missing_value' THEN 'missing ' || CASE WHEN person IS NULL THEN 'person'
                                                    WHEN t_txt IS NULL THEN 't'
                                                    WHEN x_txt IS NULL THEN 'x' ELSE 'y' END
        WHEN 'time_without_zone' THEN 't=' || t_txt || ' has no time zone'
        WHEN 'unparsable_time' THEN 't=' || t_txt || ' is neither ISO-8601 with zone nor epoch seconds'
        WHEN 'wrong_type' THEN CASE WHEN xd IS NULL THEN 'x=' || x_txt
                                    WHEN yd IS NULL THEN 'y=' || y_txt
                                    ELSE 'z=' || z_txt END || ' is not a number'
        WHEN 'non_finite' THEN 'non-finite value in ' ||
            CASE WHEN t_num IS NOT NULL AND NOT isfinite(t_num) THEN 't'
                 WHEN NOT isfinite(xd) THEN 'x' WHEN NOT isfinite(yd) THEN 'y' ELSE 'z' END
    END AS detail
FROM judged
ORDER BY row
