"""The demo's vehicles: one ``edge-agent run`` daemon per simulated drive, parked in turns.

Each daemon sees one recording folder (the drive's video, GNSS log and nominal camera file; never
the simulator's truth), processes it only while its vehicle state file says ``parked`` (the idle
signal), sends its outbox to the API over real HTTP, and keeps a map cache of the tiles around
its route. The demo parks as many vehicles at once as it has cores to spare.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

INTERSTATE_LANE_M = 3.66  # 12 ft, the US interstate standard: what a fleet knows of these roads


@dataclass
class Vehicle:
    name: str
    vehicle_id: str
    folder: Path
    config: Path
    state_file: Path
    proc: subprocess.Popen[bytes] | None = None

    def park(self, parked: bool) -> None:
        self.state_file.write_text("parked\n" if parked else "driving\n")

    def status(self) -> dict[str, Any]:
        from edge_agent.daemon.config import load_config
        from edge_agent.daemon.status import collect_status

        return collect_status(load_config(self.config))


def prepare(drive_dir: Path, root: Path, vehicle_id: str, token: str, api_url: str, osm: Path) -> Vehicle:
    name = drive_dir.name
    folder = root / name
    recording = folder / "recordings" / f"{name}-recording"
    recording.mkdir(parents=True, exist_ok=True)
    for src in ("video.mp4", "gps.gpx", "camera.json"):
        link = recording / src
        if not link.exists():
            link.symlink_to((drive_dir / src).resolve())
    (recording / ".complete").touch()
    state_file = folder / "vehicle_state"
    config = {
        "vehicle_id": vehicle_id,
        "state_dir": str(folder / "state"),
        "log_level": "info",
        "recordings": {"dir": str(folder / "recordings"), "settle_s": 1.0, "scan_interval_s": 1.0},
        "server": {"base_url": api_url, "token": token},
        "sender": {"backoff_base_s": 0.5, "backoff_cap_s": 5.0, "idle_poll_s": 0.5},
        "idle": {"state_file": str(state_file), "max_load": 1000.0, "check_interval_s": 1.0},
        "mapcache": {"enabled": True, "zoom": 15, "radius_m": 300.0, "interval_s": 2.0},
        # Each vehicle's camera file is the fleet's nominal mounting; the daemon refines it from each
        # drive's own video, the height from a 12 ft (3.66 m) interstate lane (docs/perception.md).
        "processing": {
            "osm_file": str(osm),
            "progress_log_s": 10.0,
            "perception": {"refine_mounting": True, "lane_width_m": INTERSTATE_LANE_M},
        },
    }
    path = folder / "daemon.yaml"
    path.write_text(yaml.safe_dump(config, sort_keys=False))
    vehicle = Vehicle(name, vehicle_id, folder, path, state_file)
    vehicle.park(False)
    return vehicle


def start(vehicle: Vehicle) -> None:
    edge = str(Path(sys.executable).with_name("edge-agent"))
    with open(vehicle.folder / "daemon.log", "wb") as log:
        vehicle.proc = subprocess.Popen(
            [edge, "run", "--config", str(vehicle.config)],
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )


def stop(vehicles: list[Vehicle], timeout: float = 30.0) -> None:
    for v in vehicles:
        if v.proc is not None and v.proc.poll() is None:
            v.proc.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + timeout
    for v in vehicles:
        if v.proc is None:
            continue
        try:
            v.proc.wait(max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            os.killpg(v.proc.pid, signal.SIGKILL)
            v.proc.wait(5)


def summary(status: dict[str, Any]) -> tuple[bool, bool, int, int | None]:
    """(recording finished, outbox drained, uploads sent, map cache change seq)."""
    rec = status.get("recordings") or {}
    outbox = status.get("outbox") or {}
    finished = (
        bool(rec)
        and not rec.get("processing")
        and not rec.get("waiting_to_start")
        and (rec.get("done", 0) + len(rec.get("failed", [])) >= 1)
    )
    drained = bool(outbox) and outbox.get("queued", 1) == 0 and outbox.get("in_flight", 1) == 0
    return finished, drained, int(outbox.get("sent", 0) or 0), (status.get("mapcache") or {}).get("change_seq")
