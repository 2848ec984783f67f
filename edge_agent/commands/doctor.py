"""`edge-agent doctor`: library versions, ONNX providers, and what it finds (in the spirit of pyproj's show_versions).

Checks, each reported as ok / missing / problem: the Python and library versions; OpenCV's video
back-ends and whether it can write and read back the ``mp4v`` video the simulator produces; the ONNX
Runtime execution providers; and, when given, a camera file and an ONNX model with its card.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import platform
import sys
import tempfile
from importlib import metadata
from pathlib import Path
from typing import Any

LIBRARIES = (
    "numpy",
    "scipy",
    "opencv-python-headless",
    "onnxruntime",
    "onnx",
    "pyproj",
    "shapely",
    "pydantic",
    "pyyaml",
    "httpx",
    "osmium",
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--camera", metavar="C.json", help="also check this camera file")
    parser.add_argument("--model", metavar="M.onnx", help="also load this ONNX lane model and check its card")
    parser.add_argument("--card", metavar="CARD", help="the model's card (default: next to the model)")
    parser.add_argument("--json", action="store_true", help="print the findings as JSON")


def _versions() -> dict[str, str | None]:
    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in LIBRARIES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def _video_check() -> dict[str, Any]:
    import cv2
    import numpy as np

    info: dict[str, Any] = {"threads": cv2.getNumThreads(), "backends": []}
    with contextlib.suppress(AttributeError, cv2.error):
        info["backends"] = [cv2.videoio_registry.getBackendName(b) for b in cv2.videoio_registry.getStreamBackends()]
    with tempfile.TemporaryDirectory() as tmp:
        path = str(Path(tmp) / "probe.mp4")
        writer = cv2.VideoWriter(path, cv2.VideoWriter.fourcc(*"mp4v"), 30.0, (64, 48))
        ok_write = writer.isOpened()
        if ok_write:
            for i in range(3):
                writer.write(np.full((48, 64, 3), 40 * i, np.uint8))
        writer.release()
        cap = cv2.VideoCapture(path)
        n = 0
        while ok_write and cap.isOpened():
            ok, _ = cap.read()
            if not ok:
                break
            n += 1
        cap.release()
    info["mp4v_write"] = ok_write
    info["mp4v_read_frames"] = n
    info["ok"] = ok_write and n == 3
    return info


def _onnx_check() -> dict[str, Any]:
    try:
        import onnxruntime as ort
    except ImportError as exc:
        return {"ok": False, "problem": f"onnxruntime not importable: {exc}"}
    return {"ok": True, "providers": list(ort.get_available_providers()), "device": ort.get_device()}


def _camera_check(path: str) -> dict[str, Any]:
    from edge_agent.errors import EdgeError
    from edge_agent.sources.camera_file import read_camera

    try:
        cam = read_camera(path)
    except EdgeError as exc:
        return {"ok": False, "path": path, "problem": str(exc)}
    return {"ok": True, "path": path, "size": [cam.width, cam.height], "horizon_row": round(cam.horizon_row(), 1)}


def _model_check(path: str, card: str | None) -> dict[str, Any]:
    from edge_agent.errors import EdgeError
    from edge_agent.sources.model import load_lane_model

    try:
        model = load_lane_model(path, card)
    except EdgeError as exc:
        return {"ok": False, "path": path, "problem": str(exc)}
    return {
        "ok": True,
        "path": path,
        "card": str(model.card_path),
        "family": model.card.family,
        "input_hw": list(model.card.input.hw),
    }


def run(args: argparse.Namespace) -> int:
    report: dict[str, Any] = {
        "versions": _versions(),
        "platform": f"{platform.system()} {platform.machine()}",
        "video": _video_check(),
        "onnxruntime": _onnx_check(),
    }
    if args.camera:
        report["camera"] = _camera_check(args.camera)
    if args.model:
        report["model"] = _model_check(args.model, args.card)
    problems = [k for k, v in report.items() if isinstance(v, dict) and v.get("ok") is False]
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(f"edge-agent doctor on {report['platform']}")
        for name, version in report["versions"].items():
            print(f"  {name:24s} {version or 'missing'}")
        video = report["video"]
        print(
            f"  video back-ends          {', '.join(video['backends']) or 'unknown'}; OpenCV threads {video['threads']}"
        )
        print(f"  mp4v write/read          {'ok' if video['ok'] else 'FAILED'}")
        onnx = report["onnxruntime"]
        print(f"  onnx providers           {', '.join(onnx.get('providers', [])) or onnx.get('problem')}")
        for key in ("camera", "model"):
            if key in report:
                item = report[key]
                detail = (
                    item.get("problem")
                    if not item["ok"]
                    else ", ".join(f"{k} {v}" for k, v in item.items() if k not in ("ok", "path"))
                )
                print(f"  {key:24s} {item['path']}: {'ok' if item['ok'] else 'PROBLEM'} ({detail})")
    for name in problems:
        print(f"edge-agent doctor: problem with {name}", file=sys.stderr)
    return 1 if problems else 0
