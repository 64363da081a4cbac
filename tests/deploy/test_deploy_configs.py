"""The configuration files of deploy/: Zenoh accepts each JSON5, the daemon accepts the TOML."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import zenoh
from deploy_support import DEPLOY

JSON5_FILES = sorted(DEPLOY.rglob("*.json5"))
TOML = DEPLOY / "lidarloc.toml"


def test_there_are_three_zenoh_configs() -> None:
    """The client for the CLI, the robot's fleet client and the router example are all there."""
    assert {p.name for p in JSON5_FILES} == {
        "cli-client.json5",
        "fleet-client.json5",
        "fleet-router.json5",
    }


@pytest.mark.parametrize("path", JSON5_FILES, ids=lambda p: p.name)
def test_zenoh_accepts_the_file_and_it_never_scouts(path: Path) -> None:
    """Zenoh 1.10 parses the file (it rejects unknown keys and values) and scouting is off."""
    cfg = zenoh.Config.from_file(str(path))
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False
    assert json.loads(cfg.get_json("scouting/gossip/enabled")) is False


def test_cli_client_reaches_only_the_local_daemon() -> None:
    """The CLI config is a client of tcp/127.0.0.1:7447 and listens nowhere."""
    cfg = zenoh.Config.from_file(str(DEPLOY / "zenoh" / "cli-client.json5"))
    assert json.loads(cfg.get_json("mode")) == "client"
    assert json.loads(cfg.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(cfg.get_json("listen/endpoints")) == []


@pytest.mark.parametrize("name", ["fleet-client.json5", "fleet-router.json5"])
def test_fleet_files_use_mutual_tls_only(name: str) -> None:
    """Both fleet ends speak TLS only, demand a client certificate and enforce access control."""
    cfg = zenoh.Config.from_file(str(DEPLOY / "zenoh" / name))
    assert json.loads(cfg.get_json("transport/link/protocols")) == ["tls"]
    assert json.loads(cfg.get_json("transport/link/tls/enable_mtls")) is True
    endpoints = json.loads(cfg.get_json("listen/endpoints")) + json.loads(
        cfg.get_json("connect/endpoints")
    )
    assert endpoints and all(e.startswith("tls/") for e in endpoints)
    acl = json.loads(cfg.get_json("access_control"))
    assert acl["enabled"] is True and acl["default_permission"] == "deny"


def test_every_toml_key_is_commented() -> None:
    """Each key line of the default configuration has a comment right above it."""
    lines = TOML.read_text().splitlines()
    for number, line in enumerate(lines):
        if re.match(r"^[a-z_]+\s*=", line):
            assert lines[number - 1].startswith("#"), f"line {number + 1} has no comment: {line}"


def test_default_robot_config_decodes_with_the_daemons_loader() -> None:
    """deploy/lidarloc.toml decodes with daemon.config: an RPLIDAR on /dev/lidar, and the fleet
    client profile, relative to the file, as the Zenoh config the daemon merges."""
    config_mod = pytest.importorskip("daemon.config")
    config = config_mod.load_config(TOML)
    assert config.lidar.model == "rplidar"
    assert config.lidar.port == "/dev/lidar"
    assert Path(config.zenoh.config_file) == DEPLOY / "zenoh" / "fleet-client.json5"


def test_the_daemons_merged_session_is_the_fleet_profile() -> None:
    """Merged over the daemon's loopback defaults, the fleet profile wins: a TLS peer that listens
    nowhere and retries the router in the background, with access control on; Zenoh accepts it."""
    config_mod = pytest.importorskip("daemon.config")
    session_mod = pytest.importorskip("daemon.zenoh_session")
    merged = session_mod.session_dict(config_mod.load_config(TOML).zenoh)
    assert merged["mode"] == "peer"
    assert merged["listen"]["endpoints"] == []
    assert merged["connect"]["endpoints"] == ["tls/fleet-router.warehouse.example:7447"]
    assert (merged["connect"]["timeout_ms"], merged["connect"]["exit_on_failure"]) == (-1, False)
    assert merged["access_control"]["enabled"] is True
    assert merged["scouting"] == {"multicast": {"enabled": False}, "gossip": {"enabled": False}}
    zenoh.Config.from_json5(json.dumps(merged))
