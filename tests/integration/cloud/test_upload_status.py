"""An upload's state says when fusion discarded its data: failed when every boundary was rejected,
fused with a reason when some were (it once said ``fused`` either way, CONTRACT §2)."""

from __future__ import annotations

import asyncio
import uuid
from typing import Any

import psycopg
import pytest
from psycopg import AsyncConnection

from cloud_api.geometry.fusion import fuse_region
from cloud_api.geometry.types import FusionSettings
from cloud_api.services.ingest import ingest
from cloud_api.services.upload_rules import Limits
from cloud_api.worker import queue
from cloud_api.worker.fusion_job import PublishSettings, reconcile_uploads, run_job_safely
from tests import pg
from tests.uploads import dumps, line, upload

pytestmark = pytest.mark.postgis

LIMITS = Limits(64, 20_000, 200_000, 86_400)


def _ingest(db_url: str, body: dict[str, Any]) -> str:
    async def go() -> str:
        async with await AsyncConnection.connect(pg.libpq(db_url)) as conn:
            result = await ingest(
                conn, body=dumps(body), kind="json", idempotency_key=str(uuid.uuid4()), token_vehicle="veh-1",
                limits=LIMITS,
            )  # fmt: skip
            await conn.commit()
            return result.upload_id

    return asyncio.run(go())


def _short(body: dict[str, Any], lane: int) -> None:
    """Both boundaries of one lane 1 m long: fusion rejects them as too short."""
    for side, offset in (("left_boundary", 1.8), ("right_boundary", -1.8)):
        body["lanes"][lane][side] = {"coordinates": line(offset - 3.65 * lane, n=3, length_m=1.0)}


def _fuse_all(db_url: str) -> None:
    with psycopg.connect(pg.libpq(db_url)) as conn:
        while (job := queue.claim(conn, "w1")) is not None:
            outcome = run_job_safely(conn, job, "w1", fuse_region, FusionSettings(), PublishSettings(15, 100))
            assert outcome.status == "done"


def _state(db_url: str, upload_id: str) -> tuple[str, str | None]:
    with psycopg.connect(pg.libpq(db_url)) as conn:
        row = conn.execute("SELECT status, status_reason FROM uploads WHERE upload_id = %s", (upload_id,)).fetchone()
    assert row is not None
    return row[0], row[1]


@pytest.fixture
def db(db_url):
    with psycopg.connect(pg.libpq(db_url), autocommit=True) as conn:
        conn.execute("INSERT INTO vehicles (vehicle_id, token_hash) VALUES ('veh-1', 'h1')")
    return db_url


def test_an_upload_whose_every_boundary_fusion_rejects_has_failed(db):
    whole = _ingest(db, upload("veh-1", lanes=2))
    partly = upload("veh-1", lanes=2)
    _short(partly, 1)
    partly_id = _ingest(db, partly)
    nothing = upload("veh-1", lanes=1)
    _short(nothing, 0)
    nothing_id = _ingest(db, nothing)
    _fuse_all(db)
    assert _state(db, whole) == ("fused", None)
    status, reason = _state(db, partly_id)
    assert status == "fused" and reason is not None
    assert reason.startswith("fusion rejected 2 of 4 boundaries, the first as too short: ")
    status, reason = _state(db, nothing_id)
    assert status == "failed" and reason is not None
    assert reason.startswith("fusion rejected all 2 boundaries, the first as too short: ")


def test_reconciling_after_a_crash_finishes_uploads_the_same_way(db):
    nothing = upload("veh-1", lanes=1)
    _short(nothing, 0)
    upload_id = _ingest(db, nothing)
    _fuse_all(db)
    with psycopg.connect(pg.libpq(db)) as conn, conn.transaction():
        # As if the worker died between its commit and the uploads' post-commit step.
        conn.execute("UPDATE uploads SET status = 'accepted', received_at = now() - interval '1 minute'")
    with psycopg.connect(pg.libpq(db)) as conn:
        assert reconcile_uploads(conn) == 1
    status, reason = _state(db, upload_id)
    assert status == "failed" and reason is not None and reason.startswith("fusion rejected all 2 boundaries")
