"""The weight-free lane detector: bird's-eye grid → ridge candidates → MSAC parabolas → plausible set.

The default of the project (no model file needed).  One :class:`ClassicalDetector` is built per camera
(it precomputes the grid's remap tables); ``detect`` turns one BGR frame into vehicle-frame boundaries.
``fit`` is exposed separately so that video perception can fit candidates pooled over a few frames.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
import numpy.typing as npt

from edge_agent.geo.camera import CameraModel
from edge_agent.pipeline.birdseye import FULL_RANGE, GridSpacing, GroundGrid, Roi
from edge_agent.pipeline.boundary_set import (
    BoundarySetConfig,
    Fitted,
    confidence,
    conflicts,
    heading_agreement,
    lane_grid_support,
    refit_shared_shape,
    row_sigma,
    select_plausible,
    to_boundaries,
)
from edge_agent.pipeline.candidates import CandidateConfig, Candidates, RidgeMap, candidates_of_map, ridge_map
from edge_agent.pipeline.fill_in import FillInConfig, Response, fill_in, lane_width, predicted_offsets, road_shape
from edge_agent.pipeline.parabola import (
    FitConfig,
    PointSet,
    coverage,
    curvature_weight,
    default_validator,
    msac_parabola,
    sequential_msac,
)
from edge_agent.pipeline.parallel_search import (
    SearchConfig,
    find_offsets,
    predicted_lateral,
    search_shape,
    search_shape_jointly,
)
from edge_agent.pipeline.raised_markers import (
    MarkerConfig,
    marker_lines,
    markers_along,
    paired_lines,
    same_line_kept,
    spot_response,
)
from edge_agent.pipeline.slab_joints import JointConfig, joint_lines
from edge_agent.pipeline.types import ParabolicBoundary


@dataclass(frozen=True)
class ClassicalConfig:
    roi: Roi = field(default_factory=Roi)
    spacing: GridSpacing = field(default_factory=GridSpacing)
    candidates: CandidateConfig = field(default_factory=CandidateConfig)
    fit: FitConfig = field(default_factory=FitConfig)
    boundary_set: BoundarySetConfig = field(default_factory=BoundarySetConfig)
    search: SearchConfig = field(default_factory=SearchConfig)
    fill_in: FillInConfig = field(default_factory=FillInConfig)
    markers: MarkerConfig = field(default_factory=MarkerConfig)
    joints: JointConfig = field(default_factory=JointConfig)
    strategy: str = "parallel"  # "parallel": shape search + MSAC per corridor; "sequential": plain MSAC
    seed: int = 0
    luma_levels: tuple[int, int] = FULL_RANGE  # black and white of single-channel frames (video luma: 16, 235)


def _conflict(a: Fitted, b: Fitted, config: BoundarySetConfig) -> bool:
    return conflicts(a, b, config.min_separation)


class ClassicalDetector:
    """Lane boundaries of single frames for one camera."""

    def __init__(self, camera: CameraModel, config: ClassicalConfig | None = None) -> None:
        self.camera = camera
        self.config = config or ClassicalConfig()
        self.grid = GroundGrid.build(camera, self.config.roi, self.config.spacing)
        self._row_length = self.grid.row_lengths
        self.row_sigma = row_sigma(self.grid.lateral_resolution, self.config.boundary_set)
        self._rng = np.random.default_rng(self.config.seed)
        self.last_shape: tuple[float, float, float] | None = None  # (A, B, K) of the last full search
        self._thresholds: npt.NDArray[np.float64] | None = None
        self._last_ridge: RidgeMap | None = None  # the last frame's, for the sensitive pass
        self._last_grey: npt.NDArray[np.uint8] | None = None  # the last frame's grid image, for the markers
        self._response: Response | None = None

    def candidates(self, image: npt.NDArray[np.uint8], reuse_noise: bool = False) -> Candidates:
        """Candidate points of a frame (BGR, or luma with the configured levels); ``reuse_noise`` keeps the
        last frame's detection thresholds."""
        cached = self._thresholds if reuse_noise else None
        cfg = self.config.candidates
        grey = self.grid.sample(image, self.config.luma_levels)
        ridge = ridge_map(self.grid, grey, cfg)
        cands, self._thresholds, _ = candidates_of_map(self.grid, ridge, cfg, cached)
        self._last_ridge, self._last_grey, self._response = ridge, grey, None
        return cands

    def _frame_response(self) -> Response:
        response = self.last_response
        assert response is not None  # fill_in runs only after candidates()
        return response

    @property
    def last_response(self) -> Response | None:
        """The last frame's ridge response in noise units (computed when the sensitive pass asks)."""
        if self._response is None and self._last_ridge is not None and self._thresholds is not None:
            ridge, cfg = self._last_ridge, self.config
            noise = self._thresholds / cfg.candidates.noise_factor
            self._response = Response.from_ridge(ridge.r, noise, ridge.valid, cfg.fill_in.z_cap, cfg.fill_in.pool_cells)
        return self._response

    def point_set(self, cands: Candidates) -> PointSet:
        return PointSet(cands.x, cands.y, self._row_length[cands.row], cands.row)

    def fit(
        self,
        cands: Candidates,
        rng: np.random.Generator | None = None,
        shape_prior: tuple[float, float, float] | None = None,
    ) -> list[ParabolicBoundary]:
        """Boundaries from candidate points, left to right.

        ``shape_prior`` (A, B, K), e.g. the previous frame's road shape, narrows the shape search around it.
        """
        return to_boundaries(
            self.fit_supported(cands, rng, shape_prior), self.config.boundary_set, sigma=self.row_sigma
        )

    def fit_supported(
        self,
        cands: Candidates,
        rng: np.random.Generator | None = None,
        shape_prior: tuple[float, float, float] | None = None,
        known: list[Fitted] | None = None,
    ) -> list[Fitted]:
        """Boundaries with their supporting points, left to right.

        ``known`` boundaries (video: the tracked ones, refitted to this frame) are not searched again:
        ``cands`` should then hold only the points away from them.  They take part in the lane-width
        prior (a new boundary must not duplicate one, and the sensitive pass predicts from them) but are
        not returned.
        """
        known = known or []
        pts = self.point_set(cands)
        rng = rng or self._rng
        # Without a shape search this frame, the sensitive pass follows the last one's shape.
        if len(pts) < self.config.fit.min_inliers:
            return self._completed([], known, self.last_shape)
        if self.config.strategy == "sequential":
            fits = [Fitted(params, support) for params, support in sequential_msac(pts, rng, self.config.fit)]
            return self._completed(fits, known, self.last_shape)
        search = self.config.search
        if shape_prior is not None:
            shapes = [search_shape(pts.x, pts.y, pts.length, search, shape_prior)]
        else:
            # Without a prior the two searches find different optima, and neither is reliably the
            # right one (search_shape_jointly): each shape's boundaries are found, and the set with
            # the more confidence in all is kept.  Same start for both, so the choice is reproducible.
            shapes = [search_shape(pts.x, pts.y, pts.length, search)]
            if search.joint_hypothesis:
                jointly = search_shape_jointly(pts.x, pts.y, pts.length, search)
                shapes += [jointly] if jointly != shapes[0] else []
        return self._most_confident(shapes, pts, rng, known)

    def _most_confident(
        self, shapes: list[tuple[float, float, float]], pts: PointSet, rng: np.random.Generator, known: list[Fitted]
    ) -> list[Fitted]:
        """The boundaries under each shape, from the same random state; the set with the larger sum of
        confidences wins (the first on a tie), and the generator continues from its draws."""
        start = rng.bit_generator.state
        tried = []
        for shape in shapes:
            rng.bit_generator.state = start
            fits = self._completed(self._fit_corridors(pts, rng, shape), known, shape)
            total = sum(confidence(f, self.config.boundary_set, self.row_sigma) for f in fits)
            tried.append((total, fits, shape, rng.bit_generator.state))
        _, fits, self.last_shape, rng.bit_generator.state = max(tried, key=lambda t: t[0])
        return fits

    def _completed(
        self, fits: list[Fitted], known: list[Fitted], shape: tuple[float, float, float] | None
    ) -> list[Fitted]:
        """The corridors' fits made a plausible set, with the sensitive pass (along ``shape``, the
        searched road shape), the markers and the joints."""
        if known:
            fits = [f for f in fits if not any(_conflict(f, k, self.config.boundary_set) for k in known)]
        fits = select_plausible(fits, self.config.boundary_set)
        fits = refit_shared_shape(fits, self.config.boundary_set, curvature_weight(self.config.fit))
        if self.config.fill_in.enabled and self._last_ridge is not None:
            fits = self._fill_in(fits, known, shape or (0.0, 0.0, 0.0))
        fits = heading_agreement(fits, self.config.boundary_set, [*known, *fits])
        if self.config.markers.enabled and self._last_grey is not None:
            fits = self._marker_evidence(fits)
            fits = self._raised_markers(fits, known)
            # Again: the headings were judged against boundaries the marker lines may have replaced
            # (a vehicle's edge across the lanes can be the only other long line until then).
            fits = heading_agreement(fits, self.config.boundary_set, [*known, *fits])
            fits = paired_lines(fits, self.config.boundary_set, self.config.markers, self.row_sigma)
        return lane_grid_support(fits, self.config.boundary_set, self.row_sigma, [*known, *fits])

    def _reliable(self, fits: list[Fitted]) -> list[Fitted]:
        """The boundaries confident enough to predict the others (the sensitive pass, the marker search)."""
        bs, floor = self.config.boundary_set, self.config.fill_in.reliable
        return [f for f in fits if confidence(f, bs, self.row_sigma) >= floor]

    def _fill_in(self, fits: list[Fitted], known: list[Fitted], shape: tuple[float, float, float]) -> list[Fitted]:
        """The sensitive pass around the reliable boundaries; what it finds replaces weak ones it overlaps."""
        cfg = self.config
        reliable = self._reliable(fits)
        extra = fill_in(
            self.grid, self._frame_response, [*known, *reliable], shape, self._row_length,
            cfg.fill_in, cfg.fit, cfg.boundary_set.min_separation,
        )  # fmt: skip
        sep = cfg.boundary_set.min_separation
        weak = [
            f for f in fits
            if not any(f is r for r in reliable) and all(abs(f.params[2] - e.params[2]) >= sep for e in extra)
        ]  # fmt: skip
        return sorted([*reliable, *weak, *extra], key=lambda f: -float(f.params[2]))

    def _marker_evidence(self, fits: list[Fitted]) -> list[Fitted]:
        """Boundaries of sparse support whose line is a row of raised markers: the road they mark counts."""
        cfg = self.config.markers
        sparse = [f for f in fits if f.marked is None and f.strength < cfg.sparse_below]
        if not sparse:
            return fits
        assert self._last_grey is not None
        response = spot_response(self.grid, self._last_grey, road_shape(sparse, (0.0, 0.0, 0.0)), cfg)
        out = []
        for f in fits:
            marked = markers_along(self.grid, response, f, cfg) if any(f is s for s in sparse) else None
            out.append(replace(f, marked=max(marked, f.covered_length())) if marked is not None else f)
        return out

    def _raised_markers(self, fits: list[Fitted], known: list[Fitted]) -> list[Fitted]:
        """Lines of raised markers, and slab joints, where the lane-width prior says a boundary is missing
        and none was found."""
        cfg = self.config
        bs = cfg.boundary_set
        reliable = [*known, *self._reliable(fits)]
        assert self._last_grey is not None
        offsets = np.array([float(f.params[2]) for f in reliable])
        if not predicted_offsets(offsets, lane_width(offsets, cfg.fill_in), float(self.grid.ys[0]), cfg.fill_in):
            return fits  # no boundary missing (the usual case in video): no search
        # Parallel to the reliable boundaries, or to the camera's axis without them (its yaw comes from
        # the vanishing point); the fan of headings covers the rest.
        shape = road_shape(reliable, (0.0, 0.0, 0.0))
        grey, sep = self._last_grey, bs.min_separation
        lines = marker_lines(self.grid, grey, shape, self._row_length, cfg.markers, cfg.fit, sep)
        if cfg.joints.enabled:
            lines += joint_lines(self.grid, grey, shape, self._row_length, cfg.candidates, cfg.joints, cfg.fit, sep)
        out = list(fits)
        floor = cfg.markers.replaces_below
        half = cfg.fit.approx_boundary_width / 2
        for line in heading_agreement(lines, bs, reliable) if reliable else lines:
            if any(_conflict(line, k, bs) for k in known):
                continue
            # Only where no paint is: paint, even weak, localises better than dots.  What is all but
            # ruled out (a vehicle edge across the lanes) does not count as paint.
            rivals = [f for f in out if _conflict(line, f, bs)]
            if all(confidence(f, bs, self.row_sigma) < floor for f in rivals):
                out = [f for f in out if not any(f is r for r in rivals)] + [line]
                continue
            tolerance = cfg.markers.points.point_window
            kept: list[Fitted] = []
            for f in out:
                g = same_line_kept(f, line, bs, half, tolerance, self.row_sigma) if any(f is r for r in rivals) else f
                if not any(g is k for k in kept):  # the line, once, where it took the place of two rivals
                    kept.append(g)
            out = kept
        return sorted(out, key=lambda f: -float(f.params[2]))

    def _fit_corridors(
        self, pts: PointSet, rng: np.random.Generator, found_shape: tuple[float, float, float]
    ) -> list[Fitted]:
        fit_cfg, search = self.config.fit, self.config.search
        shape = find_offsets(pts.x, pts.y, pts.length, found_shape, search)
        validate = default_validator(fit_cfg)
        fits = []
        for offset in shape.offsets:
            corridor = pts.subset(np.abs(pts.y - predicted_lateral(shape, pts.x, offset)) < search.corridor)
            if len(corridor) < fit_cfg.min_inliers:
                continue
            found = msac_parabola(corridor, fit_cfg.approx_boundary_width / 2, rng, fit_cfg, validate)
            if found is None:
                continue
            support = corridor.subset(found[1])
            if len(support) < fit_cfg.min_inliers:
                continue
            x_min, x_max = float(support.x.min()), float(support.x.max())
            if x_max - x_min < fit_cfg.min_extent or coverage(support, x_min, x_max) < fit_cfg.min_strength:
                continue
            fits.append(Fitted(found[0], support))
        return fits

    def detect(
        self, image_bgr: npt.NDArray[np.uint8], rng: np.random.Generator | None = None
    ) -> list[ParabolicBoundary]:
        """Boundaries of one frame; pass a seeded generator for reproducible results."""
        return self.fit(self.candidates(image_bgr), rng)
