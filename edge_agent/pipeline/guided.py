"""Fitting around predicted boundaries: the cheap per-frame path of video perception.

Between full searches, the tracker already knows where each boundary is.  Every candidate point goes
to the nearest predicted boundary if it lies within ``corridor`` of it; each boundary is then refitted
by least squares on its points (with the fitter's curvature prior), the points farther than half the
approximate boundary width are dropped, and it is refitted once more: the inlier-refit stage of MSAC,
with the prediction as its hypothesis.  All boundaries are solved at once with batched normal
equations, and their extent, strength, scatter and confidence are computed for all of them at once
too (the same definitions as :mod:`edge_agent.pipeline.boundary_set`), so the cost is a handful of
array operations whatever the number of boundaries, the lane-grid support of the confidence
included.  The line type is left ``unknown``: the tracker takes it from the full searches.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from edge_agent.pipeline.boundary_set import BoundarySetConfig, on_lane_grid
from edge_agent.pipeline.parabola import FitConfig, PointSet
from edge_agent.pipeline.types import ParabolicBoundary

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
_HANKEL = np.array([[4, 3, 2], [3, 2, 1], [2, 1, 0]])


def _moments(x: FloatArray, y: FloatArray) -> FloatArray:
    """Per point: 1, x, x², x³, x⁴, y, y x, y x² (the normal equations' terms)."""
    x2 = x * x
    return np.column_stack([np.ones_like(x), x, x2, x2 * x, x2 * x2, y, y * x, y * x2])


def _solve(member: FloatArray, moments: FloatArray, regulariser: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(A, B, C) of every boundary (rows of the 0/1 ``member`` matrix, (K, M)) at once, and the inverse
    normal matrices (the parameters' covariance in units of the points' variance)."""
    sums = member @ moments  # (K, 8)
    # Unknowns ordered (A, B, C): the (i, j) entry is Σ x^(4 - i - j).
    inverse = np.linalg.inv(sums[:, _HANKEL] + regulariser)
    params = (inverse @ sums[:, 7:4:-1, None])[..., 0]  # rhs Σ y x², Σ y x, Σ y
    return np.asarray(params), np.asarray(inverse)


def _residuals(member: FloatArray, params: FloatArray, moments: FloatArray) -> FloatArray:
    """Each point's residual from its own boundary's parabola (zero weight where it belongs to none)."""
    p = member.T @ params  # (M, 3): the parameters of each point's boundary
    return np.asarray(moments[:, 5] - (p[:, 0] * moments[:, 2] + p[:, 1] * moments[:, 1] + p[:, 2]))


@dataclass(frozen=True)
class Refits:
    """The refitted boundaries as arrays: which predicted boundaries survived and their measurements.

    ``rows`` index the rows of ``predicted``; ``measurements`` has one row each, the columns of
    :data:`MEASUREMENT_COLUMNS` (the tracker's detection layout, line type NaN: not classified).
    """

    rows: IntArray
    measurements: FloatArray
    idx: IntArray  # the points taken (indices into the point set) ...
    member: FloatArray  # ... and which boundary each belongs to, (K, len(idx)) 0/1
    spread: FloatArray  # (len(rows), 3, 3) covariance of (C, B, A) per unit point variance: inv(normal)

    def boundaries(self) -> list[ParabolicBoundary]:
        return [
            ParabolicBoundary(a, b, c, x0, x1, strength, "unknown", conf, int(n))
            for c, b, a, x0, x1, strength, conf, n, _ in self.measurements.tolist()
        ]

    def supports(self, pts: PointSet) -> list[PointSet]:
        out = []
        for k in self.rows.tolist():
            sel = self.idx[self.member[k] > 0]
            out.append(PointSet(pts.x[sel], pts.y[sel], pts.length[sel], pts.row[sel]))
        return out


MEASUREMENT_COLUMNS = ("c", "b", "a", "x_min", "x_max", "strength", "confidence", "n_inliers", "dashed")


def guided_fit(
    pts: PointSet,
    predicted: FloatArray,
    config: FitConfig,
    corridor: float,
    curvature_weight: float,
    quality: BoundarySetConfig | None = None,
    sigma: FloatArray | None = None,
) -> list[ParabolicBoundary]:
    """Refit each predicted boundary ``[A, B, C]`` (rows of ``predicted``) to its nearby points.

    ``sigma`` is the localisation noise per grid row (the detector's ``row_sigma``) for the scatter term
    of the confidence.  Everything is done with one (boundaries × points) membership matrix: a few
    matrix products, whatever the numbers of points and boundaries.
    """
    return refit(pts, predicted, config, corridor, curvature_weight, quality, sigma).boundaries()


def guided_fit_supported(
    pts: PointSet,
    predicted: FloatArray,
    config: FitConfig,
    corridor: float,
    curvature_weight: float,
    quality: BoundarySetConfig | None = None,
    sigma: FloatArray | None = None,
) -> list[tuple[ParabolicBoundary, PointSet, FloatArray]]:
    """:func:`guided_fit` with each boundary's supporting points and its ``[A, B, C]``."""
    fitted = refit(pts, predicted, config, corridor, curvature_weight, quality, sigma)
    params = fitted.measurements[:, 2::-1]
    return list(zip(fitted.boundaries(), fitted.supports(pts), params, strict=True))


def refit(
    pts: PointSet,
    predicted: FloatArray,
    config: FitConfig,
    corridor: float,
    curvature_weight: float,
    quality: BoundarySetConfig | None = None,
    sigma: FloatArray | None = None,
) -> Refits:
    """:func:`guided_fit` as arrays (what video perception hands the tracker directly)."""
    quality = quality or BoundarySetConfig()
    k = len(predicted)
    none = np.zeros(0, dtype=np.int64)
    if k == 0 or len(pts) == 0:
        return Refits(none, np.zeros((0, len(MEASUREMENT_COLUMNS))), none, np.zeros((k, 0)), np.zeros((0, 3, 3)))
    x, y = pts.x, pts.y
    dist = np.abs(y - ((predicted[:, 0:1] * x + predicted[:, 1:2]) * x + predicted[:, 2:3]))
    nearest = dist.min(axis=0)
    idx = np.flatnonzero(nearest < corridor)
    member = (dist[:, idx] == nearest[idx]).astype(np.float64)  # (K, M): each point's nearest boundary
    moments = _moments(x[idx], y[idx])
    regulariser = np.diag([curvature_weight, 1e-9, 1e-9])
    params, _ = _solve(member, moments, regulariser)
    member *= np.abs(_residuals(member, params, moments)) < config.approx_boundary_width / 2.0
    params, inverse = _solve(member, moments, regulariser)
    resid = _residuals(member, params, moments)
    resid /= quality.point_sigma if sigma is None else sigma[pts.row[idx]]
    return _measure(pts, idx, member, params, inverse, resid, config, quality)


def _measure(
    pts: PointSet,
    idx: IntArray,
    member: FloatArray,
    params: FloatArray,
    inverse: FloatArray,
    resid: FloatArray,
    config: FitConfig,
    quality: BoundarySetConfig,
) -> Refits:
    """Extent, strength, scatter and confidence of every boundary from its points (``idx``, ``member``)."""
    counts = member.sum(axis=1)
    x = pts.x[idx]
    far = float(x.max()) + 1.0 if len(x) else 1.0
    x_max = (member * x).max(axis=1, initial=0.0)  # forward distances are positive
    x_min = far - (member * (far - x)).max(axis=1, initial=0.0)
    # ``resid`` is in point sigmas, as the scatter term of the confidence takes it.
    rms = np.sqrt((member @ (resid * resid)) / np.maximum(counts, 1))
    # Strength: road length of the grid rows with support (each row once) over the extent.
    lo = int(pts.row.min())
    occupied = np.zeros((len(params), int(pts.row.max()) - lo + 1))
    ks, js = np.nonzero(member)
    occupied[ks, pts.row[idx[js]] - lo] = pts.length[idx[js]]
    extent = x_max - x_min
    strength = np.clip(occupied.sum(axis=1) / np.maximum(extent + float(pts.length.mean()), 1e-9), 0.0, 1.0)
    evidence = 1.0 - np.exp(-strength * extent / quality.evidence_length)
    ok = (
        (counts >= config.min_inliers)
        & (np.abs(params[:, 0]) <= config.max_curvature)
        & (np.abs(params[:, 1]) <= config.max_slope)
        & (extent >= config.min_extent)
    )
    conf = np.clip(evidence * np.exp(-((rms / quality.scatter_scale) ** 2)), 0.0, 1.0)
    if quality.grid_weight > 0.0:  # the lane grid of the confident refits, as a full search judges it
        on = on_lane_grid(params, 0.5 * (x_min + x_max), ok & (conf >= quality.grid_anchor), quality)
        conf = np.where(on & ok, 1.0 - (1.0 - conf) * (1.0 - quality.grid_weight), conf)
    table = np.column_stack(
        [params[:, 2], params[:, 1], params[:, 0], x_min, x_max, strength, conf, counts, np.full(len(params), np.nan)]
    )
    rows = np.flatnonzero(ok)
    return Refits(rows, table[rows], idx, member, inverse[rows][:, ::-1, ::-1])
