"""The chunked, resumable processing API (docs/edge-processing.md) on a synthetic drive."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from edge_agent.errors import ConfigError, SourceError
from edge_agent.geo.enu import LocalFrame
from edge_agent.processing import Checkpoint, ProcessingConfig, Progress, process_recording
from edge_agent.sources.osm import OsmFile
from tests.unit.edge.georef.synth import (
    CAMERA,
    Drive,
    ReferenceLine,
    SyntheticPerception,
    constant_lanes,
    lane_change_path,
    write_osm,
)


@pytest.fixture
def recording(tmp_path: Path) -> tuple[Drive, Path, Path, OsmFile]:
    frame = LocalFrame(8.4, 49.0, 100.0)
    xy = np.column_stack([np.arange(0.0, 1400.0, 10.0), 0.0002 * np.arange(0.0, 1400.0, 10.0) ** 2 / 10])
    lonlat = np.column_stack(frame.reverse(xy[:, 0], xy[:, 1])[:2])
    osm = write_osm(tmp_path / "map.osm", [(3, lonlat, {"highway": "motorway", "lanes": "3", "oneway": "yes"})])
    drive = Drive(ReferenceLine.from_polyline(xy), frame, constant_lanes(3, 3.6), lane_change_path([0.0, 3.6], [450.0]),
                  s0=20.0, s1=900.0, speed=30.0)  # fmt: skip
    gnss = drive.write_gnss_csv(tmp_path / "gps.csv")
    camera = tmp_path / "camera.json"
    camera.write_text(json.dumps(CAMERA))
    return drive, gnss, camera, OsmFile(osm)


def _bodies(chunks) -> list[bytes]:
    return [u.to_json_bytes() for c in chunks for u in c.uploads]


def test_resume_gives_exactly_the_remaining_chunks(recording) -> None:
    drive, gnss, camera, osm = recording
    cfg = ProcessingConfig(vehicle_id="veh-1", seed=5, chunk_frames=200)
    seen: list[Progress] = []
    whole = list(process_recording(SyntheticPerception(drive), gnss, camera, osm, cfg, on_progress=seen.append))
    n = drive.n_frames
    assert [c.index for c in whole] == list(range(len(whole))) and len(whole) == -(-n // 200)
    assert whole[-1].done and not whole[0].done and whole[-1].frames_done == n
    assert seen[-1] == Progress(n, n, "chunk") and any(p.stage == "perception" for p in seen)
    # Stop after two chunks (the daemon found the vehicle busy), persist, resume later.
    source = SyntheticPerception(drive)
    gen = process_recording(source, gnss, camera, osm, cfg)
    first = [next(gen), next(gen)]
    gen.close()
    saved = json.dumps(first[-1].checkpoint.to_dict())
    rest = list(process_recording(SyntheticPerception(drive), gnss, camera, osm, cfg,
                                  resume=Checkpoint.from_dict(json.loads(saved))))  # fmt: skip
    assert [c.index for c in rest] == list(range(2, len(whole)))
    assert _bodies(first + rest) == _bodies(whole)
    # Chunks share their boundary frame: perception was asked for frames 0..200, 200..400.
    assert source.calls == [(0, 201), (200, 401)]
    # A finished checkpoint yields nothing.
    assert (
        list(process_recording(SyntheticPerception(drive), gnss, camera, osm, cfg, resume=whole[-1].checkpoint)) == []
    )


def test_a_checkpoint_of_other_inputs_is_refused(recording, tmp_path: Path) -> None:
    drive, gnss, camera, osm = recording
    cfg = ProcessingConfig(vehicle_id="veh-1", seed=5, chunk_frames=200)
    first = next(iter(process_recording(SyntheticPerception(drive), gnss, camera, osm, cfg)))
    gnss.write_text(gnss.read_text() + "\n")  # another GNSS file now
    with pytest.raises(ConfigError, match="other inputs"):
        next(iter(process_recording(SyntheticPerception(drive), gnss, camera, osm, cfg, resume=first.checkpoint)))
    with pytest.raises(ConfigError, match="version"):
        Checkpoint.from_dict({"version": 99})


def test_bad_inputs_name_the_file(recording, tmp_path: Path) -> None:
    drive, gnss, camera, osm = recording
    cfg = ProcessingConfig(vehicle_id="veh-1", seed=5)
    bad_camera = tmp_path / "bad.json"
    bad_camera.write_text('{"width": 10')
    with pytest.raises(SourceError, match=r"bad\.json: line 1"):
        next(iter(process_recording(SyntheticPerception(drive), gnss, bad_camera, osm, cfg)))
    with pytest.raises(SourceError, match=r"missing\.osm: no such OSM file"):
        next(iter(process_recording(SyntheticPerception(drive), gnss, camera, OsmFile(tmp_path / "missing.osm"), cfg)))
    with pytest.raises(ConfigError, match="trim_range_m"):
        ProcessingConfig(trim_range_m=(50.0, 100.0))


def test_plain_form_and_a_lane_change(recording) -> None:
    drive, gnss, camera, osm = recording
    cfg = ProcessingConfig(
        vehicle_id="veh-1", seed=5, chunk_frames=3000, polyline_form="plain", trim_range_m=(200.0, 200.0)
    )
    bodies = [u for c in process_recording(SyntheticPerception(drive), gnss, camera, osm, cfg) for u in c.uploads]
    lanes = [lane for b in bodies for lane in b.lanes]
    assert {lane.lane_id for lane in lanes} == {1, 2, 3}
    assert all(lane.left_boundary.model_dump().get("coordinates") for lane in lanes)
    # The host drove in lane 2, then in lane 1: each trajectory piece goes with its lane.
    with_path = sorted(lane.lane_id for lane in lanes if lane.trajectory is not None)
    assert with_path == [1, 2]


def test_process_command_errors_are_one_line(recording, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from edge_agent.cli import main

    _, gnss, camera, osm = recording
    args = ["process", "--video", str(tmp_path / "nope.mp4"), "--gps", str(gnss), "--camera", str(camera),
            "--osm", str(osm.path), "--out", str(tmp_path / "out")]  # fmt: skip
    assert main(args) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "nope.mp4: no such file" in err
    with pytest.raises(SystemExit):
        main(["process", "--video", "v.mp4", "--gps", str(gnss), "--camera", str(camera), "--out", "x"])
    assert "one of the arguments --osm --overpass is required" in capsys.readouterr().err


@pytest.mark.parametrize(
    "content",
    [
        b'{"width": "\xff\xfe"}',  # not UTF-8
        b'{"width": ' + b"1" * 5001 + b"}",  # an integer past Python's 4300-digit conversion limit
        b"[" * 100_000 + b"]" * 100_000,  # deeper than the recursion limit
    ],
    ids=["latin1", "5001-digits", "deep"],
)
def test_camera_files_that_are_not_json_text_name_the_file(recording, tmp_path: Path, content: bytes) -> None:
    drive, gnss, _, osm = recording
    camera = tmp_path / "cam.json"
    camera.write_bytes(content)
    with pytest.raises(SourceError, match=r"camera file .*cam\.json: (byte offset \d+: not UTF-8|not usable JSON)"):
        next(iter(process_recording(SyntheticPerception(drive), gnss, camera, osm, ProcessingConfig(seed=5))))


def _process_args(recording, out: Path, *extra: str) -> list[str]:
    _, gnss, camera, osm = recording
    return ["process", "--video", "v.mp4", "--gps", str(gnss), "--camera", str(camera), "--osm", str(osm.path),
            "--out", str(out), "--quiet", "--seed", "1", *extra]  # fmt: skip


@pytest.fixture
def synthetic_video(recording, monkeypatch: pytest.MonkeyPatch) -> None:
    """`process --video` perceives the synthetic drive (one chunk, one upload body: upload-000-00.json)."""
    from edge_agent import processing

    monkeypatch.setattr(processing, "video_perception", lambda *_args: SyntheticPerception(recording[0]))


def _one_line_error(main_args: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    from edge_agent.cli import main

    assert main(main_args) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    return err


def test_process_out_that_cannot_be_made(recording, synthetic_video, tmp_path: Path, capsys) -> None:
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    assert "--out" in _one_line_error(_process_args(recording, a_file), capsys)
    assert "a_file is not a folder" in _one_line_error(_process_args(recording, a_file / "sub"), capsys)
    err = _one_line_error(_process_args(recording, Path("/proc/edge-agent-test")), capsys)
    assert "/proc/edge-agent-test: cannot create the folder" in err


def test_process_out_that_cannot_be_written_leaves_no_part_file(
    recording, synthetic_video, tmp_path: Path, capsys
) -> None:
    from edge_agent.cli import main

    out = tmp_path / "out"
    (out / "upload-000-00.json.part").mkdir(parents=True)  # a folder where the temporary file goes
    err = _one_line_error(_process_args(recording, out), capsys)
    assert "upload-000-00.json.part is a folder" in err and (out / "upload-000-00.json.part").is_dir()
    if Path("/dev/full").exists():  # a full disk: every write fails with ENOSPC
        full = tmp_path / "full"
        full.mkdir()
        (full / "upload-000-00.json.part").symlink_to("/dev/full")
        err = _one_line_error(_process_args(recording, full), capsys)
        assert "upload-000-00.json: No space left on device" in err
        assert list(full.iterdir()) == []  # neither the part file nor a truncated body
    ok = tmp_path / "ok"
    assert main(_process_args(recording, ok)) == 0
    assert [p.name for p in ok.iterdir()] == ["upload-000-00.json"]


def test_process_checks_its_inputs_before_making_out(recording, tmp_path: Path, monkeypatch, capsys) -> None:
    from edge_agent import processing
    from edge_agent.cli import main

    _, gnss, camera, osm = recording
    out = tmp_path / "out"
    args = ["process", "--gps", str(gnss), "--camera", str(camera), "--out", str(out)]
    assert main([*args, "--video", str(tmp_path / "nope.mp4"), "--osm", str(osm.path)]) == 1
    assert "nope.mp4: no such file" in capsys.readouterr().err and not out.exists()
    monkeypatch.setattr(processing, "video_perception", lambda *_args: SyntheticPerception(recording[0]))
    assert main([*args, "--video", "v.mp4", "--osm", str(tmp_path / "nope.osm")]) == 1
    assert "nope.osm: no such OSM file" in capsys.readouterr().err and not out.exists()


@pytest.mark.parametrize("option", ["--chunk-seconds", "--clock-offset"])
@pytest.mark.parametrize("value", ["nan", "inf"])
def test_process_numbers_must_be_finite(recording, tmp_path: Path, capsys, option: str, value: str) -> None:
    err = _one_line_error(_process_args(recording, tmp_path / "out", f"{option}={value}"), capsys)
    assert f"{option} must be a" in err and "finite number" in err
    assert not (tmp_path / "out").exists()
    with pytest.raises(ConfigError, match="clock_offset_s"):
        ProcessingConfig(clock_offset_s=float(value))


def test_a_video_outside_the_gnss_log_is_an_error(recording, synthetic_video, tmp_path: Path, capsys) -> None:
    """A clock offset that puts every frame outside the fixes would give an empty, "successful" run."""
    err = _one_line_error(_process_args(recording, tmp_path / "out", "--clock-offset=100000"), capsys)
    assert "no video frame falls within the GNSS log" in err and "clock offset 100000 s" in err
    assert not (tmp_path / "out").exists()


def test_process_reports_the_frames_it_skipped(recording, tmp_path: Path, monkeypatch, capsys) -> None:
    from edge_agent import processing
    from edge_agent.cli import main

    class Damaged(SyntheticPerception):
        @property
        def frames_skipped(self) -> int:
            return 3

    monkeypatch.setattr(processing, "video_perception", lambda *_args: Damaged(recording[0]))
    assert main(_process_args(recording, tmp_path / "out")) == 0
    assert "(3 undecodable video frames skipped)" in capsys.readouterr().out


def test_bodies_of_an_earlier_run_are_not_mixed_in(recording, synthetic_video, tmp_path: Path, capsys) -> None:
    from edge_agent.cli import main

    out = tmp_path / "out"
    out.mkdir()
    stale = [out / "upload-000-00.json", out / "upload-007-01.kml"]
    for p in stale:
        p.write_text("{}")
    (out / "notes.txt").write_text("mine")
    err = _one_line_error(_process_args(recording, out), capsys)
    assert "already holds 2 upload bodies (upload-000-00.json...)" in err and "--overwrite" in err
    assert all(p.read_text() == "{}" for p in stale)
    assert main(_process_args(recording, out, "--overwrite")) == 0
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt", "upload-000-00.json"]
    assert json.loads((out / "upload-000-00.json").read_bytes())["lanes"]
