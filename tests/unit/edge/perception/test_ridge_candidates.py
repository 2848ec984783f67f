"""The marking filter and the candidate points, on grid images and rendered roads."""

from __future__ import annotations

import numpy as np
import pytest

from edge_agent.pipeline.birdseye import GroundGrid, Roi
from edge_agent.pipeline.candidates import CandidateConfig, find_candidates
from edge_agent.pipeline.ridge import ridge_and_side, ridge_response
from tests.unit.edge.perception.synthetic_road import SMALL_CAMERA, Road, four_lines, render


def _grid_image(profile: np.ndarray, rows: int = 5) -> np.ndarray:
    return np.repeat(profile[None, :], rows, axis=0).astype(np.uint8)


def test_bright_bar_peaks_at_its_centre_with_its_contrast():
    profile = np.full(60, 100.0)
    profile[28:31] = 180.0
    r = ridge_response(_grid_image(profile), 3)
    assert int(np.argmax(r[2])) == 29
    assert r[2, 29] == 80.0


def test_step_edges_and_wide_areas_give_no_response():
    step = np.r_[np.full(30, 60.0), np.full(30, 200.0)]  # a shadow border
    assert ridge_response(_grid_image(step), 3).max() <= 0.0
    wide = np.full(60, 100.0)
    wide[10:50] = 200.0  # a bright area far wider than a marking (a white vehicle)
    r = ridge_response(_grid_image(wide), 3)
    assert r[2, 20:40].max() <= 0.0


def test_side_level_is_the_brighter_neighbour():
    profile = np.full(40, 100.0)
    profile[:19] = 140.0
    profile[19:22] = 220.0
    r, side = ridge_and_side(_grid_image(profile), 3)
    assert side[2, 20] == 140.0 and r[2, 20] == 80.0


def test_candidates_lie_on_the_painted_lines():
    road = Road(four_lines(dashed_inner=False), noise=4.0)
    grid = GroundGrid.build(SMALL_CAMERA, Roi(x_far=40.0))
    cands, _ = find_candidates(grid, grid.sample(render(SMALL_CAMERA, road)), CandidateConfig())
    assert len(cands) > 300
    centres = np.array([m.c for m in road.markings])
    err = np.min(np.abs(cands.y[:, None] - centres[None, :]), axis=1)
    assert np.mean(err < 0.08) > 0.95  # sub-cell peaks: within about one grid cell
    assert np.median(err) < 0.03
    assert set(np.round(cands.y[err < 0.1])).issuperset({-5.0, -2.0, 2.0, 5.0})


def test_candidates_ignore_a_shadow_edge_and_keep_paint_inside_it():
    road = Road(four_lines(dashed_inner=False), shadows=((8.0, 20.0, -8.0, 0.5),), noise=3.0)
    grid = GroundGrid.build(SMALL_CAMERA, Roi(x_far=30.0))
    cands, _ = find_candidates(grid, grid.sample(render(SMALL_CAMERA, road)), CandidateConfig())
    centres = np.array([m.c for m in road.markings])
    stray = np.min(np.abs(cands.y[:, None] - centres[None, :]), axis=1) > 0.3
    assert stray.sum() < 0.02 * len(cands)  # the shadow's border along y = 0.5 m gives nothing
    in_shadow = (cands.x > 9) & (cands.x < 19) & (np.abs(cands.y + 1.825) < 0.1)
    assert in_shadow.sum() >= 20  # the host-right line inside the shadow is still found


def test_grid_rejects_frames_of_another_size():
    grid = GroundGrid.build(SMALL_CAMERA, Roi())
    import pytest

    with pytest.raises(ValueError, match="camera is 960x720"):
        grid.sample(np.zeros((100, 100, 3), np.uint8))


@pytest.mark.parametrize(
    "change",
    [
        {"fx": 0.001, "fy": 0.001},  # the whole road within a pixel
        {"dist": (-5.0, 0.0, 0.0, 0.0, 0.0)},  # distortion folds the road out of the frame
        {"pitch_deg": -40.0},  # looking at the sky
        {"width": 640, "height": 16, "cx": 320.0, "cy": 8.0, "pitch_deg": 0.0},  # road only beyond x_far
    ],
)
def test_grid_of_a_camera_that_sees_no_road_is_a_config_error(change):
    from edge_agent.errors import ConfigError
    from edge_agent.pipeline.detect_classical import ClassicalDetector

    camera = SMALL_CAMERA.with_changes(**change)
    with pytest.raises(ConfigError, match="the camera sees no usable road area"):
        GroundGrid.build(camera, Roi())
    with pytest.raises(ConfigError, match="the camera sees no usable road area"):
        ClassicalDetector(camera)  # was a ValueError from np.gradient of a one-row grid
