"""Joints between concrete slabs, searched for as lane lines where a boundary is missing.

On concrete highways marked with raised pavement markers (:mod:`edge_agent.pipeline.raised_markers`)
the longitudinal joints between the slabs run along the lane lines, and the dots sit on them: the
line the eye follows is the dark joint, a few centimetres wide, which the bright-ridge filter does not
use.  Mixed into the candidates, dark lines hurt: a tyre-track edge or a crack stands as strong as a
joint (docs/perception.md, "Tried and left out").  Here they are searched for as the lines of markers
are, and held to the same rules:

1. **Valley response.** The ridge filter (:mod:`edge_agent.pipeline.ridge`) at a joint's widths
   (``widths_m``: 6 and 12 cm) on the inverted grid image, in units of its per-row noise, capped.
2. **Line search** (:func:`~edge_agent.pipeline.fill_in.searched_lines`): the response averaged along the
   road shape at every offset and a fan of headings; peaks ``min_significance`` robust deviations high,
   a lane-width prior apart, become boundaries through the strongest valley cell per grid row near them.
3. **Searched, so capped.** Their confidence is capped as a line of markers' (``1 − 2^(−s/4)``, at most
   ``max_confidence``, below the detection threshold), and they count as lines that were searched for
   (``marked`` with their own length): alone they stay below 0.75, and a joint one lane width from
   another boundary, parallel to it, passes as a pair (``paired_lines``).  A tyre track lies about a
   metre from a lane line: where the line is found, the track conflicts with it (the lane-width prior's
   2 m), and a joint goes only where no paint is.  Where the line is not found, a track a lane width
   from another boundary could pass; on the sample frames none does.

The detector runs the search only on full searches where the lane-width prior says a boundary is missing.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
import numpy.typing as npt

from edge_agent.pipeline.birdseye import GroundGrid
from edge_agent.pipeline.boundary_set import Fitted
from edge_agent.pipeline.candidates import CandidateConfig, ridge_map, row_thresholds
from edge_agent.pipeline.fill_in import FillInConfig, Response, Shape, searched_lines, significance_cap
from edge_agent.pipeline.parabola import FitConfig

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class JointConfig:
    enabled: bool = True
    widths_m: tuple[float, ...] = (0.06, 0.12)  # a sawn joint and its shadowed edges; paint is 0.15 m and more
    z_cap: float = 3.0  # noise levels a cell counts for at most
    heading_fan: float = 0.04  # rad either side of the road shape's heading
    heading_step: float = 0.01
    min_significance: float = 6.0  # robust deviations of the best heading's profile peak
    min_rows_seen: int = 20  # grid rows a profile must cover to count
    half_significance: float = 4.0  # confidence cap 1 − 2^(−s/4), as the lines of markers
    max_confidence: float = 0.7  # ... and never more: alone, a joint stays below the 0.75 threshold
    points: FillInConfig = field(default_factory=FillInConfig)

    def confidence_cap(self, significance: float) -> float:
        return min(self.max_confidence, significance_cap(significance, self.half_significance))


def valley_response(
    grid: GroundGrid, grey: npt.NDArray[np.uint8], candidates: CandidateConfig, config: JointConfig
) -> Response:
    """The ridge filter's response to dark lines (on ``255 − grey``), in noise units, capped (-1: cannot look)."""
    valley = ridge_map(
        grid, np.asarray(255 - grey, dtype=np.uint8), replace(candidates, marking_widths_m=config.widths_m)
    )
    r, valid = valley.r, valley.valid
    noise = row_thresholds(r, valid, candidates) / candidates.noise_factor if valid.any() else np.ones((len(r), 1))
    return Response.from_ridge(r, noise, valid, config.z_cap)


def joint_lines(
    grid: GroundGrid,
    grey: npt.NDArray[np.uint8],
    shape: Shape,
    row_length: FloatArray,
    candidates: CandidateConfig,
    config: JointConfig,
    fit: FitConfig,
    min_separation: float,
) -> list[Fitted]:
    """Boundaries along slab joints in one grid image, strongest first (capped, marked as searched)."""
    response = valley_response(grid, grey, candidates, config)
    return [
        replace(line, cap=config.confidence_cap(s), marked=line.covered_length())
        for line, s in searched_lines(grid, response, shape, row_length, config, fit, min_separation)
    ]
