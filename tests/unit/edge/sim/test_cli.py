"""``edge-agent simulate`` as a command: help, errors as one line, parallel workers."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest

from edge_agent.cli import main
from edge_agent.sim.runner import simulate

from .conftest import small_scenario


def test_help_lists_the_contract_options(capsys: pytest.CaptureFixture[str]):
    with pytest.raises(SystemExit) as done:
        main(["simulate", "--help"])
    assert done.value.code == 0
    out = capsys.readouterr().out
    for option in ("--scenario", "--drives", "--seed", "--uploads-only", "--out", "--workers"):
        assert option in out


def test_bad_scenario_is_a_one_line_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]):
    bad = tmp_path / "bad.yaml"
    bad.write_text("road: {source: osm, file: x.pbf, ways: [1]}\ncamera: {fx: -3}\n")
    assert main(["simulate", "--scenario", str(bad), "--out", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "camera.fx" in err


def test_uploads_only_from_the_command_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]):
    scenario = tmp_path / "s.yaml"
    scenario.write_text(small_scenario().to_yaml())
    out = tmp_path / "out"
    assert (
        main(
            [
                "simulate",
                "--scenario",
                str(scenario),
                "--drives",
                "2",
                "--seed",
                "9",
                "--uploads-only",
                "--out",
                str(out),
                "--quiet",
            ]
        )
        == 0
    )
    assert "limit_rmse_m" in capsys.readouterr().out
    assert json.loads((out / "oracle.json").read_text())["n_drives"] == 2
    assert sorted(p.name for p in out.glob("drive_*")) == ["drive_01", "drive_02"]
    assert any((out / "uploads").iterdir())


def _simulate_error(tmp_path: Path, out: Path, capsys: pytest.CaptureFixture[str]) -> str:
    scenario = tmp_path / "s.yaml"
    scenario.write_text(small_scenario(**{"drives.count": 1}).to_yaml())
    assert main(["simulate", "--scenario", str(scenario), "--uploads-only", "--quiet", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    return err


def test_an_out_that_cannot_be_a_folder_is_a_one_line_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]):
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    assert "--out" in _simulate_error(tmp_path, a_file, capsys) and a_file.read_text() == ""
    assert "a_file is not a folder" in _simulate_error(tmp_path, a_file / "sim", capsys)
    assert "cannot create the folder" in _simulate_error(tmp_path, Path("/proc/edge-agent-sim"), capsys)


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full to play a full disk")
def test_a_full_disk_leaves_no_truncated_map(tmp_path: Path, capsys: pytest.CaptureFixture[str]):
    out = tmp_path / "out"
    out.mkdir()
    (out / "map.osm.part").symlink_to("/dev/full")  # map.osm is written there first: ENOSPC
    err = _simulate_error(tmp_path, out, capsys)
    assert f"cannot write {out / 'map.osm'}: No space left on device" in err
    assert not (out / "map.osm").exists() and not (out / "map.osm.part").exists()


@pytest.mark.slow
def test_parallel_workers_write_the_same_bytes(tmp_path: Path):
    sc = small_scenario(**{"drives.count": 2})
    simulate(sc, tmp_path / "one", workers=1, max_frames=8)
    simulate(sc, tmp_path / "two", workers=2, max_frames=8)
    for name in ("drive_01/video.mp4", "drive_02/video.mp4", "drive_02/truth/frames.npz", "oracle.json"):
        a = hashlib.sha256((tmp_path / "one" / name).read_bytes()).hexdigest()
        b = hashlib.sha256((tmp_path / "two" / name).read_bytes()).hexdigest()
        assert a == b, name
