"""ONNX backend: model cards, preprocessing, the three decoders, and shape checks (small graphs)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from edge_agent.errors import ConfigError, ModelError
from edge_agent.pipeline.onnx.card import ModelCard
from edge_agent.pipeline.onnx.detector import OnnxLaneDetector
from edge_agent.pipeline.onnx.preprocess import input_geometry, preprocess
from edge_agent.sources.model import load_lane_model
from tests.unit.edge.perception.onnx_graphs import clrnet_ground_lines, const_model

pytestmark = pytest.mark.onnx
FRAME = np.zeros((590, 1640, 3), np.uint8)


def _write_card(path: Path, card: dict[str, object]) -> Path:
    path.write_text(json.dumps(card))
    return path


def _logit(p: float) -> tuple[float, float]:
    return 0.0, float(np.log(p / (1 - p)))


def _clrnet_pred() -> np.ndarray:
    pred = np.zeros((1, 192, 78), np.float32)
    pred[0, :, 0:2] = (3.0, -3.0)  # every prior is background ...
    rows = np.arange(72)
    lane = 0.30 + 0.15 * rows / 71  # x from 0.30 (bottom) to 0.45 (top)
    for k, (p, shift, start, length) in enumerate(
        [(0.95, 0.0, 0.0, 1.0), (0.90, 0.005, 0.0, 1.0), (0.80, 0.4, 0.2, 0.5)]
    ):
        pred[0, k, 0:2] = _logit(p)
        pred[0, k, 2] = start
        pred[0, k, 5] = length
        pred[0, k, 6:] = lane + shift
    return pred


@pytest.fixture()
def clrnet(tmp_path: Path):
    model = const_model(tmp_path / "clr.onnx", [1, 3, 320, 800], {"pred": _clrnet_pred()})
    _write_card(tmp_path / "clr.lane.json", {"family": "clrnet"})
    return load_lane_model(model)


def test_clrnet_decoding_scores_nms_and_geometry(clrnet):
    lanes = clrnet.detector().detect([FRAME])[0]
    assert [round(ln.confidence, 2) for ln in lanes] == [0.95, 0.8]  # the near-duplicate is suppressed
    first = lanes[0].points
    np.testing.assert_allclose(first[0], [0.30 * 1640, 590.0], atol=1e-3)  # row 0: the bottom of the frame
    # length 1.0 = 71 strips: rows 0..70 (end = start + length - 1), the last just below the cut line
    np.testing.assert_allclose(first[-1], [(0.30 + 0.15 * 70 / 71) * 1640, 270.0 + 320.0 / 71], atol=1e-3)
    assert len(first) == 71
    third = lanes[1].points  # starts at strip 14, 36 strips long, extended down to the bottom
    assert len(third) == 14 + 36
    assert third[0, 1] == pytest.approx(590.0)


def test_threshold_of_the_card_drops_weak_lanes(tmp_path: Path):
    model = const_model(tmp_path / "m.onnx", [1, 3, 320, 800], {"pred": _clrnet_pred()})
    card = _write_card(tmp_path / "c.json", {"family": "clrnet", "decoder": {"conf_threshold": 0.85}})
    lanes = load_lane_model(model, card).detector().detect([FRAME])[0]
    assert [round(ln.confidence, 2) for ln in lanes] == [0.95]


def test_laneatt_two_dimensional_output_with_probabilities(tmp_path: Path):
    pred = np.zeros((1000, 77), np.float32)
    pred[:, 0] = 1.0
    pred[0, 0:2] = (0.1, 0.9)
    pred[0, 2] = 0.0  # start_y
    pred[0, 4] = 40  # length in rows, not normalised
    pred[0, 5:] = np.linspace(320, 400, 72)  # x in 640-px model pixels
    model = const_model(tmp_path / "att.onnx", [1, 3, 360, 640], {"pred": pred})
    _write_card(tmp_path / "att.lane.yaml", {"family": "laneatt"})
    lanes = load_lane_model(model).detector(batch_size=4).detect([FRAME, FRAME])
    assert len(lanes) == 2 and len(lanes[0]) == 1
    pts = lanes[0][0].points
    assert len(pts) == 40 and lanes[0][0].confidence == pytest.approx(0.9)
    np.testing.assert_allclose(pts[0], [320 / 640 * 1640, 590.0], atol=1e-3)


def test_ufldv2_row_and_column_branches(tmp_path: Path):
    n_cell, n_row = 200, 72
    loc_row = np.zeros((1, n_cell, n_row, 4), np.float32)
    exist_row = np.zeros((1, 2, n_row, 4), np.float32)
    exist_row[0, 0] = 5.0  # absent everywhere ...
    cells = (60 + np.arange(n_row) // 2, 140 - np.arange(n_row) // 2)
    for slot, cell in zip((1, 2), cells, strict=True):
        loc_row[0, cell, np.arange(n_row), slot] = 10.0
        exist_row[0, :, :, slot] = np.array([[0.0], [5.0]])  # ... but slots 1 and 2 on every row anchor
    loc_col = np.zeros((1, 100, 81, 4), np.float32)
    exist_col = np.zeros((1, 2, 81, 4), np.float32)
    exist_col[0, 0] = 5.0
    model = const_model(
        tmp_path / "ufld.onnx",
        [1, 3, 320, 1600],
        {"loc_row": loc_row, "loc_col": loc_col, "exist_row": exist_row, "exist_col": exist_col},
    )
    _write_card(tmp_path / "ufld.lane.json", {"family": "ufldv2"})
    lanes = load_lane_model(model).detector().detect([FRAME])[0]
    assert len(lanes) == 2
    anchors = np.linspace(0.42, 1.0, n_row) * 590
    left = lanes[0].points[np.argsort(lanes[0].points[:, 1])]
    np.testing.assert_allclose(left[:, 1], anchors, atol=1e-3)
    np.testing.assert_allclose(left[:, 0], (cells[0] + 0.5) / (n_cell - 1) * 1640, atol=0.01)
    assert lanes[0].confidence == pytest.approx(1 / (1 + np.exp(-5.0)), abs=1e-4)


def test_outputs_that_do_not_match_the_card_are_refused(tmp_path: Path):
    model = const_model(tmp_path / "bad.onnx", [1, 3, 320, 800], {"pred": np.zeros((1, 192, 77), np.float32)})
    _write_card(tmp_path / "bad.lane.json", {"family": "clrnet"})
    with pytest.raises(ModelError, match=r"output 'pred' has shape \(1, 192, 77\).*clrnet.*\('N', 'N', 78\)"):
        load_lane_model(model)


def test_missing_outputs_and_wrong_input_size_are_refused(tmp_path: Path):
    model = const_model(tmp_path / "u.onnx", [1, 3, 320, 1600], {"loc_row": np.zeros((1, 200, 72, 4), np.float32)})
    _write_card(tmp_path / "u.lane.json", {"family": "ufldv2"})
    with pytest.raises(ModelError, match="no output named 'loc_col'"):
        load_lane_model(model)
    model = const_model(tmp_path / "c.onnx", [1, 3, 288, 800], {"pred": _clrnet_pred()})
    _write_card(tmp_path / "c.lane.json", {"family": "clrnet"})
    with pytest.raises(ModelError, match="height is 288, the card says 320"):
        load_lane_model(model)


def test_model_files_and_cards_that_cannot_be_used(tmp_path: Path):
    with pytest.raises(ModelError, match="no such file"):
        load_lane_model(tmp_path / "none.onnx")
    (tmp_path / "junk.onnx").write_bytes(b"not a model")
    with pytest.raises(ModelError, match="no model card next to it"):
        load_lane_model(tmp_path / "junk.onnx")
    _write_card(tmp_path / "junk.lane.json", {"family": "clrnet"})
    with pytest.raises(ModelError, match="not a usable ONNX model"):
        load_lane_model(tmp_path / "junk.onnx")
    (tmp_path / "junk.lane.json").write_text("{not json")
    with pytest.raises(ModelError, match="not valid JSON"):
        load_lane_model(tmp_path / "junk.onnx")


@pytest.mark.parametrize(
    ("name", "content", "message"),
    [
        ("m.lane.yaml", b'family: clrnet\ninput: {color: "\xff"}\n', "not UTF-8 text"),
        ("m.lane.json", b'{"family": "\xe9"}', "not UTF-8 text"),
        ("m.lane.json", b"[" * 100_000 + b"]" * 100_000, "not usable JSON: nested too deeply"),
        ("m.lane.yaml", b"[" * 100_000 + b"]" * 100_000, "not usable YAML: nested too deeply"),
        ("m.lane.yaml", b"family: " + b"1" * 5001, "not usable YAML: Exceeds the limit"),
    ],
)
def test_card_files_that_are_not_text_of_their_format(tmp_path: Path, name: str, content: bytes, message: str):
    from edge_agent.sources.model import load_card

    (tmp_path / name).write_bytes(content)
    with pytest.raises(ModelError, match=f"model card .*{name}: .*{message}"):
        load_card(tmp_path / name)


@pytest.mark.parametrize(
    ("card", "message"),
    [
        ({"family": "yolo"}, "family must be one of"),
        ({"family": "clrnet", "inptu": {}}, "unknown key"),
        ({"family": "clrnet", "input": {"std": [1, 0, 1]}}, "std must be positive"),
        ({"family": "clrnet", "input": {"roi": {"mode": "middle"}}}, "roi.mode"),
        ({"family": "clrnet", "decoder": {"conf_threshold": 2}}, "outside 0..1"),
        ({"family": "ufldv2", "outputs": {"loc": "x"}}, "unknown key"),
        # Values of the wrong type are ModelErrors too, not TypeErrors or silent truncations.
        ({"family": "clrnet", "input": {"roi": 5}}, r"input\.roi must be a mapping"),
        ({"family": "clrnet", "input": {"roi": {"cut_top_frac": "abc"}}}, r"roi\.cut_top_frac must be a finite"),
        ({"family": "clrnet", "decoder": {"conf_threshold": "abc"}}, r"conf_threshold must be a finite number"),
        ({"family": "clrnet", "decoder": {"nms_thres_px": "abc"}}, r"nms_thres_px must be a finite number"),
        ({"family": "clrnet", "decoder": {"nms_thres_px": -1}}, r"nms_thres_px must be positive"),
        ({"family": "clrnet", "input": {"std": [float("nan"), 1, 1]}}, r"std must be a list of 3 finite numbers"),
        ({"family": "clrnet", "input": {"mean": [float("nan"), 0, 0]}}, r"mean must be a list of 3 finite numbers"),
        ({"family": "clrnet", "input": {"std": [0.2, float("inf"), 1]}}, r"std must be a list of 3 finite numbers"),
        ({"family": "clrnet", "input": {"hw": [320.7, 800]}}, r"hw must be a list of 2 integers"),
        ({"family": "clrnet", "input": {"scale": float("inf")}}, r"scale must be a positive number"),
        ({"family": "clrnet", "decoder": {"length_normalised": "yes"}}, r"length_normalised must be true or false"),
    ],
)
def test_card_validation(card, message):
    with pytest.raises(ModelError, match=message):
        ModelCard.from_dict(card)


def test_preprocessing_follows_the_card():
    frame = np.zeros((590, 1640, 3), np.uint8)
    frame[:270] = (255, 0, 0)  # blue above the CLRNet cut line: must not be seen
    frame[270:, :, 2] = 200  # red below
    clr = ModelCard.from_dict({"family": "clrnet"}).input
    tensor, _ = preprocess([frame], clr)
    assert tensor.shape == (1, 3, 320, 800)
    np.testing.assert_allclose(tensor[0, :, 10, 10], [0.0, 0.0, 200 / 255], atol=1e-6)  # BGR, /255, no mean
    ufld = ModelCard.from_dict({"family": "ufldv2"}).input
    tensor, geometry = preprocess([frame], ufld)
    assert tensor.shape == (1, 3, 320, 1600)
    expected_r = (200 / 255 - 0.485) / 0.229  # RGB order with ImageNet mean/std
    assert tensor[0, 0, -1, 5] == pytest.approx(expected_r, rel=1e-5)
    # The bottom 320 of 533 resized rows: model row 0 is 40 % down the frame.
    assert geometry.model_rows_to_box(np.array([0.0]))[0] == pytest.approx(0.4)
    boxed = ModelCard.from_dict({"family": "laneatt", "input": {"roi": {"box_px": [100, 50, 900, 550]}}}).input
    np.testing.assert_allclose(
        input_geometry(boxed, 1640, 590).to_source(np.array([0.5]), np.array([1.0])), [[500, 550]]
    )


class _FakeSession:
    """A session with symbolic shapes whose outputs turn out wrong at run time."""

    class _Info:
        def __init__(self, name, shape):
            self.name, self.shape = name, shape

    def __init__(self, out_shape):
        self.out_shape = out_shape
        self.calls = []

    def get_inputs(self):
        return [self._Info("input", ["batch", 3, 320, 800])]

    def get_outputs(self):
        return [self._Info("pred", ["batch", "priors", 78])]

    def run(self, names, feed):
        self.calls.append(feed["input"].shape[0])
        return [np.zeros((feed["input"].shape[0], *self.out_shape[1:]), np.float32)]


def test_batches_are_split_and_runtime_shapes_checked():
    card = ModelCard.from_dict({"family": "clrnet"})
    session = _FakeSession((1, 192, 78))
    out = OnnxLaneDetector(session, card, batch_size=2).detect([FRAME] * 5)
    assert len(out) == 5 and session.calls == [2, 2, 1]
    with pytest.raises(ModelError, match="has shape"):
        OnnxLaneDetector(_FakeSession((1, 192, 60)), card).detect([FRAME])


def test_a_fixed_batch_export_gets_a_padded_last_batch(tmp_path: Path):
    """onnxruntime refuses any other batch than the graph's own; five frames with batch 4 are 4 + 1 + 3 copies."""
    model = const_model(tmp_path / "b4.onnx", [4, 3, 320, 800], {"pred": np.repeat(_clrnet_pred(), 4, axis=0)})
    _write_card(tmp_path / "b4.lane.json", {"family": "clrnet"})
    detector = load_lane_model(model).detector(batch_size=1)
    assert detector.batch_size == 4
    out = detector.detect([FRAME] * 5)
    assert len(out) == 5 and all([round(ln.confidence, 2) for ln in lanes] == [0.95, 0.8] for lanes in out)


def test_model_lanes_become_tracked_vehicle_frame_boundaries(tmp_path: Path):
    from edge_agent.pipeline.perception import Perception, PerceptionConfig
    from tests.unit.edge.perception.synthetic_road import SMALL_CAMERA as cam

    cut = 0.5  # the model sees the lower half of the 960x720 frame
    pred = clrnet_ground_lines(cam, [1.825, -1.825], score=0.9, cut=cut)
    model = const_model(tmp_path / "m.onnx", [1, 3, 320, 800], {"pred": pred})
    card = _write_card(tmp_path / "m.lane.json", {"family": "clrnet", "input": {"roi": {"cut_top_frac": cut}}})
    lm = load_lane_model(model, card)
    perception = Perception(cam, PerceptionConfig(detector="onnx"), session=lm.session, card=lm.card)
    frames = [(i, i / 30, np.zeros((cam.height, cam.width, 3), np.uint8)) for i in range(6)]
    out = list(perception.run(frames))
    last = out[-1].boundaries
    assert [b.slot for b in last] == [-1, 1]
    np.testing.assert_allclose([b.boundary.c for b in last], [1.825, -1.825], atol=0.03)
    # five hits in the last five frames: the track confidence is the model score
    assert all(b.boundary.confidence == pytest.approx(0.9, abs=0.01) for b in last)
    assert not perception.takes_luma  # a model reads colour: a luma frame is refused
    with pytest.raises(ConfigError, match="expected a BGR frame"):
        perception.step(6, 0.2, np.zeros((cam.height, cam.width), np.uint8))
