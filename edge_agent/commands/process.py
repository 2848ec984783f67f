"""``edge-agent process``: one recorded drive → the upload bodies it would send (CONTRACT §1).

Writes one body per file into ``--out`` (``upload-CCC-K.json`` or ``.kml``), and a one-line summary
to stdout.  Progress goes to stderr (rich) unless ``--quiet``.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from edge_agent.commands._perception_io import add_detector_arguments

    parser.add_argument("--video", type=Path, required=True, help="the drive's video (any file OpenCV reads)")
    parser.add_argument(
        "--gps", type=Path, required=True, help="GNSS log: GPX, NMEA 0183, CSV t,lat,lon,alt or GoPro MP4"
    )
    parser.add_argument("--camera", type=Path, required=True, help="camera.json (CONTRACT §4)")
    roads = parser.add_mutually_exclusive_group(required=True)
    roads.add_argument("--osm", type=Path, help="local OSM extract (XML or PBF)")
    roads.add_argument("--overpass", metavar="URL", help="Overpass API interpreter URL")
    parser.add_argument("--out", type=Path, required=True, help="folder for the upload bodies")
    parser.add_argument("--vehicle-id", default="vehicle", help="vehicle id written into the bodies")
    parser.add_argument(
        "--clock-offset", type=float, default=0.0, metavar="SECONDS",
        help="video frame i was captured at GNSS time t0 + SECONDS + i / fps (default 0)",
    )  # fmt: skip
    parser.add_argument("--format", choices=("json", "kml"), default="json", help="body format (default json)")
    parser.add_argument("--plain", action="store_true", help="plain [lon, lat, alt] arrays instead of delta-varint-e7")
    parser.add_argument("--chunk-seconds", type=float, default=60.0, help="video seconds per chunk (default 60)")
    parser.add_argument("--seed", type=int, help="seed the privacy randomness (reproducible tests only)")
    parser.add_argument(
        "--overwrite", action="store_true", help="replace the upload bodies an earlier run left in --out"
    )
    parser.add_argument("--quiet", action="store_true", help="no progress display")
    add_detector_arguments(parser.add_argument_group("lane detector (default: classical, no weights)"))
    mounting = parser.add_argument_group("camera mounting (default: the camera file's)")
    mounting.add_argument(
        "--refine-mounting", action="store_true",
        help="take the camera's pitch and yaw from frames spread over the video (calibrate vanishing)",
    )  # fmt: skip
    mounting.add_argument(
        "--lane-width",
        type=float,
        metavar="M",
        help="with --refine-mounting: the roads' lane width, 2..6 m, for the height",
    )


BODY_GLOB = "upload-*.*"  # what a run writes into --out (json or kml), and all it removes with --overwrite


def _earlier_bodies(out: Path, overwrite: bool) -> list[Path]:
    """Bodies of an earlier run in ``out``: mixed with this run's, they would be uploaded as one drive."""
    from edge_agent.errors import OutputError

    if not out.is_dir():
        return []
    old = sorted(p for p in out.glob(BODY_GLOB) if p.suffix in (".json", ".kml") and p.is_file())
    if old and not overwrite:
        raise OutputError(
            f"--out {out} already holds {len(old)} upload bodies ({old[0].name}...) of an earlier run: "
            "remove them, choose another folder, or pass --overwrite"
        )
    return old


def _finite(value: float, option: str, *, positive: bool = False) -> float:
    from edge_agent.errors import ConfigError

    # NaN fails every comparison, so "<= 0" alone would let it through, and inf overflows round().
    if not math.isfinite(value) or (positive and value <= 0):
        raise ConfigError(f"{option} must be a {'positive ' if positive else ''}finite number, got {value}")
    return value


def run(args: argparse.Namespace) -> int:
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    from edge_agent.commands._perception_io import perception_settings, roi_options
    from edge_agent.errors import ConfigError
    from edge_agent.output import check_folder, make_folder, remove_file, write_atomic
    from edge_agent.processing import ProcessingConfig, RoadSource, process_recording
    from edge_agent.processing import Progress as Step
    from edge_agent.sources.camera_file import read_camera
    from edge_agent.sources.osm import OsmFile
    from edge_agent.sources.overpass import OverpassEndpoint
    from edge_agent.uplink.kml import to_kml

    perception = perception_settings(args)
    check_folder(args.out)  # before any work; the folder itself is made once the inputs have been read
    earlier = _earlier_bodies(args.out, args.overwrite)
    camera = read_camera(args.camera)
    try:
        perception.roi(camera)
    except ConfigError as exc:
        raise ConfigError(f"{roi_options(args)}: {exc}") from None
    fps = camera.fps
    config = ProcessingConfig(
        vehicle_id=args.vehicle_id,
        clock_offset_s=_finite(args.clock_offset, "--clock-offset"),
        polyline_form="plain" if args.plain or args.format == "kml" else "encoded",
        chunk_frames=max(2, round(_finite(args.chunk_seconds, "--chunk-seconds", positive=True) * fps)),
        seed=args.seed,
    )
    source: RoadSource = OsmFile(args.osm) if args.osm is not None else OverpassEndpoint(args.overpass)
    written: list[Path] = []
    lanes = skipped = 0
    said_mounting = False
    with Progress(
        TextColumn("[bold]{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total} frames"),
        TimeRemainingColumn(), disable=args.quiet, transient=True, console=None,
    ) as bar:  # fmt: skip
        task = bar.add_task("processing", total=None)

        def progress(step: Step) -> None:
            bar.update(task, completed=step.frames_done, total=step.frames_total, description=step.stage)

        # process_recording reads the camera, video, GNSS log and roads before its first chunk, so a
        # bad input fails here without leaving an empty --out behind.
        chunks = process_recording(
            args.video, args.gps, args.camera, source, config, on_progress=progress, perception=perception
        )
        for chunk in chunks:
            make_folder(args.out)
            for path in earlier:  # once the inputs have been read: a bad input leaves them in place
                remove_file(path)
            earlier = []
            for k, body in enumerate(chunk.uploads):
                data = to_kml(body) if args.format == "kml" else body.to_json_bytes()
                written.append(write_atomic(args.out / f"upload-{chunk.index:03d}-{k:02d}.{args.format}", data))
                lanes += len(body.lanes)
            skipped = chunk.frames_skipped
            if chunk.mounting is not None and not said_mounting:
                print(f"edge-agent process: {chunk.mounting}", file=sys.stderr)
                said_mounting = True
    note = f" ({skipped} undecodable video frames skipped)" if skipped else ""
    print(f"{len(written)} upload bodies with {lanes} lanes written to {args.out}{note}")
    if not written:
        print("edge-agent process: no lane was observed long enough to upload", file=sys.stderr)
    return 0
