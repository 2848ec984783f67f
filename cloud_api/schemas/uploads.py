"""Wire schema of ``POST /v1/uploads`` (CONTRACT §2, ``lane-upload/1``) and its answers.

Structure and types are checked here (strict: no coercion, unknown fields rejected, no NaN or
Infinity); rules that need numbers or the clock (coordinate ranges, distinct vertices, the total
vertex cap, time windows) are checked in ``cloud_api.services.upload_rules``.

Ingestion validates with :func:`capped_upload_model`, which puts the deployment's lane and vertex caps
into the schema itself: an array over its cap then fails before its items are validated, and a
polyline's vertices stop at the first bad one (``fail_fast``).  Without both, a 3 KB gzip body of a million
empty lanes kept the server busy for a minute building millions of error entries.
"""

from __future__ import annotations

import re
from datetime import datetime
from functools import cache
from typing import Annotated, Any, Literal

from pydantic import (
    AwareDatetime,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Discriminator,
    Field,
    StringConstraints,
    Tag,
)

LineType = Literal["solid", "dashed", "unknown"]
Printable = Annotated[str, StringConstraints(min_length=1, max_length=200, pattern=r"^[\x20-\x7E]+$")]
Identifier = Annotated[str, StringConstraints(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9._:-]+$")]
DriveId = Annotated[str, StringConstraints(min_length=1, max_length=128, pattern=r"^[A-Za-z0-9._:-]+$")]


_RFC3339 = re.compile(
    r"[0-9]{4}-[0-9]{2}-[0-9]{2}[Tt ][0-9]{2}:[0-9]{2}:[0-9]{2}(\.[0-9]{1,9})?([Zz]|[+-][0-9]{2}:[0-9]{2})"
)


def _rfc3339_text(value: Any) -> Any:
    """A time as RFC 3339 text only (pydantic also reads "1734567890" as a Unix time), parsed here:
    after a function, strict validation takes only a datetime, not text."""
    if not isinstance(value, str):
        return value  # not text: the datetime check below refuses it
    if not _RFC3339.fullmatch(value):
        raise ValueError("expected an RFC 3339 time with its offset, e.g. 2026-12-14T10:00:00Z")
    try:
        return datetime.fromisoformat(value.upper())
    except ValueError as exc:
        raise ValueError(f"not a valid time ({exc})") from None


Rfc3339Time = Annotated[AwareDatetime, BeforeValidator(_rfc3339_text)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True)


class PlainPolyline(_Strict):
    """Vertices as ``[lon, lat, alt]``: degrees (WGS84) and metres."""

    coordinates: list[tuple[float, float, float]] = Field(
        description="at least two distinct vertices; at most CLOUD_MAX_VERTICES (default 20000)", fail_fast=True
    )


class EncodedPolyline(_Strict):
    """The compact form defined in docs/polyline-encoding.md."""

    encoding: Literal["delta-varint-e7"]
    data: Annotated[str, StringConstraints(min_length=1, max_length=4_000_000, pattern=r"^[A-Za-z0-9_=-]+$")]


def _polyline_form(value: Any) -> str:
    """Which form a polyline is in: with an ``encoding`` it is encoded, else plain.

    Chosen before validation, so that a bad encoded polyline hears what is wrong with it rather than
    that plain coordinates are missing (an untagged union reported both, the wrong one first).
    """
    if isinstance(value, dict):
        return "encoded" if "encoding" in value else "plain"
    return "encoded" if isinstance(value, EncodedPolyline) else "plain"


POLYLINE_FORMS = frozenset({"plain", "encoded"})  # the tags, which appear in error locations
Polyline = Annotated[
    Annotated[PlainPolyline, Tag("plain")] | Annotated[EncodedPolyline, Tag("encoded")],
    Discriminator(_polyline_form),
]


class LaneBoundaryIn(_Strict):
    """One observed lane (the thesis's LaneBoundary): two boundaries, the host path, what it lies on."""

    time_stamp: int = Field(description="ms since the Unix epoch (UTC)")
    road_id: Printable = Field(description="the OSM way the lane lies on, e.g. osm:way/123456")
    lane_id: int = Field(ge=1, le=16, description="1 = leftmost lane in the direction of travel")
    lane_count: int | None = Field(ge=1, le=16, description="lanes of that direction as seen, null if unknown")
    confidence: float = Field(ge=0.0, le=1.0)
    left_boundary: Polyline
    right_boundary: Polyline
    trajectory: Polyline | None = None
    left_type: LineType = "unknown"
    right_type: LineType = "unknown"
    left_confidence: float | None = Field(None, ge=0.0, le=1.0)
    right_confidence: float | None = Field(None, ge=0.0, le=1.0)
    osm_lane_count: int | None = Field(None, ge=1, le=16, description="OSM's lanes tag, kept beside the camera's")


class UploadIn(_Strict):
    """The body of ``POST /v1/uploads``."""

    schema_: Literal["lane-upload/1"] = Field(alias="schema")
    vehicle_id: Identifier = Field(description="must be the token's vehicle")
    drive_id: DriveId = Field(description="pseudonymous id of one recording")
    started_at: Rfc3339Time
    ended_at: Rfc3339Time
    lanes: list[LaneBoundaryIn] = Field(min_length=1, description="at most CLOUD_MAX_LANES (default 64)")


@cache
def capped_upload_model(max_lanes: int, max_vertices: int) -> type[UploadIn]:
    """:class:`UploadIn` with at most ``max_lanes`` lanes and ``max_vertices`` vertices per plain polyline.

    Subclasses, so code that checks for :class:`UploadIn` or :class:`EncodedPolyline` still holds;
    an encoded polyline's vertices are counted by its decoder, before it builds them.
    """

    class CappedPolyline(PlainPolyline):
        coordinates: list[tuple[float, float, float]] = Field(max_length=max_vertices, fail_fast=True)

    capped = Annotated[
        Annotated[CappedPolyline, Tag("plain")] | Annotated[EncodedPolyline, Tag("encoded")],
        Discriminator(_polyline_form),
    ]

    class CappedLane(LaneBoundaryIn):
        left_boundary: capped
        right_boundary: capped
        trajectory: capped | None = None

    class CappedUpload(UploadIn):
        # No fail_fast here: the length is checked before the items only without it.  At most
        # max_lanes lanes of a few errors each (their polylines stop at their first bad vertex).
        lanes: list[CappedLane] = Field(min_length=1, max_length=max_lanes)  # type: ignore[assignment]

    return CappedUpload


UploadStatusName = Literal["accepted", "fused", "failed"]


class UploadAccepted(BaseModel):
    upload_id: str
    status: Literal["accepted"] = "accepted"


class UploadState(BaseModel):
    upload_id: str
    status: UploadStatusName
    reason: str | None = None
    vehicle_id: str
    drive_id: str
    received_at: datetime
    n_lanes: int
    n_observations: int
