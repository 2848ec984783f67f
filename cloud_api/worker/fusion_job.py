"""One fusion job, as one transaction: load the region, fuse it, publish, mark what was consumed.

Because the job's completion commits with the map, a worker killed at any moment leaves either
the whole fusion or none of it; the job is then taken back by the stall recovery and re-run on
the same stored observations, which gives the same map (fusion is deterministic).
"""

from __future__ import annotations

import logging
import re
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

import psycopg
from psycopg.types.json import Jsonb

from cloud_api.geometry.prepare import DUPLICATE
from cloud_api.geometry.types import FusionResult, FusionSettings, Observation
from cloud_api.worker import queue
from cloud_api.worker.loader import load_region
from cloud_api.worker.publish import PublishReport, publish

log = logging.getLogger("cloud_api.worker")

FuseFn = Callable[[list[Observation], dict[str, Any] | None, FusionSettings], FusionResult]

REGION_LOCK = "SELECT pg_try_advisory_xact_lock(hashtextextended('fusion:' || %s, 0))"
# Only uploads the fusion saw: an upload can hold ids below max_obs yet commit after the region was
# loaded (the parts of one ingest statement run in no set order); its job fuses it later.
MARK_FUSED = """
UPDATE observations SET fused_at = %s
WHERE road_id = %s AND fused_at IS NULL AND obs_id <= %s AND upload_id = ANY(%s::uuid[])
RETURNING upload_id
"""
# Before MARK_FUSED, on the same rows: why fusion rejected some of them (duplicates aside).
MARK_REJECTED = """
UPDATE observations o SET rejected_reason = r.reason
FROM unnest(%s::bigint[], %s::text[]) AS r(obs_id, reason)
WHERE o.obs_id = r.obs_id AND o.road_id = %s AND o.fused_at IS NULL AND o.obs_id <= %s
"""
# An upload is finished once every observation of it has been through a fusion (they may lie in
# several regions): failed if fusion rejected all of them, else fused; either way with the first
# rejection's reason when there was one, so the vehicle hears that data of it was discarded.
_FINISH_UPLOADS = """
UPDATE uploads u SET
    status = CASE WHEN s.used = 0 THEN 'failed' ELSE 'fused' END,
    status_reason = CASE
        WHEN s.used = s.total THEN NULL
        WHEN s.used = 0 THEN 'fusion rejected all ' || s.total || ' boundaries, the first as ' || s.reason
        ELSE 'fusion rejected ' || (s.total - s.used) || ' of ' || s.total || ' boundaries, the first as ' || s.reason
    END
FROM (
    SELECT o.upload_id, count(*) FILTER (WHERE o.kind <> 'trajectory') AS total,  -- trajectories are not fused
           count(*) FILTER (WHERE o.kind <> 'trajectory') - count(o.rejected_reason) AS used,
           (array_agg(o.rejected_reason ORDER BY o.obs_id) FILTER (WHERE o.rejected_reason IS NOT NULL))[1] AS reason
    FROM observations o
    WHERE {uploads}
    GROUP BY o.upload_id
    HAVING bool_and(o.fused_at IS NOT NULL)
) s
WHERE u.upload_id = s.upload_id AND u.status = 'accepted'
"""
RECONCILE_UPLOADS = _FINISH_UPLOADS.format(
    uploads="o.upload_id IN (SELECT upload_id FROM uploads WHERE status = 'accepted' "
    "AND received_at < now() - interval '10 seconds')"
)
MARK_UPLOADS = _FINISH_UPLOADS.format(uploads="o.upload_id = ANY(%s)")
SAVE_STATE = """
INSERT INTO region_state (region, state, fusion_count, last_obs_id, updated_at) VALUES (%s, %s, 1, %s, now())
ON CONFLICT (region) DO UPDATE SET state = EXCLUDED.state, fusion_count = region_state.fusion_count + 1,
    last_obs_id = EXCLUDED.last_obs_id, updated_at = now()
"""
# finished_at is the clock at the end of the run (the column's default, now(), is the transaction's start).
LOG_RUN = """
INSERT INTO fusion_runs (job_id, region, worker_id, started_at, finished_at, outcome, n_observations, n_drives,
                         n_boundaries, n_rejected, duration_ms, message, diagnostics)
VALUES (%s, %s, %s, %s, clock_timestamp(), %s, %s, %s, %s, %s, %s, %s, %s)
"""
MAX_OBS = "SELECT coalesce(max(obs_id), 0) FROM observations WHERE road_id = %s"


@dataclass(frozen=True)
class JobOutcome:
    status: str  # "done", "busy" (region locked by another worker), "lost" (job taken back meanwhile)
    report: PublishReport | None = None


@dataclass(frozen=True)
class PublishSettings:
    zoom: int
    keep_versions: int


def run_job(
    conn: psycopg.Connection,
    job: queue.Job,
    worker_id: str,
    fuse: FuseFn,
    settings: FusionSettings,
    publish_settings: PublishSettings,
) -> JobOutcome:
    with conn.transaction():
        if not conn.execute(REGION_LOCK, (job.region,)).fetchone()[0]:  # type: ignore[index]
            return JobOutcome("busy")
        # The run starts once the region is ours: [started_at, finished_at] of two committed runs of one
        # region can then never overlap, so fusion_runs shows any double fusion.
        started = datetime.now(UTC)
        t0 = time.perf_counter()
        # Everything stored up to now is consumed; observations that arrive during the fusion wait
        # for the next job (ingestion has already queued one for them).
        max_obs = int(conn.execute(MAX_OBS, (job.region,)).fetchone()[0])  # type: ignore[index]
        region = load_region(conn, job.region)
        observations = [o for o in region.observations if o.obs_id <= max_obs]
        result = fuse(observations, region.state, settings)
        state = {**result.state, "frame": region.frame.to_dict()}
        report = publish(
            conn,
            job.region,
            region.frame,
            result,
            zoom=publish_settings.zoom,
            keep_versions=publish_settings.keep_versions,
            now=started,
        )
        seen = sorted({o.upload_id for o in observations})
        # A duplicate is not discarded data (its twin carries it; every lane's shared boundary comes twice).
        lost = sorted((k, v) for k, v in result.rejected_obs.items() if not v.startswith(DUPLICATE))
        if lost:
            ids, reasons = zip(*lost, strict=True)
            conn.execute(MARK_REJECTED, (list(ids), list(reasons), job.region, max_obs))
        uploads = {r[0] for r in conn.execute(MARK_FUSED, (started, job.region, max_obs, seen)).fetchall()}
        if uploads:
            conn.execute(MARK_UPLOADS, (list(uploads),))
        conn.execute(SAVE_STATE, (job.region, Jsonb(state), max_obs))
        duration_ms = (time.perf_counter() - t0) * 1000.0
        _log_run(conn, job, worker_id, started, observations, result, report, duration_ms)
        if not queue.mark_done(conn, job, worker_id):
            # Our lease expired and the job was taken back: roll everything back, the new owner redoes it.
            raise _LostJob
    if uploads:
        # Again after commit: an upload spanning two regions fused at the same time by two workers is
        # seen as unfinished inside both transactions; whichever commits last finishes it here.
        with conn.transaction():
            conn.execute(MARK_UPLOADS, (list(uploads),))
    log.info(
        "fused region",
        extra={
            "region": job.region,
            "job_id": job.job_id,
            "observations": len(observations),
            "changed": len(report.changed),
            "tiles": len(report.tiles),
            "ms": round(duration_ms, 1),
        },
    )
    return JobOutcome("done", report)


def reconcile_uploads(conn: psycopg.Connection) -> int:
    """Finish the uploads whose last fusion ended between commit and the post-commit step (a crash)."""
    with conn.transaction():
        return conn.execute(RECONCILE_UPLOADS).rowcount


class _LostJob(Exception):
    pass


def run_job_safely(
    conn: psycopg.Connection,
    job: queue.Job,
    worker_id: str,
    fuse: FuseFn,
    settings: FusionSettings,
    publish_settings: PublishSettings,
) -> JobOutcome:
    try:
        return run_job(conn, job, worker_id, fuse, settings, publish_settings)
    except _LostJob:
        return JobOutcome("lost")


def _log_run(
    conn: psycopg.Connection,
    job: queue.Job,
    worker_id: str,
    started: datetime,
    observations: list[Observation],
    result: FusionResult,
    report: PublishReport,
    duration_ms: float,
) -> None:
    outcome = "changed" if report.changed or report.retired else "unchanged"
    message = None
    if result.rejected_obs:
        reasons: dict[str, int] = {}
        for reason in result.rejected_obs.values():
            kind = re.sub(r"\d+(\.\d+)?", "#", reason)  # "duplicate of obs 12 (within 0.0 cm)" -> one kind
            reasons[kind] = reasons.get(kind, 0) + 1
        message = "; ".join(f"{n} rejected: {r}" for r, n in sorted(reasons.items()))
    diagnostics = {
        "rejected": {str(k): v for k, v in list(result.rejected_obs.items())[:200]},
        "tiles": report.tiles[:200],
        "retired": report.retired,
        "fusion": _jsonable(result.diagnostics),
    }
    conn.execute(
        LOG_RUN,
        (
            job.job_id,
            job.region,
            worker_id,
            started,
            outcome,
            len(observations),
            len({o.drive_id for o in observations}),
            len(result.boundaries),
            len(result.rejected_obs),
            duration_ms,
            message,
            Jsonb(diagnostics),
        ),
    )


def _jsonable(value: Any) -> Any:
    """Diagnostics may hold numpy values; keep what JSON can carry."""
    import numpy as np

    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist()) if value.size <= 1000 else f"array{value.shape}"
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value
