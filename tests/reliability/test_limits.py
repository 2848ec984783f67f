"""The documented limits (docs/limits.md), enforced: body size before and after gzip, the per-vehicle
token bucket, retention of raw bodies, and token revocation — each at its boundary, through real HTTP."""

from __future__ import annotations

import gzip
import math
import subprocess
import sys
import time
import uuid

import psycopg
import pytest

from cloud_api.worker.retention import purge_raw_bodies
from tests import live, pg
from tests.reliability import procs
from tests.reliability.mapstate import one
from tests.uploads import dumps, upload

pytestmark = [pytest.mark.e2e, pytest.mark.postgis]

MAX_BODY = 20_000
MAX_INFLATED = 60_000
RATE = 1.0
BURST = 3
JSON = "application/json"


@pytest.fixture(scope="module")
def server(pg_admin_url, template_db, tmp_path_factory):
    name = pg.unique_name("hdmap_limits")
    url = pg.create_database(pg_admin_url, name, template=template_db)
    api = live.start_api(
        url,
        tmp_path_factory.mktemp("limits"),
        CLOUD_MAX_BODY_BYTES=str(MAX_BODY),
        CLOUD_MAX_DECOMPRESSED_BYTES=str(MAX_INFLATED),
        CLOUD_RATE_PER_VEHICLE=str(RATE),
        CLOUD_BURST_PER_VEHICLE=str(BURST),
    )
    yield api
    api.stop()
    pg.drop_database(pg_admin_url, name)


def _post(api, token: str, body: bytes, *, key: str | None = None, headers: dict[str, str] | None = None):
    h = {"Content-Type": JSON, "Idempotency-Key": key or str(uuid.uuid4()), **(headers or {})}
    with api.client(token) as c:
        return c.post("/v1/uploads", content=body, headers=h)


def _padded(vehicle: str, size: int) -> bytes:
    """A valid upload of exactly ``size`` bytes (JSON allows trailing whitespace)."""
    body = dumps(upload(vehicle))
    assert len(body) <= size
    return body + b" " * (size - len(body))


def _count(api, sql: str, *args) -> int:
    with psycopg.connect(pg.libpq(api.db_url)) as conn:
        return int(one(conn, sql, args)[0])


# ---------------------------------------------------------------- size, before and after gzip
@pytest.mark.parametrize(("size", "status"), [(MAX_BODY, 201), (MAX_BODY + 1, 413)])
def test_body_cap_as_sent(server, size, status):
    vid = f"veh-size-{size}"
    r = _post(server, server.new_vehicle(vid), _padded(vid, size))
    assert r.status_code == status, r.text
    if status == 413:
        assert r.json()["error"] == "payload_too_large" and str(MAX_BODY) in r.json()["message"]


def test_body_cap_holds_without_content_length(server):
    """A chunked body declares no length: reading stops at the cap."""
    vid = "veh-chunked"
    body = _padded(vid, MAX_BODY + 5000)

    def chunks():
        for i in range(0, len(body), 4096):
            yield body[i : i + 4096]

    with server.client(server.new_vehicle(vid)) as c:
        r = c.post("/v1/uploads", content=chunks(), headers={"Content-Type": JSON, "Idempotency-Key": "chunked"})
    assert r.status_code == 413, r.text
    assert _count(server, "SELECT count(*) FROM uploads WHERE vehicle_id = %s", vid) == 0


@pytest.mark.parametrize(("inflated", "status"), [(MAX_INFLATED, 201), (MAX_INFLATED + 1, 413)])
def test_body_cap_after_gzip(server, inflated, status):
    vid = f"veh-gzip-{inflated}"
    sent = gzip.compress(_padded(vid, inflated))
    assert len(sent) < MAX_BODY  # small on the wire: only the inflated size is over
    r = _post(server, server.new_vehicle(vid), sent, headers={"Content-Encoding": "gzip"})
    assert r.status_code == status, r.text
    if status == 413:
        assert "inflates" in r.json()["message"]


# ---------------------------------------------------------------- the per-vehicle token bucket
def test_token_bucket_per_vehicle(server):
    token_a, token_b = server.new_vehicle("veh-rate-a"), server.new_vehicle("veh-rate-b")
    statuses, retry_after, rejected_key = [], None, None
    t0 = time.monotonic()
    for _ in range(BURST + 5):
        key = str(uuid.uuid4())
        r = _post(server, token_a, dumps(upload("veh-rate-a")), key=key)
        statuses.append(r.status_code)
        if r.status_code == 429:
            assert r.json()["error"] == "rate_limited"
            retry_after, rejected_key = r.headers["Retry-After"], key
    elapsed = time.monotonic() - t0
    accepted = statuses.count(201)
    # The bucket holds BURST tokens and refills at RATE per second while we send.
    assert BURST <= accepted <= BURST + math.ceil(elapsed * RATE), (statuses, elapsed)
    assert set(statuses) == {201, 429} and retry_after is not None and retry_after.isdigit()
    assert 1 <= int(retry_after) <= math.ceil(1 / RATE)
    # Another vehicle has its own bucket.
    assert _post(server, token_b, dumps(upload("veh-rate-b"))).status_code == 201
    # A refused upload stored nothing, and may be retried once Retry-After has passed.
    assert _count(server, "SELECT count(*) FROM uploads WHERE idempotency_key = %s", rejected_key) == 0
    time.sleep(int(retry_after))
    again = _post(server, token_a, dumps(upload("veh-rate-a")), key=rejected_key)
    assert again.status_code == 201, again.text


# ---------------------------------------------------------------- revocation
def test_revocation_is_immediate_everywhere_and_final(server, tmp_path):
    """Revoked through one API process, the token fails at once on another (no cache), and can never
    be brought back: the vehicle id cannot be registered again."""
    other = live.start_api(server.db_url, tmp_path)
    try:
        token = server.new_vehicle("veh-revoked")
        body = dumps(upload("veh-revoked"))
        assert _post(other, token, body).status_code == 201
        with server.operator() as op:
            assert op.delete("/v1/vehicles/veh-revoked").status_code == 204
        for api in (other, server):
            r = _post(api, token, body)
            assert r.status_code == 401 and r.headers["WWW-Authenticate"] == "Bearer"
            with api.client(token) as c:
                assert c.get("/v1/fusion/status").status_code == 401
        with server.operator() as op:
            assert op.post("/v1/vehicles", json={"vehicle_id": "veh-revoked"}).status_code == 409
            assert op.delete("/v1/vehicles/veh-revoked").status_code == 204  # idempotent, stays revoked
        cli = subprocess.run(
            [sys.executable, "-m", "cloud_api", "vehicle", "add", "veh-revoked"],
            env=live.service_env(server.db_url),
            capture_output=True,
            text=True,
            cwd=live.REPO,
        )
        assert cli.returncode == 1 and "exists" in cli.stderr
        assert _post(other, token, body).status_code == 401
    finally:
        other.stop()


def _revoke_behind_the_apis_back(api, vehicle_id: str) -> None:
    """Revoked in the database directly: as another replica does, before any notification arrives."""
    with psycopg.connect(pg.libpq(api.db_url), autocommit=True) as conn:
        conn.execute("UPDATE vehicles SET revoked_at = now() WHERE vehicle_id = %s", (vehicle_id,))


def _stored(api, vehicle_id: str) -> int:
    with psycopg.connect(pg.libpq(api.db_url)) as conn:
        return int(one(conn, "SELECT count(*) FROM uploads WHERE vehicle_id = %s", (vehicle_id,))[0])


def test_a_token_hint_never_stores_for_a_revoked_token(server):
    """The upload route takes a token it has seen at its hint's word and checks it in the storing
    statement (services/token_cache.py): a revocation it has not heard of still refuses at once."""
    token = server.new_vehicle("veh-hinted")
    assert _post(server, token, dumps(upload("veh-hinted"))).status_code == 201  # the hint is remembered
    _revoke_behind_the_apis_back(server, "veh-hinted")
    r = _post(server, token, dumps(upload("veh-hinted")))
    assert r.status_code == 401 and r.headers["WWW-Authenticate"] == "Bearer"
    assert _stored(server, "veh-hinted") == 1


def test_a_revoked_token_with_a_hint_hears_401_before_anything_else(server):
    token = server.new_vehicle("veh-hinted-bad")
    assert _post(server, token, dumps(upload("veh-hinted-bad"))).status_code == 201
    _revoke_behind_the_apis_back(server, "veh-hinted-bad")
    for body in (b"{not json", dumps(upload("someone-else")), dumps({**upload("veh-hinted-bad"), "lanes": []})):
        r = _post(server, token, body)
        assert r.status_code == 401, r.text
    assert _stored(server, "veh-hinted-bad") == 1


# ---------------------------------------------------------------- retention of raw bodies
def _age(api, upload_ids: list[str], days: float) -> None:
    with psycopg.connect(pg.libpq(api.db_url)) as conn:
        conn.execute(
            "UPDATE uploads SET received_at = now() - make_interval(days => %s) WHERE upload_id = ANY(%s::uuid[])",
            (days, upload_ids),
        )


def test_raw_bodies_past_retention_are_dropped_by_the_worker(server, tmp_path):
    token = server.new_vehicle("veh-retention")
    sent = {}
    for _ in range(3):
        body, key = dumps(upload("veh-retention")), str(uuid.uuid4())
        r = _post(server, token, body, key=key)
        assert r.status_code == 201, r.text
        sent[r.json()["upload_id"]] = (key, body)
        time.sleep(1.0 / RATE)  # stay inside the bucket
    old, recent = list(sent)[:2], list(sent)[2]
    _age(server, old, 91)
    _age(server, [recent], 89)
    obs_before = _count(server, "SELECT count(*) FROM observations WHERE vehicle_id = 'veh-retention'")
    worker = procs.start_worker(
        server.db_url, tmp_path, "retention", exit_when_idle=1.0, CLOUD_RAW_BODY_RETENTION_DAYS="90"
    )
    assert worker.proc.wait(120) == 0, worker.log.read_text()[-2000:]
    with psycopg.connect(pg.libpq(server.db_url)) as conn:
        kept: dict[str, bool] = dict(
            conn.execute(
                "SELECT upload_id::text, raw_body IS NOT NULL FROM uploads WHERE vehicle_id = 'veh-retention'"
            ).fetchall()
        )
    assert kept == {old[0]: False, old[1]: False, recent: True}
    assert _count(server, "SELECT count(*) FROM observations WHERE vehicle_id = 'veh-retention'") == obs_before
    # A late retry of a dropped body is still recognised by its hash; another body under its key is not.
    key, body = sent[old[0]]
    replay = _post(server, token, body, key=key)
    assert replay.status_code == 201 and replay.json()["upload_id"] == old[0]
    time.sleep(1.0 / RATE)
    assert _post(server, token, dumps(upload("veh-retention")), key=key).status_code == 409


def test_retention_runs_in_batches(db_url):
    with psycopg.connect(pg.libpq(db_url)) as conn:
        conn.execute("INSERT INTO vehicles (vehicle_id, token_hash) VALUES ('v', 'h')")
        for i, age in enumerate([10, 11, 13, 14, 15, 16, 17]):
            conn.execute(
                "INSERT INTO uploads (upload_id, vehicle_id, idempotency_key, body_sha256, content_type, raw_body, "
                "drive_id, started_at, ended_at, n_lanes, n_observations, received_at) VALUES "
                "(%s, 'v', %s, 'h', 'json', 'x', 'd', now(), now(), 1, 0, now() - make_interval(days => %s))",
                (uuid.uuid4(), f"k{i}", age),
            )
        conn.commit()
        assert purge_raw_bodies(conn, 12, batch=2) == 5  # three batches: 2, 2, 1
        assert purge_raw_bodies(conn, 12, batch=2) == 0
        left = conn.execute("SELECT count(*) FROM uploads WHERE raw_body IS NOT NULL").fetchone()
        with pytest.raises(ValueError):
            purge_raw_bodies(conn, 0)
    assert left == (2,)
