"""Speed of the whole perception chain on one core, as a ratio to bare decoding of the same file.

    .venv/bin/python -m bench.bench_perception [--video V --camera C.json] [--frames N] [--repeats R]

Without ``--video`` it renders one drive of the built-in simulator scenario at 1920x1440
(``edge_agent.sim``, ``mp4v``, sensor noise, shadows, vehicles) into a temporary folder; with
``--synthetic`` (or if the simulator cannot run) it renders a plain test road with the camera model
and ``cv2.fillPoly`` instead.  Then, alternating ``--repeats`` times and keeping each one's best:

- ``decode``: ``cv2.VideoCapture.read`` over the file, nothing else: decoding to BGR frames, the
  baseline the issue names;
- ``decode-Y``: the same without the colour conversion (``CAP_PROP_CONVERT_RGB`` off: the decoder's
  luma plane), the true floor for a detector that reads brightness only;
- ``chain``: :class:`VideoSource` + :class:`Perception` (classical detector, tracking), i.e. decode,
  bird's-eye sampling, ridge filter, fitting and tracking of every frame (the default configuration,
  as processing runs it: luma frames);
- ``chain-BGR``: the same chain fed BGR frames (as before luma frames were read);
- ``chain/2``: the chain with ``detect_every=2`` (detection on every other frame, the tracks' prediction
  reported in between: detection at 15 Hz, output at 30 Hz).

Both run with ``cv2.setNumThreads(1)`` and one BLAS thread (``OPENBLAS_NUM_THREADS=1`` unless set).
It prints frames/s per wall-clock second and per CPU-second of
this process (on the shared 2-core machine the wall figure drops whenever others run; the CPU figure
is what one free core would do) and the ratios of each chain to both decodings.  Target (issue 4):
ratio to ``decode`` >= 0.8.
"""

from __future__ import annotations

import os

# One core: numpy's BLAS too (it reads these when it loads), not only OpenCV (cv2.setNumThreads below).
# On a busy machine a BLAS thread pool waking up for every small matrix product costs more than the
# product itself.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from bench.common import Clock  # noqa: E402
from edge_agent.geo.camera import CameraModel  # noqa: E402
from edge_agent.pipeline.perception import Perception, PerceptionConfig  # noqa: E402
from edge_agent.sources.video import VideoSource  # noqa: E402


def _simulated(out: Path, frames: int) -> tuple[Path, Path]:
    from edge_agent.sim.runner import simulate
    from edge_agent.sim.scenario import load_scenario, validate_scenario

    data = load_scenario(None).model_dump(by_alias=True)
    data["drives"]["count"] = 1
    simulate(validate_scenario(data, "bench"), out, max_frames=frames)
    drive = next(p for p in sorted(out.glob("drive_*")) if p.is_dir())
    return drive / "video.mp4", drive / "truth" / "camera_true.json"


def _synthetic(out: Path, frames: int) -> tuple[Path, Path]:
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from tests.unit.edge.perception.synthetic_road import SIM_CAMERA, Road, four_lines, render

    path = out / "synthetic.mp4"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"mp4v"), 30.0, (SIM_CAMERA.width, SIM_CAMERA.height))
    for i in range(frames):
        writer.write(render(SIM_CAMERA, Road(four_lines(), a=0.0008, phase=0.9 * i, noise=6.0, seed=i)))
    writer.release()
    camera = out / "camera.json"
    camera.write_text(json.dumps(SIM_CAMERA.to_dict()))
    return path, camera


def _decode(path: Path, convert: bool = True) -> tuple[int, Clock]:
    cap = cv2.VideoCapture(str(path))
    cap.set(cv2.CAP_PROP_CONVERT_RGB, 1.0 if convert else 0.0)
    n = 0
    with Clock() as clock:
        while True:
            ok, _ = cap.read()
            if not ok:
                break
            n += 1
    cap.release()
    return n, clock


def _chain(path: Path, camera: CameraModel, config: PerceptionConfig, luma: bool) -> tuple[int, Clock, int]:
    source = VideoSource(path, camera)
    perception = Perception(camera, replace(config, luma_levels=source.luma_levels) if luma else config)
    n = boundaries = 0
    with Clock() as clock:
        for result in perception.run(source.frames(luma=luma)):
            n += 1
            boundaries += len(result.boundaries)
    return n, clock, boundaries


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--video", type=Path)
    parser.add_argument("--camera", type=Path)
    parser.add_argument("--frames", type=int, default=150)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--synthetic", action="store_true", help="a plain rendered road instead of the simulator")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    with tempfile.TemporaryDirectory() as tmp:
        if args.video:
            video, camera_path = args.video, args.camera
            if camera_path is None:
                parser.error("--video needs --camera")
            source = "given"
        elif args.synthetic:
            video, camera_path = _synthetic(Path(tmp), args.frames)
            source = "synthetic road"
        else:
            try:
                video, camera_path = _simulated(Path(tmp), args.frames)
                source = "simulator drive (true camera)"
            except Exception as exc:  # the simulator is another engineer's moving target
                print(f"simulator unavailable ({exc}); rendering a synthetic road", file=sys.stderr)
                video, camera_path = _synthetic(Path(tmp), args.frames)
                source = "synthetic road"
        camera = CameraModel.from_dict(json.loads(Path(camera_path).read_text()))
        configs = {
            "chain": (PerceptionConfig(), True),
            "chain-BGR": (PerceptionConfig(), False),
            "chain/2": (PerceptionConfig(detect_every=2), True),
        }
        best: dict[str, tuple[float, float]] = {}
        n_frames = n_bound = 0
        for _ in range(args.repeats):
            n_frames, dec = _decode(video)
            clocks = [("decode", dec), ("decode-Y", _decode(video, convert=False)[1])]
            for name, (config, luma) in configs.items():
                n_chain, ch, bounds = _chain(video, camera, config, luma)
                assert n_chain == n_frames, (n_chain, n_frames)
                clocks.append((name, ch))
                n_bound = bounds if name == "chain" else n_bound
            for name, clock in clocks:
                wall, cpu = best.get(name, (np.inf, np.inf))
                best[name] = (min(wall, clock.wall), min(cpu, clock.cpu))
        print(
            f"perception chain vs bare decoding, {camera.width}x{camera.height}, {n_frames} frames of a {source}, "
            f"cv2 threads {cv2.getNumThreads()}, BLAS threads {os.environ['OPENBLAS_NUM_THREADS']}, "
            f"best of {args.repeats}"
        )
        for name, (wall, cpu) in best.items():
            print(
                f"  {name:9s} {n_frames / wall:7.1f} frames/s wall  {n_frames / cpu:7.1f} frames/s CPU  "
                f"({1000 * cpu / n_frames:.2f} ms CPU per frame)"
            )
        print(f"  {n_bound / n_frames:.2f} boundaries reported per frame")
        for name, (_, luma) in configs.items():
            base = "decode-Y" if luma else "decode"
            alone = (best[name][1] - best[base][1]) / n_frames * 1000
            print(
                f"  {name:9s} perception alone {alone:.2f} ms CPU per frame (beyond {base}); ratio to decode "
                f"{best['decode'][0] / best[name][0]:.3f} wall, {best['decode'][1] / best[name][1]:.3f} CPU "
                f"(target >= 0.8); to decode-Y {best['decode-Y'][1] / best[name][1]:.3f} CPU"
            )


if __name__ == "__main__":
    main()
