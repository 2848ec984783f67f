"""``POST /v1/uploads`` and ``GET /v1/uploads/{upload_id}`` (CONTRACT §2)."""

from __future__ import annotations

import uuid
from typing import Any

from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse
from psycopg import AsyncConnection

from cloud_api.api.body import read_capped
from cloud_api.api.deps import ConnDep, Principal, PrincipalDep, authenticate, db_connection, held, hinted_principal
from cloud_api.api.openapi_docs import ERROR_RESPONSES, UPLOAD_PARAMETERS, UPLOAD_REQUEST_BODY
from cloud_api.db import queries
from cloud_api.errors import CloudError, Forbidden, MalformedRequest, NotFound, RateLimited
from cloud_api.schemas.uploads import UploadAccepted, UploadState
from cloud_api.services.auth import bearer_token
from cloud_api.services.ingest import IngestResult, decode_body, ingest, media_kind
from cloud_api.services.upload_rules import Limits
from cloud_api.settings import ApiSettings

router = APIRouter(tags=["uploads"])


def _idempotency_key(value: str | None, n_headers: int) -> str:
    # Two keys in one request would make a retry's identity depend on which one is read.
    printable = value is not None and 1 <= len(value) <= 255 and all(32 <= ord(c) < 127 for c in value)
    if value is None or not printable or n_headers != 1:
        raise MalformedRequest(
            "exactly one Idempotency-Key is required: 1-255 printable ASCII characters (a client-made UUID)",
            details=[{"loc": ["header", "idempotency-key"], "msg": "missing or malformed"}],
        )
    return value


@router.post(
    "/v1/uploads",
    operation_id="uploads-create",
    status_code=201,
    response_model=UploadAccepted,
    summary="Upload the lane boundaries of one drive (idempotent by Idempotency-Key)",
    responses=ERROR_RESPONSES,
    openapi_extra={"requestBody": UPLOAD_REQUEST_BODY, "parameters": UPLOAD_PARAMETERS},
)
async def create_upload(request: Request) -> JSONResponse:
    # No dependencies and no declared headers: the route is the ingest hot path, and FastAPI's
    # dependency solving (a generator for the connection, one parameter per header) cost more than
    # validating the upload's geometry (bench/bench_ingest.py).  The headers are documented in
    # UPLOAD_PARAMETERS instead.
    settings: ApiSettings = request.app.state.settings
    metrics = request.app.state.metrics
    headers = request.headers
    try:
        bearer_token(headers.get("authorization"))  # cheap syntax check before reading anything
        key = _idempotency_key(headers.get("idempotency-key"), len(headers.getlist("idempotency-key")))
        kind = media_kind(headers.get("content-type"))
        # The body is read before a pooled connection is taken: a vehicle on a slow link must not hold
        # one of the few database connections while its upload trickles in.
        raw = await read_capped(request, settings.max_body_bytes)
        async with db_connection(request.app.state.pool) as conn:
            # A token seen before is checked in the storing statement itself, not by a query of its own.
            principal, unverified = await hinted_principal(request, settings, lambda: held(conn))
            try:
                result = await _store(request, settings, conn, raw, kind, key, principal, unverified)
            except CloudError:
                if unverified is not None:  # a revoked token hears 401 first, whatever else is wrong
                    await authenticate(request, settings, lambda: held(conn))
                raise
    except CloudError as exc:
        metrics.uploads_rejected.labels(exc.code).inc()
        raise
    (metrics.uploads_replayed if result.replayed else metrics.uploads_accepted).inc()
    return JSONResponse({"upload_id": result.upload_id, "status": "accepted"}, status_code=201)


async def _store(
    request: Request,
    settings: ApiSettings,
    conn: AsyncConnection[Any],
    raw: bytes,
    kind: str,
    key: str,
    principal: Principal,
    unverified: bytes | None,
) -> IngestResult:
    if principal.vehicle_id is None:
        raise Forbidden("only a vehicle may upload (the operator token cannot)")
    wait = request.app.state.rate_limiter.take(principal.vehicle_id)
    if wait > 0:
        raise RateLimited(f"vehicle {principal.vehicle_id} is over its upload rate", retry_after_s=wait)
    body = decode_body(raw, request.headers.get("content-encoding"), settings.max_decompressed_bytes)
    limits = Limits(settings.max_lanes, settings.max_vertices, settings.max_total_vertices, settings.max_clock_skew_s)
    return await ingest(
        conn,
        body=body,
        kind=kind,
        idempotency_key=key,
        token_vehicle=principal.vehicle_id,
        limits=limits,
        unverified_token=unverified,
    )


@router.get(
    "/v1/uploads/{upload_id}",
    operation_id="uploads-get",
    response_model=UploadState,
    summary="The state of an upload: accepted, fused or failed (its vehicle and the operator only)",
    responses=ERROR_RESPONSES,
)
async def get_upload(upload_id: str, principal: PrincipalDep, conn: ConnDep) -> UploadState:
    try:
        uid = uuid.UUID(upload_id)
    except ValueError:
        raise NotFound(f"no upload {upload_id[:64]!r}") from None
    cur = await conn.execute(queries.UPLOAD_STATE, (uid,))
    row = await cur.fetchone()
    # Another vehicle's upload answers like a missing one: its existence is not the caller's business.
    if row is None or (principal.vehicle_id is not None and row[1] != principal.vehicle_id):
        raise NotFound(f"no upload {upload_id!r}")
    return UploadState(
        upload_id=str(row[0]),
        vehicle_id=row[1],
        drive_id=row[2],
        status=row[3],
        reason=row[4],
        received_at=row[5],
        n_lanes=row[6],
        n_observations=row[7],
    )
