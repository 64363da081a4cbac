"""The fleet path: two daemons and a monitor that meet only through a Zenoh router.

zenohd is not installable here; a Python session in router mode stands in for it, on loopback.
The daemons are clients of the router (as on a real fleet) and listen nowhere, so the monitor
can reach them only through it.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import zenoh
from _support import Collector, DaemonProcess, client_session, daemon_config, poll, query
from support import free_port

from daemon.zenoh_session import loopback_defaults
from protocol import FLEET_ALIVE, FLEET_ALL, Pose, Status, robot_keys, robot_of


def test_monitor_sees_both_robots_through_the_router(tmp_path: Path) -> None:
    """One wildcard subscription gets poses of r1 and r2; liveliness shows both, then one."""
    port = free_port()
    router_endpoint = f"tcp/127.0.0.1:{port}"
    router = zenoh.open(
        zenoh.Config.from_json5(json.dumps(loopback_defaults("router", listen=[router_endpoint])))
    )
    daemons = {
        robot: DaemonProcess(
            tmp_path,
            robot,
            daemon_config(
                robot, None, mode="client", connect=(router_endpoint,), extra=f"[sim]\nseed = {i}\n"
            ),
        )
        for i, robot in enumerate(("r1", "r2"))
    }
    try:
        monitor = client_session(router_endpoint)
        collector = Collector(monitor, FLEET_ALL)
        alive: dict[str, bool] = {}
        monitor.liveliness().declare_subscriber(
            FLEET_ALIVE,
            lambda s: alive.__setitem__(str(s.key_expr), s.kind == zenoh.SampleKind.PUT),
            history=True,
        )

        def robots_with_poses() -> set[str]:
            return {m.robot for m in collector.messages(Pose)}

        poll(lambda: robots_with_poses() == {"r1", "r2"}, timeout_s=30.0)
        poll(
            lambda: alive == {robot_keys("r1").alive: True, robot_keys("r2").alive: True},
            timeout_s=10.0,
        )
        keys = {robot_of(k) for k, _, _ in collector.items()}
        assert keys == {"r1", "r2"}
        ((ok, status),) = query(monitor, robot_keys("r2").status)
        assert ok and isinstance(status, Status) and status.robot == "r2"

        assert daemons["r1"].stop() == 0
        poll(lambda: alive.get(robot_keys("r1").alive) is False, timeout_s=5.0)
        since = time.monotonic()
        poll(lambda: collector.messages(Pose, since), timeout_s=5.0)
        assert {m.robot for m in collector.messages(Pose, since + 0.5)} <= {"r2"}
        assert alive[robot_keys("r2").alive] is True
        monitor.close()
    finally:
        for daemon in daemons.values():
            daemon.stop()
        router.close()
