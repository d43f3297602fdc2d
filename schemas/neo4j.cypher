// neo4j — the world-model schema (Neo4j 5.26 Community), applied idempotently by
// treadmap.world.WorldClient.apply_schema(): statements are separated by ";" at line ends and all
// use IF NOT EXISTS. Community edition has unique constraints but no type/existence constraints.
// Vocabulary after OGC IndoorGML 2.0 (cells and boundaries as a dual graph): (:Epoch), (:Space)
// with (:Room) or (:Corridor), (:Doorway), (:Object), (:Waypoint), (:Current) -[:IS]-> (:Epoch).
// Element nodes carry `key` = "<epoch>#<version>:<id>" (epoch- and version-scoped, so epochs never
// collide) besides the topology's own `id`; positions are cartesian point() values.
CREATE CONSTRAINT epoch_id IF NOT EXISTS FOR (e:Epoch) REQUIRE e.id IS UNIQUE;
CREATE CONSTRAINT current_name IF NOT EXISTS FOR (c:Current) REQUIRE c.name IS UNIQUE;
CREATE CONSTRAINT space_key IF NOT EXISTS FOR (s:Space) REQUIRE s.key IS UNIQUE;
CREATE CONSTRAINT doorway_key IF NOT EXISTS FOR (d:Doorway) REQUIRE d.key IS UNIQUE;
CREATE CONSTRAINT object_key IF NOT EXISTS FOR (o:Object) REQUIRE o.key IS UNIQUE;
CREATE CONSTRAINT waypoint_key IF NOT EXISTS FOR (w:Waypoint) REQUIRE w.key IS UNIQUE;
CREATE INDEX space_label IF NOT EXISTS FOR (s:Space) ON (s.label);
CREATE POINT INDEX space_centroid IF NOT EXISTS FOR (s:Space) ON (s.centroid);
CREATE POINT INDEX doorway_position IF NOT EXISTS FOR (d:Doorway) ON (d.position);
CREATE POINT INDEX object_position IF NOT EXISTS FOR (o:Object) ON (o.position);
CREATE POINT INDEX waypoint_position IF NOT EXISTS FOR (w:Waypoint) ON (w.position);
