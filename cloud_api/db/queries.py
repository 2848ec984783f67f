"""Named SQL of the ingestion path, with bound parameters only (no SQL or WKT built from values)."""

from __future__ import annotations

AUTH_VEHICLE = "SELECT vehicle_id FROM vehicles WHERE token_hash = %s AND revoked_at IS NULL"

# One statement, hence one transaction even in autocommit mode: the upload, its observations and the
# work items that ask for their fusion are stored together or not at all. The unique constraint on
# (vehicle_id, idempotency_key) decides between "new" and "retry" inside the same statement, so two
# concurrent retries cannot both insert (no read-then-write race). Regions are sorted by the caller so
# that concurrent uploads take the pending-job index entries in the same order (no deadlock). An upload
# that joins an existing pending job locks its row until the upload commits (``DO UPDATE ... WHERE false``
# locks without writing), so a worker's claim (``SKIP LOCKED``) cannot take the job before the upload is
# visible: the fusion would miss it, and no job would be left to fuse it. The rows travel as one JSON
# parameter (cheaper to build and send than a dozen typed arrays), the geometries as one binary bytea[]
# (no hex text to build or to parse), joined by ordinal.
INGEST_UPLOAD = """
WITH up AS (
    INSERT INTO uploads (upload_id, vehicle_id, idempotency_key, body_sha256, content_type, raw_body,
                         drive_id, started_at, ended_at, n_lanes, n_observations)
    SELECT %(upload_id)s, %(vehicle_id)s, %(key)s, %(sha)s, %(content_type)s, %(raw)s,
           %(drive_id)s, %(started_at)s, %(ended_at)s, %(n_lanes)s, %(n_obs)s
    -- token_live: when the caller was known only by a token hint (services/token_cache.py), the token
    -- must still be this vehicle's and not revoked, checked in the statement that stores the upload.
    WHERE %(token)s::bytea IS NULL
       OR EXISTS (SELECT 1 FROM vehicles
                  WHERE token_hash = %(token)s::bytea AND vehicle_id = %(vehicle_id)s AND revoked_at IS NULL)
    ON CONFLICT (vehicle_id, idempotency_key) DO NOTHING
    RETURNING upload_id
), obs AS (
    INSERT INTO observations (upload_id, lane_index, kind, vehicle_id, drive_id, road_id, lane_id, lane_count,
                              osm_lane_count, position, line_type, confidence, observed_at, n_vertices, geom)
    SELECT up.upload_id, t.lane_index, t.kind, %(vehicle_id)s, %(drive_id)s, t.road_id, t.lane_id, t.lane_count,
           t.osm_lane_count, t.position, t.line_type, t.confidence, t.observed_at, t.n_vertices,
           ST_GeomFromEWKB(g.wkb)
    FROM up, jsonb_to_recordset(%(rows)s::jsonb)
         AS t(lane_index smallint, kind text, road_id text, lane_id smallint, lane_count smallint,
              osm_lane_count smallint, position smallint, line_type text, confidence float8, observed_at timestamptz,
              n_vertices int, i bigint)
         JOIN unnest(%(wkb)b::bytea[]) WITH ORDINALITY AS g(wkb, i) ON g.i = t.i
), jobs AS (
    INSERT INTO fusion_jobs (region)
    SELECT r FROM up, jsonb_array_elements_text(%(regions)s::jsonb) AS r
    ON CONFLICT (region) WHERE status = 'pending' DO UPDATE SET region = EXCLUDED.region WHERE false
)
SELECT upload_id FROM up
"""

UPLOAD_BY_KEY = "SELECT upload_id, body_sha256 FROM uploads WHERE vehicle_id = %s AND idempotency_key = %s"

UPLOAD_STATE = """
SELECT upload_id, vehicle_id, drive_id, status, status_reason, received_at, n_lanes, n_observations
FROM uploads WHERE upload_id = %s
"""

CREATE_VEHICLE = """
INSERT INTO vehicles (vehicle_id, token_hash) VALUES (%s, %s)
ON CONFLICT (vehicle_id) DO NOTHING RETURNING vehicle_id
"""

REVOKE_VEHICLE = """
UPDATE vehicles SET revoked_at = coalesce(revoked_at, now()) WHERE vehicle_id = %s RETURNING vehicle_id
"""

FUSION_STATUS = """
WITH running_regions AS (SELECT DISTINCT region FROM fusion_jobs WHERE status = 'running'),
accepted AS (SELECT upload_id FROM uploads WHERE status = 'accepted'),
running_uploads AS (
    SELECT count(DISTINCT o.upload_id) AS n
    FROM observations o JOIN accepted a USING (upload_id)
    WHERE o.fused_at IS NULL AND o.road_id IN (SELECT region FROM running_regions)
)
SELECT (SELECT count(*) FROM accepted) AS accepted,
       (SELECT n FROM running_uploads) AS running,
       (SELECT count(*) FROM uploads WHERE status = 'failed') AS failed,
       (SELECT coalesce(max(seq), 0) FROM map_changes) AS map_seq,
       (SELECT count(*) FROM fusion_jobs WHERE status = 'pending') AS jobs_pending,
       (SELECT count(*) FROM fusion_jobs WHERE status = 'running') AS jobs_running,
       (SELECT count(*) FROM fusion_jobs WHERE status = 'failed') AS jobs_failed,
       (SELECT count(*) FROM fused_boundaries WHERE retired_at IS NULL) AS boundaries
"""

# Lane records whose boundaries intersect a bbox (evaluate/export commands and GET /v1/map/export).
LANES_IN_BBOX = """
SELECT lane_id, road_id, number, left_boundary_id, right_boundary_id, width_mean_m, width_min_m, width_max_m,
       successors, predecessors
FROM fused_lanes l
WHERE EXISTS (
    SELECT 1 FROM fused_boundaries b
    WHERE b.boundary_id IN (l.left_boundary_id, l.right_boundary_id) AND b.retired_at IS NULL
      AND ST_Intersects(b.geom, ST_MakeEnvelope(%s, %s, %s, %s, 4326))
)
ORDER BY road_id, number
"""
LANE_KEYS = (
    "lane_id",
    "road_id",
    "number",
    "left_boundary_id",
    "right_boundary_id",
    "width_mean_m",
    "width_min_m",
    "width_max_m",
    "successors",
    "predecessors",
)
