"""The camera's mounting refined from a drive's own video (edge_agent.sources.mounting, ``process
--refine-mounting``): what it recovers on a simulated drive, and when it keeps the camera file."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from edge_agent.cli import main
from edge_agent.sources.mounting import refine_mounting
from edge_agent.sources.video import VideoSource
from tests.unit.edge.perception.sim_scoring import read_camera

pytestmark = pytest.mark.slow


def _simulated(out: Path, max_frames: int | None) -> Path:
    """The default scenario's first drive at half resolution (the demo's), mounted off the nominal
    camera file as the scenario draws it."""
    from edge_agent.sim.runner import simulate
    from edge_agent.sim.scenario import load_scenario, validate_scenario

    data = load_scenario(None).model_dump(by_alias=True)
    data["drives"]["count"] = 1
    data["camera"]["scale"] = 0.5
    simulate(validate_scenario(data, "mounting-test"), out, max_frames=max_frames)
    return out / "drive_01"


@pytest.fixture(scope="module")
def drive(tmp_path_factory) -> Path:
    """Its first 240 frames (8 s)."""
    return _simulated(tmp_path_factory.mktemp("sim_mounting"), 240)


@pytest.fixture(scope="module")
def whole_drive(tmp_path_factory) -> Path:
    """All of it: 1129 frames, 38 s, a straight into a curve of about 600 m."""
    return _simulated(tmp_path_factory.mktemp("sim_mounting_whole"), None)


def test_the_mounting_is_recovered_from_the_drive(drive):
    nominal, true = read_camera(drive / "camera.json"), read_camera(drive / "truth" / "camera_true.json")
    assert abs(nominal.pitch_deg - true.pitch_deg) > 0.1  # there is something to recover
    found = refine_mounting(VideoSource(drive / "video.mp4"), nominal, 3.65)
    assert found.refined and "mounting from 30 frames of the video" in found.note and "host lane 3.6" in found.note
    assert "yaw from the vanishing point: 8 s of video is too short" in found.note
    assert found.camera.pitch_deg == pytest.approx(true.pitch_deg, abs=0.1)
    assert found.camera.yaw_deg == pytest.approx(true.yaw_deg, abs=0.1)
    assert found.camera.height_m == pytest.approx(true.height_m, abs=0.015)
    assert (found.camera.fx, found.camera.dist) == (nominal.fx, nominal.dist)  # the intrinsics are the file's
    without_width = refine_mounting(VideoSource(drive / "video.mp4"), nominal, None)
    assert without_width.camera.height_m == nominal.height_m and "height from the camera file" in without_width.note


def test_over_a_whole_drive_the_yaw_comes_from_the_host_lines_heading(whole_drive):
    """The curve moves the vanishing point sideways, and its yaw is 0.28° off; the host lines' heading
    at the car, which averages to zero while the car keeps its lane, brings it within 0.1°."""
    from edge_agent.pipeline.vanishing import VanishingOptions, estimate_from_frames

    drive = whole_drive
    nominal, true = read_camera(drive / "camera.json"), read_camera(drive / "truth" / "camera_true.json")
    found = refine_mounting(VideoSource(drive / "video.mp4"), nominal, 3.66)
    assert found.refined and "yaw from the host lines' heading" in found.note
    assert found.camera.yaw_deg == pytest.approx(true.yaw_deg, abs=0.1)
    frames = [image for _, image in VideoSource(drive / "video.mp4").sample(30)]
    by_vanishing_point = estimate_from_frames(frames, nominal, VanishingOptions(lane_width_m=3.66)).camera
    assert abs(by_vanishing_point.yaw_deg - true.yaw_deg) > 0.2


def test_calibrate_vanishing_on_a_drive_takes_the_yaw_from_the_headings_too(whole_drive, tmp_path, capsys):
    out = tmp_path / "camera.json"
    argv = ["calibrate", "vanishing", str(whole_drive / "video.mp4"), "--camera", str(whole_drive / "camera.json"),
            "--lane-width", "3.66", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    assert "; yaw from the host lines' heading" in capsys.readouterr().out
    true = read_camera(whole_drive / "truth" / "camera_true.json")
    assert read_camera(out).yaw_deg == pytest.approx(true.yaw_deg, abs=0.1)


def test_a_video_without_a_road_keeps_the_camera_file(drive, tmp_path):
    nominal = read_camera(drive / "camera.json")
    video = tmp_path / "grey.mp4"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter.fourcc(*"mp4v"), 30.0, (nominal.width, nominal.height))
    for i in range(40):
        writer.write(np.full((nominal.height, nominal.width, 3), 100 + i, np.uint8))
    writer.release()
    found = refine_mounting(VideoSource(video), nominal, 3.65)
    assert not found.refined and found.camera == nominal
    assert found.note.startswith("mounting kept from the camera file: found no vanishing point")


def test_a_mounting_far_from_the_camera_file_is_not_trusted(drive):
    """A camera file pitched 9° where the video shows about 3°: a misreading is likelier than a camera
    moved by 6°, so the file is kept and the note says what the video showed."""
    tilted = read_camera(drive / "camera.json").with_changes(pitch_deg=9.0)
    found = refine_mounting(VideoSource(drive / "video.mp4"), tilted, None)
    assert not found.refined and found.camera == tilted
    assert "too far from it to trust" in found.note and "the video shows pitch 2." in found.note


def test_process_refines_the_mounting_and_says_so(drive, tmp_path, capsys):
    map_osm = drive.parent / "map.osm"
    argv = ["process", "--video", str(drive / "video.mp4"), "--gps", str(drive / "gps.gpx"),
            "--camera", str(drive / "camera.json"), "--osm", str(map_osm), "--quiet", "--seed", "7"]  # fmt: skip
    assert main([*argv, "--out", str(tmp_path / "plain")]) == 0
    assert "mounting" not in capsys.readouterr().err
    assert main([*argv, "--out", str(tmp_path / "refined"), "--refine-mounting", "--lane-width", "3.65"]) == 0
    err = capsys.readouterr().err
    assert err.count("edge-agent process: mounting from 30 frames of the video: pitch ") == 1, err

    def bodies(folder: Path) -> list[dict]:
        return [json.loads(p.read_text()) for p in sorted(folder.glob("upload-*.json"))]

    plain, refined = bodies(tmp_path / "plain"), bodies(tmp_path / "refined")
    assert plain and refined and all(b["lanes"] for b in plain + refined)
    # The same privacy draws (--seed): only the camera differs, and the lines moved with it.
    assert [b["lanes"] for b in plain] != [b["lanes"] for b in refined]


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (
            ["--lane-width", "3.65"],
            "--lane-width sets the height the mounting refinement finds: it needs --refine-mounting",
        ),
        (["--refine-mounting", "--lane-width", "9"], "--lane-width 9 is outside 2..6 m"),
    ],
)
def test_process_mounting_options_are_checked_first(drive, tmp_path, capsys, extra, message):
    argv = ["process", "--video", str(drive / "video.mp4"), "--gps", str(drive / "gps.gpx"),
            "--camera", str(drive / "camera.json"), "--osm", str(drive.parent / "map.osm"),
            "--out", str(tmp_path / "out"), *extra]  # fmt: skip
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and not (tmp_path / "out").exists()


def test_the_refinement_waits_for_the_first_frame_asked_for(drive):
    """``process_recording`` reads the GNSS log and the roads after making its video source: a bad one
    must fail before the video is grabbed through for the mounting."""
    from edge_agent.sources.perceived_video import PerceptionSettings, VideoPerception

    source = VideoPerception(
        drive / "video.mp4", read_camera(drive / "camera.json"), settings=PerceptionSettings(refine_mounting=True)
    )
    assert source.mounting is None
    next(iter(source.frames(0, 1)))
    assert source.mounting is not None and source.mounting.startswith("mounting from 30 frames of the video")
