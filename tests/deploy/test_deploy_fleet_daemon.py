"""The daemon itself on the fleet profile, behind the fleet router's access control.

deploy/lidarloc.toml and deploy/zenoh/fleet-client.json5 are used as installed; only the lidar
(simulated: no hardware here), the router's address and the certificate paths are changed.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
import zenoh
from deploy_daemon import Poses, daemon
from deploy_fleet import (
    ALIVE,
    SET_POSE,
    STATUS,
    client_config,
    fleet_robot_config,
    replies,
    router_config,
)
from deploy_support import DEPLOY, Pki


@pytest.mark.slow
def test_daemon_serves_the_fleet_through_the_router_acl(
    tmp_path: Path, pki: Pki, port: int
) -> None:
    """As a TLS client of the router, the daemon's poses and liveliness reach a monitor; the
    monitor's set_pose is refused before reaching the daemon; the manager's moves the pose."""
    router = zenoh.open(router_config(DEPLOY / "zenoh" / "fleet-router.json5", port, pki))
    sessions = [router]
    try:
        with daemon(fleet_robot_config(tmp_path, port, pki)) as running:
            monitor = zenoh.open(client_config(port, pki.ca, pki.leaves["fleet-monitor"]))
            sessions.append(monitor)
            manager = zenoh.open(client_config(port, pki.ca, pki.leaves["fleet-manager"]))
            sessions.append(manager)
            poses = Poses()
            sub = monitor.declare_subscriber("robots/*/lidarloc/pose", poses)
            first = poses.wait(3, running, within_s=30.0)
            assert {p["robot"] for p in first} == {"z250-01"}
            alive = monitor.liveliness().get("robots/*/lidarloc/alive", timeout=2.0)
            assert [str(r.ok.key_expr) for r in alive if r.ok] == [ALIVE]
            status = [json.loads(r) for r in replies(monitor, STATUS)]
            assert [(s["kind"], s["robot"]) for s in status] == [("status", "z250-01")]

            assert replies(monitor, SET_POSE, b'{"x": 50.0, "y": 60.0, "theta": 0.0}') == []
            accepted = replies(manager, SET_POSE, b'{"x": 5.0, "y": -3.0, "theta": 0.0}')
            assert len(accepted) == 1
            reply = json.loads(accepted[0])
            assert (reply["kind"], reply["x"], reply["y"]) == ("set_pose_reply", 5.0, -3.0)

            deadline = time.monotonic() + 10.0
            while not any(
                abs(p["x"] - 5.0) < 0.5 and abs(p["y"] + 3.0) < 0.5  # type: ignore[operator]
                for p in poses.items()[len(first) :]
            ):
                assert running.alive() and time.monotonic() < deadline, "set_pose never took effect"
                time.sleep(0.05)
            # Had the monitor's request got through, the pose would have jumped near (50, 60).
            assert all(abs(p["x"] - 50.0) > 10.0 for p in poses.items())  # type: ignore[operator]
            sub.undeclare()
            assert running.stop() == 0, running.output()[-3000:]
    finally:
        for session in reversed(sessions):
            session.close()
