"""From raw MSAC boundaries to a plausible set: lane-width prior, shared-shape refit, confidence.

- **Lane-width prior.** Boundaries are accepted strongest first; one that runs closer than
  ``min_separation`` to an accepted one anywhere on their common stretch, or crosses it, is dropped
  (a second edge of the same paint, a crack, a vehicle outline).
- **Shared curvature.** Lane boundaries of one road bend together, so they are refitted together as
  ``y = A x² + B_i x + C_i`` (one A, a heading and an offset each: with a slightly wrong camera pitch,
  parallel lines fan out on the ground, so headings are not shared).  A boundary whose own fit is
  clearly better (an exit ramp, a merge) keeps its own shape.  The shared fit steadies short and dashed
  boundaries, whose own curvature is poorly determined.
- **Heading agreement.** Lane boundaries are parallel and the car drives along them, so one whose
  heading is far from the others' (a seam or crack across the lanes) loses confidence.
- **Lane grid.** Where two or more confident boundaries fix the lane width, a boundary that sits a
  whole lane or two from the nearest of them, parallel to it, is where a boundary is expected: that
  is evidence beside its own paint (a worn or far line that is short of paint but in its place).
  It counts as an independent detection of confidence ``grid_weight``: ``1 − (1 − c)(1 − 0.5)``, so
  0.5 becomes 0.75 and below 0.5 it cannot reach the default threshold.  A vehicle or shadow edge
  lies anywhere across a lane, rarely on its grid; a single confident boundary does not fix a width
  (the cameras of datasets are guessed, so metres are only roughly metres), and gives no support.
  Only boundaries below ``grid_anchor`` are judged: the anchors are confident already.
- **Confidence** (0..1) grows with the length of road that has paint on the boundary, with a scale
  ``evidence_length`` (a 3 m dash alone gives 0.45 at the default 5 m; 7 m of paint gives 0.75, the
  default detection threshold), and falls with the inlier scatter measured in each point's
  localisation noise (a 5 cm floor combined with one pixel's width at its row, :func:`row_sigma`), so
  that a far boundary on a small image is not penalised for the scatter its pixels force on it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np
import numpy.typing as npt

from edge_agent.pipeline.parabola import PointSet, boundary_from_support, coverage
from edge_agent.pipeline.types import ParabolicBoundary

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class BoundarySetConfig:
    min_separation: float = 2.0  # m: closer than this, two boundaries are one
    evidence_length: float = 5.0  # m of painted road for confidence 1 − 1/e
    point_sigma: float = 0.05  # m: localisation noise of a marking point where pixels are small
    scatter_scale: float = 3.0  # inlier RMS (in point sigmas) at which the confidence drops by a factor e
    shared_tolerance: float = 0.04  # m of extra RMS a boundary accepts from the shared shape
    heading_free: float = 0.08  # heading difference from the road's (rad, 4.6°) that costs no confidence
    heading_sigma: float = 0.03  # beyond it, the confidence falls as a Gaussian of this width
    grid_anchor: float = 0.75  # confidence of the boundaries that fix the lane grid
    grid_tolerance: float = 0.12  # off the grid by at most this fraction of the lane width
    grid_heading: float = 0.05  # rad: parallel to the nearest anchor within this
    grid_weight: float = 0.5  # the confidence that being on the grid lends (0: off)


@dataclass(frozen=True)
class Fitted:
    """A boundary with the points that support it (kept until the confidence is known)."""

    params: FloatArray  # [A, B, C]
    support: PointSet
    cap: float = 1.0  # the most confidence the way it was found allows (see fill_in)
    agreement: float = 1.0  # factor for how well its heading agrees with the others' (heading_agreement)
    grid: float = 0.0  # confidence lent by the lane grid of the other boundaries (lane_grid_support)
    marked: float | None = None  # m of road marked, where the support is not paint (raised markers)

    @cached_property
    def x_min(self) -> float:
        return float(self.support.x.min())

    @cached_property
    def x_max(self) -> float:
        return float(self.support.x.max())

    def lateral(self, x: FloatArray) -> FloatArray:
        return np.asarray((self.params[0] * x + self.params[1]) * x + self.params[2])

    def heading(self, x: float) -> float:
        """dy/dx at ``x`` (rad, for the small angles of a lane)."""
        return float(2.0 * self.params[0] * x + self.params[1])

    def rms(self, params: FloatArray | None = None) -> float:
        p = self.params if params is None else params
        r = self.support.y - ((p[0] * self.support.x + p[1]) * self.support.x + p[2])
        return float(np.sqrt(np.mean(r * r)))

    @cached_property
    def strength(self) -> float:
        return coverage(self.support, self.x_min, self.x_max)

    def covered_length(self) -> float:
        if self.marked is not None:
            return self.marked
        return self.strength * (self.x_max - self.x_min)


_EIGHTHS = np.linspace(0.0, 1.0, 8)


def conflicts(a: Fitted, b: Fitted, min_separation: float) -> bool:
    """The lane-width prior: closer than ``min_separation`` anywhere on the common stretch, or crossing."""
    lo, hi = max(a.x_min, b.x_min), min(a.x_max, b.x_max)
    if hi <= lo:  # no common stretch: compare where they come closest to overlapping
        lo = hi = 0.5 * (lo + hi)
    xs = lo + (hi - lo) * _EIGHTHS
    gap = a.lateral(xs) - b.lateral(xs)
    return bool(np.min(np.abs(gap)) < min_separation or (gap.max() > 0 > gap.min()))


def select_plausible(fits: list[Fitted], config: BoundarySetConfig) -> list[Fitted]:
    """Strongest first, drop boundaries that a lane-width prior rules out."""
    accepted: list[Fitted] = []
    for fit in sorted(fits, key=lambda f: -f.covered_length()):
        if not any(conflicts(fit, other, config.min_separation) for other in accepted):
            accepted.append(fit)
    return sorted(accepted, key=lambda f: -float(f.params[2]))


def _shared_fit(fits: list[Fitted], curvature_weight: float) -> FloatArray:
    """Least squares for y = A x² + B_i x + C_i (the fitter's prior on A): [A, B_1, C_1, ..., B_n, C_n]."""
    xs = np.concatenate([f.support.x for f in fits])
    ys = np.concatenate([f.support.y for f in fits])
    design = np.zeros((len(xs), 1 + 2 * len(fits)))
    design[:, 0] = xs * xs
    start = 0
    for i, f in enumerate(fits):
        n = len(f.support)
        design[start : start + n, 1 + 2 * i] = f.support.x
        design[start : start + n, 2 + 2 * i] = 1.0
        start += n
    normal = design.T @ design
    normal[0, 0] += curvature_weight
    return np.asarray(np.linalg.solve(normal, design.T @ ys))


def refit_shared_shape(fits: list[Fitted], config: BoundarySetConfig, curvature_weight: float = 0.0) -> list[Fitted]:
    """Give the mutually parallel boundaries one shape; the others keep their own."""
    members = list(range(len(fits)))
    while len(members) >= 2:
        sol = _shared_fit([fits[i] for i in members], curvature_weight)
        excess = []
        shared = [np.array([sol[0], sol[1 + 2 * k], sol[2 + 2 * k]]) for k in range(len(members))]
        for k, i in enumerate(members):
            excess.append(fits[i].rms(shared[k]) - fits[i].rms() - config.shared_tolerance)
        worst = int(np.argmax(excess))
        if excess[worst] <= 0:
            out = list(fits)
            for k, i in enumerate(members):
                out[i] = replace(fits[i], params=shared[k])
            return out
        members.pop(worst)
    return fits


def weighted_median(values: npt.ArrayLike, weights: npt.ArrayLike) -> float:
    """The value below which half the weight lies (of a non-empty sample)."""
    v, w = np.asarray(values, dtype=np.float64), np.asarray(weights, dtype=np.float64)
    order = np.argsort(v)
    cum = np.cumsum(w[order])
    return float(v[order][np.searchsorted(cum, 0.5 * cum[-1])])


def heading_agreement(
    fits: list[Fitted], config: BoundarySetConfig, reference: list[Fitted] | None = None
) -> list[Fitted]:
    """Each boundary with a factor for how far its heading is from the road's direction.

    Lane boundaries are parallel and the car drives along them within a few degrees, so a boundary
    running across the others (a crack, a seam, a vehicle edge lined up by chance) is implausible.
    The road's heading is the painted-length-weighted median heading B of the *other* boundaries
    (``reference``: the boundaries to compare with, default ``fits``), or 0 (the camera's forward axis)
    when there are none.  Within ``heading_free`` of it nothing changes, which also leaves room for
    lane changes and for the fan of a slightly wrong pitch (parallel lines whose headings grow with
    their offset); beyond, the factor falls off as a Gaussian of width ``heading_sigma``.
    """
    reference = fits if reference is None else reference
    out = []
    for fit in fits:
        others = [f for f in reference if f is not fit]
        road = 0.0
        if others:
            road = weighted_median([float(f.params[1]) for f in others], [f.covered_length() for f in others])
        excess = max(0.0, abs(float(fit.params[1]) - road) - config.heading_free)
        out.append(replace(fit, agreement=math.exp(-0.5 * (excess / config.heading_sigma) ** 2)))
    return out


def lane_grid_support(
    fits: list[Fitted],
    config: BoundarySetConfig,
    sigma: FloatArray | None = None,
    reference: list[Fitted] | None = None,
) -> list[Fitted]:
    """Each boundary that is not confident on its own with the support of the lane grid that the
    confident boundaries fix.

    The anchors are the boundaries of ``reference`` (default ``fits``) whose own confidence reaches
    ``grid_anchor``; they are confident already and get no support, and support does not chain.
    Boundaries of the sensitive pass (:mod:`edge_agent.pipeline.fill_in`) get none either.  See the
    module docstring."""
    reference = fits if reference is None else reference
    if config.grid_weight <= 0.0:
        return fits
    anchors = [f for f in reference if confidence(f, config, sigma) >= config.grid_anchor]
    # A boundary of the sensitive pass (capped) was looked for where the grid predicts one: the grid is
    # already why it was found, and must not be counted twice.
    judged = [i for i, f in enumerate(fits) if f.cap >= 1.0 and confidence(f, config, sigma) < config.grid_anchor]
    if len(anchors) < 2 or not judged:
        return fits
    every = [*anchors, *(fits[i] for i in judged)]
    params = np.array([f.params for f in every])
    x_mid = np.array([0.5 * (f.x_min + f.x_max) for f in every])
    on = on_lane_grid(params, x_mid, np.arange(len(every)) < len(anchors), config)[len(anchors) :]
    out = list(fits)
    for i in np.asarray(judged)[on].tolist():
        out[i] = replace(fits[i], grid=config.grid_weight)
    return out


def on_lane_grid(
    params: FloatArray, x_mid: FloatArray, anchor: npt.NDArray[np.bool_], config: BoundarySetConfig
) -> npt.NDArray[np.bool_]:
    """Which of the boundaries that are not anchors (rows ``[A, B, C]`` of ``params``) sit on the lane
    grid of the anchors.

    Judged at each boundary's ``x_mid`` (the middle of its paint): the anchors' spacing there fixes the
    lane width (anchors two lanes apart count it twice); the boundary must be one or two widths from
    the nearest anchor, within ``grid_tolerance`` of a width, and parallel to it within
    ``grid_heading``.  Anchors are confident already and are not judged, so the usual video frame, all
    of whose boundaries are confident, costs nothing here.
    """
    out = np.zeros(len(params), dtype=bool)
    if int(anchor.sum()) < 2:
        return out
    fixed = params[anchor]
    for i in np.flatnonzero(~anchor).tolist():
        x = float(x_mid[i])
        lateral = (fixed[:, 0] * x + fixed[:, 1]) * x + fixed[:, 2]
        spacing = np.diff(np.sort(lateral))
        spacing = spacing[spacing >= config.min_separation]
        if not len(spacing):
            continue
        width = float(np.median(spacing / np.maximum(1.0, np.round(spacing / spacing.min()))))
        offsets = float((params[i, 0] * x + params[i, 1]) * x + params[i, 2]) - lateral
        nearest = int(np.argmin(np.abs(offsets)))
        distance = abs(float(offsets[nearest]))
        lanes = max(1, round(distance / width))
        heading = 2.0 * x * params[i, 0] + params[i, 1]
        anchor_heading = 2.0 * x * fixed[nearest, 0] + fixed[nearest, 1]
        out[i] = (
            lanes <= 2
            and abs(distance - lanes * width) <= config.grid_tolerance * width
            and abs(float(heading - anchor_heading)) <= config.grid_heading
        )
    return out


def row_sigma(lateral_resolution: FloatArray, config: BoundarySetConfig) -> FloatArray:
    """Localisation noise of a point per grid row: the fine-resolution floor and one pixel's width, combined."""
    return np.asarray(np.hypot(config.point_sigma, lateral_resolution))


def normalised_rms(fit: Fitted, sigma: FloatArray | None, config: BoundarySetConfig) -> float:
    p = fit.params
    r = fit.support.y - ((p[0] * fit.support.x + p[1]) * fit.support.x + p[2])
    s = config.point_sigma if sigma is None else sigma[fit.support.row]
    return float(np.sqrt(np.mean((r / s) ** 2)))


def confidence(fit: Fitted, config: BoundarySetConfig, sigma: FloatArray | None = None) -> float:
    evidence = 1.0 - math.exp(-fit.covered_length() / config.evidence_length)
    scatter = math.exp(-((normalised_rms(fit, sigma, config) / config.scatter_scale) ** 2))
    own = min(evidence * scatter, fit.cap) * fit.agreement
    return float(np.clip(1.0 - (1.0 - own) * (1.0 - fit.grid), 0.0, 1.0))


def to_boundaries(
    fits: list[Fitted], config: BoundarySetConfig, classify: bool = True, sigma: FloatArray | None = None
) -> list[ParabolicBoundary]:
    """Boundaries with confidences; ``classify=False`` skips the solid/dashed test (line type unknown)."""
    return [
        boundary_from_support(fit.params, fit.support, fit.strength, classify, confidence(fit, config, sigma))
        for fit in fits
    ]
