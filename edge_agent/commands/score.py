"""`edge-agent score DETECTIONS (--tusimple LABELS | --culane)`: lane detections against benchmark labels.

The figures of the issue's accuracy table for any detector: the classical one, an ONNX export, or
another model's output converted to the JSON of ``edge-agent detect --json`` (CONTRACT §1)::

    edge-agent detect clips/*/*/20.jpg --json > det.json
    edge-agent score det.json --tusimple label_data.json --label-size 1280x720 --threshold 0.5 --threshold 0.75

Metrics as in :mod:`edge_agent.pipeline.lane_metrics` (the official scripts': TuSimple accuracy, FP and FN;
CULane precision, recall and F1 with 30-px lines and IoU 0.5).  Image paths are read as ``detect``
printed them (relative ones from the current folder): TuSimple frames are matched to the label whose
``raw_file`` the path ends with, CULane frames to the ``.lines.txt`` beside them.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from edge_agent.sources.lane_labels import DetectedImage


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("detections", metavar="DETECTIONS", help="edge-agent detect --json output (- for stdin)")
    which = parser.add_mutually_exclusive_group(required=True)
    which.add_argument("--tusimple", type=Path, metavar="LABELS.json", help="score against a TuSimple label file")
    which.add_argument("--culane", action="store_true", help="score against the .lines.txt beside each image")
    parser.add_argument(
        "--label-size",
        metavar="WxH",
        help="TuSimple: the labels' image size when the images were resized (e.g. 1280x720); "
        "the 20-px tolerance then applies at the labels' size, as in the benchmark",
    )
    parser.add_argument(
        "--threshold",
        type=float,
        action="append",
        metavar="T",
        help="keep lanes of confidence T or more (repeat for a row per threshold; default: every lane in the file)",
    )
    parser.add_argument(
        "--unique-labels",
        action="store_true",
        help="CULane: score a frame whose label file repeats an earlier one's only once (a stationary stretch)",
    )
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")


def _size(text: str) -> tuple[int, int]:
    from edge_agent.errors import ConfigError

    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ConfigError(f"--label-size {text!r} is not WIDTHxHEIGHT, e.g. 1280x720") from None
    if not (16 <= w <= 20000 and 16 <= h <= 20000):
        raise ConfigError(f"--label-size {text} is outside 16..20000 px")
    return w, h


def _image_shape(image: str) -> tuple[int, int]:
    """(rows, cols) of an image the detections name."""
    from edge_agent.commands._perception_io import read_image

    shape = read_image(image).shape
    return int(shape[0]), int(shape[1])


def _kept(entry: DetectedImage, threshold: float) -> list[Any]:
    return [points for points, conf in entry.lanes if conf >= threshold]


def _score_tusimple(args: argparse.Namespace, detected: list[DetectedImage], thresholds: list[float]) -> dict[str, Any]:
    import numpy as np

    from edge_agent.errors import SourceError
    from edge_agent.pipeline import lane_metrics as m
    from edge_agent.sources.lane_labels import index_raw_files, match_raw_file, read_tusimple_labels

    labels = read_tusimple_labels(args.tusimple)
    index = index_raw_files(labels, f"label file {args.tusimple}")
    label_size = _size(args.label_size) if args.label_size else None
    frames: dict[float, list[m.TuSimpleFrame]] = {t: [] for t in thresholds}
    for entry in detected:
        label = match_raw_file(entry.image, index)
        if label is None:
            raise SourceError(f"image {entry.image} matches no raw_file of the label file {args.tusimple}")
        scale = np.ones(2)
        if label_size is not None:
            rows, cols = _image_shape(entry.image)
            scale = np.array([label_size[0] / cols, label_size[1] / rows])
        for t in thresholds:
            preds = [m.sample_polyline_at_rows(p * scale, label.h_samples) for p in _kept(entry, t)]
            frames[t].append(m.tusimple_frame(preds, label.lanes, label.h_samples))
    rows_out = []
    for t in thresholds:
        r = m.tusimple_dataset(frames[t])
        rows_out.append({
            "threshold": t, "accuracy": r.accuracy, "fp": r.fp, "fn": r.fn,
            "per_frame": [f.accuracy for f in r.frames],
        })  # fmt: skip
    images = [e.image for e in detected]
    return {"metric": "tusimple", "frames": len(detected), "labelled": len(labels), "images": images, "rows": rows_out}


def _score_culane(args: argparse.Namespace, detected: list[DetectedImage], thresholds: list[float]) -> dict[str, Any]:
    from edge_agent.pipeline import lane_metrics as m
    from edge_agent.sources.lane_labels import read_culane_label

    frames: dict[float, list[m.CULaneResult]] = {t: [] for t in thresholds}
    seen: set[str] = set()
    images = []
    for entry in detected:
        gt, text = read_culane_label(Path(entry.image))
        if args.unique_labels and text.strip():
            if text in seen:
                continue
            seen.add(text)
        shape = _image_shape(entry.image)
        images.append(entry.image)
        for t in thresholds:
            frames[t].append(m.culane_frame(_kept(entry, t), gt, shape))
    rows_out = []
    for t, per_frame in frames.items():
        r = sum(per_frame, m.CULaneResult(0, 0, 0))  # micro average: counts summed over the frames
        rows_out.append({
            "threshold": t, "precision": r.precision, "recall": r.recall, "f1": r.f1,
            "tp": r.tp, "fp": r.fp, "fn": r.fn, "per_frame": [[f.tp, f.fp, f.fn] for f in per_frame],
        })  # fmt: skip
    return {"metric": "culane", "frames": len(images), "detected": len(detected), "images": images, "rows": rows_out}


def _text(result: dict[str, Any], everything: bool) -> list[str]:
    lines = []
    for row in result["rows"]:
        kept = "every lane" if everything else f"confidence >= {row['threshold']:g}"
        if result["metric"] == "tusimple":
            frames = " ".join(f"{a:.2f}" for a in row["per_frame"])
            lines.append(
                f"TuSimple, {result['frames']} frames ({result['labelled']} labelled), {kept}: "
                f"accuracy {row['accuracy']:.3f}, FP {row['fp']:.3f}, FN {row['fn']:.3f} (per frame {frames})"
            )
        else:
            lines.append(
                f"CULane, {result['frames']} frames, {kept}: precision {row['precision']:.3f}, "
                f"recall {row['recall']:.3f}, F1 {row['f1']:.3f} (TP {row['tp']}, FP {row['fp']}, FN {row['fn']})"
            )
    return lines


def run(args: argparse.Namespace) -> int:
    from edge_agent.errors import ConfigError, SourceError, check_range
    from edge_agent.sources.lane_labels import read_detections

    thresholds = [check_range(t, "--threshold", (0.0, 1.0)) for t in args.threshold or [0.0]]
    if args.culane and args.label_size:
        raise ConfigError("--label-size is for --tusimple (CULane labels are at the images' own size)")
    if args.tusimple and args.unique_labels:
        raise ConfigError("--unique-labels is for --culane")
    detected = read_detections(args.detections)
    if not detected:
        raise SourceError(f"{args.detections}: holds no images to score")
    repeated = sorted(image for image, n in Counter(e.image for e in detected).items() if n > 1)
    if repeated:  # one frame scored twice would weigh twice
        raise SourceError(f"{args.detections}: image {repeated[0]} appears more than once")
    result = _score_tusimple(args, detected, thresholds) if args.tusimple else _score_culane(args, detected, thresholds)
    if args.json:
        print(json.dumps(result))
    else:
        print("\n".join(_text(result, args.threshold is None)))
    return 0
