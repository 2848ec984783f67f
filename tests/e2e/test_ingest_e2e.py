"""End to end through real HTTP (uvicorn) and real PostGIS: vehicles, JSON and KML uploads, idempotency."""

from __future__ import annotations

import uuid

import psycopg
import pytest

from tests import pg
from tests.uploads import dumps, to_kml, upload

pytestmark = pytest.mark.e2e

JSON = {"Content-Type": "application/json"}
KML = {"Content-Type": "application/vnd.google-earth.kml+xml"}


def _rows(db_url: str, sql: str, *args):
    with psycopg.connect(pg.libpq(db_url)) as conn:
        return conn.execute(sql, args).fetchall()


def test_vehicle_uploads_json_and_kml_idempotently(live_api):
    token = live_api.new_vehicle("veh-17")
    body = upload("veh-17", lanes=3)
    key = str(uuid.uuid4())
    with live_api.client(token) as c:
        first = c.post("/v1/uploads", content=dumps(body), headers={**JSON, "Idempotency-Key": key})
        assert first.status_code == 201, first.text
        assert first.json()["status"] == "accepted"
        again = c.post("/v1/uploads", content=dumps(body), headers={**JSON, "Idempotency-Key": key})
        assert again.status_code == 201 and again.json() == first.json()
        other = upload("veh-17", lanes=2)
        clash = c.post("/v1/uploads", content=dumps(other), headers={**JSON, "Idempotency-Key": key})
        assert clash.status_code == 409, clash.text
        assert "Idempotency-Key" in clash.json()["message"]

        kml_body = upload("veh-17", lanes=2)
        kml_key = str(uuid.uuid4())
        k1 = c.post("/v1/uploads", content=to_kml(kml_body), headers={**KML, "Idempotency-Key": kml_key})
        assert k1.status_code == 201, k1.text
        k2 = c.post("/v1/uploads", content=to_kml(kml_body), headers={**KML, "Idempotency-Key": kml_key})
        assert k2.json() == k1.json()

        state = c.get(f"/v1/uploads/{first.json()['upload_id']}")
        assert state.status_code == 200 and state.json()["status"] == "accepted"
        assert state.json()["n_observations"] == 9

    uploads = _rows(
        live_api.db_url,
        "SELECT upload_id::text, content_type, n_lanes, raw_body IS NOT NULL FROM uploads ORDER BY received_at",
    )
    assert [(u[1], u[2], u[3]) for u in uploads] == [("json", 3, True), ("kml", 2, True)]
    obs = _rows(
        live_api.db_url,
        "SELECT kind, position, lane_id, ST_SRID(geom), ST_NPoints(geom), ST_Z(ST_StartPoint(geom)) "
        "FROM observations WHERE upload_id = %s::uuid ORDER BY lane_index, kind",
        first.json()["upload_id"],
    )
    assert len(obs) == 9
    assert {(k, p) for k, p, *_ in obs if k != "trajectory"} == {
        ("left", 0),
        ("right", 1),
        ("left", 1),
        ("right", 2),
        ("left", 2),
        ("right", 3),
    }
    assert all(srid == 4326 and n == 50 and z == 100.0 for *_, srid, n, z in obs)
    # One coalesced work item for the region, stored with the uploads.
    assert _rows(live_api.db_url, "SELECT region, status FROM fusion_jobs") == [("osm:way/1000", "pending")]
    # The stored geometry is the uploaded geometry to the last bit.
    first_vertex = _rows(
        live_api.db_url,
        "SELECT ST_X(ST_StartPoint(geom)), ST_Y(ST_StartPoint(geom)) FROM observations "
        "WHERE upload_id = %s::uuid AND kind = 'left' AND lane_index = 0",
        first.json()["upload_id"],
    )[0]
    assert list(first_vertex) == body["lanes"][0]["left_boundary"]["coordinates"][0][:2]


def test_tokens_roles_and_revocation(live_api):
    token_a = live_api.new_vehicle("veh-a")
    token_b = live_api.new_vehicle("veh-b")
    with live_api.operator() as op:
        assert op.post("/v1/vehicles", json={"vehicle_id": "veh-a"}).status_code == 409
    body = upload("veh-a")
    with live_api.client(token_b) as c:
        r = c.post("/v1/uploads", content=dumps(body), headers={**JSON, "Idempotency-Key": "k1"})
        assert r.status_code == 403
    with live_api.client(token_a) as c:
        r = c.post("/v1/uploads", content=dumps(body), headers={**JSON, "Idempotency-Key": "k1"})
        assert r.status_code == 201
        upload_id = r.json()["upload_id"]
    with live_api.client(token_b) as c:
        assert c.get(f"/v1/uploads/{upload_id}").status_code == 404
    with live_api.operator() as op:
        assert op.get(f"/v1/uploads/{upload_id}").status_code == 200
        assert op.delete("/v1/vehicles/veh-a").status_code == 204
    with live_api.client(token_a) as c:
        r = c.post("/v1/uploads", content=dumps(upload("veh-a")), headers={**JSON, "Idempotency-Key": "k2"})
        assert r.status_code == 401
    assert _rows(live_api.db_url, "SELECT count(*) FROM uploads") == [(1,)]
    assert _rows(
        live_api.db_url, "SELECT count(*) FROM vehicles WHERE token_hash = convert_to(%s, 'UTF8')", token_b
    ) == [(0,)]


def test_operations_endpoints(live_api):
    token = live_api.new_vehicle("veh-ops")
    with live_api.client() as c:
        assert c.get("/healthz").json() == {"status": "ok"}
        assert c.get("/readyz").json()["status"] == "ready"
        assert c.get("/v1/fusion/status").status_code == 401
    with live_api.client(token) as c:
        c.post("/v1/uploads", content=dumps(upload("veh-ops")), headers={**JSON, "Idempotency-Key": "x"})
        status = c.get("/v1/fusion/status").json()
        assert status["pending"] == 1 and status["running"] == 0 and status["map_seq"] == 0
        metrics = c.get("/metrics").text
    assert "hdmap_uploads_accepted_total 1.0" in metrics
    assert "hdmap_http_request_duration_seconds_bucket" in metrics


def test_a_large_upload_is_parsed_off_the_event_loop_and_stored(live_api):
    """Bodies over INLINE_PARSE_BYTES are parsed in a worker thread: the same answer, the same rows."""
    from cloud_api.services.ingest import INLINE_PARSE_BYTES
    from tests.uploads import line

    token = live_api.new_vehicle("veh-big")
    body = upload("veh-big", lanes=3)
    for k, lane in enumerate(body["lanes"]):
        for name, offset in (("left_boundary", 1.8), ("right_boundary", -1.8), ("trajectory", 0.0)):
            lane[name] = {"coordinates": line(offset - 3.65 * k, n=1500, length_m=3000.0)}
    raw = dumps(body)
    assert len(raw) > INLINE_PARSE_BYTES
    with live_api.client(token) as c:
        r = c.post("/v1/uploads", content=raw, headers={**JSON, "Idempotency-Key": str(uuid.uuid4())})
        assert r.status_code == 201, r.text
        bad = dict(body, drive_id="../x")  # and a refusal from the thread is the same clean 422
        refused = c.post("/v1/uploads", content=dumps(bad), headers={**JSON, "Idempotency-Key": str(uuid.uuid4())})
        assert refused.status_code == 422 and "drive_id" in refused.json()["message"]
    (count,) = _rows(live_api.db_url, "SELECT sum(ST_NPoints(geom)) FROM observations")[0]
    assert count == 9 * 1500
