"""The lane detector of a recorded drive: ``process --model/--threshold/--roi-*/--mask`` on a short
simulated video, and the settings' place in the checkpoint.

A user's ONNX export is stood in for by a constant CLRNet graph whose lanes are two ground lines 3.0 m
apart as the drive's camera sees them; the simulated road's lanes are 3.65 m wide, so the lane width
in the uploads tells which detector made them.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from edge_agent.cli import main
from edge_agent.errors import ConfigError
from edge_agent.geo.enu import LocalFrame
from edge_agent.processing import ProcessingConfig, process_recording
from edge_agent.sources.camera_file import read_camera
from edge_agent.sources.osm import OsmFile
from edge_agent.sources.perceived_video import PerceptionSettings
from edge_agent.uplink.kml import plain_coordinates
from edge_agent.uplink.wire import LaneBoundary, LaneUpload
from tests.unit.edge.perception.onnx_graphs import clrnet_ground_lines, const_model
from tests.unit.edge.short_drive import simulate_short_drive

MODEL_SCORE = 0.9


@pytest.fixture(scope="module")
def drive(tmp_path_factory) -> Path:
    """Five seconds of the built-in scenario at a quarter of the thesis resolution (480x360)."""
    return simulate_short_drive(tmp_path_factory.mktemp("sim"), max_frames=150)


@pytest.fixture(scope="module")
def model(drive, tmp_path_factory) -> Path:
    camera = read_camera(drive / "drive_01" / "camera.json")
    folder = tmp_path_factory.mktemp("model")
    pred = clrnet_ground_lines(camera, [1.5, -1.5], score=MODEL_SCORE, cut=0.5)
    path = const_model(folder / "lanes.onnx", [1, 3, 320, 800], {"pred": pred})
    (folder / "lanes.lane.json").write_text(json.dumps({"family": "clrnet", "input": {"roi": {"cut_top_frac": 0.5}}}))
    return path


def _args(drive: Path, out: Path, *extra: str) -> list[str]:
    d = drive / "drive_01"
    return ["process", "--video", str(d / "video.mp4"), "--gps", str(d / "gps.gpx"), "--camera",
            str(d / "camera.json"), "--osm", str(drive / "map.osm"), "--out", str(out), "--quiet", "--seed", "1",
            *extra]  # fmt: skip


def _lanes(out: Path) -> list[LaneBoundary]:
    bodies = [LaneUpload.model_validate_json(p.read_bytes()) for p in sorted(out.glob("upload-*.json"))]
    return [lane for body in bodies for lane in body.lanes]


def _width_m(lane: LaneBoundary) -> float:
    """Median distance from the left boundary's vertices to the right boundary's nearest vertex."""
    left = np.asarray(plain_coordinates(lane.left_boundary))
    right = np.asarray(plain_coordinates(lane.right_boundary))
    frame = LocalFrame.about(left[:, 0], left[:, 1], left[:, 2])
    a, b = frame.forward_points(left)[:, :2], frame.forward_points(right)[:, :2]
    return float(np.median([np.hypot(*(b - p).T).min() for p in a]))


def test_a_users_model_maps_the_drive(drive, model, tmp_path, capsys):
    assert main(_args(drive, tmp_path / "classical")) == 0
    classical = _lanes(tmp_path / "classical")
    assert main(_args(drive, tmp_path / "onnx", "--model", str(model))) == 0
    onnx = _lanes(tmp_path / "onnx")
    assert classical and onnx
    assert all(abs(_width_m(lane) - 3.65) < 0.15 for lane in classical)  # the simulated road
    assert len(onnx) == 1 and abs(_width_m(onnx[0]) - 3.0) < 0.05  # the model's two lines
    assert onnx[0].left_confidence == pytest.approx(MODEL_SCORE, abs=0.02)


def test_the_threshold_reaches_the_tracker(drive, model, tmp_path, capsys):
    assert main(_args(drive, tmp_path / "out", "--model", str(model), "--threshold", "0.95")) == 0
    assert _lanes(tmp_path / "out") == []
    assert "no lane was observed" in capsys.readouterr().err


def test_roi_rows_reach_the_classical_detector(drive, tmp_path, capsys):
    # Rows 0..170 of the 360 hold only a sliver of road under the horizon (row 166).
    assert main(_args(drive, tmp_path / "out", "--roi-bottom", "170")) == 1
    err = capsys.readouterr().err
    assert "sees no usable road area" in err and "the ROI's image rows" in err and err.count("\n") == 1
    assert not (tmp_path / "out").exists()
    # Rows 0..200 keep 5.5 m and more of the road: the drive is mapped as before.
    assert main(_args(drive, tmp_path / "kept", "--roi-bottom", "200")) == 0
    assert _lanes(tmp_path / "kept")


def _mask(path: Path, hidden_below: int, size: tuple[int, int] = (480, 360)) -> Path:
    image = np.full((size[1], size[0]), 255, np.uint8)
    image[hidden_below:] = 0
    cv2.imwrite(str(path), image)
    return path


def test_a_mask_reaches_the_classical_detector(drive, tmp_path, capsys):
    # Black below row 170, as --roi-bottom 170: a sliver of road under the horizon is left.
    assert main(_args(drive, tmp_path / "out", "--mask", str(_mask(tmp_path / "m.png", 170)))) == 1
    err = capsys.readouterr().err
    assert "the camera sees no usable road area" in err and "where the mask allows" in err and "and the mask" in err
    assert err.count("\n") == 1 and not (tmp_path / "out").exists()
    assert main(_args(drive, tmp_path / "kept", "--mask", str(_mask(tmp_path / "k.png", 200)))) == 0
    assert _lanes(tmp_path / "kept")


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--threshold", "2"], "--threshold 2 is outside 0..1"),
        (["--threshold", "nan"], "--threshold nan is outside 0..1"),
        (["--batch-size", "0"], "--batch-size must be at least 1"),
        (["--card", "lanes.lane.json"], "--card needs --model"),
        (["--roi-top", "400"], "--roi-top/--roi-bottom: ROI rows 400..360 leave nothing of the 360 rows"),
        (["--roi-top", "200", "--roi-bottom", "100"], "ROI rows 200..100 are empty"),
        (["--roi-bottom", "inf"], "ROI rows must be finite numbers"),
        (["--model", "{model}", "--roi-bottom", "300"], "a model reads the crop of its card"),
        (["--model", "missing.onnx"], "model missing.onnx: no such file"),
        (["--mask", "missing.png"], "mask missing.png: no such file"),
        (["--mask", "{small}"], "small.png is 240x180 px but the frames are 480x360 px"),
        (["--model", "{model}", "--mask", "{small}"], "--mask hides pixels from the classical detector"),
    ],
)
def test_detector_option_mistakes_are_one_line(drive, model, tmp_path, capsys, extra, message):
    small = _mask(tmp_path / "small.png", 100, (240, 180))
    extra = [e.replace("{model}", str(model)).replace("{small}", str(small)) for e in extra]
    assert main(_args(drive, tmp_path / "out", *extra)) == 1
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1, err
    assert not (tmp_path / "out").exists()


def test_a_checkpoint_of_other_detector_settings_is_refused(drive, model):
    d = drive / "drive_01"
    osm = OsmFile(drive / "map.osm")
    config = ProcessingConfig(seed=1, chunk_frames=60)

    def run(settings: PerceptionSettings, resume=None):
        return process_recording(d / "video.mp4", d / "gps.gpx", d / "camera.json", osm, config, resume=resume,
                                 perception=settings)  # fmt: skip

    first = next(iter(run(PerceptionSettings(model=model))))
    for other in (PerceptionSettings(), PerceptionSettings(model=model, threshold=0.8)):
        with pytest.raises(ConfigError, match="perception settings changed"):
            next(iter(run(other, first.checkpoint)))
    rest = list(run(PerceptionSettings(model=model), first.checkpoint))
    assert [c.index for c in rest] == [1, 2]


def test_a_changed_model_or_card_file_is_another_setting(model, tmp_path):
    copy = tmp_path / "lanes.onnx"
    copy.write_bytes(model.read_bytes())
    card = tmp_path / "lanes.lane.json"
    card.write_text((model.parent / "lanes.lane.json").read_text())
    before = PerceptionSettings(model=copy).fingerprint()
    assert PerceptionSettings(model=copy).fingerprint() == before
    assert PerceptionSettings(model=copy, threshold=0.5).fingerprint() != before
    card.write_text(json.dumps({"family": "clrnet"}))  # the card found next to the model
    changed_card = PerceptionSettings(model=copy).fingerprint()
    assert changed_card != before
    copy.write_bytes(model.read_bytes() + b"\0")
    assert PerceptionSettings(model=copy).fingerprint() not in (before, changed_card)


def test_a_changed_mask_file_is_another_setting(tmp_path):
    mask = _mask(tmp_path / "m.png", 300)
    before = PerceptionSettings(mask=mask).fingerprint()
    assert PerceptionSettings(mask=mask).fingerprint() == before != PerceptionSettings().fingerprint()
    _mask(mask, 250)
    assert PerceptionSettings(mask=mask).fingerprint() != before
