"""``edge-agent simulate``: write a simulated fleet's recorded drives and their ground truth.

Layout of ``DIR`` (docs/simulator.md): ``scenario.yaml``, ``ground_truth.geojson``, ``oracle.json``,
``map.osm``, ``drives.json`` and per drive ``drive_NN/`` with ``video.mp4``, ``gps.gpx``,
``gps.csv``, ``camera.json`` and ``truth/``; or, with ``uploads_only``, ``uploads/drive_NN_KK.json``.
Drives render in parallel worker processes when ``workers > 1``.
"""

from __future__ import annotations

import json
import multiprocessing
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from edge_agent.errors import OutputError, os_reason
from edge_agent.output import make_folder, write_atomic
from edge_agent.sim.dataroot import resolve_source
from edge_agent.sim.fleet import Fleet, SimDrive, build_fleet
from edge_agent.sim.gnss_files import write_csv, write_gpx
from edge_agent.sim.groundtruth import ground_truth_geojson
from edge_agent.sim.map_osm import write_map_osm
from edge_agent.sim.oracle import compute_oracle
from edge_agent.sim.scenario import Scenario, validate_scenario
from edge_agent.sim.truth_files import write_truth

Report = Callable[[str], None]


def gnss_track(fleet: Fleet, drive: SimDrive) -> tuple[np.ndarray, np.ndarray]:
    """Absolute record times and the logged [lon, lat, alt] (true position + realised error)."""
    e = drive.errors
    pose = drive.plan.poses(fleet.road, e.t)
    total = e.total
    lla = fleet.road.frame.to_geodetic(pose[:, 0] + total[:, 0], pose[:, 1] + total[:, 1], np.zeros(len(e.t)))
    lla[:, 2] = fleet.road.altitude_m + total[:, 2]
    return drive.plan.t0 + e.t, lla


def write_recording_files(fleet: Fleet, drive: SimDrive, folder: Path) -> None:
    """Everything of a drive except the video: GNSS logs, camera.json, truth/."""
    folder.mkdir(parents=True, exist_ok=True)
    t, lla = gnss_track(fleet, drive)
    write_csv(folder / "gps.csv", t, lla)
    write_gpx(folder / "gps.gpx", t, lla, drive.plan.name)
    (folder / "camera.json").write_text(json.dumps(drive.camera_nominal.to_dict(), indent=2) + "\n")
    write_truth(fleet, drive, folder / "truth")


def _write_common(fleet: Fleet, out: Path) -> None:
    sc = fleet.scenario
    write_atomic(out / "scenario.yaml", sc.to_yaml().encode())
    write_atomic(out / "ground_truth.geojson", ground_truth_geojson(fleet.road).encode())
    write_atomic(out / "oracle.json", (json.dumps(compute_oracle(fleet), indent=2) + "\n").encode())
    source = resolve_source(sc.road.file) if sc.road.source == "osm" else None
    write_map_osm(out / "map.osm", fleet.road, source)
    index = [
        {
            "drive": d.plan.name,
            "drive_id": d.plan.drive_id,
            "vehicle_id": d.plan.vehicle_id,
            "day": d.plan.day,
            "t0": d.plan.t0,
            "duration_s": round(d.plan.duration_s, 3),
            "n_frames": d.plan.n_frames,
            "outlier": d.plan.outlier is not None,
        }
        for d in fleet.drives
    ]
    write_atomic(out / "drives.json", (json.dumps(index, indent=2) + "\n").encode())


# ---------------------------------------------------------------------- rendering workers
_WORKER: dict[str, Any] = {}


def _init_worker(scenario_data: dict[str, Any]) -> None:
    import cv2

    from edge_agent.sim.scene import build_scene

    # One drive per process: parallelism comes from the processes, not from OpenCV's threads.
    cv2.setNumThreads(1)
    fleet = build_fleet(validate_scenario(scenario_data, "worker"))
    _WORKER["fleet"] = fleet
    _WORKER["scene"] = build_scene(fleet.road, fleet.scenario)


def _render_one(index: int, out: str, max_frames: int | None) -> tuple[str, int, float]:
    from edge_agent.sim.video import render_drive

    fleet: Fleet = _WORKER["fleet"]
    drive = fleet.drives[index - 1]
    start = time.perf_counter()
    n = render_drive(fleet, drive, _WORKER["scene"], Path(out) / drive.plan.name / "video.mp4", max_frames)
    return drive.plan.name, n, time.perf_counter() - start


def _render_all(fleet: Fleet, out: Path, workers: int, max_frames: int | None, report: Report) -> None:
    data = fleet.scenario.model_dump(mode="python", by_alias=True)
    indices = [d.plan.index for d in fleet.drives]
    if workers <= 1:
        _init_worker(data)
        for i in indices:
            name, n, secs = _render_one(i, str(out), max_frames)
            report(f"{name}: {n} frames in {secs:.1f} s ({n / max(secs, 1e-9):.1f} fps)")
        return
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker, initargs=(data,)) as pool:
        futures = [pool.submit(_render_one, i, str(out), max_frames) for i in indices]
        for fut in futures:
            name, n, secs = fut.result()
            report(f"{name}: {n} frames in {secs:.1f} s ({n / max(secs, 1e-9):.1f} fps)")


def _write_uploads(fleet: Fleet, out: Path, report: Report) -> int:
    from edge_agent.sim.uploads import drive_uploads

    folder = out / "uploads"
    folder.mkdir(parents=True, exist_ok=True)
    total = 0
    for d in fleet.drives:
        ups = drive_uploads(fleet, d)
        for k, up in enumerate(ups, start=1):
            (folder / f"{d.plan.name}_{k:02d}.json").write_bytes(up.to_json_bytes())
        total += len(ups)
        report(f"{d.plan.name}: {len(ups)} uploads")
    return total


def simulate(
    scenario: Scenario,
    out: Path,
    uploads_only: bool = False,
    workers: int = 1,
    max_frames: int | None = None,
    report: Report | None = None,
) -> Fleet:
    """Write the whole simulation into ``out``; returns the fleet that was written."""
    say = report or (lambda _msg: None)
    fleet = build_fleet(scenario)  # reads the road source first: a bad one leaves no folder behind
    make_folder(out)
    try:
        _write_all(fleet, out, uploads_only, workers, max_frames, say)
    except OSError as exc:
        # Any file of the layout may be the one that fails (a full disk, a read-only mount).
        where = exc.filename if exc.filename is not None else out
        raise OutputError(f"cannot write {where}: {os_reason(exc)}") from None
    return fleet


def _write_all(fleet: Fleet, out: Path, uploads_only: bool, workers: int, max_frames: int | None, say: Report) -> None:
    _write_common(fleet, out)
    if uploads_only:
        for d in fleet.drives:
            write_truth(fleet, d, out / d.plan.name / "truth")
        n = _write_uploads(fleet, out, say)
        say(f"{n} upload bodies in {out / 'uploads'}")
        return
    for d in fleet.drives:
        write_recording_files(fleet, d, out / d.plan.name)
    _render_all(fleet, out, workers, max_frames, say)
