"""Lane-marking candidate points on the road, from the ridge response of one frame.

A candidate is a lateral local maximum of the ridge response that clears two thresholds: an absolute
contrast (grey levels) and a contrast relative to the local background.  The relative test keeps the
paint inside a shadow (low absolute contrast, normal relative contrast); the absolute test rejects
noise on dark asphalt.  Each row keeps at most a few of its strongest maxima, so a textured or cluttered
patch cannot flood the fitter.  Points carry the row they came from, which the fitter uses to measure
how much of a boundary's length has paint (its ``strength``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from edge_agent.pipeline.birdseye import GroundGrid
from edge_agent.pipeline.ridge import best_ridge_and_side

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class CandidateConfig:
    marking_widths_m: tuple[float, ...] = (0.15, 0.3)  # the filter runs at each; the best response counts
    along_rows: int = 1
    min_contrast: float = 8.0  # grey levels (0..255) above the brighter side
    min_relative_contrast: float = 0.08  # fraction of the brighter side's level
    noise_factor: float = 3.0  # and this many robust standard deviations of the response
    noise_band_rows: int = 10  # rows that share one noise estimate
    max_per_row: int = 8


@dataclass(frozen=True)
class Candidates:
    """Candidate marking points in the vehicle frame (metres) with their grid row and contrast."""

    x: FloatArray
    y: FloatArray
    row: IntArray
    weight: FloatArray

    def __len__(self) -> int:
        return len(self.x)

    @classmethod
    def empty(cls) -> Candidates:
        z = np.zeros(0)
        return cls(z, z.copy(), np.zeros(0, dtype=np.int64), z.copy())

    @classmethod
    def concatenate(cls, parts: list[Candidates]) -> Candidates:
        if not parts:
            return cls.empty()
        return cls(
            np.concatenate([p.x for p in parts]),
            np.concatenate([p.y for p in parts]),
            np.concatenate([p.row for p in parts]),
            np.concatenate([p.weight for p in parts]),
        )

    def subset(self, mask: npt.NDArray[np.bool_] | IntArray) -> Candidates:
        return Candidates(self.x[mask], self.y[mask], self.row[mask], self.weight[mask])

    @property
    def xy(self) -> FloatArray:
        return np.column_stack([self.x, self.y])


def marking_width_cells(grid: GroundGrid, marking_width_m: float) -> int:
    return max(1, round(marking_width_m / grid.dy))


@dataclass(frozen=True)
class RidgeMap:
    """The ridge response of one grid image (the best over the marking widths), its local background
    (the brighter side window) and where the filter could look."""

    r: npt.NDArray[np.float32]
    side: npt.NDArray[np.float32]
    valid: npt.NDArray[np.bool_]


def ridge_map(grid: GroundGrid, grey: npt.NDArray[np.uint8], config: CandidateConfig) -> RidgeMap:
    widths = sorted({marking_width_cells(grid, w) for w in config.marking_widths_m})
    r, side = best_ridge_and_side(grey, widths, config.along_rows)
    return RidgeMap(r, side, grid.valid_with_sides(widths[-1]))


def find_candidates(
    grid: GroundGrid,
    grey: npt.NDArray[np.uint8],
    config: CandidateConfig,
    thresholds: FloatArray | None = None,
) -> tuple[Candidates, FloatArray]:
    """Candidate points of one grid image (see :meth:`GroundGrid.sample`) and the per-row thresholds used.

    Pass ``thresholds`` back in to skip the noise estimate: in a video it changes slowly, so it need
    not be measured on every frame.
    """
    cands, thresholds, _ = candidates_of_map(grid, ridge_map(grid, grey, config), config, thresholds)
    return cands, thresholds


def candidates_of_map(
    grid: GroundGrid, ridge: RidgeMap, config: CandidateConfig, thresholds: FloatArray | None = None
) -> tuple[Candidates, FloatArray, RidgeMap]:
    r, valid = ridge.r, ridge.valid
    if thresholds is None or thresholds.shape != (len(r), 1):
        thresholds = row_thresholds(r, valid, config) if valid.any() else np.full((len(r), 1), np.inf)
    return _extract(grid, r, ridge.side, valid, thresholds, config), thresholds, ridge


def _extract(
    grid: GroundGrid,
    r: npt.NDArray[np.float32],
    side: npt.NDArray[np.float32],
    valid: npt.NDArray[np.bool_],
    threshold: FloatArray,
    config: CandidateConfig,
) -> Candidates:
    # The absolute threshold first: few cells clear it, and only those need the other tests.
    rows, cols = np.nonzero((r > threshold.astype(np.float32)) & valid)
    inner = (cols > 0) & (cols < r.shape[1] - 1)
    rows, cols = rows[inner], cols[inner]
    centre = r[rows, cols]
    keep = (centre >= r[rows, cols - 1]) & (centre > r[rows, cols + 1])
    keep &= centre > config.min_relative_contrast * side[rows, cols]
    rows, cols = rows[keep], cols[keep]
    if rows.size == 0:
        return Candidates.empty()
    weight = r[rows, cols].astype(np.float64)
    if np.bincount(rows).max() > config.max_per_row:
        rows, cols, weight = _strongest_per_row(rows, cols, weight, config.max_per_row)
    # Sub-cell position from a parabola through the peak and its two neighbours.
    left = r[rows, cols - 1].astype(np.float64)
    right = r[rows, cols + 1].astype(np.float64)
    denom = left - 2.0 * weight + right
    with np.errstate(divide="ignore", invalid="ignore"):
        offset = np.where(denom < 0, 0.5 * (left - right) / denom, 0.0)
    offset = np.clip(offset, -0.5, 0.5)
    y = grid.lateral_of(cols + offset)
    return Candidates(grid.xs[rows].astype(np.float64), y, rows.astype(np.int64), weight)


def row_thresholds(r: npt.NDArray[np.float32], valid: npt.NDArray[np.bool_], config: CandidateConfig) -> FloatArray:
    """Per-row detection threshold: ``noise_factor`` robust standard deviations of the response.

    The noise level (1.4826 × the median absolute deviation) is taken per band of rows, because texture
    differs a lot between the near rows (many image pixels per cell) and the far ones (interpolated,
    smooth).  Every other column is plenty for a level, which keeps this cheap.
    """
    sub_r = r[:, ::2]
    sub_v = valid[:, ::2]
    band = max(1, config.noise_band_rows)
    levels = []
    everything = sub_r[sub_v]
    global_level = _mad(everything) if everything.size else 0.0
    for start in range(0, len(r), band):
        values = sub_r[start : start + band][sub_v[start : start + band]]
        levels.append(_mad(values) if values.size >= 40 else global_level)
    per_row = np.repeat(np.asarray(levels), band)[: len(r)]
    return np.maximum(config.noise_factor * per_row, config.min_contrast)[:, None]


def _mad(values: npt.NDArray[np.float32]) -> float:
    """1.4826 × median absolute deviation, with partial sorts (``np.partition``) only."""
    mid = len(values) // 2
    median = float(np.partition(values, mid)[mid])
    dev = np.abs(values - median)
    return 1.4826 * float(np.partition(dev, mid)[mid])


def _strongest_per_row(
    rows: IntArray, cols: IntArray, weight: FloatArray, max_per_row: int
) -> tuple[IntArray, IntArray, FloatArray]:
    order = np.lexsort((-weight, rows))
    rows, cols, weight = rows[order], cols[order], weight[order]
    starts = np.r_[0, np.flatnonzero(np.diff(rows)) + 1]
    rank = np.arange(len(rows)) - np.repeat(starts, np.diff(np.r_[starts, len(rows)]))
    keep = rank < max_per_row
    return rows[keep], cols[keep], weight[keep]
