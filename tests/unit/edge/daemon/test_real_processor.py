"""The real thing on the vehicle side: ``edge-agent run`` (the CLI, the real processing pipeline)
on a short simulated drive, killed with SIGKILL after its first chunk and restarted; the stand-in
cloud must end with exactly the uploads of an uninterrupted run of the same pipeline."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from edge_agent.daemon.status import collect_status
from edge_agent.mapcache.tiling import lonlat_to_tile
from edge_agent.processing import ProcessingConfig, process_recording
from edge_agent.sources.gnss import read_gnss
from edge_agent.sources.osm import OsmFile
from tests.unit.edge.short_drive import simulate_short_drive

from .helpers import VEHICLE, make_config, read_state, wait_for, write_config
from .standin import StandinCloud

pytestmark = [pytest.mark.slow, pytest.mark.e2e]
REPO = Path(__file__).resolve().parents[4]
OPTIONS = {"chunk_frames": 100, "seed": 7}


@pytest.fixture(scope="module")
def sim_drive(tmp_path_factory) -> Path:
    return simulate_short_drive(tmp_path_factory.mktemp("sim"), max_frames=300)


def _run_cli(cfg_path: Path) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    cmd = [sys.executable, "-m", "edge_agent", "run", "--config", str(cfg_path)]
    return subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _shape(body: dict[str, Any]) -> tuple[str, str, tuple[int, ...]]:
    return (body["drive_id"], body["started_at"], tuple(lane["time_stamp"] for lane in body["lanes"]))


def test_cli_daemon_with_the_real_pipeline_survives_a_kill(sim_drive, tmp_path):
    (drive,) = sorted(p for p in sim_drive.iterdir() if p.is_dir())
    recordings = tmp_path / "recordings"
    shutil.copytree(drive, recordings / drive.name)
    (recordings / drive.name / ".complete").write_text("")
    rec = recordings / drive.name
    expected = [
        json.loads(u.to_json_bytes())
        for chunk in process_recording(rec / "video.mp4", rec / "gps.gpx", rec / "camera.json",
                                       OsmFile(sim_drive / "map.osm"),
                                       ProcessingConfig(vehicle_id=VEHICLE, **OPTIONS))  # type: ignore[arg-type]
        for u in chunk.uploads
    ]  # fmt: skip
    assert expected, "the pipeline produced no upload for the simulated drive"
    cloud = StandinCloud()
    with cloud.serve() as url:
        processing = {"osm_file": str(sim_drive / "map.osm"), "options": OPTIONS, "progress_log_s": 1}
        cfg_path = write_config(tmp_path, url, processing=processing, mapcache={"radius_m": 50})
        cfg = make_config(tmp_path, url, processing=processing, mapcache={"radius_m": 50})
        proc = _run_cli(cfg_path)
        try:
            wait_for(lambda: read_state(cfg.state_db)["recordings"].get(drive.name, ("", None, 0))[2] >= 1, 300,
                     "the first chunk committed")  # fmt: skip
            proc.send_signal(signal.SIGKILL)
            proc.communicate(timeout=30)
            proc = _run_cli(cfg_path)

            def drained() -> bool:
                state = read_state(cfg.state_db)
                return state["recordings"][drive.name][0] == "done" and all(u[2] == "sent" for u in state["uploads"])

            wait_for(drained, 300, "the recording processed and sent")
            first_fix = read_gnss(rec / "gps.gpx")
            home = lonlat_to_tile(float(first_fix.lon[0]), float(first_fix.lat[0]), 15)
            wait_for(lambda: home in {tuple(t["tile"]) for t in collect_status(cfg)["mapcache"]["tiles"]}, 30,
                     "the route's tiles in the map cache")  # fmt: skip
            proc.send_signal(signal.SIGTERM)
            _, err = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
    assert proc.returncode == 0, err[-3000:]
    assert f"recording {drive.name}: resuming" in err and "stopped cleanly" in err
    with cloud.lock:
        got = [json.loads(s.body) for s in cloud.uploads.values()]
    # The same uploads as the uninterrupted run: one drive id (kept in the checkpoint), each chunk once.
    assert sorted(map(_shape, got)) == sorted(map(_shape, expected))
    assert {b["vehicle_id"] for b in got} == {VEHICLE}
