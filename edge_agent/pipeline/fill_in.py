"""A second, more sensitive pass: boundaries where the lane-width prior says one is missing.

The first pass (candidates → shape search → MSAC) needs paint that clears a per-point threshold on
enough grid rows.  Raised pavement markers a few pixels wide, worn dashes and far lines often do not,
yet the boundaries that *were* found say where the others must be: parallel to them (the same road
shape), one lane width further out or in the middle of a gap two lanes wide.  So:

1. The road shape ``y = A x² + B x + u (1 + K x)`` comes from the first-pass boundaries (shared A, and
   B and K from how the headings change with the offset: a pitch error fans parallel lines out).
2. The ridge response, in units of the image noise and capped (one bright object cannot dominate), is
   averaged along that shape for every offset ``u``: a line profile, a Hough transform of the dense
   response for the one shape.  Faint marks that are *aligned* add up; texture and clutter do not.
3. In a window around each predicted position (a lane width from a known boundary, or evenly inside
   a gap), the strongest profile peak is taken if it stands ``min_significance`` robust deviations
   above the profile's median.
4. Its points (per grid row the strongest response near the line, above ``point_z`` noise levels) are
   fitted with the shape as a prior: the curvature is the shape's and the heading may move a little.

All of it is a few array operations over the bird's-eye grid, and only runs where the first pass left
a hole.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np
import numpy.typing as npt
from scipy.ndimage import maximum_filter1d

from edge_agent.pipeline.birdseye import GroundGrid
from edge_agent.pipeline.boundary_set import Fitted
from edge_agent.pipeline.parabola import FitConfig, PointSet

FloatArray = npt.NDArray[np.float64]
Shape = tuple[float, float, float]  # (A, B, K)


@dataclass(frozen=True)
class FillInConfig:
    enabled: bool = True
    reliable: float = 0.5  # first-pass boundaries at this confidence or more predict the others
    lane_width_range: tuple[float, float] = (2.5, 5.5)  # m: an adjacent pair this far apart is one lane
    default_lane_width: float = 3.6  # m, when no lane is seen whole
    window: float = 0.3  # fraction of the lane width searched each side of a predicted position
    max_outward: int = 1  # boundaries predicted beyond the outermost ones, each side
    z_cap: float = 3.0  # noise levels: a cell counts at most this much in the profile
    pool_cells: int = 1  # lateral tolerance (cells) of the profile, for shape errors
    min_significance: float = 4.0  # robust deviations of the profile peak above its median
    point_z: float = 1.5  # noise levels for a row's strongest response near the line to be a point
    point_window: float = 0.15  # m each side of the line where the points are taken
    heading_sigma: float = 0.01  # prior σ of the boundary's heading around the shape's
    min_rows: int = 8
    rounds: int = 3  # a boundary found by the sensitive pass predicts the next one
    # Its confidence is capped at 1 − 2^(−s / half_significance) for a profile peak s robust deviations
    # high: 0.5 at the acceptance level, 0.75 at twice it.  Faint evidence found because it was looked
    # for is weaker than the same paint found unprompted.
    half_significance: float = 4.0

    def confidence_cap(self, significance: float) -> float:
        return significance_cap(significance, self.half_significance)


def significance_cap(significance: float, half_significance: float) -> float:
    """``1 − 2^(−s / half)``: the confidence a peak ``s`` robust deviations high allows (0.5 at ``half``)."""
    return float(1.0 - 2.0 ** (-significance / half_significance))


@dataclass(frozen=True)
class Response:
    """The ridge response of one grid image in noise units, capped; -1 where the filter cannot look.

    ``pooled`` is the same with each cell the maximum over ``pool`` cells either side, the lateral
    tolerance of the line profile for small shape errors.
    """

    z: npt.NDArray[np.float32]
    pooled: npt.NDArray[np.float32]

    @classmethod
    def from_ridge(
        cls,
        r: npt.NDArray[np.float32],
        noise: FloatArray,
        valid: npt.NDArray[np.bool_],
        cap: float,
        pool: int = 1,
    ) -> Response:
        z = np.clip(r / np.maximum(noise, 1e-6).astype(np.float32), 0.0, cap).astype(np.float32)
        z[~valid] = -1.0
        pooled = maximum_filter1d(z, 2 * pool + 1, axis=1) if pool > 0 else z
        pooled[~valid] = -1.0
        return cls(z, np.asarray(pooled, dtype=np.float32))


def road_shape(fits: list[Fitted], fallback: Shape) -> Shape:
    """(A, B, K) of the lane model from fitted boundaries: B_i = B + K·C_i across them."""
    if not fits:
        return fallback
    w = np.array([f.covered_length() for f in fits])
    p = np.array([f.params for f in fits])
    a = float(np.average(p[:, 0], weights=w))
    if len(fits) == 1 or np.ptp(p[:, 2]) < 1.0:
        k = fallback[2]
        return a, float(np.average(p[:, 1] - k * p[:, 2], weights=w)), k
    k = float(np.clip(np.polyfit(p[:, 2], p[:, 1], 1, w=np.sqrt(w))[0], -0.03, 0.03))
    return a, float(np.average(p[:, 1] - k * p[:, 2], weights=w)), k


def line_profile(grid: GroundGrid, response: Response, shape: Shape, us: FloatArray, min_rows: int = 1) -> FloatArray:
    """Mean (pooled) response along ``y = A x² + B x + u (1 + K x)`` for every offset ``u`` (rows equally);
    NaN where the line crosses fewer than ``min_rows`` rows the filter could look at."""
    a, b, k = shape
    x = grid.xs[:, None]
    cols = np.rint(grid.column_of(a * x * x + b * x + us[None, :] * (1.0 + k * x))).astype(np.int64)
    z = response.pooled
    inside = (cols >= 0) & (cols < z.shape[1])
    vals = z[np.arange(len(grid.xs))[:, None], np.clip(cols, 0, z.shape[1] - 1)]
    seen = inside & (vals >= 0)
    count = seen.sum(axis=0)
    total = np.where(seen, vals, 0.0).sum(axis=0)
    return np.asarray(np.where(count >= max(min_rows, 1), total / np.maximum(count, 1), np.nan))


class LineSearch(Protocol):
    """The settings of a search across the whole window for lines of one kind of evidence."""

    @property
    def heading_fan(self) -> float: ...  # rad either side of the road shape's heading
    @property
    def heading_step(self) -> float: ...
    @property
    def min_rows_seen(self) -> int: ...  # grid rows a profile must cover to count
    @property
    def min_significance(self) -> float: ...  # robust deviations of the best heading's profile peak
    @property
    def points(self) -> FillInConfig: ...  # how a found line's points are taken and fitted


def searched_lines(
    grid: GroundGrid,
    response: Response,
    shape: Shape,
    row_length: FloatArray,
    search: LineSearch,
    fit: FitConfig,
    min_separation: float,
) -> list[tuple[Fitted, float]]:
    """The boundaries a search across the whole window finds, with their significance, strongest first.

    The response is averaged along the road ``shape`` at every offset and at every heading of a fan;
    per offset the best heading counts.  Peaks ``min_significance`` robust deviations above the
    median, at least ``min_separation`` apart, become boundaries through the strongest cells near
    them (:func:`boundary_at`).  Offsets whose straight-ahead line crosses fewer than
    ``min_rows_seen`` rows the filter sees do not count, at any heading.
    """
    us = np.arange(-float(grid.ys[0]), float(grid.ys[0]) + 1e-9, grid.dy)
    a, b, k = shape
    headings = b + np.arange(-search.heading_fan, search.heading_fan + 1e-9, search.heading_step)
    counted = np.isfinite(line_profile(grid, response, shape, us, search.min_rows_seen))
    sig = np.stack([
        robust_significance(np.where(counted, line_profile(grid, response, (a, h, k), us), np.nan))
        for h in headings
    ])  # fmt: skip
    best = np.argmax(sig, axis=0)
    top = sig[best, np.arange(len(us))]
    taken: list[float] = []
    found: list[tuple[Fitted, float]] = []
    for i in np.argsort(-top):
        s = float(top[i])
        if s < search.min_significance:
            break
        u = float(us[i])
        if any(abs(u - t) < min_separation for t in taken):
            continue
        taken.append(u)
        line_shape = (a, float(headings[best[i]]), k)
        boundary = boundary_at(grid, response, line_shape, u, row_length, search.points, fit)
        if boundary is not None:
            found.append((boundary, s))
    return found


def robust_significance(profile: FloatArray, min_values: int = 20) -> FloatArray:
    """Robust deviations of each profile value above the profile's median; -inf where it is NaN, and
    everywhere when fewer than ``min_values`` values are known."""
    finite = np.isfinite(profile)
    if finite.sum() < min_values:
        return np.full(profile.shape, -np.inf)
    median = float(np.median(profile[finite]))
    spread = 1.4826 * float(np.median(np.abs(profile[finite] - median))) + 1e-6
    return np.where(finite, (profile - median) / spread, -np.inf)


def lane_width(offsets: FloatArray, config: FillInConfig) -> float:
    """The median spacing of neighbouring boundaries that is plausibly one lane, else the default."""
    gaps = -np.diff(np.sort(offsets)[::-1])
    lo, hi = config.lane_width_range
    lanes = gaps[(gaps >= lo) & (gaps <= hi)]
    return float(np.median(lanes)) if lanes.size else config.default_lane_width


def predicted_offsets(offsets: FloatArray, width: float, y_half: float, config: FillInConfig) -> list[float]:
    """Where boundaries are expected but none was found: inside wide gaps and beyond the outermost ones."""
    known = np.sort(offsets)[::-1]
    if known.size == 0:
        return [0.5 * width, -0.5 * width]
    out: list[float] = []
    for left, right in itertools.pairwise(known.tolist()):
        n = round((left - right) / width)
        out.extend(left - j * (left - right) / n for j in range(1, n))
    for j in range(1, config.max_outward + 1):
        out.extend([float(known[0] + j * width), float(known[-1] - j * width)])
    return [u for u in out if abs(u) < y_half - 0.3]


def _points(
    grid: GroundGrid, response: Response, shape: Shape, u: float, config: FillInConfig
) -> tuple[FloatArray, FloatArray, npt.NDArray[np.int64]]:
    """Per grid row, the strongest response within ``point_window`` of the line, if it clears ``point_z``."""
    a, b, k = shape
    x = grid.xs
    centre = grid.column_of(a * x * x + b * x + u * (1.0 + k * x))
    half = max(1, round(config.point_window / grid.dy))
    offs = np.arange(-half, half + 1)
    cols = np.rint(centre)[:, None].astype(np.int64) + offs[None, :]
    inside = (cols >= 0) & (cols < response.z.shape[1])
    vals = np.where(inside, response.z[np.arange(len(x))[:, None], np.clip(cols, 0, response.z.shape[1] - 1)], -1.0)
    best = np.argmax(vals, axis=1)
    ok = vals[np.arange(len(x)), best] >= config.point_z
    rows = np.flatnonzero(ok)
    y = grid.lateral_of(cols[rows, best[rows]])
    return x[rows].astype(np.float64), y.astype(np.float64), rows.astype(np.int64)


def _fit_with_prior(
    x: FloatArray, y: FloatArray, shape: Shape, u: float, config: FillInConfig, fit: FitConfig
) -> tuple[FloatArray, npt.NDArray[np.bool_]] | None:
    """(A, B, C) with A the shape's and B near the shape's heading at offset u; inliers within half a width."""
    a, b, k = shape
    b_prior = b + k * u
    keep = np.ones(len(x), dtype=bool)
    params = np.array([a, b_prior, u])
    for _ in range(2):
        if keep.sum() < config.min_rows:
            return None
        xs, ys = x[keep], y[keep] - a * x[keep] ** 2
        lam = (fit.noise_prior / config.heading_sigma) ** 2
        normal = np.array([[xs @ xs + lam, xs.sum()], [xs.sum(), float(len(xs))]])
        rhs = np.array([xs @ ys + lam * b_prior, ys.sum()])
        sol = np.linalg.solve(normal, rhs)
        params = np.array([a, sol[0], sol[1]])
        keep = np.abs(y - ((a * x + params[1]) * x + params[2])) < fit.approx_boundary_width / 2
    return params, keep


def fill_in(
    grid: GroundGrid,
    response_of_frame: Callable[[], Response],
    fits: list[Fitted],
    fallback_shape: Shape,
    row_length: FloatArray,
    config: FillInConfig,
    fit: FitConfig,
    min_separation: float,
) -> list[Fitted]:
    """Boundaries found by the sensitive pass at the positions the lane-width prior predicts.

    ``response_of_frame`` gives the frame's :class:`Response`; it is only asked for when some boundary
    is missing.
    """
    if not config.enabled:
        return []
    y_half = float(grid.ys[0])
    known = np.array([float(f.params[2]) for f in fits])
    if not predicted_offsets(known, lane_width(known, config), y_half, config):
        return []  # nothing missing (the usual case in video): no profile needed
    shape = road_shape(fits, fallback_shape)
    response = response_of_frame()
    us = np.arange(-y_half, y_half + 1e-9, grid.dy)
    profile = line_profile(grid, response, shape, us)
    significance = robust_significance(profile)
    if not np.isfinite(significance).any():
        return []
    found: list[Fitted] = []
    tried: list[float] = []
    for _ in range(config.rounds):
        offsets = np.array([float(f.params[2]) for f in [*fits, *found]])
        width = lane_width(offsets, config)
        new = 0
        for centre in predicted_offsets(offsets, width, y_half, config):
            if any(abs(centre - t) < 0.5 * config.window * width for t in tried):
                continue
            tried.append(centre)
            hit = _peak(us, significance, centre, config.window * width, config.min_significance)
            if hit is None or any(abs(hit - o) < min_separation for o in offsets):
                continue
            boundary = boundary_at(grid, response, shape, hit, row_length, config, fit)
            if boundary is None:
                continue
            s = float(significance[int(np.argmin(np.abs(us - hit)))])
            found.append(replace(boundary, cap=config.confidence_cap(s)))
            offsets = np.append(offsets, hit)
            new += 1
        if new == 0:
            break
    return found


def _peak(us: FloatArray, significance: FloatArray, centre: float, half: float, minimum: float) -> float | None:
    """The offset of the strongest profile peak within ``centre ± half``, if it is significant and interior."""
    window = np.abs(us - centre) <= half
    if not np.isfinite(significance[window]).any():
        return None
    i = int(np.flatnonzero(window)[np.argmax(significance[window])])
    if not window[max(i - 1, 0)] or not window[min(i + 1, len(us) - 1)]:
        return None  # the window's edge: the maximum lies outside it, on something else
    return float(us[i]) if significance[i] >= minimum else None


def boundary_at(
    grid: GroundGrid,
    response: Response,
    shape: Shape,
    u: float,
    row_length: FloatArray,
    config: FillInConfig,
    fit: FitConfig,
) -> Fitted | None:
    x, y, rows = _points(grid, response, shape, u, config)
    solved = _fit_with_prior(x, y, shape, u, config, fit)
    if solved is None:
        return None
    params, keep = solved
    support = PointSet(x[keep], y[keep], row_length[rows[keep]], rows[keep])
    if len(support) < config.min_rows or float(np.ptp(support.x)) < fit.min_extent:
        return None
    return Fitted(params, support)
