"""The camera model against the contract's pinned vectors and its own round trips."""

from __future__ import annotations

import json

import numpy as np
import pytest

from edge_agent.geo.camera import CameraConfigError, CameraModel


def _cases(data_dir):
    return json.loads((data_dir / "camera_vectors" / "vectors.json").read_text())["cases"]


def test_vehicle_to_image_matches_contract_vectors(data_dir):
    for case in _cases(data_dir):
        cam = CameraModel.from_dict(case["camera"])
        ground = np.array([p["vehicle_xy_m"] for p in case["ground_points"]])
        expected = np.array([p["pixel_uv"] for p in case["ground_points"]])
        np.testing.assert_allclose(cam.vehicle_to_image(ground), expected, atol=1e-3)
        # The homography used for fast rendering must agree with the full projection.
        h = cam.ground_homography @ np.column_stack([ground, np.ones(len(ground))]).T
        np.testing.assert_allclose((h[:2] / h[2]).T, expected, atol=1e-3)


def test_image_to_vehicle_inverts_contract_vectors(data_dir):
    for case in _cases(data_dir):
        cam = CameraModel.from_dict(case["camera"])
        ground = np.array([p["vehicle_xy_m"] for p in case["ground_points"]])
        pixels = np.array([p["pixel_uv"] for p in case["ground_points"]])
        # Vectors are rounded to 1e-4 px: at 35 m that is ~3 mm on the ground.
        np.testing.assert_allclose(cam.image_to_vehicle(pixels), ground, atol=5e-3)


def test_round_trip_with_distortion():
    cam = CameraModel(
        1920, 1440, 1100.0, 1100.0, 960.0, 720.0, 1.35, 3.0, 0.5, -0.3, dist=(-0.12, 0.03, 0.001, -0.0005, 0.0)
    )
    xs, ys = np.meshgrid(np.linspace(5, 60, 12), np.linspace(-8, 8, 9))
    ground = np.column_stack([xs.ravel(), ys.ravel()])
    back = cam.image_to_vehicle(cam.vehicle_to_image(ground))
    np.testing.assert_allclose(back, ground, atol=1e-6 * 60)


def test_pixels_above_horizon_are_nan():
    cam = CameraModel(1920, 1440, 1100.0, 1100.0, 960.0, 720.0, 1.35, 2.0)
    v_h = cam.horizon_row()
    assert v_h == pytest.approx(720 - 1100 * np.tan(np.radians(2.0)))
    out = cam.image_to_vehicle([[960.0, v_h - 5.0], [960.0, v_h + 5.0]])
    assert np.isnan(out[0]).all()
    assert out[1, 0] > 100.0


def test_points_behind_camera_are_nan():
    cam = CameraModel(1920, 1440, 1100.0, 1100.0, 960.0, 720.0, 1.35, 2.0)
    assert np.isnan(cam.vehicle_to_image([[-5.0, 0.0]])).all()


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"fx": -5.0}, "focal"),
        ({"height_m": 0.0}, "height_m"),
        ({"pitch_deg": float("nan")}, "finite"),
        ({"cx": 5000.0}, "principal point"),
        ({"width": 1920.5}, "integer"),
        ({"dist": [0, 0, 0]}, "dist"),
        ({"bogus": 1}, "unknown"),
        ({"fx": 1e308, "fy": 1e308}, "exceed 50 times the image's larger side"),  # overflowed projections
        ({"fy": 1920 * 50 + 1.0}, "exceed 50 times"),
    ],
)
def test_impossible_camera_files_are_rejected(change, message):
    base = CameraModel(1920, 1440, 1100.0, 1100.0, 960.0, 720.0, 1.35, 2.0).to_dict()
    base.update(change)
    with pytest.raises(CameraConfigError, match=message):
        CameraModel.from_dict(base)


def test_the_longest_plausible_focal_length_is_accepted():
    cam = CameraModel(1920, 1440, 1920 * 50.0, 1920 * 50.0, 960.0, 720.0, 1.35, 2.0)
    assert cam.fx == 96000.0


def test_json_round_trip():
    cam = CameraModel(1280, 960, 1000.0, 990.0, 645.0, 478.0, 1.45, 3.5, 1.5, -0.8)
    assert CameraModel.from_dict(json.loads(json.dumps(cam.to_dict()))) == cam
