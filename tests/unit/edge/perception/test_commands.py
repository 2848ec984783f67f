"""edge-agent detect, calibrate and doctor, through the CLI entry point."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from edge_agent.cli import main
from edge_agent.geo.camera import CameraModel
from tests.unit.edge.perception.synthetic_road import SMALL_CAMERA, Road, four_lines, render


@pytest.fixture()
def road_image(tmp_path: Path) -> Path:
    path = tmp_path / "road.png"
    cv2.imwrite(str(path), render(SMALL_CAMERA, Road(four_lines(), a=0.0005)))
    return path


@pytest.fixture()
def camera_file(tmp_path: Path) -> Path:
    path = tmp_path / "camera.json"
    path.write_text(json.dumps(SMALL_CAMERA.to_dict()))
    return path


def test_detect_json_follows_the_contract(road_image, camera_file, capsys):
    assert main(["detect", str(road_image), "--camera", str(camera_file), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [item["image"] for item in out] == [str(road_image)]
    lanes = out[0]["lanes"]
    assert len(lanes) == 4
    for lane in lanes:
        assert set(lane) == {"points", "confidence"} and 0.75 <= lane["confidence"] <= 1.0
        pts = np.array(lane["points"])
        assert pts.shape[1] == 2 and (pts[:, 0] >= 0).all() and (pts[:, 1] <= 720).all()
    # The host-left line, drawn back onto the road, is the painted one.
    ground = [SMALL_CAMERA.image_to_vehicle(np.array(ln["points"])) for ln in lanes]
    host_left = min((g for g in ground if np.median(g[:, 1]) > 0), key=lambda g: np.median(g[:, 1]))
    near = host_left[(host_left[:, 0] > 5) & (host_left[:, 0] < 30)]
    np.testing.assert_allclose(near[:, 1], 1.825 + 0.0005 * near[:, 0] ** 2, atol=0.05)


def test_detect_without_a_camera_uses_the_documented_assumption(road_image, capsys):
    assert main(["detect", str(road_image), str(road_image)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 2 and all("lane(s)" in ln for ln in lines)


def test_detect_refuses_impossible_camera_files(road_image, tmp_path, capsys):
    bad = SMALL_CAMERA.to_dict() | {"pitch_deg": 75.0}
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(bad))
    assert main(["detect", str(road_image), "--camera", str(path)]) == 1
    err = capsys.readouterr().err
    assert "bad.json" in err and "pitch_deg=75.0" in err and err.count("\n") == 1
    other = tmp_path / "other.json"
    other.write_text(json.dumps(CameraModel(1920, 1080, 1000.0, 1000.0, 960.0, 540.0, 1.4, 1.0).to_dict()))
    assert main(["detect", str(road_image), "--camera", str(other)]) == 1
    assert "is 960x720 px but the camera file" in capsys.readouterr().err
    assert main(["detect", str(tmp_path / "missing.png")]) == 1
    assert "no such file" in capsys.readouterr().err


def test_calibrate_scene_writes_a_camera_file(tmp_path, capsys):
    cam = CameraModel(1920, 1440, 1100.0, 1100.0, 960.0, 720.0, 1.35, 2.0, yaw_deg=0.5)
    rect = np.array([[8.0, -1.8], [8.0, 1.85], [12.0, 1.85], [12.0, -1.8]])
    corners = " ".join(f"{u:.3f},{v:.3f}" for u, v in cam.vehicle_to_image(rect))
    out = tmp_path / "scene.json"
    assert main(["calibrate", "scene", "--corners", corners, "--size", "1920x1440", "--out", str(out)]) == 0
    got = CameraModel.from_dict(json.loads(out.read_text()))
    assert got.pitch_deg == pytest.approx(2.0, abs=0.01) and got.yaw_deg == pytest.approx(0.5, abs=0.01)
    assert got.height_m == pytest.approx(1.35, abs=0.005) and got.fx == pytest.approx(1100, rel=0.002)
    assert "reprojection" in capsys.readouterr().out
    assert main(["calibrate", "scene", "--corners", "1,2 3,4", "--size", "1920x1440", "--out", str(out)]) == 1


def test_calibrate_vanishing_recovers_pitch_and_yaw(tmp_path, capsys):
    cam = SMALL_CAMERA.with_changes(pitch_deg=4.0, yaw_deg=1.5)
    paths = []
    for i in range(3):
        p = tmp_path / f"f{i}.png"
        cv2.imwrite(str(p), render(cam, Road(four_lines(), phase=4.0 * i, seed=i)))
        paths.append(str(p))
    base = tmp_path / "base.json"
    base.write_text(json.dumps(SMALL_CAMERA.with_changes(pitch_deg=0.0).to_dict()))
    out = tmp_path / "van.json"
    assert main(["calibrate", "vanishing", *paths, "--camera", str(base), "--out", str(out)]) == 0
    got = CameraModel.from_dict(json.loads(out.read_text()))
    assert got.pitch_deg == pytest.approx(4.0, abs=0.2) and got.yaw_deg == pytest.approx(1.5, abs=0.2)


def test_calibrate_vanishing_scales_the_height_to_the_lane_width(tmp_path, capsys):
    """--lane-width sets the height from the host lane also when the edges found the vanishing point."""
    cam = SMALL_CAMERA.with_changes(pitch_deg=4.0, yaw_deg=1.5)  # 1.35 m above the road
    paths = []
    for i in range(3):
        p = tmp_path / f"f{i}.png"
        cv2.imwrite(str(p), render(cam, Road(four_lines(lane=3.65), phase=4.0 * i, seed=i)))
        paths.append(str(p))
    base = tmp_path / "base.json"
    base.write_text(json.dumps(SMALL_CAMERA.with_changes(pitch_deg=0.0, height_m=1.0).to_dict()))
    heights = {}
    for name, extra in (("plain", []), ("width", ["--lane-width", "3.65"])):
        out = tmp_path / f"{name}.json"
        assert main(["calibrate", "vanishing", *paths, "--camera", str(base), "--out", str(out), *extra]) == 0
        heights[name] = CameraModel.from_dict(json.loads(out.read_text())).height_m
    assert heights["plain"] == 1.0  # no width given: the mounting height is the camera file's
    assert heights["width"] == pytest.approx(1.35, rel=0.03)


def test_calibrate_vanishing_reads_frames_spread_over_a_video(tmp_path, capsys):
    """A drive's own video calibrates its camera: --samples frames spread over it, as from images."""
    cam = SMALL_CAMERA.with_changes(pitch_deg=4.0, yaw_deg=1.5)
    video = tmp_path / "drive.mp4"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter.fourcc(*"mp4v"), 30.0, (cam.width, cam.height))
    for i in range(24):
        writer.write(render(cam, Road(four_lines(), phase=1.5 * i, seed=i)))
    writer.release()
    base = tmp_path / "base.json"
    base.write_text(json.dumps(SMALL_CAMERA.with_changes(pitch_deg=0.0).to_dict()))
    out = tmp_path / "van.json"
    argv = ["calibrate", "vanishing", str(video), "--samples", "4", "--camera", str(base), "--out", str(out)]
    assert main(argv) == 0
    assert f"4 frames of {video} (frames 0..23)" in capsys.readouterr().out
    got = CameraModel.from_dict(json.loads(out.read_text()))
    assert got.pitch_deg == pytest.approx(4.0, abs=0.2) and got.yaw_deg == pytest.approx(1.5, abs=0.2)


@pytest.mark.parametrize(
    ("frames", "message"),
    [
        (["drive.mp4", "f.png"], "give one video or images, not both"),
        (["a.mp4", "b.MOV"], "not both or several videos"),
        (["junk.mp4"], "video junk.mp4: cannot be opened"),
        (["junk.mp4", "--samples", "301"], "--samples 301 is outside 1..300"),
    ],
)
def test_calibrate_vanishing_takes_one_readable_video(tmp_path, capsys, monkeypatch, frames, message):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "junk.mp4").write_bytes(b"not a video")
    out = tmp_path / "van.json"
    assert message in _one_line_error(["calibrate", "vanishing", *frames, "--out", str(out)], capsys)
    assert not out.exists()


def test_doctor_reports_versions_providers_and_findings(camera_file, tmp_path, capsys):
    assert main(["doctor", "--json", "--camera", str(camera_file)]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["versions"]["numpy"] and "CPUExecutionProvider" in report["onnxruntime"]["providers"]
    assert report["video"]["ok"] and report["camera"]["ok"]
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    assert main(["doctor", "--camera", str(bad)]) == 1
    captured = capsys.readouterr()
    assert "PROBLEM" in captured.out and "problem with camera" in captured.err


@pytest.mark.onnx
def test_detect_with_an_onnx_model(road_image, tmp_path, capsys):
    from tests.unit.edge.perception.onnx_graphs import const_model
    from tests.unit.edge.perception.test_onnx_backend import _clrnet_pred

    model = const_model(tmp_path / "m.onnx", [1, 3, 320, 800], {"pred": _clrnet_pred()})
    (tmp_path / "m.lane.yaml").write_text("family: clrnet\n")
    assert main(["detect", str(road_image), "--model", str(model), "--json", "--threshold", "0.5"]) == 0
    lanes = json.loads(capsys.readouterr().out)[0]["lanes"]
    assert [ln["confidence"] for ln in lanes] == [0.95, 0.8]


def test_detect_reads_only_the_roi_rows(road_image, camera_file, tmp_path, capsys):
    # Rows below 600 are the nearest few metres: without them the four lines are still there.
    assert main(["detect", str(road_image), "--camera", str(camera_file), "--json", "--roi-bottom", "600"]) == 0
    assert len(json.loads(capsys.readouterr().out)[0]["lanes"]) == 4
    err = _one_line_error(["detect", str(road_image), "--camera", str(camera_file), "--roi-top", "700"], capsys)
    assert "sees no usable road area" in err and "the ROI's image rows" in err
    err = _one_line_error(["detect", str(road_image), "--roi-top", "500", "--roi-bottom", "400"], capsys)
    assert "--roi-top/--roi-bottom: ROI rows 500..400 are empty" in err
    model = tmp_path / "m.onnx"
    err = _one_line_error(["detect", str(road_image), "--model", str(model), "--roi-bottom", "600"], capsys)
    assert "a model reads the crop of its card" in err
    assert "--card needs --model" in _one_line_error(["detect", str(road_image), "--card", "c.yaml"], capsys)


def test_detect_does_not_look_where_the_mask_is_black(road_image, camera_file, tmp_path, capsys):
    mask = np.full((SMALL_CAMERA.height, SMALL_CAMERA.width), 255, np.uint8)
    mask[:, SMALL_CAMERA.width // 2 :] = 0  # the right half: its two lines are not seen
    cv2.imwrite(str(tmp_path / "mask.png"), mask)
    argv = ["detect", str(road_image), "--camera", str(camera_file), "--json"]
    assert main([*argv, "--mask", str(tmp_path / "mask.png")]) == 0
    lanes = json.loads(capsys.readouterr().out)[0]["lanes"]
    assert len(lanes) == 2 and all(u < SMALL_CAMERA.width / 2 for lane in lanes for u, _ in lane["points"])
    cv2.imwrite(str(tmp_path / "small.png"), mask[::2, ::2])
    err = _one_line_error([*argv, "--mask", str(tmp_path / "small.png")], capsys)
    assert f"small.png is 480x360 px but the frames are {SMALL_CAMERA.width}x{SMALL_CAMERA.height} px" in err
    err = _one_line_error([*argv, "--mask", str(tmp_path / "none.png")], capsys)
    assert "none.png: no such file" in err
    onnx = ["detect", str(road_image), "--model", "m.onnx", "--mask", str(tmp_path / "mask.png")]
    err = _one_line_error(onnx, capsys)
    assert "--mask hides pixels from the classical detector" in err


@pytest.mark.slow
def test_calibrate_chessboard_on_the_udacity_photos(data_dir, tmp_path, capsys):
    photos = sorted(str(p) for p in (data_dir / "udacity_advanced_lane_lines" / "camera_cal").glob("*.jpg"))
    out = tmp_path / "cam.json"
    assert main(["calibrate", "chessboard", *photos, "--out", str(out)]) == 0
    printed = capsys.readouterr()
    got = CameraModel.from_dict(json.loads(out.read_text()))
    # Reference (SOURCE.md): fx 1156.5, fy 1151.3, k1 clearly negative, RMS ~1.0 px over 17 photos; here the
    # two 1281x721 photos are skipped (another size), so 15 photos take part.
    assert got.fx == pytest.approx(1156.5, rel=0.01) and got.fy == pytest.approx(1151.3, rel=0.01)
    assert got.dist[0] < -0.2
    rms = float(printed.out.split("RMS reprojection error ")[1].split()[0])
    assert rms < 1.0
    assert "calibration15.jpg" in printed.err and "calibration1.jpg" in printed.err


def _one_line_error(argv, capsys) -> str:
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    return err


@pytest.mark.parametrize(
    ("content", "reason"),
    [
        (b'{"width": "\xff"}', "byte offset 11: not UTF-8 text"),
        (b'{"width": ' + b"9" * 5001 + b"}", "not usable JSON: Exceeds the limit (4300 digits)"),
        (b"[" * 100_000 + b"]" * 100_000, "not usable JSON: nested too deeply"),
    ],
)
def test_detect_names_a_camera_file_that_is_not_json_text(road_image, tmp_path, capsys, content, reason):
    path = tmp_path / "cam.json"
    path.write_bytes(content)
    err = _one_line_error(["detect", str(road_image), "--camera", str(path)], capsys)
    assert f"camera file {path}: {reason}" in err


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"fx": 0.001, "fy": 0.001}, "sees no usable road area"),
        ({"dist": [-5.0, 0.0, 0.0, 0.0, 0.0]}, "sees no usable road area"),
        ({"pitch_deg": -40.0}, "sees no usable road area"),  # the camera looks at the sky
        ({"fx": 1e308, "fy": 1e308}, "exceed 50 times the image's larger side"),
    ],
)
def test_detect_refuses_a_camera_that_sees_no_road(road_image, tmp_path, capsys, change, message):
    path = tmp_path / "cam.json"
    path.write_text(json.dumps(SMALL_CAMERA.to_dict() | change))
    err = _one_line_error(["detect", str(road_image), "--camera", str(path)], capsys)
    assert f"camera file {path}: " in err and message in err


@pytest.mark.parametrize("shape", [(16, 640), (5000, 17)])
def test_detect_on_images_too_small_to_show_road(tmp_path, capsys, shape):
    path = tmp_path / "noise.png"
    cv2.imwrite(str(path), np.random.default_rng(0).integers(0, 255, (*shape, 3), dtype=np.uint8))
    err = _one_line_error(["detect", str(path)], capsys)
    assert f"the camera assumed for {shape[1]}x{shape[0]}" in err and "sees no usable road area" in err


@pytest.mark.parametrize("hfov", ["0", "1", "179.9", "180", "nan"])
def test_hfov_must_be_a_plausible_field_of_view(road_image, tmp_path, capsys, hfov):
    err = _one_line_error(["detect", str(road_image), "--hfov", hfov], capsys)
    assert "--hfov" in err and "outside 10..170 degrees" in err
    out = tmp_path / "van.json"
    err = _one_line_error(["calibrate", "vanishing", str(road_image), "--hfov", hfov, "--out", str(out)], capsys)
    assert "outside 10..170 degrees" in err and not out.exists()


@pytest.mark.parametrize("width", ["0", "1000", "-3", "nan"])
def test_calibrate_vanishing_needs_a_plausible_lane_width(road_image, tmp_path, capsys, width):
    out = tmp_path / "van.json"
    argv = ["calibrate", "vanishing", str(road_image), "--lane-width", width, "--out", str(out)]
    err = _one_line_error(argv, capsys)
    assert "--lane-width" in err and "outside 2..6 m" in err and not out.exists()


@pytest.mark.parametrize(("size", "message"), [("0x0", "--size needs a positive"), ("10x10", "outside 16..16384")])
def test_calibrate_scene_checks_the_size_before_estimating(tmp_path, capsys, size, message):
    out = tmp_path / "scene.json"
    argv = ["calibrate", "scene", "--corners", "700,900 1220,900 1010,760 905,760", "--size", size, "--out", str(out)]
    assert message in _one_line_error(argv, capsys) and not out.exists()
