"""The adapter between the daemon's Processor protocol and edge_agent.processing (docs/edge-processing.md).

``process_recording`` itself is replaced by a stand-in generator with the documented signature, so
these tests pin the adapter's conversions, not the pipeline.
"""

from __future__ import annotations

import time

import pytest

from edge_agent import processing
from edge_agent.cli import main
from edge_agent.daemon.processor import PipelineProcessor, thin_route
from edge_agent.daemon.recordings import Recording, inspect
from edge_agent.errors import ConfigError

from .helpers import make_config, make_upload, write_config, write_recording


def _fake_process_recording(calls, mounting=None):
    def process_recording(video, gnss, camera, osm_source, config, *, resume=None, on_progress=None, perception=None):
        calls.append({"video": video, "gnss": gnss, "camera": camera, "osm": osm_source, "config": config,
                      "resume": resume, "perception": perception})  # fmt: skip
        start = 0 if resume is None else resume.chunk_index + 1
        for i in range(start, 3):
            if on_progress is not None:
                on_progress(processing.Progress(i * 10, 30, "perception"))
            cp = processing.Checkpoint("fp", "drive-1", (i + 1) * 10, 30, i, {"k": i})
            skipped = 2 if i >= 1 else 0  # two undecodable frames in the second chunk
            yield processing.ChunkResult(
                i, (make_upload("drive-1", i, 0),), cp, (i + 1) * 10, 30, frames_skipped=skipped, mounting=mounting
            )

    return process_recording


@pytest.fixture
def adapter(tmp_path, monkeypatch):
    cfg = make_config(tmp_path, processing={"options": {"clock_offset_s": 0.25}})
    monkeypatch.setattr(PipelineProcessor, "_make_osm_source", staticmethod(lambda config: "OSM"))
    calls: list[dict[str, object]] = []
    monkeypatch.setattr(processing, "process_recording", _fake_process_recording(calls))
    d = write_recording(cfg.recordings.dir, "rec")
    (d / "gps.csv").write_text(
        "t,lat,lon,alt\n" + "".join(f"{1797242400 + i},{42.6438 + i * 1e-4},-83.1865,280\n" for i in range(50))
    )
    rec = inspect(d, cfg.recordings, time.time())
    assert isinstance(rec, Recording)
    return PipelineProcessor(cfg), rec, calls


def test_adapter_converts_chunks_progress_and_route(adapter):
    proc, rec, calls = adapter
    progress = []
    chunks = list(proc.process(rec, resume=None, on_progress=lambda d, t, s: progress.append((d, t, s))))
    assert [c.done for c in chunks] == [10, 20, 30] and {c.total for c in chunks} == {30}
    assert chunks[0].checkpoint == processing.Checkpoint("fp", "drive-1", 10, 30, 0, {"k": 0}).to_dict()
    assert progress == [(0, 30, "perception"), (10, 30, "perception"), (20, 30, "perception")]
    # The GNSS route (50 fixes 11 m apart, thinned to ~50 m) rides with the first chunk only.
    assert 9 <= len(chunks[0].route) <= 12 and chunks[1].route == [] == chunks[2].route
    call = calls[0]
    assert (call["video"], call["gnss"], call["camera"], call["osm"]) == (rec.video, rec.gnss, rec.camera, "OSM")
    assert call["config"].vehicle_id == "veh-17" and call["config"].clock_offset_s == 0.25


def test_adapter_logs_undecodable_frames_once(adapter, caplog):
    proc, rec, _ = adapter
    with caplog.at_level("WARNING", logger="edge_agent.daemon.processor"):
        list(proc.process(rec, resume=None, on_progress=lambda *a: None))
    assert [r.getMessage() for r in caplog.records] == ["rec: 2 undecodable video frames skipped so far"]


def test_adapter_resumes_from_a_stored_checkpoint(adapter):
    proc, rec, calls = adapter
    stored = processing.Checkpoint("fp", "drive-1", 10, 30, 0, {"k": 0}).to_dict()
    chunks = list(proc.process(rec, resume=stored, on_progress=lambda *a: None))
    assert calls[0]["resume"] == processing.Checkpoint.from_dict(stored)
    assert [c.done for c in chunks] == [20, 30] and all(c.route == [] for c in chunks)


def test_unknown_processing_option_is_a_config_error(tmp_path, monkeypatch):
    monkeypatch.setattr(PipelineProcessor, "_make_osm_source", staticmethod(lambda config: "OSM"))
    with pytest.raises(ConfigError, match=r"processing\.options"):
        PipelineProcessor(make_config(tmp_path, processing={"options": {"colour": "red"}}))


def test_run_check_needs_a_road_map(tmp_path, capsys):
    path = write_config(tmp_path, "http://127.0.0.1:9")
    assert main(["run", "--config", str(path), "--check"]) == 1
    assert "give osm_file or overpass_url" in capsys.readouterr().err


def test_run_check_looks_at_the_state_dir(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(PipelineProcessor, "_make_osm_source", staticmethod(lambda config: "OSM"))
    path = write_config(tmp_path, "http://127.0.0.1:9")
    state = make_config(tmp_path).state_dir
    assert main(["run", "--config", str(path), "--check"]) == 0 and not state.exists()  # nothing created
    assert "configuration valid" in capsys.readouterr().out
    state.parent.mkdir(parents=True, exist_ok=True)
    state.write_text("")
    assert main(["run", "--config", str(path), "--check"]) == 1
    assert f"state_dir {state} exists and is not a folder" in capsys.readouterr().err
    state.unlink()
    state.mkdir()
    (state / "state.sqlite").write_bytes(b"not a database at all, " * 100)
    assert main(["run", "--config", str(path), "--check"]) == 1
    assert "state.sqlite: not a usable state database" in capsys.readouterr().err


def test_thin_route_keeps_spacing_and_the_end():
    pts = [(-83.0 + i * 1e-5, 42.0) for i in range(1000)]  # ~0.8 m apart, ~820 m in all
    thin = thin_route(pts, spacing_m=50)
    assert thin[0] == pts[0] and thin[-1] == pts[-1] and 15 <= len(thin) <= 18
    assert thin_route([(float("nan"), 1.0)]) == []


def test_the_detector_settings_reach_the_pipeline(tmp_path, monkeypatch):
    from edge_agent.sources.perceived_video import PerceptionSettings

    monkeypatch.setattr(PipelineProcessor, "_make_osm_source", staticmethod(lambda config: "OSM"))
    calls: list[dict[str, object]] = []
    monkeypatch.setattr(processing, "process_recording", _fake_process_recording(calls))
    perception = {
        "threshold": 0.6,
        "roi_top_px": 40,
        "roi_bottom_px": 500,
        "refine_mounting": True,
        "lane_width_m": 3.5,
    }
    cfg = make_config(tmp_path, processing={"perception": perception})
    d = write_recording(cfg.recordings.dir, "rec")
    rec = inspect(d, cfg.recordings, time.time())
    assert isinstance(rec, Recording)
    list(PipelineProcessor(cfg).process(rec, resume=None, on_progress=lambda *a: None))
    assert calls[0]["perception"] == PerceptionSettings(
        threshold=0.6, roi_top_px=40.0, roi_bottom_px=500.0, refine_mounting=True, lane_width_m=3.5
    )


def test_the_mounting_refinement_is_logged_once_per_run(adapter, monkeypatch, caplog):
    proc, rec, _ = adapter
    note = "mounting from 30 frames of the video: pitch 2.86°, yaw -0.18°, height 1.374 m"
    monkeypatch.setattr(processing, "process_recording", _fake_process_recording([], mounting=note))
    with caplog.at_level("INFO", logger="edge_agent.daemon.processor"):
        list(proc.process(rec, resume=None, on_progress=lambda *a: None))
    assert [r.getMessage() for r in caplog.records if "mounting" in r.getMessage()] == [f"{rec.recording_id}: {note}"]


def test_a_model_is_found_next_to_the_config_and_loaded_at_start(tmp_path, monkeypatch, capsys):
    from edge_agent.daemon.config import load_config
    from tests.unit.edge.perception.onnx_graphs import const_model
    from tests.unit.edge.perception.test_onnx_backend import _clrnet_pred

    monkeypatch.setattr(PipelineProcessor, "_make_osm_source", staticmethod(lambda config: "OSM"))
    path = write_config(tmp_path, "http://127.0.0.1:9", processing={"perception": {"model": "models/lanes.onnx"}})
    assert main(["run", "--config", str(path), "--check"]) == 1
    err = capsys.readouterr().err
    assert f"processing.perception: model {tmp_path / 'models' / 'lanes.onnx'}: no such file" in err, err
    (tmp_path / "models").mkdir()
    const_model(tmp_path / "models" / "lanes.onnx", [1, 3, 320, 800], {"pred": _clrnet_pred()})
    assert main(["run", "--config", str(path), "--check"]) == 1
    assert "no model card next to it" in capsys.readouterr().err
    (tmp_path / "models" / "lanes.lane.yaml").write_text("family: clrnet\n")
    assert main(["run", "--config", str(path), "--check"]) == 0
    settings = PipelineProcessor(load_config(path))._perception
    assert settings.model == tmp_path / "models" / "lanes.onnx" and settings.threshold == 0.75


def test_a_mask_is_found_next_to_the_config_and_checked_at_start(tmp_path, monkeypatch, capsys):
    import cv2
    import numpy as np

    from edge_agent.daemon.config import load_config

    monkeypatch.setattr(PipelineProcessor, "_make_osm_source", staticmethod(lambda config: "OSM"))
    path = write_config(tmp_path, "http://127.0.0.1:9", processing={"perception": {"mask": "masks/dashcam.png"}})
    assert main(["run", "--config", str(path), "--check"]) == 1
    err = capsys.readouterr().err
    assert f"processing.perception: mask {tmp_path / 'masks' / 'dashcam.png'}: no such file" in err, err
    (tmp_path / "masks").mkdir()
    cv2.imwrite(str(tmp_path / "masks" / "dashcam.png"), np.zeros((36, 48), np.uint8))
    assert main(["run", "--config", str(path), "--check"]) == 1
    assert "dashcam.png hides every pixel" in capsys.readouterr().err
    cv2.imwrite(str(tmp_path / "masks" / "dashcam.png"), np.full((36, 48), 255, np.uint8))
    assert main(["run", "--config", str(path), "--check"]) == 0
    # Its size is the camera's business: checked against each recording's camera file.
    assert PipelineProcessor(load_config(path))._perception.mask == tmp_path / "masks" / "dashcam.png"


@pytest.mark.parametrize(
    ("perception", "message"),
    [
        ({"threshold": 2}, "processing.perception.threshold"),
        ({"batch_size": 0}, "processing.perception.batch_size"),
        ({"roi_bottom_px": float("nan")}, "processing.perception.roi_bottom_px"),
        ({"detector": "onnx"}, "unknown key 'processing.perception.detector'"),
        ({"card": "c.yaml"}, "processing.perception: a model card needs its model"),
        ({"model": "m.onnx", "roi_bottom_px": 500}, "processing.perception: the ROI rows bound what the classical"),
        ({"model": "m.onnx", "mask": "m.png"}, "processing.perception: a mask hides pixels from the classical"),
        ({"lane_width_m": 3.5}, "processing.perception: lane_width_m sets the height .* it needs refine_mounting"),
        ({"refine_mounting": True, "lane_width_m": 12}, "processing.perception: lane_width_m 12 is outside 2..6 m"),
    ],
)
def test_detector_settings_mistakes_name_the_key(tmp_path, monkeypatch, perception, message):
    monkeypatch.setattr(PipelineProcessor, "_make_osm_source", staticmethod(lambda config: "OSM"))
    with pytest.raises(ConfigError, match=message):
        PipelineProcessor(make_config(tmp_path, processing={"perception": perception}))
