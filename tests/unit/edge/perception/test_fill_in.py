"""The sensitive second pass, the heading agreement and the resolution-aware scatter of the confidence."""

from __future__ import annotations

import numpy as np
import pytest

from edge_agent.pipeline.birdseye import GroundGrid, Roi
from edge_agent.pipeline.boundary_set import (
    BoundarySetConfig,
    Fitted,
    confidence,
    heading_agreement,
    lane_grid_support,
    row_sigma,
)
from edge_agent.pipeline.detect_classical import ClassicalConfig, ClassicalDetector
from edge_agent.pipeline.fill_in import FillInConfig, Response, lane_width, line_profile, predicted_offsets
from edge_agent.pipeline.guided import guided_fit_supported
from edge_agent.pipeline.parabola import FitConfig, PointSet
from tests.unit.edge.perception.synthetic_road import SIM_CAMERA, SMALL_CAMERA, Marking, Road, four_lines, render

TUSIMPLE_LIKE = SIM_CAMERA.scaled(512 / 1920)  # 512x384: marks a few pixels wide, as in the TuSimple sample
HOST_RIGHT = -0.5 * 3.65


def _faint_host_right(camera, paint: int = 110):
    """Four lines, the host-right one made of short faint marks (0.3 m every 1.8 m, 10 grey levels)."""
    lines = list(four_lines())
    lines[2] = Marking(HOST_RIGHT, dashed=True, dash=(0.3, 1.5), paint=paint)
    return render(camera, Road(tuple(lines), noise=6.0))


def _detect(camera, image, fill: bool):
    config = ClassicalConfig(fill_in=FillInConfig(enabled=fill))
    return ClassicalDetector(camera, config).detect(image, np.random.default_rng(0))


def _near(found, c: float, tol: float):
    return [b for b in found if abs(b.c - c) < tol]


def test_faint_short_marks_are_found_where_the_lane_width_predicts_them():
    image = _faint_host_right(TUSIMPLE_LIKE)
    assert _near(_detect(TUSIMPLE_LIKE, image, fill=False), HOST_RIGHT, 0.3) == []
    found = _near(_detect(TUSIMPLE_LIKE, image, fill=True), HOST_RIGHT, 0.3)
    assert len(found) == 1
    assert abs(found[0].lateral(10.0) - HOST_RIGHT) < 0.05
    # Found because it was looked for: less confident than the fresh lines around it.
    assert 0.3 < found[0].confidence < 0.75


def test_a_weak_first_pass_boundary_is_replaced_by_the_sensitive_one():
    image = _faint_host_right(SMALL_CAMERA)
    found = _near(_detect(SMALL_CAMERA, image, fill=True), HOST_RIGHT, 0.3)
    assert len(found) == 1 and abs(found[0].lateral(10.0) - HOST_RIGHT) < 0.03


def test_nothing_is_added_where_there_is_no_paint():
    host_only = tuple(m for m in four_lines() if abs(m.c) < 3)
    image = render(SMALL_CAMERA, Road(host_only, noise=6.0))
    with_fill = _detect(SMALL_CAMERA, image, fill=True)
    assert [round(b.c, 3) for b in with_fill] == [round(b.c, 3) for b in _detect(SMALL_CAMERA, image, fill=False)]
    assert len(with_fill) == 2


def test_predicted_positions_fill_gaps_and_extend_outwards():
    config = FillInConfig()
    known = np.array([5.4, -1.9])  # the host-left boundary (1.8) is missing
    width = lane_width(known, config)
    assert width == config.default_lane_width  # a 7.3 m gap is no lane
    assert lane_width(np.array([5.5, 1.8, -1.9]), config) == 3.7
    slots = predicted_offsets(known, 3.65, 7.0, config)
    assert any(abs(s - 1.75) < 1e-9 for s in slots)  # the middle of the two-lane gap
    assert any(abs(s + 5.55) < 1e-9 for s in slots)  # one lane beyond the rightmost
    assert all(abs(s) < 6.7 for s in slots)  # not beyond the ROI
    assert predicted_offsets(np.array([]), 3.6, 7.0, config) == [1.8, -1.8]


def test_line_profile_peaks_on_a_faint_line():
    grid = GroundGrid.build(SMALL_CAMERA, Roi())
    rng = np.random.default_rng(1)
    z = np.clip(rng.normal(0.0, 1.0, grid.valid.shape), 0.0, 3.0).astype(np.float32)
    col = int(np.argmin(np.abs(grid.ys - 2.0)))
    z[::3, col] = 3.0  # every third row: dots
    response = Response.from_ridge(z, np.ones((len(z), 1)), grid.valid, 3.0)
    us = np.arange(-6.0, 6.0, grid.dy)
    profile = line_profile(grid, response, (0.0, 0.0, 0.0), us)
    assert abs(us[int(np.nanargmax(profile))] - 2.0) < 1.5 * grid.dy


def _fitted(b: float, c: float) -> Fitted:
    x = np.linspace(5.0, 40.0, 60)
    return Fitted(np.array([0.0, b, c]), PointSet(x, b * x + c, np.full(60, 0.6), np.arange(60)))


def test_a_boundary_across_the_others_loses_confidence():
    fits = [_fitted(0.01, 5.4), _fitted(0.012, 1.8), _fitted(0.009, -1.9), _fitted(0.2, -0.5)]
    agreed = heading_agreement(fits, BoundarySetConfig())
    assert [f.agreement for f in agreed[:3]] == [1.0, 1.0, 1.0]
    assert agreed[3].agreement < 0.01
    config = BoundarySetConfig()
    assert confidence(agreed[3], config) < 0.01 < confidence(agreed[0], config)
    # Alone, a boundary 3.4° off the camera's axis (a lane change) keeps its confidence.
    assert heading_agreement([_fitted(0.06, 1.8)], config)[0].agreement == 1.0


def test_scatter_is_judged_against_the_pixel_size():
    grid = GroundGrid.build(TUSIMPLE_LIKE, Roi())
    res = grid.lateral_resolution
    for row in (10, len(grid.xs) // 2, len(grid.xs) - 5):
        assert abs(res[row] - grid.xs[row] / TUSIMPLE_LIKE.fx) < 0.1 * res[row]  # metres per pixel ≈ x / f
    assert np.all(np.diff(res) > 0)  # coarser with distance
    sigma = row_sigma(res, BoundarySetConfig())
    fit = _fitted(0.0, 1.8)
    noisy = Fitted(fit.params, PointSet(fit.support.x, fit.support.y + 0.08, fit.support.length, fit.support.row))
    # An 8 cm offset is a pixel or two far away on a small image, but many pixels near a large one.
    coarse = confidence(noisy, BoundarySetConfig(), np.full(len(grid.xs), float(sigma.max())))
    fine = confidence(noisy, BoundarySetConfig(), np.full(len(grid.xs), 0.05))
    assert coarse > fine


def test_guided_refit_returns_the_points_of_each_boundary():
    image = render(SMALL_CAMERA, Road(four_lines(dashed_inner=False)))
    det = ClassicalDetector(SMALL_CAMERA)
    pts = det.point_set(det.candidates(image))
    predicted = np.array([[0.0, 0.0, c] for c in (5.45, 1.85, -1.8, -5.5)])
    fitted = guided_fit_supported(pts, predicted, FitConfig(), 0.6, 10.0, BoundarySetConfig(), det.row_sigma)
    assert len(fitted) == 4
    for boundary, support, params in fitted:
        assert len(support) == boundary.n_inliers
        assert np.all(np.abs(support.y - boundary.lateral(support.x)) < 0.25)
        assert params[2] == boundary.c


def _dash(b: float, c: float, length: float = 4.0) -> Fitted:
    """A short boundary: ``length`` m of paint at 20 m, its own confidence about 1 − exp(−length / 5)."""
    x = np.linspace(20.0, 20.0 + length, 20)
    return Fitted(np.array([0.0, b, c]), PointSet(x, b * x + c, np.full(20, length / 20), np.arange(20)))


def test_a_short_boundary_on_the_lane_grid_of_confident_ones_gains_confidence():
    config = BoundarySetConfig()
    anchors = [_fitted(0.01, 5.4), _fitted(0.01, 1.8)]  # 35 m of paint each: one lane, 3.6 m
    on_grid = _dash(0.01, -1.8)  # one lane to the right of the nearer anchor
    two_lanes = _dash(0.01, -5.4)
    off_grid = _dash(0.01, -0.1)  # half a lane off: a vehicle's or a shadow's edge
    across = _dash(0.07, -1.8)  # in its place, but not parallel
    fits = [*anchors, on_grid, two_lanes, off_grid, across]
    own = confidence(on_grid, config)
    assert 0.5 < own < 0.6
    supported = lane_grid_support(fits, config)
    grids = [f.grid for f in supported]
    assert grids[2:] == [0.5, 0.5, 0.0, 0.0]
    assert confidence(supported[2], config) == pytest.approx(1 - (1 - own) * 0.5)  # 0.5 → 0.75
    assert confidence(supported[2], config) >= 0.75 > confidence(supported[4], config)
    # One confident boundary fixes no lane width: nothing is supported, and support does not chain.
    alone = lane_grid_support([anchors[1], on_grid, _dash(0.01, -5.4)], config)
    assert [f.grid for f in alone] == [0.0, 0.0, 0.0]
    assert [f.grid for f in lane_grid_support(fits, BoundarySetConfig(grid_weight=0.0))] == [0.0] * 6


def test_guided_refits_are_judged_on_the_lane_grid_as_a_full_search_judges_them():
    # In video, a boundary between full searches is a guided refit: the grid must support it there too,
    # or a faint line on the grid would pass the threshold once every ten frames and never be confirmed.
    lines = [_fitted(0.01, 5.4), _fitted(0.01, 1.8), _dash(0.01, -1.8, 6.0), _dash(0.01, -0.1, 6.0)]  # 5 m at least
    pts = PointSet(*(np.concatenate([getattr(f.support, k) for f in lines]) for k in ("x", "y", "length", "row")))
    predicted = np.array([f.params for f in lines])
    fitted = guided_fit_supported(pts, predicted, FitConfig(), 0.6, 10.0, BoundarySetConfig())
    plain = guided_fit_supported(pts, predicted, FitConfig(), 0.6, 10.0, BoundarySetConfig(grid_weight=0.0))
    assert len(fitted) == len(plain) == 4
    conf = [b.confidence for b, _, _ in fitted]
    own = [b.confidence for b, _, _ in plain]
    assert own[2] < 0.75 <= conf[2] and conf[2] == pytest.approx(1 - (1 - own[2]) * 0.5)
    assert conf[3] == own[3] < 0.75  # off the grid: nothing lent
    full = lane_grid_support(lines, BoundarySetConfig())
    assert [f.grid > 0 for f in full] == [c > o for c, o in zip(conf, own, strict=True)]
