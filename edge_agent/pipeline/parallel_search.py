"""Where are the boundaries? A search for the shared shape of the lane boundaries.

Lane boundaries of one carriageway are parallel, so after removing the right shape from the candidate
points, what is left piles up at one offset per boundary, while clutter (vehicles, cracks, shadows,
texture) spreads out.  On the ground seen through a camera whose pitch is slightly wrong, parallel
lines fan out (or in) from the camera: a pitch error δ scales the apparent offset of a line by about
``1 − x·δ/h``.  The model is therefore ``y = A x² + B x + c_i·(1 + K x)``: a shared curvature A and
heading B, a fan rate K, and one offset ``c_i`` per boundary.  The search picks (A, B, K) that make the
histogram of ``u = (y − A x² − B x) / (1 + K x)`` most concentrated (the sum of squared bin weights),
coarse to fine; the histogram's peaks are then the boundary offsets.  Points are weighed by the length
of road their grid row stands for, so a far row (one image row, a metre or two of road) counts as much
as the paint it shows.

This is a Hough transform over the lane model, cheap because only three shape parameters are searched:
one at a time (about a hundred histograms of at most ``max_points`` points), or, without a prior,
heading and curvature together as well (:func:`search_shape_jointly`, some 1300 histograms).  The
boundaries are then fitted one by one, by MSAC, in a corridor around each peak
(:mod:`edge_agent.pipeline.parabola`): a boundary that is not quite parallel (an exit ramp) still gets
its own shape.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class SearchConfig:
    max_slope: float = 0.15  # |B| searched
    max_curvature: float = 0.002  # |A| searched, 1/m
    max_fan: float = 0.02  # |K| searched, 1/m: a pitch error of about ±1.7° at 1.5 m height
    slope_steps: int = 31
    curvature_steps: int = 21
    fan_steps: int = 11
    bin_m: float = 0.1
    min_peak_support: float = 1.5  # m of painted road for a peak to be a boundary candidate
    min_peak_separation: float = 1.0  # m between peaks
    corridor: float = 0.6  # m each side of a peak whose points go to that boundary's fit
    prior_steps: int = 9  # steps per parameter around a prior shape (video: the previous frame's)
    max_points: int = 1500  # the shape search looks at most at this many points (evenly thinned)
    joint_hypothesis: bool = True  # without a prior, also try the shape of search_shape_jointly


@dataclass(frozen=True)
class LaneShape:
    a: float
    b: float
    k: float
    offsets: FloatArray  # peak offsets C (m, decreasing: left to right)
    support: FloatArray  # m of road behind each peak


# Under a fan K the lines' spacing at x is scaled by 1 + K x; where that falls below this, the lines
# would have met before x (K = -0.02 meets them at 50 m, the far end of the default window), so a point
# there says nothing about the shape, and dividing by it would send u off to infinity.
MIN_FAN_SCALE = 0.1


def _residual(x: FloatArray, y: FloatArray, shapes: FloatArray) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """``u`` of every point (columns) under every (A, B, K) row of ``shapes``, and where it is defined
    (``1 + K x`` at least ``MIN_FAN_SCALE``; elsewhere ``u`` is finite but means nothing)."""
    num = y[None, :] - shapes[:, 0:1] * (x * x)[None, :] - shapes[:, 1:2] * x[None, :]
    scale = 1.0 + shapes[:, 2:3] * x[None, :]
    return np.asarray(num / np.maximum(scale, MIN_FAN_SCALE)), scale >= MIN_FAN_SCALE


def _concentration(x: FloatArray, y: FloatArray, w: FloatArray, shapes: FloatArray, bin_m: float) -> FloatArray:
    """Sum of squared histogram weights of ``u`` for each (A, B, K) row of ``shapes``."""
    d, valid = _residual(x, y, shapes)
    every = bool(valid.all())  # the usual case, kept cheap
    if not (every or valid.any()):
        return np.zeros(len(shapes))
    lo = float(d.min()) if every else float(d[valid].min())
    weights = np.broadcast_to(w, d.shape) if every else np.where(valid, w[None, :], 0.0)
    if not every:
        d = np.where(valid, d, lo)  # in the first bin, with no weight
    idx = np.floor((d - lo) / bin_m).astype(np.int64)
    n_bins = int(idx.max()) + 2
    flat = idx + (np.arange(len(shapes)) * n_bins)[:, None]
    hist = np.bincount(flat.ravel(), weights=weights.ravel(), minlength=len(shapes) * n_bins)
    hist = hist.reshape(len(shapes), n_bins)
    # Two-bin sums make the score insensitive to where a peak falls between bin edges.
    pairs = hist[:, :-1] + hist[:, 1:]
    return np.asarray((pairs * pairs).sum(axis=1))


def _best(x: FloatArray, y: FloatArray, w: FloatArray, shapes: FloatArray, bin_m: float) -> FloatArray:
    return np.asarray(shapes[int(np.argmax(_concentration(x, y, w, shapes, bin_m)))])


def _vary(best: FloatArray, column: int, values: FloatArray) -> FloatArray:
    shapes = np.repeat(best[None, :], len(values), axis=0)
    shapes[:, column] = values
    return shapes


def _thinned(
    x: FloatArray, y: FloatArray, w: FloatArray, config: SearchConfig
) -> tuple[FloatArray, FloatArray, FloatArray]:
    if len(x) <= config.max_points:
        return x, y, w
    keep = np.linspace(0, len(x) - 1, config.max_points).astype(np.int64)
    return x[keep], y[keep], w[keep]


def _refined(
    x: FloatArray, y: FloatArray, w: FloatArray, best: FloatArray, ranges: FloatArray, steps: list[int], bin_m: float
) -> tuple[float, float, float]:
    """A fine joint pass: one grid step each way in all three parameters, at half the bin."""
    deltas = [2 * ranges[i] / (steps[i] - 1) for i in range(3)]
    axes = [best[i] + np.linspace(-deltas[i], deltas[i], 3) for i in range(3)]
    fine = np.stack(np.meshgrid(*axes), -1).reshape(-1, 3)
    found = _best(x, y, w, fine, bin_m / 2)
    return float(found[0]), float(found[1]), float(found[2])


def _full_ranges(config: SearchConfig) -> tuple[FloatArray, list[int]]:
    ranges = np.array([config.max_curvature, config.max_slope, config.max_fan])
    return ranges, [config.curvature_steps, config.slope_steps, config.fan_steps]


def search_shape(
    x: FloatArray,
    y: FloatArray,
    w: FloatArray,
    config: SearchConfig,
    prior: tuple[float, float, float] | None = None,
) -> tuple[float, float, float]:
    """The (A, B, K) under which the points line up best, one parameter at a time (heading, fan,
    curvature, heading again); ``prior`` narrows the search around it."""
    x, y, w = _thinned(x, y, w, config)
    ranges, steps = _full_ranges(config)
    centre = np.zeros(3)
    if prior is not None:
        ranges = ranges / 6.0
        centre = np.asarray(prior, dtype=np.float64)
        steps = [config.prior_steps] * 3
    grids = [centre[i] + np.linspace(-ranges[i], ranges[i], steps[i]) for i in range(3)]
    best = centre.copy()
    for column in (1, 2, 0, 1):
        best = _best(x, y, w, _vary(best, column, grids[column]), config.bin_m)
    return _refined(x, y, w, best, ranges, steps, config.bin_m)


def search_shape_jointly(
    x: FloatArray, y: FloatArray, w: FloatArray, config: SearchConfig
) -> tuple[float, float, float]:
    """The (A, B, K) found with heading and curvature searched together (the whole grid at the current
    fan, then the fan; twice).

    On a curve seen over a short stretch, heading and curvature trade off, and the search one parameter
    at a time can settle on a heading that suits the first curvature it tried (TuSimple frame 1 moved
    from -0.02 to -0.07 when the camera's yaw changed by 0.13°).  Searching both at once avoids that
    but finds other optima, not always better ones, so the detector tries both (see
    :meth:`ClassicalDetector.fit_supported`).  It costs about 20 times the other search (some 9 ms on
    the 450 points of a typical real frame).
    """
    x, y, w = _thinned(x, y, w, config)
    ranges, steps = _full_ranges(config)
    grids = [np.linspace(-ranges[i], ranges[i], steps[i]) for i in range(3)]
    aa, bb = (g.ravel() for g in np.meshgrid(grids[0], grids[1], indexing="ij"))
    best = np.zeros(3)
    for _ in range(2):
        best = _best(x, y, w, np.stack([aa, bb, np.full(aa.size, best[2])], -1), config.bin_m)
        best = _best(x, y, w, _vary(best, 2, grids[2]), config.bin_m)
    return _refined(x, y, w, best, ranges, steps, config.bin_m)


def find_offsets(
    x: FloatArray, y: FloatArray, w: FloatArray, shape: tuple[float, float, float], config: SearchConfig
) -> LaneShape:
    """Peaks of the offset histogram under shape (A, B, K): the boundary candidates, left to right."""
    a, b, k = shape
    u, defined = _residual(x, y, np.array([[a, b, k]]))
    d, w = u[0][defined[0]], w[defined[0]]
    if d.size == 0:
        return LaneShape(a, b, k, np.zeros(0), np.zeros(0))
    lo = float(d.min()) - 3 * config.bin_m
    n_bins = int((float(d.max()) - lo) / config.bin_m) + 4
    hist = np.bincount(np.floor((d - lo) / config.bin_m).astype(np.int64), weights=w, minlength=n_bins)
    kernel = np.array([1.0, 2.0, 3.0, 2.0, 1.0]) / 3.0  # sums to 3: about the weight within ±1.5 bins
    smooth = np.convolve(hist, kernel, mode="same")
    order = np.argsort(-smooth)
    peaks: list[int] = []
    sep = config.min_peak_separation / config.bin_m
    for i in order:
        if smooth[i] < config.min_peak_support:
            break
        if all(abs(int(i) - p) >= sep for p in peaks):
            peaks.append(int(i))
    centres = lo + (np.asarray(peaks, dtype=np.float64) + 0.5) * config.bin_m
    support = smooth[peaks] if peaks else np.zeros(0)
    order_lr = np.argsort(-centres)
    return LaneShape(a, b, k, centres[order_lr], np.asarray(support, dtype=np.float64)[order_lr])


def predicted_lateral(shape: LaneShape, x: FloatArray, offset: float) -> FloatArray:
    return np.asarray(shape.a * x * x + shape.b * x + offset * (1.0 + shape.k * x))
