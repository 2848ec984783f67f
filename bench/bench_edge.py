"""Edge processing benchmark: upload size per km per boundary, what it costs, and processing speed.

Simulates one drive of the built-in (default) scenario (or uses ``--sim DIR``), processes it with
``edge_agent.processing`` and reports, side by side in the same run:

- bytes per km per boundary of the ``delta-varint-e7`` upload polylines, against the plain-array
  JSON form of the same simplified vertices and of the smoothed lines before simplification (the
  baseline), with the largest deviation simplification + quantisation cost (metres);
- processing time of the recording as a ratio to its duration, beside the time that only decoding
  its video takes: to BGR frames, and to the luma plane that processing reads (the floor set by the
  decoder).

Usage: ``python -m bench.bench_edge [--sim DIR] [--scale 1.0] [--json]``.  Run sparingly (2 cores).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path


def _simulate(out: Path, scale: float) -> Path:
    from edge_agent.cli import main

    code = main(["simulate", "--drives", "1", "--scale", str(scale), "--quiet", "--out", str(out)])
    if code != 0:
        raise SystemExit(f"simulate failed with {code}")
    return out


def _decode_seconds(video: Path, luma: bool = False) -> float:
    from edge_agent.sources.video import VideoSource

    source = VideoSource(video)
    t0 = time.perf_counter()
    for _ in source.read(luma=luma):
        pass
    return time.perf_counter() - t0


def measure(sim: Path) -> dict[str, float | int]:
    from edge_agent.processing import ProcessingConfig, process_recording
    from edge_agent.sources.osm import OsmFile
    from edge_agent.uplink.build import BuildStats

    drive = sim / "drive_01"
    truth = json.loads((drive / "truth" / "truth.json").read_text())
    stats = BuildStats()
    n_uploads = 0
    body_bytes = 0
    t0 = time.perf_counter()
    for chunk in process_recording(
        drive / "video.mp4", drive / "gps.gpx", drive / "camera.json", OsmFile(sim / "map.osm"),
        ProcessingConfig(vehicle_id=truth["vehicle_id"], seed=1),
    ):  # fmt: skip
        stats.add(chunk.stats)
        n_uploads += len(chunk.uploads)
        body_bytes += sum(len(u.to_json_bytes()) for u in chunk.uploads)
    elapsed = time.perf_counter() - t0
    decode = _decode_seconds(drive / "video.mp4")
    decode_luma = _decode_seconds(drive / "video.mp4", luma=True)
    per = stats.length_m / 1000.0  # boundary-kilometres: each uploaded boundary polyline's length
    return {
        "drive_duration_s": float(truth["duration_s"]),
        "drive_length_m": float(truth["station_range_m"][1] - truth["station_range_m"][0]),
        "boundaries": stats.boundaries,
        "boundary_km": per,
        "encoded_bytes_per_km_per_boundary": stats.encoded_bytes / per if per else float("nan"),
        "plain_simplified_bytes_per_km_per_boundary": stats.plain_bytes / per if per else float("nan"),
        "plain_unsimplified_bytes_per_km_per_boundary": stats.plain_unsimplified_bytes / per if per else float("nan"),
        "vertices_per_km_per_boundary": stats.vertices_out / per if per else float("nan"),
        "max_deviation_m": stats.max_deviation_m,
        "uploads": n_uploads,
        "upload_body_bytes": body_bytes,
        "processing_s": elapsed,
        "decode_only_s": decode,
        "processing_to_duration": elapsed / float(truth["duration_s"]),
        "decode_to_duration": decode / float(truth["duration_s"]),
        "decode_luma_to_duration": decode_luma / float(truth["duration_s"]),
    }


def comma2k19(data: Path, clock_offset_s: float = 0.0) -> dict[str, float]:
    """Horizontal error of the real u-blox log against comma's fused 20 Hz poses, before and after smoothing."""
    import numpy as np

    from edge_agent.geo.enu import LocalFrame, ecef_to_geodetic
    from edge_agent.pipeline.smoothing import linear_interpolate
    from edge_agent.pipeline.sync import poses_at, smooth_track

    base = data / "comma2k19_example" / "b0c9d2329ad1606b_2018-08-02--08-34-47" / "40"
    fixes = np.load(base / "processed_log/GNSS/live_gnss_ublox/value")
    t_gnss = np.load(base / "processed_log/GNSS/live_gnss_ublox/t")
    geo = ecef_to_geodetic(np.load(base / "global_pose/frame_positions"))
    frame = LocalFrame.about(geo[:, 0], geo[:, 1], geo[:, 2])
    gnss = np.column_stack(frame.forward(fixes[:, 1], fixes[:, 0], fixes[:, 4]))
    ref = np.column_stack(frame.forward(geo[:, 0], geo[:, 1], geo[:, 2]))[:, :2]
    t_frame = np.load(base / "global_pose/frame_times")
    inside = (t_frame >= t_gnss[0]) & (t_frame <= t_gnss[-1])
    tq, ref = t_frame[inside] + clock_offset_s, ref[inside]
    raw = np.linalg.norm(linear_interpolate(t_gnss, gnss[:, :2], tq) - ref, axis=1)
    poses = poses_at(smooth_track(t_gnss, gnss, window=30), tq)
    smooth = np.linalg.norm(poses.enu[:, :2] - ref, axis=1)
    ref_v = np.gradient(ref, tq, axis=0)
    heading = np.degrees(np.angle(np.exp(1j * (poses.heading - np.arctan2(ref_v[:, 1], ref_v[:, 0])))))
    out: dict[str, float] = {"clock_offset_s": clock_offset_s}
    for name, err in (("interp1", raw), ("smoothed", smooth)):
        out[f"{name}_rms_m"] = float(np.sqrt(np.mean(err**2)))
        out[f"{name}_median_m"] = float(np.median(err))
        out[f"{name}_p95_m"] = float(np.percentile(err, 95))
        out[f"{name}_max_m"] = float(np.max(err))
    out["heading_rms_deg"] = float(np.sqrt(np.mean(heading**2)))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--comma2k19", type=Path, metavar="DATA", help="only the GNSS smoothing check on DATA/comma2k19_example"
    )
    parser.add_argument("--sim", type=Path, help="an existing `edge-agent simulate` output folder")
    parser.add_argument("--scale", type=float, default=1.0, help="render scale when simulating (default 1.0)")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = parser.parse_args()
    if args.comma2k19 is not None:
        for offset in (0.0, 0.1):
            print(json.dumps(comma2k19(args.comma2k19, offset)))
        return
    with tempfile.TemporaryDirectory(prefix="bench_edge_") as tmp:
        sim = args.sim or _simulate(Path(tmp) / "sim", args.scale)
        result = measure(sim)
    if args.json:
        print(json.dumps(result, indent=2))
        return
    print(f"drive: {result['drive_length_m']:.0f} m in {result['drive_duration_s']:.1f} s; "
          f"{result['boundaries']} uploaded boundaries, {result['boundary_km']:.2f} boundary-km")  # fmt: skip
    print("bytes per km per boundary:")
    print(f"  plain JSON, unsimplified (1 m)  {result['plain_unsimplified_bytes_per_km_per_boundary']:10.0f}")
    print(f"  plain JSON, simplified          {result['plain_simplified_bytes_per_km_per_boundary']:10.0f}")
    print(f"  delta-varint-e7, simplified     {result['encoded_bytes_per_km_per_boundary']:10.0f}")
    print(f"  vertices per km per boundary    {result['vertices_per_km_per_boundary']:10.1f}")
    print(f"  max deviation from the smoothed line: {100 * result['max_deviation_m']:.2f} cm")
    print(f"processing {result['processing_s']:.1f} s = {result['processing_to_duration']:.2f} x the drive's duration "
          f"(decoding the video alone: {result['decode_to_duration']:.2f} x to BGR, "
          f"{result['decode_luma_to_duration']:.2f} x to luma)")  # fmt: skip


if __name__ == "__main__":
    main()
