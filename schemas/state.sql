-- DuckDB state (a rebuildable cache: the Parquet archive and daily vote files are the record).
CREATE TABLE IF NOT EXISTS epochs (
    epoch       VARCHAR PRIMARY KEY,
    valid_from  VARCHAR NOT NULL,
    valid_to    VARCHAR NOT NULL,
    digest      VARCHAR NOT NULL,
    published   VARCHAR,            -- digest of the content last published to the graph
    created     TIMESTAMPTZ NOT NULL DEFAULT now(),
    topology    VARCHAR NOT NULL    -- canonical JSON (treadmap.state.topology_json)
);
CREATE TABLE IF NOT EXISTS regions (
    epoch VARCHAR, id VARCHAR, kind VARCHAR, label VARCHAR, area_m2 DOUBLE, wkt VARCHAR,
    PRIMARY KEY (epoch, id)
);
CREATE TABLE IF NOT EXISTS doorways (
    epoch VARCHAR, id VARCHAR, region_a VARCHAR, region_b VARCHAR, width_m DOUBLE,
    clearance_m DOUBLE, confidence DOUBLE, wkt VARCHAR,
    PRIMARY KEY (epoch, id)
);
CREATE TABLE IF NOT EXISTS objects (
    epoch VARCHAR, id VARCHAR, kind VARCHAR, size_a_m DOUBLE, size_b_m DOUBLE, wkt VARCHAR,
    PRIMARY KEY (epoch, id)
);
