"""Scenario files: the built-in one loads, bad ones get a ConfigError naming the key."""

from __future__ import annotations

from pathlib import Path

import pytest

from edge_agent.errors import ConfigError
from edge_agent.sim.dataroot import resolve_source
from edge_agent.sim.scenario import load_scenario


def test_builtin_scenario_is_thesis_like():
    sc = load_scenario(None)
    assert sc.drives.count == 16
    assert (sc.camera.width, sc.camera.height, sc.camera.fx, sc.camera.cx, sc.camera.cy) == (1920, 1440, 1100, 960, 720)
    assert sc.camera.height_m == 1.35 and sc.markings.dash_length_m == 4.0 and sc.road.lane_width_m == 3.65
    assert sc.road.source == "osm" and sc.road.ways


def test_overrides_apply_and_revalidate():
    sc = load_scenario(None).with_overrides(drives=3, seed=7)
    assert (sc.drives.count, sc.seed) == (3, 7)
    assert sc.gnss.outliers.count <= 3


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("road: {source: osm, file: x.pbf, ways: [1]}\ndrives: {count: '3'}\n", "drives.count"),
        ("road: {source: osm, file: x.pbf, ways: [1]}\ndrivs: {}\n", "drivs"),
        ("road: {source: osm, file: x.pbf, ways: [1]}\ngnss: {slow_tau_s: -5}\n", "gnss.slow_tau_s"),
        ("road: {source: osm, file: x.pbf, ways: [1]}\ndrives: {speed_mps: [30, 20]}\n", "drives.speed_mps"),
        ("road: {source: osm, file: x.pbf, ways: [1]}\ncamera: {fx: 1100, colour: red}\n", "camera.colour"),
        ("road: {source: osm, file: x.pbf}\n", "road.ways"),
        ("road: {source: opendrive, file: x.xodr, road: '0'}\n", "road.origin"),
        ("road: {source: osm, file: x.pbf, ways: [1]}\ngnss: {outliers: {drives: [40]}}\n", "gnss.outliers.drives"),
        ("road: {source: osm, file: x.pbf, ways: [1]}\nseed: 1.5\n", "seed"),
    ],
)
def test_bad_scenarios_name_the_key(tmp_path: Path, text: str, key: str):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_scenario(path)
    assert key in str(err.value)
    assert str(path) in str(err.value)


def test_unreadable_and_non_mapping_files(tmp_path: Path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_scenario(tmp_path / "missing.yaml")
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="mapping"):
        load_scenario(tmp_path / "list.yaml")
    (tmp_path / "broken.yaml").write_text("road: {source: [\n")
    with pytest.raises(ConfigError, match="YAML"):
        load_scenario(tmp_path / "broken.yaml")


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"name: \xe9t\xe9\n", "byte offset 6: not UTF-8 text"),
        (b"seed: " + b"1" * 5001 + b"\n", "not usable YAML: Exceeds the limit (4300 digits)"),
        (b"[" * 100_000 + b"]" * 100_000, "not usable YAML: nested too deeply"),
        (b"drives: {first_day: 2026-13-45}\n", "not usable YAML: month must be in 1..12"),
        (b"road: {source: [\n", "not valid YAML"),
    ],
)
def test_files_that_are_not_yaml_text_are_one_line_errors(tmp_path: Path, content: bytes, message: str):
    path = tmp_path / "s.yaml"
    path.write_bytes(content)
    with pytest.raises(ConfigError) as err:
        load_scenario(path)
    assert f"scenario file {path}: " in str(err.value) and message in str(err.value)
    assert "\n" not in str(err.value)


def test_missing_data_root_says_what_to_set(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setenv("HDMAP_DATA", str(tmp_path / "nowhere"))
    with pytest.raises(ConfigError, match="HDMAP_DATA"):
        resolve_source("osm_motorway_lanes/harrisburg.osm.pbf")
    monkeypatch.setenv("HDMAP_DATA", str(tmp_path))
    with pytest.raises(ConfigError, match="not found under the data root"):
        resolve_source("osm_motorway_lanes/harrisburg.osm.pbf")
