"""The rules of CONTRACT §2 that need numbers or the clock, applied to a structurally valid upload.

Produces the rows to store; raises ``InvalidInput``/``Forbidden`` naming the field and the reason.
Nothing is stored until every rule has passed.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from itertools import accumulate

import numpy as np
import numpy.typing as npt

from cloud_api.errors import Forbidden, InvalidInput
from cloud_api.geometry.polyline_codec import PolylineDecodeError, decode, decode_many
from cloud_api.geometry.webmercator import MAX_LAT
from cloud_api.schemas.uploads import EncodedPolyline, LaneBoundaryIn, Polyline, UploadIn

EARLIEST = datetime(2000, 1, 1, tzinfo=UTC)
ALT_RANGE_M = (-1000.0, 10_000.0)
# A segment longer than this is a teleport, not a lane line (DP-simplified straight motorway is ~km).
MAX_SEGMENT_DEG = 0.1
# Above this much encoded text an upload is checked polyline by polyline: decoding all at once needs
# ~40 bytes of memory per byte of it, and the per-polyline caps must bound that before it is spent.
# A 10 km drive's three polylines are ~60 000 characters.
FAST_PATH_CHARS = 512 * 1024


@dataclass(frozen=True)
class Limits:
    max_lanes: int
    max_vertices: int
    max_total_vertices: int
    max_clock_skew_s: int


@dataclass(frozen=True)
class ObservationRow:
    lane_index: int
    kind: str
    road_id: str
    lane_id: int
    lane_count: int | None
    osm_lane_count: int | None
    position: int | None
    line_type: str
    confidence: float
    observed_at: datetime
    coords: npt.NDArray[np.float64]


def _fail(loc: list[str | int], msg: str) -> InvalidInput:
    """The error of one rule, located in the body as the schema's errors are (``body.lanes.0...``)."""
    where = ["body", *loc]
    return InvalidInput(f"{'.'.join(str(p) for p in where)}: {msg}", details=[{"loc": where, "msg": msg}])


def check_upload(upload: UploadIn, *, token_vehicle: str, limits: Limits, now: datetime) -> list[ObservationRow]:
    """Every rule of CONTRACT §2; returns one row per polyline in upload order."""
    if upload.vehicle_id != token_vehicle:
        raise Forbidden(
            f"this token belongs to vehicle {token_vehicle!r}, not {upload.vehicle_id!r}",
            details=[{"loc": ["body", "vehicle_id"], "msg": "a vehicle may upload only as itself"}],
        )
    latest = now + timedelta(seconds=limits.max_clock_skew_s)
    for name in ("started_at", "ended_at"):
        _check_time(getattr(upload, name), [name], latest)
    if upload.started_at > upload.ended_at:
        raise _fail(["ended_at"], "ended_at is before started_at")
    if len(upload.lanes) > limits.max_lanes:
        raise _fail(["lanes"], f"{len(upload.lanes)} lanes exceed the cap of {limits.max_lanes}")
    checked = _checked_coords(upload, limits)
    rows: list[ObservationRow] = []
    total = 0
    for i, lane in enumerate(upload.lanes):
        lane_rows = _lane_rows(lane, i, limits, latest, checked[i] if checked else None)
        total += sum(len(r.coords) for r in lane_rows)
        if total > limits.max_total_vertices:
            raise _fail(["lanes"], f"more than {limits.max_total_vertices} vertices in one upload")
        rows.extend(lane_rows)
    return rows


def _check_time(value: datetime, loc: list[str | int], latest: datetime) -> None:
    if value < EARLIEST:
        raise _fail(loc, "before 2000-01-01")
    if value > latest:
        raise _fail(loc, "more than the allowed clock skew in the future")


def _polylines(lane: LaneBoundaryIn) -> list[Polyline]:
    """The polylines of a lane in the order of its rows."""
    return [lane.left_boundary, lane.right_boundary, *([lane.trajectory] if lane.trajectory is not None else [])]


def _checked_coords(upload: UploadIn, limits: Limits) -> list[list[npt.NDArray[np.float64]]] | None:
    """Every polyline's vertices, per lane, when all of them pass the per-polyline rules; else None.

    The fast path: all polylines decoded and checked in one pass (an upload's are few and short, so
    numpy's cost per call is most of the work).  When anything is wrong, None sends the caller to the
    polyline-by-polyline checks, which say which polyline and vertex broke which rule.
    """
    lines = [line for lane in upload.lanes for line in _polylines(lane)]
    if not lines:
        return []
    encoded = [line.data for line in lines if isinstance(line, EncodedPolyline)]
    if sum(len(d) for d in encoded) > FAST_PATH_CHARS:
        return None
    if any(not isinstance(line, EncodedPolyline) and len(line.coordinates) > limits.max_vertices for line in lines):
        return None
    try:
        decoded = iter(decode_many(encoded, limits.max_vertices))
    except PolylineDecodeError:
        return None
    coords = [
        next(decoded)
        if isinstance(line, EncodedPolyline)
        else np.array(line.coordinates, dtype=np.float64).reshape(-1, 3)
        for line in lines
    ]
    if not _vertices_ok(coords):
        return None
    out, k = [], 0
    for lane in upload.lanes:
        n = len(_polylines(lane))
        out.append(coords[k : k + n])
        k += n
    return out


def _vertices_ok(coords: list[npt.NDArray[np.float64]]) -> bool:
    """Whether every polyline passes :func:`_check_vertices`, in one pass over all of them."""
    sizes = [len(c) for c in coords]
    if min(sizes) < 2:
        return False
    # Columns (3, N): numpy reduces a contiguous row many times faster than a column of (N, 3).
    lon, lat, alt = np.concatenate([c.T for c in coords], axis=1)
    if not (np.isfinite(lon).all() and np.isfinite(lat).all() and np.isfinite(alt).all()):
        return False
    if lon.min() < -180.0 or lon.max() > 180.0 or lat.min() < -MAX_LAT or lat.max() > MAX_LAT:
        return False
    if alt.min() < ALT_RANGE_M[0] or alt.max() > ALT_RANGE_M[1]:
        return False
    steps = np.maximum(np.abs(np.diff(lon)), np.abs(np.diff(lat)))
    starts = [0, *accumulate(sizes[:-1])]
    steps[[s - 1 for s in starts[1:]]] = 0.0  # from one polyline's last vertex to the next one's first
    # A polyline's steps run from its first vertex to the junction zeroed above (or the end).
    return bool(steps.max() <= MAX_SEGMENT_DEG and (np.maximum.reduceat(steps, starts) > 0.0).all())


def _lane_rows(
    lane: LaneBoundaryIn,
    i: int,
    limits: Limits,
    latest: datetime,
    checked: list[npt.NDArray[np.float64]] | None = None,
) -> list[ObservationRow]:
    """The lane's rows; ``checked`` holds its polylines' vertices when they are known to pass their rules."""
    loc: list[str | int] = ["lanes", i]
    try:
        observed_at = datetime.fromtimestamp(lane.time_stamp / 1000.0, tz=UTC)
    except (OverflowError, OSError, ValueError):
        raise _fail([*loc, "time_stamp"], "not a valid time") from None
    _check_time(observed_at, [*loc, "time_stamp"], latest)
    if lane.lane_count is not None and lane.lane_id > lane.lane_count:
        raise _fail([*loc, "lane_id"], f"lane_id {lane.lane_id} exceeds lane_count {lane.lane_count}")

    def row(
        k: int, kind: str, position: int | None, line_type: str, confidence: float, line: Polyline
    ) -> ObservationRow:
        if checked is not None:
            coords = checked[k]
        else:
            coords = polyline_coords(line, [*loc, f"{kind}_boundary" if kind != "trajectory" else kind], limits)
        return ObservationRow(
            lane_index=i,
            kind=kind,
            road_id=lane.road_id,
            lane_id=lane.lane_id,
            lane_count=lane.lane_count,
            osm_lane_count=lane.osm_lane_count,
            position=position,
            line_type=line_type,
            confidence=confidence,
            observed_at=observed_at,
            coords=coords,
        )

    left_conf = lane.left_confidence if lane.left_confidence is not None else lane.confidence
    right_conf = lane.right_confidence if lane.right_confidence is not None else lane.confidence
    rows = [
        row(0, "left", lane.lane_id - 1, lane.left_type, left_conf, lane.left_boundary),
        row(1, "right", lane.lane_id, lane.right_type, right_conf, lane.right_boundary),
    ]
    if lane.trajectory is not None:
        rows.append(row(2, "trajectory", None, "unknown", lane.confidence, lane.trajectory))
    return rows


def polyline_coords(line: Polyline, loc: list[str | int], limits: Limits) -> npt.NDArray[np.float64]:
    """``(N, 3)`` vertices of a polyline after every per-polyline rule."""
    if isinstance(line, EncodedPolyline):
        try:
            coords = decode(line.data, limits.max_vertices)
        except PolylineDecodeError as exc:
            raise _fail([*loc, "data"], str(exc)) from exc
    else:
        if len(line.coordinates) > limits.max_vertices:
            raise _fail(
                [*loc, "coordinates"],
                f"{len(line.coordinates)} vertices exceed the cap of {limits.max_vertices}",
            )
        coords = np.array(line.coordinates, dtype=np.float64).reshape(-1, 3)
    _check_vertices(coords, loc)
    return coords


def _check_vertices(coords: npt.NDArray[np.float64], loc: list[str | int]) -> None:
    if len(coords) < 2:
        raise _fail(loc, "a polyline needs at least two vertices")
    if not np.isfinite(coords).all():
        raise _fail(loc, "coordinates must be finite")
    lo = coords.min(axis=0)
    hi = coords.max(axis=0)
    limits = (
        (-180.0, 180.0, "longitude out of range [-180, 180]"),
        # Beyond the Web Mercator tiles' edge a line would be fused but in no tile a vehicle pulls.
        (-MAX_LAT, MAX_LAT, f"latitude out of range [-{MAX_LAT:.4f}, {MAX_LAT:.4f}] (the map tiles end there)"),
        (*ALT_RANGE_M, f"altitude out of range {list(ALT_RANGE_M)} m"),
    )
    for axis, (low, high, msg) in enumerate(limits):
        if lo[axis] < low or hi[axis] > high:  # only now look for the first offending vertex
            bad = int(np.flatnonzero((coords[:, axis] < low) | (coords[:, axis] > high))[0])
            raise _fail([*loc, "coordinates", bad, axis], msg)
    steps = np.abs(np.diff(coords[:, :2], axis=0)).max(axis=1)
    biggest = steps.max()
    if biggest == 0.0:
        raise _fail(loc, "a polyline needs at least two distinct vertices")
    if biggest > MAX_SEGMENT_DEG:
        jumps = np.flatnonzero(steps > MAX_SEGMENT_DEG)
        raise _fail(
            [*loc, "coordinates", int(jumps[0]) + 1],
            f"jumps more than {MAX_SEGMENT_DEG} degree from the previous vertex",
        )
