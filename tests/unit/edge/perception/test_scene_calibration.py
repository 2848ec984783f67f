"""estimateMonoCameraFromScene: mounting (and focal length) from a road rectangle."""

from __future__ import annotations

import numpy as np
import pytest

from edge_agent.errors import ConfigError
from edge_agent.geo.camera import CameraModel
from edge_agent.pipeline.scene_calibration import estimate_camera_from_scene, order_trapezoid

THESIS = CameraModel(1920, 1440, 1100.0, 1100.0, 960.0, 720.0, 1.35, 2.0)
TILTED = CameraModel(1920, 1440, 1400.0, 1400.0, 960.0, 720.0, 1.45, 5.0, yaw_deg=3.0, roll_deg=1.0)


def _trapezoid(cam: CameraModel, x0=8.0, y0=-1.8, width=3.65, length=4.0) -> np.ndarray:
    rect = np.array([[x0, y0], [x0, y0 + width], [x0 + length, y0 + width], [x0 + length, y0]])
    return cam.vehicle_to_image(rect)


@pytest.mark.parametrize("cam", [THESIS, TILTED])
def test_exact_corners_recover_the_camera(cam):
    result = estimate_camera_from_scene(_trapezoid(cam)[::-1], 3.65, 4.0, (1920, 1440))
    got = result.camera
    assert got.fx == pytest.approx(cam.fx, rel=1e-4)
    for name in ("pitch_deg", "yaw_deg", "roll_deg"):
        assert getattr(got, name) == pytest.approx(getattr(cam, name), abs=1e-3)
    assert got.height_m == pytest.approx(cam.height_m, abs=1e-3)
    assert result.reprojection_px < 0.01


def test_half_pixel_noise_stays_within_stated_tolerances():
    # Tolerances stated in docs/perception.md (worst of 200 draws of σ = 0.5 px corner noise, 8-12 m
    # rectangle): angles within 0.25°, height within 4 %, focal length within 3 %.
    for seed in range(10):
        px = _trapezoid(THESIS) + np.random.default_rng(seed).normal(0, 0.5, (4, 2))
        for intr in (None, THESIS):
            got = estimate_camera_from_scene(px, 3.65, 4.0, (1920, 1440), intrinsics=intr).camera
            assert abs(got.pitch_deg - 2.0) < 0.25 and abs(got.roll_deg) < 0.25 and abs(got.yaw_deg) < 0.25
            assert got.height_m == pytest.approx(1.35, rel=0.04)
            assert got.fx == pytest.approx(1100.0, rel=0.03)


def test_known_intrinsics_with_distortion():
    cam = TILTED.with_changes(dist=(-0.15, 0.02, 0.0, 0.0, 0.0))
    got = estimate_camera_from_scene(_trapezoid(cam), 3.65, 4.0, (1920, 1440), intrinsics=cam).camera
    assert got.dist == cam.dist
    assert got.pitch_deg == pytest.approx(5.0, abs=0.01) and got.height_m == pytest.approx(1.45, abs=0.005)


def test_corner_order_does_not_matter():
    px = _trapezoid(THESIS)
    np.testing.assert_allclose(order_trapezoid(px[[2, 0, 3, 1]]), order_trapezoid(px))


@pytest.mark.parametrize(
    ("corners", "message"),
    [
        ([[0, 0], [1, 1], [2, 2]], "four finite"),
        ([[0, 0], [0, 0], [5, 5], [5, 5]], "coincide"),
    ],
)
def test_bad_trapezoids(corners, message):
    with pytest.raises(ConfigError, match=message):
        estimate_camera_from_scene(corners, 3.65, 4.0, (1920, 1440))


def test_intrinsics_of_another_size_are_refused():
    with pytest.raises(ConfigError, match="1920x1440 px but the image is 1280x720"):
        estimate_camera_from_scene(_trapezoid(THESIS), 3.65, 4.0, (1280, 720), intrinsics=THESIS)


@pytest.mark.parametrize("size", [(0, 0), (10, 1440), (1920, 20000)])
def test_an_impossible_image_size_is_refused_before_the_estimate(size):
    with pytest.raises(ConfigError, match=f"image size {size[0]}x{size[1]} is outside 16..16384 px"):
        estimate_camera_from_scene(_trapezoid(THESIS), 3.65, 4.0, size)


@pytest.mark.parametrize(
    ("width", "length", "intrinsics", "message"),
    [
        (3.0, 6.0, THESIS, r"reprojects them 2\d\.\d px RMS away \(limit 12\.0 px\)"),
        (100.0, 4.0, None, "px RMS away"),
        (3.65, 40.0, None, r"horizontal field of view of \d+\.\d degrees \(outside 10\.\.170\)"),
    ],
)
def test_corners_that_cannot_be_the_rectangle_are_refused(width, length, intrinsics, message):
    """A wrong size gives a camera far off the corners, or a lens no car has: an error, not a file."""
    with pytest.raises(ConfigError, match=message):
        estimate_camera_from_scene(_trapezoid(THESIS), width, length, (1920, 1440), intrinsics=intrinsics)
