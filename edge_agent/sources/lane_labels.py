"""Lane files read for scoring: TuSimple label files, CULane ``*.lines.txt`` labels, and detections.

- **TuSimple** labels are JSON lines, one frame each: ``{"lanes": [[x, ...], ...], "h_samples": [y, ...],
  "raw_file": "clips/.../20.jpg"}``, x = -2 where a lane is absent.  Every lane must have one x per
  row of ``h_samples``.
- **CULane** keeps each frame's label next to it: ``05250.jpg`` → ``05250.lines.txt``, one lane per
  line as ``x y x y ...``.  An empty file is a frame without lanes.
- **Detections** are what ``edge-agent detect --json`` prints (CONTRACT §1): ``[{"image": PATH,
  "lanes": [{"points": [[x, y], ...], "confidence": c}]}]``; any model's output converted to that form
  can be scored the same way.

Every failure is a one-line :class:`SourceError` naming the file and, inside it, the line or entry.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path, PurePath
from typing import Any

import numpy as np
import numpy.typing as npt

from edge_agent.errors import SourceError
from edge_agent.pipeline.lane_metrics import parse_culane_lines
from edge_agent.sources.textfile import parse_json, read_text

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class TuSimpleLabel:
    raw_file: str
    lanes: tuple[FloatArray, ...]  # x per h_samples row, -2 where absent
    h_samples: FloatArray


@dataclass(frozen=True)
class DetectedImage:
    image: str
    lanes: tuple[tuple[FloatArray, float], ...]  # (points (N, 2), confidence)


def _number(value: Any) -> bool:
    # bool is an int to Python, and json accepts NaN and Infinity; neither is a coordinate.
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _numbers(value: Any, where: str) -> FloatArray:
    if not isinstance(value, list) or not all(_number(v) for v in value):
        raise SourceError(f"{where}: must be a list of finite numbers")
    return np.asarray(value, dtype=np.float64)


def _json_line(line: str, where: str) -> Any:
    try:
        return json.loads(line)
    except json.JSONDecodeError as exc:  # the file's line is the place; the parser's is always 1
        raise SourceError(f"{where}, column {exc.colno}: not valid JSON: {exc.msg}") from None
    except (ValueError, RecursionError):
        return parse_json(line, where, SourceError)  # raises, in its words for JSON Python cannot hold


def read_tusimple_labels(path: Path) -> list[TuSimpleLabel]:
    """The frames of a TuSimple label file, in file order."""
    text = read_text(path, f"label file {path}", SourceError)
    labels = []
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        where = f"label file {path}: line {number}"
        entry = _json_line(line, where)
        if not isinstance(entry, dict):
            raise SourceError(f"{where}: must be a JSON object with lanes, h_samples and raw_file")
        for key in ("lanes", "h_samples", "raw_file"):
            if key not in entry:
                raise SourceError(f"{where}: has no {key!r}")
        if not isinstance(entry["raw_file"], str) or not entry["raw_file"]:
            raise SourceError(f"{where}: raw_file must be a non-empty string")
        rows = _numbers(entry["h_samples"], f"{where}: h_samples")
        if not isinstance(entry["lanes"], list):
            raise SourceError(f"{where}: lanes must be a list of lanes")
        lanes = []
        for k, lane in enumerate(entry["lanes"]):
            xs = _numbers(lane, f"{where}: lanes[{k}]")
            if xs.shape != rows.shape:
                raise SourceError(f"{where}: lanes[{k}] has {len(xs)} values for {len(rows)} h_samples")
            lanes.append(xs)
        labels.append(TuSimpleLabel(entry["raw_file"], tuple(lanes), rows))
    if not labels:
        raise SourceError(f"label file {path}: holds no frames")
    return labels


def culane_label_path(image: Path) -> Path:
    return image.with_suffix(".lines.txt")


def read_culane_label(image: Path) -> tuple[list[FloatArray], str]:
    """The lanes labelled for a CULane frame, and the label file's text (to spot repeated labels)."""
    path = culane_label_path(image)
    text = read_text(path, f"label file {path} (of {image})", SourceError)
    try:
        lanes = parse_culane_lines(text)
    except ValueError as exc:
        raise SourceError(f"label file {path}: {exc}") from None
    for k, lane in enumerate(lanes):
        if not np.isfinite(lane).all():
            raise SourceError(f"label file {path}: lane {k + 1} has a coordinate that is not a finite number")
    return lanes, text


def read_detections(path: str) -> list[DetectedImage]:
    """Detections in the JSON form of ``edge-agent detect --json``; ``-`` reads standard input."""
    if path == "-":
        where, text = "detections on standard input", sys.stdin.read()
    else:
        where = f"detections file {path}"
        text = read_text(Path(path), where, SourceError)
    payload = parse_json(text, where, SourceError)
    if not isinstance(payload, list):
        raise SourceError(f"{where}: must be a JSON list of {{image, lanes}} (edge-agent detect --json)")
    out = []
    for i, entry in enumerate(payload):
        at = f"{where}: [{i}]"
        if not isinstance(entry, dict) or not isinstance(entry.get("image"), str) or not entry["image"]:
            raise SourceError(f"{at}: must be an object with an image path")
        if not isinstance(entry.get("lanes"), list):
            raise SourceError(f"{at}: lanes must be a list")
        lanes = []
        for k, lane in enumerate(entry["lanes"]):
            lane_at = f"{at}.lanes[{k}]"
            if not isinstance(lane, dict):
                raise SourceError(f"{lane_at}: must be an object with points and confidence")
            points = lane.get("points")
            if not isinstance(points, list) or not all(
                isinstance(p, list) and len(p) == 2 and all(_number(v) for v in p) for p in points
            ):
                raise SourceError(f"{lane_at}.points: must be a list of [x, y] pairs of finite numbers")
            conf: Any = lane.get("confidence")
            if not _number(conf) or not 0.0 <= conf <= 1.0:
                raise SourceError(f"{lane_at}.confidence: must be a number 0..1")
            lanes.append((np.asarray(points, dtype=np.float64).reshape(-1, 2), float(conf)))
        out.append(DetectedImage(entry["image"], tuple(lanes)))
    return out


def index_raw_files(labels: Sequence[TuSimpleLabel], where: str) -> dict[tuple[str, ...], TuSimpleLabel]:
    """The labels by the parts of their ``raw_file``; a file labelled twice is an error."""
    index: dict[tuple[str, ...], TuSimpleLabel] = {}
    for lab in labels:
        key = PurePath(lab.raw_file.replace("\\", "/")).parts
        if key in index:
            raise SourceError(f"{where}: raw_file {lab.raw_file} is labelled more than once")
        index[key] = lab
    return index


def match_raw_file(image: str, index: dict[tuple[str, ...], TuSimpleLabel]) -> TuSimpleLabel | None:
    """The label whose ``raw_file`` the image path ends with (the dataset root is wherever the images are)."""
    parts = PurePath(image.replace("\\", "/")).parts
    found = [index[parts[-k:]] for k in range(1, len(parts) + 1) if parts[-k:] in index]
    if len(found) > 1:
        raise SourceError(f"image {image} matches {len(found)} labels ({found[0].raw_file}, {found[1].raw_file})")
    return found[0] if found else None
