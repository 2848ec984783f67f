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


def _dash_quad(grey: np.ndarray, near: np.ndarray) -> np.ndarray:
    """The four pixel corners of the painted dash nearest ``near`` (sub-pixel: contour of an 8x upsample)."""
    import cv2

    level = 158  # half-way between the renderer's asphalt (100) and paint (215)
    n, labels, stats, centres = cv2.connectedComponentsWithStats((grey > level).astype(np.uint8))
    dash = min(range(1, n), key=lambda i: np.inf if stats[i, 4] < 50 else np.hypot(*(centres[i] - near)))
    ys, xs = np.nonzero(labels == dash)
    x0, y0 = xs.min() - 3, ys.min() - 3
    patch = grey[y0 : ys.max() + 4, x0 : xs.max() + 4].astype(np.float32)
    k = 8
    big = cv2.resize(patch, None, fx=k, fy=k, interpolation=cv2.INTER_LINEAR)
    contour = max(cv2.findContours((big > level).astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)[0],
                  key=cv2.contourArea)  # fmt: skip
    quad = cv2.approxPolyDP(contour, 0.01 * cv2.arcLength(contour, True), True).reshape(-1, 2)
    assert len(quad) == 4
    return (quad + 0.5) / k - 0.5 + [x0, y0]


def _inner_corners(quad: np.ndarray, left: bool) -> np.ndarray:
    """Near and far corner of the dash's edge that faces the host lane."""
    by_row = quad[np.argsort(-quad[:, 1])]
    return np.array(
        [end[np.argmax(end[:, 0])] if left else end[np.argmin(end[:, 0])] for end in (by_row[:2], by_row[2:])]
    )


@pytest.mark.parametrize(
    "cam",
    [
        THESIS.with_changes(pitch_deg=3.0, yaw_deg=0.5, roll_deg=0.5),
        THESIS.with_changes(pitch_deg=1.0, yaw_deg=-1.0, roll_deg=-0.3, height_m=1.5),
    ],
)
def test_calibrate_scene_from_corners_found_in_a_rendered_frame(cam, tmp_path):
    """The whole workflow from pixels: a frame rendered through the shared camera model, the corners of
    the host lane's 4 m dashes (inner edges 3.65 m apart) found in it, `calibrate scene --image`.
    The recovered camera is held to the tolerances stated for 0.5 px of corner noise."""
    import json

    import cv2

    from edge_agent.cli import main
    from tests.unit.edge.perception.synthetic_road import Marking, Road, render

    lines = tuple(Marking(c, dashed=True, dash=(4.0, 8.0)) for c in (1.9, -1.9))  # 0.15 m paint
    image = render(cam, Road(lines, phase=4.0, seed=1))  # dashes at 8-12 m on both lines
    frame = tmp_path / "frame.png"
    cv2.imwrite(str(frame), image)
    grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    guess = THESIS  # where a user would look: the nominal camera's view of the dashes
    corners = [
        _inner_corners(_dash_quad(grey, guess.vehicle_to_image(np.array([[10.0, y]]))[0]), left=y > 0)
        for y in (1.9, -1.9)
    ]
    text = " ".join(f"{u:.2f},{v:.2f}" for u, v in np.vstack(corners))
    out = tmp_path / "camera.json"
    assert main(["calibrate", "scene", "--corners", text, "--image", str(frame), "--out", str(out)]) == 0
    got = CameraModel.from_dict(json.loads(out.read_text()))
    for name in ("pitch_deg", "yaw_deg", "roll_deg"):
        assert getattr(got, name) == pytest.approx(getattr(cam, name), abs=0.25), name
    assert got.height_m == pytest.approx(cam.height_m, rel=0.04)
    assert got.fx == pytest.approx(cam.fx, rel=0.03)
