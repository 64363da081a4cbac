"""Fleet test helpers: the deploy/zenoh files pointed at a loopback router and a test PKI."""

from __future__ import annotations

import json
from pathlib import Path

import zenoh
from deploy_support import DEPLOY, Identity, Pki

ROBOT = "z250-01"
SET_POSE = f"robots/{ROBOT}/lidarloc/cmd/set_pose"
POSE = f"robots/{ROBOT}/lidarloc/pose"
STATUS = f"robots/{ROBOT}/lidarloc/status"
ALIVE = f"robots/{ROBOT}/lidarloc/alive"
BASE_ODOM = f"robots/{ROBOT}/base/odom"  # input: the robot's wheel odometry from its base
REQUEST = b'{"x": 1.0, "y": 2.0, "theta": 0.5}'


def router_config(path: Path, port: int, pki: Pki) -> zenoh.Config:
    """The router file with a loopback listener and the test PKI."""
    cfg = zenoh.Config.from_file(str(path))
    me = pki.leaves["fleet-router"]
    cfg.insert_json5("listen/endpoints", json.dumps([f"tls/127.0.0.1:{port}"]))
    cfg.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(pki.ca)))
    cfg.insert_json5("transport/link/tls/listen_certificate", json.dumps(str(me.cert)))
    cfg.insert_json5("transport/link/tls/listen_private_key", json.dumps(str(me.key)))
    return cfg


def robot_config(port: int, pki: Pki) -> zenoh.Config:
    """deploy/zenoh/fleet-client.json5 pointed at the loopback router and the test PKI."""
    cfg = zenoh.Config.from_file(str(DEPLOY / "zenoh" / "fleet-client.json5"))
    me = pki.leaves[ROBOT]
    cfg.insert_json5("connect/endpoints", json.dumps([f"tls/127.0.0.1:{port}"]))
    cfg.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(pki.ca)))
    cfg.insert_json5("transport/link/tls/connect_certificate", json.dumps(str(me.cert)))
    cfg.insert_json5("transport/link/tls/connect_private_key", json.dumps(str(me.key)))
    return cfg


def client_config(port: int, ca: Path, me: Identity | None) -> zenoh.Config:
    """A monitor-style client: loopback TLS, no scouting, optionally a client certificate."""
    tls: dict[str, object] = {"root_ca_certificate": str(ca), "enable_mtls": me is not None}
    if me is not None:
        tls |= {"connect_certificate": str(me.cert), "connect_private_key": str(me.key)}
    cfg = {
        "mode": "client",
        "connect": {"endpoints": [f"tls/127.0.0.1:{port}"]},
        "listen": {"endpoints": []},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"link": {"tls": tls}},
    }
    return zenoh.Config.from_json5(json.dumps(cfg))


def replies(session: zenoh.Session, key: str, payload: bytes | None = None) -> list[bytes]:
    """Payloads of the OK replies to a get; error replies count as failures of the test."""
    out = []
    for reply in session.get(key, payload=payload, timeout=2.0):
        assert reply.ok is not None, f"error reply on {key}: {reply.err}"
        out.append(reply.ok.payload.to_bytes())
    return out


def substitute(text: str, changes: dict[str, str]) -> str:
    """`text` with each key replaced by its value; each key must occur exactly once."""
    for old, new in changes.items():
        assert text.count(old) == 1, f"{old!r} occurs {text.count(old)} times"
        text = text.replace(old, new)
    return text


def fleet_robot_config(folder: Path, port: int, pki: Pki) -> Path:
    """The installed layout (lidarloc.toml beside zenoh/fleet-client.json5) in `folder`."""
    robot = pki.leaves["z250-01"]
    client = substitute(
        (DEPLOY / "zenoh" / "fleet-client.json5").read_text(),
        {
            "tls/fleet-router.warehouse.example:7447": f"tls/127.0.0.1:{port}",
            "/etc/lidarloc/tls/fleet-ca.pem": str(pki.ca),
            "/etc/lidarloc/tls/robot.pem": str(robot.cert),
            "/etc/lidarloc/tls/robot.key": str(robot.key),
        },
    )
    (folder / "zenoh").mkdir()
    (folder / "zenoh" / "fleet-client.json5").write_text(client)
    toml = substitute(
        (DEPLOY / "lidarloc.toml").read_text(),
        {'model = "rplidar"': 'model = "sim"', 'format = "auto"': 'format = "json"'},
    )
    (folder / "lidarloc.toml").write_text(toml)
    return folder / "lidarloc.toml"
