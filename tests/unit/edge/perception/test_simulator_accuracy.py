"""Perception on simulator video (edge-agent simulate): lateral accuracy, slots, lane changes.

The drives are rendered here with the simulator's Python API (docs/simulator.md), from the built-in
scenario: two drives at the scenario's full resolution (1920x1440, first 150 frames), and one
half-resolution drive on a shortened road with a lane change.  Each drive carries its truth:
``frames.npz`` (true lateral offsets of the boundaries at 5..30 m in the true vehicle frame),
``camera_true.json`` and the nominal ``camera.json``.  A last, quarter-resolution drive checks that a
recording resumed in the middle reports what an uninterrupted run reports.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.unit.edge.perception.sim_scoring import mounting_error_rms, read_camera, score_drive

pytestmark = pytest.mark.slow


def _simulate(out: Path, changes: dict[tuple[str, str], object], max_frames: int | None = None) -> list[Path]:
    from edge_agent.sim.runner import simulate
    from edge_agent.sim.scenario import load_scenario, validate_scenario

    data = load_scenario(None).model_dump(by_alias=True)
    for (section, key), value in changes.items():
        data[section][key] = value
    simulate(validate_scenario(data, "perception-test"), out, max_frames=max_frames)
    return sorted(p for p in out.glob("drive_*") if p.is_dir())


@pytest.fixture(scope="module")
def full_resolution_drives(tmp_path_factory) -> list[Path]:
    return _simulate(tmp_path_factory.mktemp("sim_full"), {("drives", "count"): 2}, max_frames=150)


@pytest.fixture(scope="module")
def lane_change_drive(tmp_path_factory) -> Path:
    drives = _simulate(
        tmp_path_factory.mktemp("sim_lc"),
        {
            ("drives", "count"): 1,
            ("drives", "lane_change_probability"): 1.0,
            ("drives", "speed_mps"): [22.0, 25.0],
            ("drives", "lane_change_duration_s"): [4.0, 5.0],
            ("road", "end_m"): 1500.0,
            ("camera", "scale"): 0.5,
        },
    )
    truth = np.load(drives[0] / "truth" / "frames.npz")
    assert len(set(truth["host_lane"].tolist())) == 2, "the scenario drew no lane change"
    return drives[0]


def test_true_calibration_lateral_rms_within_ten_centimetres(full_resolution_drives):
    scores = [score_drive(d, "true") for d in full_resolution_drives]
    total = scores[0].merged(scores[1])
    print(
        f"true calibration: lateral RMS {total.rms:.3f} m at 5-30 m over {len(total.errors)} samples, "
        f"host boundaries found {total.host_rate:.3f}, slots right {total.slot_accuracy:.3f}"
    )
    assert total.rms <= 0.10
    assert total.host_rate >= 0.95 and total.slot_accuracy >= 0.98
    assert all(s.lane_changes == [] for s in scores)  # these stretches have no lane change


def test_nominal_calibration_degrades_as_the_mounting_error_predicts(full_resolution_drives):
    for drive in full_resolution_drives:
        nominal = score_drive(drive, "nominal")
        true = score_drive(drive, "true")
        geometric = mounting_error_rms(drive)
        print(
            f"{drive.name}: nominal {nominal.rms:.3f} m, true {true.rms:.3f} m, mounting error alone {geometric:.3f} m"
        )
        assert nominal.rms > true.rms
        # The detector adds little to what the wrong calibration itself causes.
        assert abs(nominal.rms - geometric) <= 0.05 + true.rms


def test_a_drive_calibrated_from_its_own_video_loses_most_of_the_mounting_error(full_resolution_drives):
    """``process --refine-mounting --lane-width 3.65`` (the scenario's lanes; ``calibrate vanishing
    video.mp4`` finds the same): pitch and yaw from the drive's own frames and the height from its host
    lane take the drives' mounting errors (0.3° and 3 cm drawn) out of the nominal camera, and the
    error with it."""
    from edge_agent.sources.mounting import refine_mounting
    from edge_agent.sources.video import VideoSource

    for drive in full_resolution_drives:
        nominal, true = read_camera(drive / "camera.json"), read_camera(drive / "truth" / "camera_true.json")
        refinement = refine_mounting(VideoSource(drive / "video.mp4"), nominal, 3.65)
        assert refinement.refined
        found = refinement.camera
        scores = {name: score_drive(drive, name) for name in ("true", "nominal")}
        scores["calibrated"] = score_drive(drive, camera=found)
        print(
            f"{drive.name}: pitch {found.pitch_deg:.3f} (true {true.pitch_deg:.3f}, nominal {nominal.pitch_deg:.2f}), "
            f"yaw {found.yaw_deg:.3f} ({true.yaw_deg:.3f}), height {found.height_m:.4f} ({true.height_m:.4f}); "
            + ", ".join(f"{name} {s.rms:.3f} m" for name, s in scores.items())
        )
        assert found.pitch_deg == pytest.approx(true.pitch_deg, abs=0.1)
        assert found.yaw_deg == pytest.approx(true.yaw_deg, abs=0.1)
        assert found.height_m == pytest.approx(true.height_m, abs=0.015)
        assert scores["calibrated"].rms <= min(scores["true"].rms + 0.05, scores["nominal"].rms / 2)


def test_lane_change_is_detected_once_and_slots_follow(lane_change_drive):
    truth = np.load(lane_change_drive / "truth" / "frames.npz")
    host = truth["host_lane"]
    crossing = int(np.flatnonzero(np.diff(host))[0]) + 1
    direction = -1 if host[crossing] < host[crossing - 1] else 1  # lane 1 is leftmost: a lower index is left
    score = score_drive(lane_change_drive, "true")
    print(
        f"lane change: truth at frame {crossing} ({direction:+d}), reported {score.lane_changes}; "
        f"RMS {score.rms:.3f} m, slots right {score.slot_accuracy:.3f}"
    )
    assert len(score.lane_changes) == 1
    frame, sign = score.lane_changes[0]
    assert sign == direction and abs(frame - crossing) <= 15
    assert score.slot_accuracy >= 0.97 and score.host_rate >= 0.95
    assert score.rms <= 0.10


@pytest.fixture(scope="module")
def short_drive(tmp_path_factory) -> Path:
    """A quarter-resolution drive of 300 frames (the daemon's resume test uses the same)."""
    from edge_agent.sim.runner import simulate
    from edge_agent.sim.scenario import load_scenario, validate_scenario

    data = load_scenario(None).model_dump(by_alias=True)
    data["drives"]["count"] = 1
    data["seed"] = 3
    data["camera"]["scale"] = 0.25
    out = tmp_path_factory.mktemp("sim_resume")
    simulate(validate_scenario(data, "resume"), out, max_frames=300)
    return Path(out) / "drive_01"


def test_a_resumed_recording_reports_what_an_uninterrupted_run_reports(short_drive):
    """Processing resumes a recording 60 frames before the chunk it restarts (sources/perceived_video.py);
    from the chunk on, the same boundaries must be reported as without the interruption.  The full
    search's random draws therefore depend on the frame, not on the searches before it."""
    from edge_agent.pipeline.perception import Perception
    from edge_agent.sources.video import VideoSource

    camera = read_camera(short_drive / "camera.json")
    frames = list(VideoSource(short_drive / "video.mp4", camera).frames())
    whole = {f.frame_index: f for f in Perception(camera).run(frames)}
    resumed = {f.frame_index: f for f in Perception(camera).run(frames[40:])}
    differ = [
        i
        for i in range(100, len(frames))
        if [b.slot for b in whole[i].boundaries] != [b.slot for b in resumed[i].boundaries]
    ]
    assert differ == []
