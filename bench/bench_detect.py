"""Speed of the classical detector on single frames, with one shape search and with two, side by side.

    .venv/bin/python -m bench.bench_detect [--video V --camera C.json | --images I... [--hfov 60]]
                                           [--frames N] [--repeats R]

Single frames are what ``edge-agent detect`` sees, and what video sees until it has a first road
shape: no previous frame's shape narrows the search, so the detector searches the shape two ways
(:func:`edge_agent.pipeline.parallel_search.search_shape_jointly`) and fits the boundaries under
each.  This measures what that costs against the one search (``SearchConfig(joint_hypothesis=False)``),
on the frames of the same drive as ``bench_perception`` (the simulator at 1920x1440 unless
``--video``), or on ``--images`` (a dataset's frames, e.g. TuSimple's, with the camera estimated from
them as ``detect`` estimates it), held in memory so decoding does not count.  The two configurations alternate
``--repeats`` times and each keeps its best CPU time, with one OpenCV and one BLAS thread.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from bench.bench_perception import _simulated  # noqa: E402
from bench.common import Clock  # noqa: E402
from edge_agent.geo.camera import CameraModel  # noqa: E402
from edge_agent.pipeline.detect_classical import ClassicalConfig, ClassicalDetector  # noqa: E402
from edge_agent.pipeline.parallel_search import SearchConfig  # noqa: E402
from edge_agent.pipeline.vanishing import estimate_from_frames, guess_camera  # noqa: E402
from edge_agent.sources.video import VideoSource  # noqa: E402


def _detect_all(detector: ClassicalDetector, frames: list[np.ndarray]) -> tuple[Clock, int]:
    found = 0
    with Clock() as clock:
        for image in frames:
            found += len(detector.detect(image, np.random.default_rng(0)))
    return clock, found


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--video", type=Path)
    parser.add_argument("--camera", type=Path)
    parser.add_argument("--images", type=Path, nargs="+", help="still frames of one camera instead of a video")
    parser.add_argument("--hfov", type=float, default=60.0, help="field of view assumed for --images (degrees)")
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    cv2.setNumThreads(1)
    if args.images:
        frames = [_read(path) for path in args.images[: args.frames]]
        height, width = frames[0].shape[:2]
        camera = estimate_from_frames(frames, guess_camera(width, height, args.hfov)).camera
    else:
        camera, frames = _video_frames(args, parser)
    _compare(camera, frames, args.repeats)


def _read(path: Path) -> np.ndarray:
    image = cv2.imread(str(path))
    if image is None:
        raise SystemExit(f"{path}: not an image OpenCV can read")
    return np.asarray(image)


def _video_frames(args: argparse.Namespace, parser: argparse.ArgumentParser) -> tuple[CameraModel, list[np.ndarray]]:
    with tempfile.TemporaryDirectory() as tmp:
        if args.video:
            if args.camera is None:
                parser.error("--video needs --camera")
            video, camera_path = args.video, args.camera
        else:
            video, camera_path = _simulated(Path(tmp), args.frames)
        camera = CameraModel.from_dict(json.loads(Path(camera_path).read_text()))
        return camera, [image for _, _, image in VideoSource(video, camera).frames(stop=args.frames)]


def _compare(camera: CameraModel, frames: list[np.ndarray], repeats: int) -> None:
    detectors = {
        "one search": ClassicalDetector(camera, ClassicalConfig(search=SearchConfig(joint_hypothesis=False))),
        "two searches": ClassicalDetector(camera),
    }
    best = dict.fromkeys(detectors, np.inf)
    found = dict.fromkeys(detectors, 0)
    for _ in range(repeats):
        for name, detector in detectors.items():
            clock, found[name] = _detect_all(detector, frames)
            best[name] = min(best[name], clock.cpu)
    print(
        f"classical detector on single frames (no prior), {camera.width}x{camera.height}, {len(frames)} frames, "
        f"cv2 threads {cv2.getNumThreads()}, BLAS threads {os.environ['OPENBLAS_NUM_THREADS']}, best of {repeats}"
    )
    for name, cpu in best.items():
        print(
            f"  {name:12s} {1000 * cpu / len(frames):6.2f} ms CPU per frame, "
            f"{found[name] / len(frames):.2f} boundaries per frame"
        )
    print(f"  two searches / one search: {best['two searches'] / best['one search']:.2f}x CPU")


if __name__ == "__main__":
    main()
