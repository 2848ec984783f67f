"""Lines of raised pavement markers: rows of small bright dots, found where they line up.

Much of the US's concrete is marked with Botts' dots and retroreflective markers instead of paint: a
dot is a few pixels, the gaps between groups are metres long, and the concrete around them carries
bright streaks along the road (tining, polished wheel paths).  The ridge filter responds to the
streaks as strongly as to the dots, so the candidates never make a line of them.  Here:

1. **Spot response.** A cell counts when it is brighter than its neighbours both across *and* along
   the road: ``min(I − I(±across), I − I(±along))``.  Streaks along the road and painted lines are
   bright across but not along, so they give nothing (a dash only at its two ends); a dot gives its
   full contrast.  It is put in units of the local noise (per band of rows) and capped, so one bright
   object cannot dominate.
2. **Line profile.** The response is averaged along ``y = A x² + B x + u (1 + K x)`` for every offset
   ``u`` and a fan of headings ``B`` (:func:`fill_in.line_profile`): aligned dots add up, scattered
   specks do not.  Per offset the best heading counts.
3. Profile peaks that stand ``min_significance`` robust deviations above the median, at least a
   lane-width prior apart, become boundaries: per grid row the strongest spot near the line is a point,
   fitted with the shape's curvature and the peak's heading as priors.  Their confidence is capped as
   the sensitive pass caps its own (``1 − 2^(−s / half_significance)``), and at ``max_confidence``
   below the detection threshold: the dots are found because a line of them was searched for, and
   alone they pass only with the lane grid's support.  Their evidence is the road between markers at
   most ``max_gap_m`` apart.  8 m is one cycle of the common US pattern (groups of four dots every
   24 ft, 7.3 m), for when only one dot of a group is seen (at 512 px a group is a spot or two), with
   room for the 10 % a guessed camera height puts on the metres.  Dashes of paint (3 m on 9 m off)
   stay apart.
4. **Markers along a fitted boundary** (:func:`markers_along`).  Where the dots are big enough, the
   ridge filter finds them itself, but the boundary's support is then the dots alone, a third of its
   length or less.  A row of markers along it (the spot-response profile at its offset standing
   ``confirm_significance`` robust deviations above parallel lines, with ``min_markers`` markers
   over ``min_extent_m``) counts the road it marks as above.  5 deviations rather than the search's
   6, because one given line is tested rather than the best of a search over offsets and headings.
   Paint keeps its own evidence when that is more.

5. **Pairs** (:func:`paired_lines`).  A line of markers one lane width (``points.lane_width_range``)
   from another boundary of at least ``pair_partner`` confidence, and parallel to it within the lane
   grid's ``grid_heading``, gets the lane grid's weight: two lines found independently a lane apart
   corroborate each other as two confident boundaries corroborate a third (the lane grid itself
   needs two anchors of 0.75, which a road marked only with dots never has).  A partner's own
   confidence counts, not what a pair lent it, so support does not chain.

The joints between concrete slabs (:mod:`edge_agent.pipeline.slab_joints`) are searched in the same
place and held to the same rules: capped, marked, paired.  Where a searched line is the same line as a
fit of the sensitive pass but its points do not lie on that fit, the fit is something beside the
line (a bright band along a joint) and the searched line takes its place (:func:`same_line_kept`).

Pure array code over the bird's-eye grid; the detector runs it only on full searches that leave a
lane boundary missing, and step 4 on boundaries of sparse support.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
import numpy.typing as npt
from scipy.ndimage import maximum_filter1d

from edge_agent.pipeline.birdseye import GroundGrid
from edge_agent.pipeline.boundary_set import BoundarySetConfig, Fitted, confidence
from edge_agent.pipeline.fill_in import (
    FillInConfig,
    Response,
    Shape,
    line_profile,
    robust_significance,
    searched_lines,
    significance_cap,
)
from edge_agent.pipeline.parabola import FitConfig

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class MarkerConfig:
    enabled: bool = True
    across_m: float = 0.18  # m to the lateral neighbours: beyond a dot's ~0.10 m width
    along_m: float = 0.30  # m to the neighbours along the road
    along_min_rows: int = 3  # and at least this many grid rows: a far dot is blurred over its neighbour rows
    noise_band_rows: int = 10
    z_cap: float = 4.0  # noise levels a cell counts for at most
    heading_fan: float = 0.06  # rad either side of the road shape's heading
    heading_step: float = 0.01
    min_significance: float = 6.0  # robust deviations of the best heading's profile peak
    min_rows_seen: int = 20  # grid rows a profile must cover to count
    max_gap_m: float = 8.0  # m: markers at most this far apart mark the road between them (see the docstring)
    half_significance: float = 4.0  # confidence cap 1 − 2^(−s/4): 0.65 at 6, 0.75 at 8 ...
    max_confidence: float = 0.7  # ... and never more: alone, a line of dots stays below the 0.75 threshold
    replaces_below: float = 0.25  # a line of markers takes the place of boundaries less confident than this
    min_markers: int = 3  # separate markers (support more than 1 m apart) a line needs
    min_extent_m: float = 10.0
    confirm_significance: float = 5.0  # along a boundary already fitted: one line tested, not a search
    sparse_below: float = 0.5  # a fitted boundary covering less of its length may be a row of markers
    pair_partner: float = 0.5  # confidence of a boundary a lane away that corroborates a line of markers
    points: FillInConfig = field(default_factory=lambda: FillInConfig(point_z=2.0, min_rows=6))

    def confidence_cap(self, significance: float) -> float:
        return min(self.max_confidence, significance_cap(significance, self.half_significance))


def _shifted(a: FloatArray, rows: npt.NDArray[np.int64] | int, cols: npt.NDArray[np.int64] | int) -> FloatArray:
    """``a`` read ``rows`` rows and ``cols`` columns away (each per row, or one for all); NaN beyond the edges."""
    n_rows, n_cols = a.shape
    r = np.arange(n_rows)[:, None] + np.broadcast_to(np.asarray(rows), (n_rows,))[:, None]
    c = np.arange(n_cols)[None, :] + np.broadcast_to(np.asarray(cols), (n_rows,))[:, None]
    inside = (r >= 0) & (r < n_rows) & (c >= 0) & (c < n_cols)
    out = a[np.clip(r, 0, n_rows - 1), np.clip(c, 0, n_cols - 1)]
    return np.where(inside, out, np.nan)


def spot_response(grid: GroundGrid, grey: npt.NDArray[np.uint8], shape: Shape, config: MarkerConfig) -> Response:
    """Brighter than the neighbours across and along the road, in noise units, capped (-1: cannot look).

    "Along" follows the road ``shape``, so that a line slanted on the grid is not a row of spots.
    """
    img = np.where(grid.valid, grey.astype(np.float64), np.nan)
    across = max(1, round(config.across_m / grid.dy))
    along = np.clip(np.rint(config.along_m / np.maximum(grid.row_lengths, 1e-3)), config.along_min_rows, None)
    along = along.astype(np.int64)
    a, b, _ = shape
    x = grid.xs
    forward = []
    for sign in (1, -1):
        target = np.clip(np.arange(len(x)) + sign * along, 0, len(x) - 1)
        drift = ((a * x[target] + b) * x[target] - (a * x + b) * x) / grid.dy  # columns the road moves
        forward.append(img - _shifted(img, target - np.arange(len(x)), np.rint(drift).astype(np.int64)))
    lateral = [img - _shifted(img, 0, across), img - _shifted(img, 0, -across)]
    with np.errstate(invalid="ignore"):
        spot = np.min(np.stack([*lateral, *forward]), axis=0)
    seen = np.isfinite(spot)
    # Noise: the spread of the plain lateral difference, which texture and noise set, per band of rows.
    noise = np.full(len(img), np.nan)
    for start in range(0, len(img), config.noise_band_rows):
        band = lateral[0][start : start + config.noise_band_rows]
        values = band[np.isfinite(band)]
        if values.size >= 40:
            noise[start : start + config.noise_band_rows] = 1.4826 * np.median(np.abs(values - np.median(values)))
    noise = np.where(np.isfinite(noise), noise, np.nanmedian(noise) if np.isfinite(noise).any() else 1.0)
    z = np.clip(np.nan_to_num(spot, nan=0.0) / np.maximum(noise, 1.0)[:, None], 0.0, config.z_cap)
    z = np.where(seen, z, -1.0).astype(np.float32)
    pooled = np.asarray(maximum_filter1d(z, 3, axis=1), dtype=np.float32)
    pooled[~seen] = -1.0
    return Response(z, pooled)


def marker_lines(
    grid: GroundGrid,
    grey: npt.NDArray[np.uint8],
    shape: Shape,
    row_length: FloatArray,
    config: MarkerConfig,
    fit: FitConfig,
    min_separation: float,
) -> list[Fitted]:
    """Boundaries made of raised markers in one grid image, strongest first."""
    response = spot_response(grid, grey, shape, config)
    return [
        replace(line, cap=config.confidence_cap(s), marked=marked_length(line, config))
        for line, s in searched_lines(grid, response, shape, row_length, config, fit, min_separation)
        if _enough_markers(np.unique(line.support.x), config)
    ]


def _enough_markers(x: FloatArray, config: MarkerConfig) -> bool:
    """Whether sorted positions ``x`` hold enough separate markers (more than 1 m apart) over enough road."""
    markers = 1 + int((np.diff(x) > 1.0).sum())  # the rows of one dot are one marker
    return markers >= config.min_markers and float(x[-1] - x[0]) >= config.min_extent_m


def marked_length(line: Fitted, config: MarkerConfig) -> float:
    """Road length between neighbouring markers no more than ``max_gap_m`` apart: what the markers mark."""
    return _bridged(np.unique(line.support.x), config.max_gap_m)


def _bridged(x: FloatArray, max_gap: float) -> float:
    """The length of the stretches between neighbouring sorted positions ``x`` at most ``max_gap`` apart."""
    gaps = np.diff(x)
    return float(gaps[gaps <= max_gap].sum())


def markers_along(grid: GroundGrid, response: Response, line: Fitted, config: MarkerConfig) -> float | None:
    """The road length a row of markers along a fitted boundary marks, or None where no row of them is.

    A boundary the ridge filter found on raised markers has little paint to show (a dot is a few
    cells), so its evidence would be only the dots' own length.  Along it, a row of markers counts as a
    line of them does (:func:`marker_lines`): its spot-response profile (along its own shape) stands
    ``confirm_significance`` robust deviations above parallel lines, and ``min_markers`` markers
    (spot response of ``points.point_z`` or more on it) lie over ``min_extent_m`` or more.
    """
    a, b, c = (float(v) for v in line.params)
    us = np.arange(-float(grid.ys[0]), float(grid.ys[0]) + 1e-9, grid.dy)
    sig = robust_significance(line_profile(grid, response, (a, b, 0.0), us, config.min_rows_seen))
    i = int(np.argmin(np.abs(us - c)))
    if not float(sig[max(i - 1, 0) : i + 2].max()) >= config.confirm_significance:
        return None
    rows = np.flatnonzero((grid.xs >= line.x_min) & (grid.xs <= line.x_max))
    cols = np.rint(grid.column_of(line.lateral(grid.xs[rows]))).astype(np.int64)
    inside = (cols >= 0) & (cols < response.pooled.shape[1])
    rows, cols = rows[inside], cols[inside]
    x = grid.xs[rows[response.pooled[rows, cols] >= config.points.point_z]]  # rows increase with x
    if x.size == 0 or not _enough_markers(x, config):
        return None
    return _bridged(x, config.max_gap_m)


def paired_lines(
    fits: list[Fitted], bs: BoundarySetConfig, config: MarkerConfig, sigma: FloatArray | None = None
) -> list[Fitted]:
    """Lines of markers a lane from another boundary, with the lane grid's weight (step 5)."""
    # Lines of markers that were searched for: capped below 1 (the marker search and the sensitive pass
    # cap) and marked (by the marker search, by markers_along, or as the same line as one of the
    # search's).  A ridge fit found unprompted (cap 1) is the lane grid's to judge.
    lines = [i for i, f in enumerate(fits) if f.cap < 1.0 and f.marked is not None]
    if not lines or bs.grid_weight <= 0.0:
        return fits
    partners = [f for f in fits if confidence(f, bs, sigma) >= config.pair_partner]
    lo, hi = config.points.lane_width_range
    out = list(fits)
    for i in lines:
        line = fits[i]
        for other in partners:
            if other is line:
                continue
            apart, turn = _apart_and_turn(line, other)
            if lo <= apart <= hi and turn <= bs.grid_heading:
                out[i] = replace(line, grid=bs.grid_weight)
                break
    return out


def same_line_marked(
    fit: Fitted, line: Fitted, bs: BoundarySetConfig, half_width: float, sigma: FloatArray | None = None
) -> Fitted:
    """``fit`` marked as a line of markers where the marker search found the same ``line``.

    Two detections of one line, by the ridge filter and by the spot search across the whole window:
    the fit keeps its geometry (paint, even faint, localises better than dots) and counts the road the
    markers mark, as a line of them does (and so partners in :func:`paired_lines`).  The same line:
    within ``half_width`` (half a boundary's width) of it at the middle of the fit's support, and
    parallel within the lane grid's heading.  A fit confident on its own is left as it is.
    """
    if fit.marked is not None or line.marked is None or confidence(fit, bs, sigma) >= bs.grid_anchor:
        return fit
    apart, turn = _apart_and_turn(fit, line)
    if apart > half_width or turn > bs.grid_heading:
        return fit
    return replace(fit, marked=max(line.marked, fit.covered_length()))


def same_line_kept(
    fit: Fitted,
    line: Fitted,
    bs: BoundarySetConfig,
    half_width: float,
    tolerance: float,
    sigma: FloatArray | None = None,
) -> Fitted:
    """What stays of ``fit`` where a searched ``line`` (of markers, or a joint) conflicts with it.

    Not the same line: ``fit`` as it is.  The same line (:func:`same_line_marked`): ``fit`` marked,
    keeping its geometry, unless the sensitive pass found it (capped) and the line's own points do not
    lie on it (:func:`follows`, within ``tolerance``): then the fit is something beside the line (a
    bright band along a joint whose dots are on the joint), and ``line`` takes its place.
    """
    marked = same_line_marked(fit, line, bs, half_width, sigma)
    if marked is not fit and fit.cap < 1.0 and not follows(fit, line, tolerance):
        return line
    return marked


def follows(fit: Fitted, line: Fitted, tolerance: float) -> bool:
    """Whether ``line``'s own points lie on ``fit``: their median distance from it is within ``tolerance``."""
    return float(np.median(np.abs(fit.lateral(line.support.x) - line.support.y))) <= tolerance


def _apart_and_turn(a: Fitted, b: Fitted) -> tuple[float, float]:
    """How far apart and how far from parallel (rad) ``b`` is from ``a``, at the middle of ``a``'s support."""
    x = 0.5 * (a.x_min + a.x_max)
    at = np.array(x)
    return abs(float(a.lateral(at) - b.lateral(at))), abs(a.heading(x) - b.heading(x))
