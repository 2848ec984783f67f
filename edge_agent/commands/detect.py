"""`edge-agent detect IMAGE... [--camera C.json] [--json]`: lane detection only, on still images.

Lanes are printed in pixels of each input image (CONTRACT §1).  With ``--json``:
``[{"image": PATH, "lanes": [{"points": [[x, y], ...], "confidence": c}]}]``.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from typing import Any

DEFAULT_ASSUMPTION = (
    "Without --camera the camera is assumed, per image size: square pixels, principal point at the "
    "image centre, a {hfov:g} degree horizontal field of view (--hfov), mounted {height:g} m above the road "
    "(--height-m), roll zero, and pitch and yaw from the vanishing point of the road edges in the given "
    "images (edge-agent calibrate vanishing). Give a camera file for metric results."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from edge_agent.commands._perception_io import add_detector_arguments

    parser.description = (
        "Detect lane markings in still images and print them in pixels of each image. "
        + DEFAULT_ASSUMPTION.format(hfov=60, height=1.5)
    )
    parser.add_argument("images", nargs="+", metavar="IMAGE", help="image files (any format OpenCV reads)")
    parser.add_argument("--camera", metavar="C.json", help="camera file (CONTRACT §4) of the images")
    parser.add_argument("--json", action="store_true", help="print JSON (CONTRACT §1) instead of a summary")
    parser.add_argument(
        "--detector",
        choices=("classical", "onnx"),
        default=None,
        help="classical (default, no weights) or onnx (default when --model is given)",
    )
    add_detector_arguments(parser)
    parser.add_argument(
        "--hfov",
        type=float,
        default=60.0,
        help="assumed horizontal field of view without --camera, 10..170 degrees (default 60)",
    )
    parser.add_argument("--height-m", type=float, default=1.5, help="assumed mounting height without --camera")


def _roi(args: argparse.Namespace, width: int, height: int) -> Any:
    from edge_agent.commands._perception_io import roi_options
    from edge_agent.errors import ConfigError
    from edge_agent.pipeline.birdseye import Roi
    from edge_agent.sources.image_mask import read_mask

    mask = None if args.mask is None else read_mask(args.mask, (width, height))
    try:
        return Roi.image_rows(width, height, args.roi_top, args.roi_bottom, mask)
    except ValueError as exc:
        raise ConfigError(f"{roi_options(args)}: {exc}") from None


def _cameras(args: argparse.Namespace, images: dict[str, Any]) -> tuple[dict[tuple[int, int], Any], list[str]]:
    """One camera per image size: the camera file's, or the documented assumption; and notes on the latter."""
    from edge_agent.errors import ConfigError
    from edge_agent.pipeline.vanishing import estimate_from_frames, guess_camera
    from edge_agent.sources.camera_file import read_camera

    by_size: dict[tuple[int, int], list[Any]] = defaultdict(list)
    for image in images.values():
        by_size[(image.shape[1], image.shape[0])].append(image)
    if args.camera:
        camera = read_camera(args.camera)
        for (w, h), _ in by_size.items():
            if (w, h) != (camera.width, camera.height):
                bad = next(p for p, im in images.items() if (im.shape[1], im.shape[0]) == (w, h))
                raise ConfigError(
                    f"image {bad} is {w}x{h} px but the camera file {args.camera} describes "
                    f"{camera.width}x{camera.height} px"
                )
        return {(camera.width, camera.height): camera}, []
    cameras, notes = {}, []
    for (w, h), group in by_size.items():
        try:
            guess = guess_camera(w, h, args.hfov, args.height_m)
        except ConfigError as exc:
            raise ConfigError(f"--hfov/--height-m: {exc}") from None
        try:
            cameras[(w, h)] = estimate_from_frames(group, guess).camera
        except ConfigError:
            cameras[(w, h)] = guess.with_changes(pitch_deg=0.0)
            notes.append(f"edge-agent detect: no vanishing point in the {w}x{h} images; assuming a level camera")
    return cameras, notes


def _classical_detector(args: argparse.Namespace, size: tuple[int, int], camera: Any) -> Any:
    from edge_agent.errors import ConfigError
    from edge_agent.pipeline.detect_classical import ClassicalConfig, ClassicalDetector

    config = ClassicalConfig(roi=_roi(args, *size))
    try:
        return ClassicalDetector(camera, config)
    except ConfigError as exc:  # the camera sees no road: say which camera
        assumed = f"(--hfov {args.hfov:g}, --height-m {args.height_m:g})"
        source = (
            f"camera file {args.camera}" if args.camera else f"the camera assumed for {size[0]}x{size[1]} {assumed}"
        )
        raise ConfigError(f"{source}: {exc}") from None


def _detect_classical(
    args: argparse.Namespace, images: dict[str, Any], cameras: dict[tuple[int, int], Any]
) -> dict[str, list[Any]]:
    import numpy as np

    from edge_agent.pipeline.image_lanes import boundaries_to_image

    detectors = {size: _classical_detector(args, size, cam) for size, cam in cameras.items()}
    out = {}
    for path, image in images.items():
        size = (image.shape[1], image.shape[0])
        found = detectors[size].detect(image, np.random.default_rng(0))
        kept = [b for b in found if b.confidence >= args.threshold]
        out[path] = boundaries_to_image(cameras[size], kept)
    return out


def _detect_onnx(args: argparse.Namespace, images: dict[str, Any]) -> dict[str, list[Any]]:
    from edge_agent.sources.model import load_lane_model

    model = load_lane_model(args.model, args.card)
    detector = model.detector(args.batch_size)
    out: dict[str, list[Any]] = {}
    by_size: dict[tuple[int, ...], list[str]] = defaultdict(list)
    for path, image in images.items():
        by_size[image.shape].append(path)
    for paths in by_size.values():
        for path, lanes in zip(paths, detector.detect([images[p] for p in paths]), strict=True):
            out[path] = [lane for lane in lanes if lane.confidence >= args.threshold]
    return out


def run(args: argparse.Namespace) -> int:
    from edge_agent.commands._perception_io import check_detector_arguments, read_image
    from edge_agent.errors import ConfigError, check_range
    from edge_agent.geo.camera import HFOV_RANGE_DEG

    check_range(args.hfov, "--hfov", HFOV_RANGE_DEG, "degrees")
    detector = args.detector or ("onnx" if args.model else "classical")
    if detector == "onnx" and not args.model:
        raise ConfigError("--detector onnx needs --model M.onnx")
    check_detector_arguments(args, onnx=detector == "onnx")
    images = {path: read_image(path) for path in args.images}
    if detector == "onnx":
        results = _detect_onnx(args, images)
    else:
        cameras, notes = _cameras(args, images)
        results = _detect_classical(args, images, cameras)
        for note in notes:  # after detection: an error (a camera that sees no road) is then the only line
            print(note, file=sys.stderr)
    if args.json:
        payload = [{"image": p, "lanes": [lane.to_json() for lane in results[p]]} for p in args.images]
        print(json.dumps(payload))
    else:
        for path in args.images:
            lanes = results[path]
            confs = ", ".join(f"{lane.confidence:.2f}" for lane in lanes)
            print(f"{path}: {len(lanes)} lane(s)" + (f" (confidence {confs})" if lanes else ""))
    return 0
