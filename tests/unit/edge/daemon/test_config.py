"""Strict validation of the daemon's YAML configuration."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from edge_agent.cli import main
from edge_agent.daemon.config import load_config, parse_config
from edge_agent.errors import ConfigError
from edge_agent.uplink.sender import MeteredPolicy, NetworkState

from .helpers import config_dict, write_config

MINIMAL = """
vehicle_id: veh-17
state_dir: state
recordings:
  dir: /data/recordings
server:
  base_url: https://maps.example.org
  token_file: secrets/token
"""


def test_minimal_config_defaults_and_relative_paths(tmp_path):
    path = tmp_path / "cfg.yaml"
    path.write_text(MINIMAL)
    cfg = load_config(path)
    assert cfg.state_dir == tmp_path / "state"  # relative to the config file's folder
    assert cfg.server.token_file == tmp_path / "secrets" / "token"
    assert cfg.recordings.dir == Path("/data/recordings")
    assert cfg.recordings.complete_marker == ".complete"
    assert cfg.sender.metered_policy is MeteredPolicy.SMALL_OR_URGENT
    assert cfg.network.missing is NetworkState.UNMETERED
    assert cfg.mapcache.zoom == 15
    assert cfg.state_db == tmp_path / "state" / "state.sqlite"
    cs = cfg.client_settings()
    assert (cs.base_url, cs.token, cs.read_timeout_s) == ("https://maps.example.org", None, 30.0)


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d.update(colour="red"), "unknown key 'colour'"),
        (lambda d: d["sender"].update(backof_base_s=1), "unknown key 'sender.backof_base_s'"),
        (lambda d: d["recordings"].pop("dir"), "missing key 'recordings.dir'"),
        (lambda d: d.pop("vehicle_id"), "missing key 'vehicle_id'"),
        (lambda d: d["sender"].update(metered_policy="sometimes"), "sender.metered_policy"),
        (lambda d: d["sender"].update(backoff_base_s=-1), "sender.backoff_base_s"),
        (lambda d: d["server"].update(base_url="ftp://x"), "server.base_url"),
        (lambda d: d["server"].update(token_file="t"), "exactly one of token and token_file"),
        (lambda d: d["mapcache"].update(zoom=40), "mapcache.zoom"),
        (lambda d: d.update(idle={"ignition": "/run/ign"}), "unknown key 'idle.ignition'"),
        (lambda d: d["processing"].update(osm_file="a.osm", overpass_url="http://o"), "at most one"),
    ],
)
def test_bad_configs_name_the_key(tmp_path, mutate, message):
    data = config_dict(tmp_path)
    mutate(data)
    with pytest.raises(ConfigError, match=r"cfg\.yaml") as info:
        parse_config(data, source="cfg.yaml")
    assert message in str(info.value)


def test_not_yaml_and_not_a_mapping(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("vehicle_id: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(bad)
    bad.write_text("- a list\n")
    with pytest.raises(ConfigError, match="mapping"):
        load_config(bad)
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "absent.yaml")


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"vehicle_id: v\xe9h\n", "byte offset 13: not UTF-8 text"),
        (b"[" * 100_000 + b"]" * 100_000, "not usable YAML: nested too deeply"),
        (b"vehicle_id: " + b"7" * 5001 + b"\n", "not usable YAML: Exceeds the limit"),
    ],
)
def test_config_files_that_are_not_yaml_text(tmp_path, content, message):
    path = tmp_path / "cfg.yaml"
    path.write_bytes(content)
    with pytest.raises(ConfigError, match=r"cfg\.yaml") as info:
        load_config(path)
    assert message in str(info.value)


def test_cli_reports_a_config_error_on_one_line(tmp_path, capsys):
    path = write_config(tmp_path, "http://127.0.0.1:9")
    data = yaml.safe_load(path.read_text())
    data["sender"]["retries"] = 3
    path.write_text(yaml.safe_dump(data))
    assert main(["run", "--config", str(path)]) == 1
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "unknown key 'sender.retries'" in err and err.startswith("edge-agent run:")
