"""Preparation: check each observation's geometry, fix the region's axis and direction, drop duplicates.

Everything an observation can be rejected for before clustering is decided here, with a reason that
names the problem (the worker logs it and shows it in the status); nothing raises for bad data.
The checks run on all observations at once (concatenated vertices, one group per observation).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely

from cloud_api.geometry.axis import RoadAxis, build_axis, smooth_path
from cloud_api.geometry.piecewise import interp_pieces
from cloud_api.geometry.types import FloatArray, FusionSettings, Observation

_GROUP_STRIDE_M = 1e7  # keeps the stations of consecutive observations apart in one concatenated array
_DUP_BAND_M = 0.5  # repeats' mean offsets differ by less (a shorter repeat covers a part of the longer)
DUPLICATE = "duplicate of obs"  # the reason's start: its data is in its twin (e.g. two lanes' shared boundary)


@dataclass
class Line:
    """One usable observation in the region's curvilinear frame (vertices ordered by station)."""

    obs: Observation
    xy: FloatArray
    z: FloatArray
    s: FloatArray
    d: FloatArray
    flipped: bool = False


@dataclass
class Prepared:
    lines: list[Line]
    axis: RoadAxis
    rejected: dict[int, str]
    flipped: list[int]


@dataclass
class _Batch:
    """Observations' vertices concatenated; group ``g`` is ``xyz[starts[g]:starts[g + 1]]``."""

    obs: list[Observation]
    xyz: FloatArray
    starts: np.ndarray

    @classmethod
    def of(cls, obs: list[Observation], arrays: list[FloatArray]) -> _Batch:
        counts = [len(a) for a in arrays]
        xyz = np.concatenate(arrays) if arrays else np.zeros((0, 3))
        return cls(obs, xyz, np.concatenate([[0], np.cumsum(counts)]).astype(np.int64))

    def group(self) -> np.ndarray:
        return np.repeat(np.arange(len(self.obs)), np.diff(self.starts))

    def take(self, keep: np.ndarray, vertex_keep: np.ndarray | None = None) -> _Batch:
        """The observations where ``keep`` holds, with only the vertices where ``vertex_keep`` holds."""
        group = self.group()
        vk = keep[group] if vertex_keep is None else keep[group] & vertex_keep
        counts = np.bincount(group[vk], minlength=len(self.obs))[keep]
        return _Batch(
            [o for o, k in zip(self.obs, keep, strict=True) if k],
            self.xyz[vk],
            np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
        )


def _screen(observations: Sequence[Observation], rejected: dict[int, str]) -> _Batch:
    """Shape, finiteness and identical repeats (checked before any geometry is computed)."""
    shaped: list[tuple[Observation, FloatArray]] = []
    for obs in observations:
        xyz = np.asarray(obs.xyz, dtype=np.float64)
        if xyz.ndim != 2 or xyz.shape[1] != 3 or len(xyz) == 0:
            rejected[obs.obs_id] = f"geometry must be (N, 3), got shape {xyz.shape}"
        else:
            shaped.append((obs, xyz))
    if not shaped:
        return _Batch.of([], [])
    counts = np.array([len(a) for _, a in shaped])
    finite = np.logical_and.reduceat(
        np.isfinite(np.concatenate([a for _, a in shaped])).all(axis=1), np.concatenate([[0], np.cumsum(counts)[:-1]])
    )
    seen: dict[tuple[int, float, float, float], list[tuple[int, FloatArray]]] = {}
    obs_ok, arrays = [], []
    for (obs, xyz), ok in zip(shaped, finite, strict=True):
        if not ok:
            rejected[obs.obs_id] = "non-finite coordinates"
            continue
        key = (len(xyz), float(xyz[0, 0]), float(xyz[-1, 1]), float(xyz[len(xyz) // 2, 0]))
        twin = next((i for i, other in seen.get(key, []) if np.array_equal(other, xyz)), None)
        if twin is not None:
            rejected[obs.obs_id] = f"{DUPLICATE} {twin} (identical geometry)"
            continue
        seen.setdefault(key, []).append((obs.obs_id, xyz))
        obs_ok.append(obs)
        arrays.append(xyz)
    return _Batch.of(obs_ok, arrays)


def _segments(batch: _Batch) -> tuple[FloatArray, np.ndarray]:
    """Segment vectors of the concatenation and whether each lies inside one observation."""
    seg = np.diff(batch.xyz[:, :2], axis=0)
    inside = np.ones(len(seg), dtype=bool)
    inside[batch.starts[1:-1] - 1] = False
    return seg, inside


def _per_group(values: FloatArray, batch: _Batch, how: str) -> FloatArray:
    """Sum or max of per-segment values over each observation (segments of group g start at starts[g])."""
    n = len(batch.obs)
    if n == 0:
        return np.zeros(0)
    padded = np.append(values, 0.0)
    idx = np.minimum(batch.starts[:-1], len(values))
    out = (np.add if how == "sum" else np.maximum).reduceat(padded, idx)
    return np.where(np.diff(batch.starts) > 1, out, 0.0)


def _check_shapes(batch: _Batch, settings: FusionSettings, rejected: dict[int, str]) -> _Batch:
    seg, inside = _segments(batch)
    length = np.hypot(seg[:, 0], seg[:, 1])
    vertex_keep = np.ones(len(batch.xyz), dtype=bool)
    vertex_keep[1:] = ~inside | (length > 1e-3)  # repeated vertices go
    if not vertex_keep.all():
        batch = batch.take(np.ones(len(batch.obs), dtype=bool), vertex_keep)
        seg, inside = _segments(batch)
    length = np.where(inside, np.hypot(seg[:, 0], seg[:, 1]), 0.0)
    heading = np.arctan2(seg[:, 1], seg[:, 0])
    turn = np.abs((np.diff(heading) + np.pi) % (2 * np.pi) - np.pi)
    turn = np.where(inside[1:] & inside[:-1], turn, 0.0)
    total = _per_group(length, batch, "sum")
    sharpest = np.degrees(_per_group(np.append(turn, 0.0), batch, "max"))
    counts = np.diff(batch.starts)
    keep = np.ones(len(batch.obs), dtype=bool)
    for g, obs in enumerate(batch.obs):
        if counts[g] < 2:
            rejected[obs.obs_id] = "fewer than two distinct vertices (zero length)"
        elif total[g] < settings.min_obs_length_m:
            rejected[obs.obs_id] = f"too short: {total[g]:.2f} m < {settings.min_obs_length_m} m"
        elif sharpest[g] > settings.max_turn_deg:
            rejected[obs.obs_id] = f"reverses inside the line: a {sharpest[g]:.0f}° turn between segments"
        else:
            continue
        keep[g] = False
    return batch.take(keep)


def _on_the_road(
    batch: _Batch, axis_state: dict[str, Any] | None, settings: FusionSettings, rejected: dict[int, str]
) -> _Batch:
    """The lines near enough to the region's road to be on it; the others are rejected.

    Only lines on the road may shape its axis: a line under the same road id but thousands of km away
    once grew a region's axis across the globe (its state from 336 KB to 18 MB, each fusion from 60 ms
    to 10 s) before the off-road check rejected the line itself.  The road is the stored axis; in a new
    region, the lines within reach of the line with the most line length within its reach (so that a
    lone far line cannot seed it).
    """
    lines = shapely.linestrings(batch.xyz[:, :2], indices=batch.group())
    gap = settings.max_road_gap_m
    if axis_state:
        distance = shapely.distance(lines, shapely.linestrings(np.asarray(axis_state["knots"], dtype=np.float64)))
    else:
        pairs = shapely.STRtree(lines).query(lines, predicate="dwithin", distance=gap)
        reach = np.bincount(pairs[0], shapely.length(lines)[pairs[1]], len(lines))
        distance = shapely.distance(lines, lines[int(np.argmax(reach))])
    far = distance > gap
    for g in np.flatnonzero(far).tolist():
        rejected[batch.obs[g].obs_id] = (
            f"not on this road: {distance[g] / 1000:.0f} km from its other lines (> {gap / 1000:.0f} km)"
        )
    return batch.take(~far) if far.any() else batch


def _new_axis(batch: _Batch, groups: list[FloatArray], step: float) -> RoadAxis:
    seg, inside = _segments(batch)
    lengths = _per_group(np.hypot(seg[:, 0], seg[:, 1]) * inside, batch, "sum")
    seed = groups[int(np.argmax(lengths))]  # first of the longest: observations are sorted by id
    probe = RoadAxis.from_path(smooth_path(seed), step)
    # The direction of travel is the length-weighted majority of the lines' own directions.
    ends = batch.xyz[np.column_stack([batch.starts[:-1], batch.starts[1:] - 1]).ravel(), :2]
    s_ends, _ = probe.project(ends)
    vote = float(np.sum(np.sign(s_ends[1::2] - s_ends[0::2]) * lengths))
    return build_axis(groups, probe.reversed() if vote < 0 else probe)


def _orient(
    batch: _Batch, s: FloatArray, d: FloatArray, settings: FusionSettings, rejected: dict[int, str]
) -> list[Line]:
    """Lines in the direction of travel (reversed ones flipped or rejected), checked along the road."""
    n = len(batch.obs)
    first, last = batch.starts[:-1], batch.starts[1:] - 1
    flipped = s[last] < s[first]
    group = batch.group()
    signed = np.where(flipped[group], -s, s)  # stations as the flipped line would run
    step = np.diff(signed)
    inside = np.ones(len(step), dtype=bool)
    inside[batch.starts[1:-1] - 1] = False
    back = np.where(inside, np.clip(-step, 0, None), 0.0)
    worst = _per_group(back, batch, "max")
    total_back = _per_group(back, batch, "sum")
    span = np.abs(s[last] - s[first])
    far = np.maximum.reduceat(np.abs(d), first)  # vertex-aligned: every group has vertices
    # Vertices that jitter put behind their predecessor go, so that stations increase strictly.
    ordered = signed + group * _GROUP_STRIDE_M
    keep = np.concatenate([[True], ordered[1:] > np.maximum.accumulate(ordered)[:-1] + 1e-3])
    keep[first] = True
    lines = []
    for g in range(n):
        obs = batch.obs[g]
        reason = _orientation_problem(g, batch, flipped[g], worst[g], total_back[g], span[g], far[g], settings)
        a, b = batch.starts[g], batch.starts[g + 1]
        k = keep[a:b]
        if reason is None and k.sum() < 2:
            reason = "fewer than two vertices along the road"
        if reason is not None:
            rejected[obs.obs_id] = reason
            continue
        rev = slice(None, None, -1) if flipped[g] else slice(None)
        xy, z, sg, dg = batch.xyz[a:b, :2][k], batch.xyz[a:b, 2][k], s[a:b][k], d[a:b][k]
        lines.append(Line(obs, xy[rev].copy(), z[rev].copy(), sg[rev].copy(), dg[rev].copy(), bool(flipped[g])))
    return lines


def _orientation_problem(
    g: int,
    batch: _Batch,
    flipped: bool,
    worst: float,
    total_back: float,
    span: float,
    far: float,
    settings: FusionSettings,
) -> str | None:
    if flipped and settings.reversed_lines == "reject":
        return "reversed: drawn against the region's direction of travel"
    if worst > 1.0 or total_back > 0.2 * span + 1.0:
        xy = batch.xyz[batch.starts[g] : batch.starts[g + 1], :2]
        if not shapely.is_simple(shapely.linestrings(xy)):
            return "self-intersecting (loop)"
        return "doubles back along the road (stations not increasing)"
    if span < 0.5 * settings.min_obs_length_m:
        return f"runs across the road: {span:.1f} m along it"
    if far > settings.max_lateral_m:
        return f"off the road: {far:.1f} m from the region's axis (> {settings.max_lateral_m} m)"
    return None


def _near_duplicates(lines: list[Line], tol: float) -> dict[int, str]:
    """Observations that repeat another one to within ``tol`` everywhere (the shorter one goes).

    Candidates are screened all at once on a 5 m station grid; only the few that survive are
    compared vertex by vertex.
    """
    if len(lines) < 2:
        return {}
    grid = np.arange(min(ln.s[0] for ln in lines), max(ln.s[-1] for ln in lines) + 5.0, 5.0)
    n = len(lines)
    sizes = np.array([len(ln.s) for ln in lines])
    v_piece = np.repeat(np.arange(n), sizes)
    v_s, v_d = np.concatenate([ln.s for ln in lines]), np.concatenate([ln.d for ln in lines])
    q_piece = np.repeat(np.arange(n), len(grid))
    q_s = np.tile(grid, n)
    lo, hi = v_s[np.cumsum(sizes) - sizes], v_s[np.cumsum(sizes) - 1]
    inside = (q_s >= lo[q_piece]) & (q_s <= hi[q_piece])
    table = np.where(
        inside, interp_pieces(q_piece, np.clip(q_s, lo[q_piece], hi[q_piece]), v_piece, v_s, v_d), np.nan
    ).reshape(n, len(grid))
    means = np.bincount(v_piece, v_d, n) / sizes  # repeats have nearly equal means
    order = np.argsort(means, kind="stable")
    ends = np.searchsorted(means[order], means[order] + _DUP_BAND_M, side="right")
    width = np.maximum(ends - np.arange(len(lines)) - 1, 0)  # later lines within the band
    a = np.repeat(np.arange(len(lines)), width)
    b = a + 1 + np.arange(len(a)) - np.repeat(np.cumsum(width) - width, width)
    ia, ib = order[a], order[b]
    with np.errstate(invalid="ignore"):
        gap = np.abs(table[ia] - table[ib])
    both = np.isfinite(gap)
    close = both.any(axis=1) & (np.where(both, gap, 0.0).max(axis=1) < tol)
    out: dict[int, str] = {}
    for i, j in zip(ia[close], ib[close], strict=True):
        la, lb = lines[i], lines[j]
        if la.obs.obs_id in out or lb.obs.obs_id in out:
            continue
        key_a = (la.s[-1] - la.s[0], -la.obs.obs_id)
        key_b = (lb.s[-1] - lb.s[0], -lb.obs.obs_id)
        long_, short = (la, lb) if key_a >= key_b else (lb, la)
        if short.s[0] < long_.s[0] - tol or short.s[-1] > long_.s[-1] + tol:
            continue
        d_gap = np.abs(short.d - np.interp(short.s, long_.s, long_.d))
        dz = np.abs(short.z - np.interp(short.s, long_.s, long_.z))
        if d_gap.max() < tol and dz.max() < tol:
            out[short.obs.obs_id] = f"{DUPLICATE} {long_.obs.obs_id} (within {d_gap.max() * 100:.1f} cm)"
    return out


def prepare(
    observations: Sequence[Observation], axis_state: dict[str, Any] | None, settings: FusionSettings
) -> Prepared:
    """Check, orient and de-duplicate; build (or grow) the axis. ``observations`` sorted by obs_id."""
    rejected: dict[int, str] = {}
    batch = _check_shapes(_screen(observations, rejected), settings, rejected)
    if batch.obs:
        batch = _on_the_road(batch, axis_state, settings, rejected)
    step = settings.resample_step_m
    if not batch.obs:
        axis = (
            RoadAxis.from_state(axis_state, step)
            if axis_state
            else RoadAxis.from_path(np.array([[0.0, 0.0], [1.0, 0.0]]), step)
        )
        return Prepared([], axis, dict(sorted(rejected.items())), [])
    groups = [batch.xyz[a:b, :2] for a, b in zip(batch.starts[:-1], batch.starts[1:], strict=True)]
    axis = RoadAxis.from_state(axis_state, step).extended(groups) if axis_state else _new_axis(batch, groups, step)
    axis = axis.canonical()
    xy = batch.xyz[:, :2]
    s, d = axis.project(xy, axis.initial_stations(xy, batch.starts[:-1]))
    lines = _orient(batch, s, d, settings, rejected)
    dups = _near_duplicates(lines, settings.duplicate_tolerance_m)
    rejected.update(dups)
    lines = [line for line in lines if line.obs.obs_id not in dups]
    flipped = [line.obs.obs_id for line in lines if line.flipped]
    return Prepared(lines, axis, dict(sorted(rejected.items())), flipped)
