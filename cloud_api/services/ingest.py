"""Ingestion of one upload: decode, parse, check every rule, store atomically and idempotently."""

from __future__ import annotations

import hashlib
import json
import uuid
import zlib
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

from anyio import to_thread
from psycopg import AsyncConnection
from pydantic import ValidationError

from cloud_api.db import queries
from cloud_api.db.convert import linestring_z_ewkb
from cloud_api.errors import (
    Conflict,
    InvalidInput,
    MalformedRequest,
    PayloadTooLarge,
    Unauthenticated,
    UnsupportedMediaType,
)
from cloud_api.schemas.uploads import POLYLINE_FORMS, UploadIn, capped_upload_model
from cloud_api.services.kml_upload import parse_kml
from cloud_api.services.upload_rules import Limits, ObservationRow, check_upload

JSON_TYPES = {"application/json"}
INLINE_PARSE_BYTES = 64 * 1024  # bodies up to this are parsed on the event loop (a few ms at most)
KML_TYPES = {"application/vnd.google-earth.kml+xml"}


@dataclass(frozen=True)
class IngestResult:
    upload_id: str
    replayed: bool  # True when this was a retry of an upload already stored


def media_kind(content_type: str | None) -> str:
    """``json`` or ``kml`` from a Content-Type header (parameters such as charset are allowed)."""
    base = (content_type or "").split(";", 1)[0].strip().lower()
    if base in JSON_TYPES:
        return "json"
    if base in KML_TYPES:
        return "kml"
    raise UnsupportedMediaType(
        f"unsupported Content-Type {base or '(none)'!r}",
        details=[
            {
                "loc": ["header", "content-type"],
                "msg": "use application/json or application/vnd.google-earth.kml+xml",
            }
        ],
    )


def decode_body(raw: bytes, content_encoding: str | None, max_decompressed: int) -> bytes:
    """The body after ``Content-Encoding``; gzip is inflated with a hard cap on its output (no bombs)."""
    enc = (content_encoding or "identity").strip().lower()
    if enc == "identity":
        return raw
    if enc != "gzip":
        raise UnsupportedMediaType(
            f"unsupported Content-Encoding {enc!r}",
            details=[{"loc": ["header", "content-encoding"], "msg": "use gzip"}],
        )
    inflater = zlib.decompressobj(wbits=16 + zlib.MAX_WBITS)
    try:
        out = inflater.decompress(raw, max_decompressed + 1)
    except zlib.error as exc:
        raise MalformedRequest("the body is not valid gzip", details=[{"loc": ["body"], "msg": str(exc)}]) from exc
    if len(out) > max_decompressed:
        raise PayloadTooLarge(
            f"the body inflates to more than {max_decompressed} bytes",
            details=[{"loc": ["body"], "msg": "decompressed size cap exceeded"}],
        )
    if not inflater.eof or inflater.unused_data:
        raise MalformedRequest(
            "the gzip body is truncated or has trailing data", details=[{"loc": ["body"], "msg": "bad gzip"}]
        )
    return out


def parse_upload(body: bytes, kind: str, limits: Limits) -> UploadIn:
    """Structure and types (strict), within the lane and vertex caps; errors keep pydantic's location
    of the offending item."""
    model = capped_upload_model(limits.max_lanes, limits.max_vertices)
    try:
        # The KML form, once read into the JSON form's structure, is held to the JSON form's strict
        # rules by going through JSON (strict validation of Python objects would refuse every
        # datetime given as text; lax validation took an epoch number for one).
        return model.model_validate_json(body if kind == "json" else json.dumps(parse_kml(body)))
    except ValidationError as exc:
        errors = exc.errors(include_url=False, include_input=False)
        if kind == "json" and errors and errors[0]["type"] == "json_invalid":
            raise MalformedRequest(
                "the body is not valid JSON", details=[{"loc": ["body"], "msg": errors[0]["msg"]}]
            ) from exc
        # A polyline's form (plain or encoded) is a tag of the schema, not a field of the wire.
        details = [
            {"loc": ["body", *(p for p in e["loc"] if p not in POLYLINE_FORMS)], "msg": _message(e)}
            for e in errors[:20]
        ]
        first = details[0]
        raise InvalidInput(f"{'.'.join(map(str, first['loc']))}: {first['msg']}", details=details) from exc


_CAPPED = {"lanes": "lanes", "coordinates": "vertices"}


def _message(error: Any) -> str:
    """pydantic's message, but a cap in the words of the limits (docs/limits.md)."""
    if error["type"] == "too_long" and error["loc"] and error["loc"][-1] in _CAPPED:
        ctx = error.get("ctx", {})
        what = _CAPPED[error["loc"][-1]]
        return f"{ctx.get('actual_length', 'too many')} {what} exceed the cap of {ctx.get('max_length')}"
    return str(error["msg"])


def _parse_and_check(
    body: bytes, kind: str, token_vehicle: str, limits: Limits
) -> tuple[UploadIn, list[ObservationRow]]:
    upload = parse_upload(body, kind, limits)
    return upload, check_upload(upload, token_vehicle=token_vehicle, limits=limits, now=datetime.now(UTC))


def _rows_json(rows: list[ObservationRow]) -> str:
    return json.dumps(
        [
            {
                "lane_index": r.lane_index,
                "kind": r.kind,
                "road_id": r.road_id,
                "lane_id": r.lane_id,
                "lane_count": r.lane_count,
                "osm_lane_count": r.osm_lane_count,
                "position": r.position,
                "line_type": r.line_type,
                "confidence": r.confidence,
                "observed_at": r.observed_at.isoformat(),
                "n_vertices": len(r.coords),
                "i": k,
            }
            for k, r in enumerate(rows, start=1)
        ]
    )


async def ingest(
    conn: AsyncConnection[Any],
    *,
    body: bytes,
    kind: str,
    idempotency_key: str,
    token_vehicle: str,
    limits: Limits,
    unverified_token: bytes | None = None,
) -> IngestResult:
    """Parse, check and store one upload; a retry with the same key and body answers the same.

    ``unverified_token``: the hash of a token known only by its hint (api/deps.py ``hinted_principal``);
    the upload is stored only if that token is still ``token_vehicle``'s and not revoked.
    """
    # Parsing and checking a body at its caps is up to a second of CPU: off the event loop, so that one
    # large upload does not hold up every other request.  Not the usual few KB, a fraction of a
    # millisecond: the hop to a thread costs more than that (bench_ingest: 0.4-0.6 ms of API CPU
    # per upload, a quarter of it).
    if len(body) > INLINE_PARSE_BYTES:
        upload, rows = await to_thread.run_sync(_parse_and_check, body, kind, token_vehicle, limits)
    else:
        upload, rows = _parse_and_check(body, kind, token_vehicle, limits)
    sha = hashlib.sha256(kind.encode() + b"\0" + body).digest()
    params = {
        "upload_id": uuid.uuid4(),
        "vehicle_id": token_vehicle,
        "key": idempotency_key,
        "sha": sha,
        "content_type": kind,
        "raw": zlib.compress(body, 1),
        "drive_id": upload.drive_id,
        "started_at": upload.started_at,
        "ended_at": upload.ended_at,
        "n_lanes": len(upload.lanes),
        "n_obs": len(rows),
        "regions": json.dumps(sorted({r.road_id for r in rows})),
        "rows": _rows_json(rows),
        "wkb": [linestring_z_ewkb(r.coords) for r in rows],
        "token": unverified_token,
    }
    cur = await conn.execute(queries.INGEST_UPLOAD, params)
    inserted = await cur.fetchone()
    if inserted is not None:
        return IngestResult(str(inserted[0]), replayed=False)
    if unverified_token is not None:  # nothing stored: a retry, or a token revoked since its hint
        cur = await conn.execute(queries.AUTH_VEHICLE, (unverified_token,))
        live = await cur.fetchone()
        if live is None or live[0] != token_vehicle:
            raise Unauthenticated("unknown or revoked token")
    cur = await conn.execute(queries.UPLOAD_BY_KEY, (token_vehicle, idempotency_key))
    existing = await cur.fetchone()
    if existing is None:  # pragma: no cover - the conflicting row cannot vanish: uploads are never deleted
        raise Conflict("the Idempotency-Key is in use by an upload being stored; retry")
    if bytes(existing[1]) != sha:
        raise Conflict(
            "this Idempotency-Key was already used with a different body",
            details=[{"loc": ["header", "idempotency-key"], "msg": "reuse a key only to retry the same upload"}],
        )
    return IngestResult(str(existing[0]), replayed=True)
