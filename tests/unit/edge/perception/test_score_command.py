"""edge-agent score: detections against TuSimple and CULane labels, through the CLI entry point."""

from __future__ import annotations

import io
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from edge_agent.cli import main
from tests.unit.edge.perception.test_real_data_accuracy import culane_score, culane_unique_images, tusimple_score

ROWS = list(range(100, 210, 10))  # 11 label rows


def _vertical(x: float, confidence: float) -> dict[str, object]:
    return {"points": [[x, 205.0], [x, 95.0]], "confidence": confidence}


def _write(path: Path, payload: object) -> Path:
    path.write_text(json.dumps(payload))
    return path


@pytest.fixture()
def tusimple(tmp_path: Path) -> tuple[Path, Path]:
    """Two labelled frames of two vertical lanes (x = 300 and 600), and detections of them."""
    labels = tmp_path / "label_data.json"
    lanes = [[300] * len(ROWS), [600] * len(ROWS), [-2] * len(ROWS)]  # an empty lane: ignored
    labels.write_text(
        "\n".join(json.dumps({"lanes": lanes, "h_samples": ROWS, "raw_file": f"clips/{k}/20.jpg"}) for k in "ab") + "\n"
    )
    # Frame a: one confident lane exactly on the label, one weak lane 10 px off (within 20 px);
    # frame b: nothing.
    detections = _write(
        tmp_path / "det.json",
        [
            {"image": "root/clips/a/20.jpg", "lanes": [_vertical(300, 0.9), _vertical(610, 0.4)]},
            {"image": "root/clips/b/20.jpg", "lanes": []},
        ],
    )
    return detections, labels


def test_tusimple_accuracy_fp_fn_per_threshold(tusimple, capsys):
    detections, labels = tusimple
    argv = ["score", str(detections), "--tusimple", str(labels), "--threshold", "0", "--threshold", "0.5", "--json"]
    assert main(argv) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["metric"] == "tusimple" and result["frames"] == 2 and result["labelled"] == 2
    every, strict = result["rows"]
    # Frame a: both lanes right (1.0); frame b: none (0.0).  At 0.5 frame a keeps one lane of two.
    assert every["accuracy"] == pytest.approx(0.5) and every["fn"] == pytest.approx(0.5)
    assert every["per_frame"] == [1.0, 0.0] and result["images"] == ["root/clips/a/20.jpg", "root/clips/b/20.jpg"]
    assert strict["accuracy"] == pytest.approx(0.25) and strict["fn"] == pytest.approx(0.75)
    assert strict["fp"] == 0.0


def test_tusimple_labels_at_another_size_scale_the_detections(tmp_path, capsys):
    """Images at 320x180 and labels at 640x360: a lane at x 150 in the image is the label's x 300."""
    image = tmp_path / "clips" / "a" / "20.jpg"
    image.parent.mkdir(parents=True)
    cv2.imwrite(str(image), np.zeros((180, 320, 3), np.uint8))
    labels = tmp_path / "labels.json"
    labels.write_text(json.dumps({"lanes": [[300] * len(ROWS)], "h_samples": ROWS, "raw_file": "clips/a/20.jpg"}))
    lane = {"points": [[150.0, 103.0], [150.0, 47.0]], "confidence": 0.8}
    detections = _write(tmp_path / "det.json", [{"image": str(image), "lanes": [lane]}])
    assert main(["score", str(detections), "--tusimple", str(labels), "--label-size", "640x360", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["rows"][0]["accuracy"] == pytest.approx(1.0)
    assert main(["score", str(detections), "--tusimple", str(labels), "--json"]) == 0  # unscaled: 150 px off
    assert json.loads(capsys.readouterr().out)["rows"][0]["accuracy"] == 0.0


def test_detections_from_standard_input(tusimple, capsys, monkeypatch):
    detections, labels = tusimple
    monkeypatch.setattr("sys.stdin", io.StringIO(detections.read_text()))
    assert main(["score", "-", "--tusimple", str(labels)]) == 0
    out = capsys.readouterr().out
    assert "TuSimple, 2 frames (2 labelled), every lane: accuracy 0.500, FP 0.000, FN 0.500" in out


def _culane_frame(folder: Path, name: str, label: str) -> Path:
    image = folder / f"{name}.jpg"
    cv2.imwrite(str(image), np.zeros((200, 400, 3), np.uint8))
    image.with_suffix(".lines.txt").write_text(label)
    return image


def test_culane_precision_recall_f1_and_repeated_labels(tmp_path, capsys):
    line_a = "100 200 150 100 200 0\n"
    line_b = "300 200 280 100 260 0\n"
    first = _culane_frame(tmp_path, "00000", line_a + line_b)
    again = _culane_frame(tmp_path, "00090", line_a + line_b)  # a stationary stretch: the same label
    empty = _culane_frame(tmp_path, "00180", "")
    on_a = {"points": [[100, 200], [150, 100], [200, 0]], "confidence": 0.9}
    stray = {"points": [[390, 200], [390, 0]], "confidence": 0.6}
    detections = _write(
        tmp_path / "det.json",
        [
            {"image": str(first), "lanes": [on_a, stray]},
            {"image": str(again), "lanes": [on_a]},
            {"image": str(empty), "lanes": [stray]},
        ],
    )
    assert main(["score", str(detections), "--culane", "--threshold", "0.75", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    (row,) = result["rows"]
    assert (row["tp"], row["fp"], row["fn"]) == (2, 0, 2)
    assert result["images"] == [str(first), str(again), str(empty)]
    assert row["per_frame"] == [[1, 0, 1], [1, 0, 1], [0, 0, 0]]  # the stray lane is below 0.75
    assert main(["score", str(detections), "--culane", "--unique-labels", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["images"] == [str(first), str(empty)] and result["detected"] == 3
    assert result["rows"][0]["per_frame"] == [[1, 1, 1], [0, 1, 0]]
    assert main(["score", str(detections), "--culane", "--unique-labels"]) == 0
    out = capsys.readouterr().out
    # 00090 repeats 00000's label and is left out; the empty label of 00180 is a frame without lanes.
    assert "CULane, 2 frames, every lane: precision 0.333, recall 0.500, F1 0.400 (TP 1, FP 2, FN 1)" in out


@pytest.mark.parametrize(
    ("payload", "message"),
    [
        ({"image": "x"}, "must be a JSON list"),
        ([{"lanes": []}], "[0]: must be an object with an image path"),
        ([{"image": "clips/a/20.jpg"}], "[0]: lanes must be a list"),
        ([{"image": "clips/a/20.jpg", "lanes": [{"points": [[1, 2, 3]], "confidence": 0.5}]}], "lanes[0].points"),
        ([{"image": "clips/a/20.jpg", "lanes": [{"points": [[1, 2]], "confidence": 1.5}]}], "confidence: must be"),
        ([{"image": "clips/a/20.jpg", "lanes": [{"points": [[1, True]], "confidence": 0.5}]}], "lanes[0].points"),
        ([{"image": "clips/zz/20.jpg", "lanes": []}], "matches no raw_file"),
        ([{"image": "clips/a/20.jpg", "lanes": []}] * 2, "appears more than once"),
        ([], "holds no images to score"),
    ],
)
def test_bad_detections_are_named(tusimple, tmp_path, capsys, payload, message):
    _, labels = tusimple
    detections = _write(tmp_path / "bad.json", payload)
    assert main(["score", str(detections), "--tusimple", str(labels)]) == 1
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_non_finite_coordinates_are_refused(tusimple, tmp_path, capsys):
    _, labels = tusimple
    detections = tmp_path / "nan.json"  # Python's json reads NaN; it is no coordinate
    detections.write_text('[{"image": "clips/a/20.jpg", "lanes": [{"points": [[NaN, 2]], "confidence": 0.5}]}]')
    assert main(["score", str(detections), "--tusimple", str(labels)]) == 1
    assert "lanes[0].points" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("line", "message"),
    [
        ('{"lanes": [[1, 2]], "h_samples": [1, 2, 3], "raw_file": "a.jpg"}', "line 2: lanes[0] has 2 values for 3"),
        ('{"lanes": [], "h_samples": [1]}', "line 2: has no 'raw_file'"),
        ('{"lanes": [["x"]], "h_samples": [1], "raw_file": "a.jpg"}', "line 2: lanes[0]: must be a list of finite"),
        ("[1, 2]", "line 2: must be a JSON object"),
        ("{oops", "line 2, column 2: not valid JSON"),
    ],
)
def test_bad_tusimple_labels_are_named(tusimple, capsys, line, message):
    detections, labels = tusimple
    labels.write_text(labels.read_text().splitlines()[0] + "\n" + line + "\n")
    assert main(["score", str(detections), "--tusimple", str(labels)]) == 1
    assert message in capsys.readouterr().err


def test_culane_frames_need_their_label_files(tmp_path, capsys):
    image = _culane_frame(tmp_path, "00000", "1 2 3\n")
    detections = _write(tmp_path / "det.json", [{"image": str(image), "lanes": []}])
    assert main(["score", str(detections), "--culane"]) == 1
    assert "00000.lines.txt: line 1 has an odd number of coordinates" in capsys.readouterr().err
    image.with_suffix(".lines.txt").unlink()
    assert main(["score", str(detections), "--culane"]) == 1
    assert f"label file {image.with_suffix('.lines.txt')} (of {image}): cannot read it" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--culane", "--label-size", "1640x590"], "--label-size is for --tusimple"),
        (["--culane", "--threshold", "1.5"], "--threshold 1.5 is outside 0..1"),
        (["--tusimple", "labels.json", "--unique-labels"], "--unique-labels is for --culane"),
        (["--tusimple", "labels.json", "--label-size", "big"], "is not WIDTHxHEIGHT"),
    ],
)
def test_option_mistakes(tusimple, capsys, extra, message):
    detections, labels = tusimple
    extra = [str(labels) if e == "labels.json" else e for e in extra]
    assert main(["score", str(detections), *extra]) == 1
    assert message in capsys.readouterr().err


def _detect(images: list[Path], tmp_path: Path, capsys, *extra: str) -> Path:
    assert main(["detect", *map(str, images), "--json", "--threshold", "0", *extra]) == 0
    return _write(tmp_path / "det.json", json.loads(capsys.readouterr().out))


def _rows(capsys) -> list[dict[str, float]]:
    return list(json.loads(capsys.readouterr().out)["rows"])


@pytest.mark.slow
def test_detect_then_score_gives_the_accuracy_tests_figures(data_dir, tmp_path, capsys):
    """The commands' route (detect --json, then score) and the library's give the same figures."""
    root = data_dir / "tusimple_512x288"
    labels = root / "label_data_1280x720_original.json"
    images = [root / json.loads(line)["raw_file"] for line in labels.read_text().splitlines()]
    detections = _detect(images, tmp_path, capsys)
    argv = ["score", str(detections), "--tusimple", str(labels), "--label-size", "1280x720", "--json"]
    assert main([*argv, "--threshold", "0.75", "--threshold", "0.5"]) == 0
    library = tusimple_score(data_dir, (0.75, 0.5))
    for row, t in zip(_rows(capsys), (0.75, 0.5), strict=True):
        assert row["accuracy"] == pytest.approx(library[t].accuracy)
        assert row["fp"] == pytest.approx(library[t].fp) and row["fn"] == pytest.approx(library[t].fn)

    detections = _detect(culane_unique_images(data_dir), tmp_path, capsys, "--hfov", "70")
    assert main(["score", str(detections), "--culane", "--threshold", "0.75", "--threshold", "0.5", "--json"]) == 0
    library_cu, n = culane_score(data_dir, (0.75, 0.5))
    assert n == 33
    for row, t in zip(_rows(capsys), (0.75, 0.5), strict=True):
        assert (row["tp"], row["fp"], row["fn"]) == (library_cu[t].tp, library_cu[t].fp, library_cu[t].fn)


def test_a_frame_labelled_twice_or_matching_two_labels_is_refused(tmp_path, capsys):
    lane = {"lanes": [[300] * len(ROWS)], "h_samples": ROWS}
    labels = tmp_path / "labels.json"
    labels.write_text("\n".join(json.dumps({**lane, "raw_file": f}) for f in ("clips/a/20.jpg", "clips/a/20.jpg")))
    detections = _write(tmp_path / "det.json", [{"image": "clips/a/20.jpg", "lanes": []}])
    assert main(["score", str(detections), "--tusimple", str(labels)]) == 1
    assert "raw_file clips/a/20.jpg is labelled more than once" in capsys.readouterr().err
    labels.write_text("\n".join(json.dumps({**lane, "raw_file": f}) for f in ("clips/a/20.jpg", "a/20.jpg")))
    assert main(["score", str(detections), "--tusimple", str(labels)]) == 1
    assert "image clips/a/20.jpg matches 2 labels" in capsys.readouterr().err


@pytest.mark.onnx
def test_an_onnx_models_detections_are_scored(tmp_path, capsys):
    """The learned route: a (constant) CLRNet export through detect --json, then score against CULane labels."""
    from tests.unit.edge.perception.onnx_graphs import const_model
    from tests.unit.edge.perception.test_onnx_backend import _clrnet_pred

    model = const_model(tmp_path / "m.onnx", [1, 3, 320, 800], {"pred": _clrnet_pred()})
    (tmp_path / "m.lane.yaml").write_text("family: clrnet\n")
    image = _culane_frame(tmp_path, "00000", "")
    assert main(["detect", str(image), "--model", str(model), "--json", "--threshold", "0.5"]) == 0
    detected = json.loads(capsys.readouterr().out)
    first, _ = detected[0]["lanes"]  # confidences 0.95 and 0.8
    # Label the first lane where the model put it, and one more lane the model missed.
    label = " ".join(f"{x:.1f} {y:.1f}" for x, y in first["points"])
    image.with_suffix(".lines.txt").write_text(f"{label}\n5 199 5 100 5 0\n")
    detections = _write(tmp_path / "det.json", detected)
    assert main(["score", str(detections), "--culane", "--threshold", "0.5", "--threshold", "0.9", "--json"]) == 0
    loose, strict = _rows(capsys)
    assert (loose["tp"], loose["fp"], loose["fn"]) == (1, 1, 1)
    assert (strict["tp"], strict["fp"], strict["fn"]) == (1, 0, 1)
