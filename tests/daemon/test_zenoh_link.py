"""The daemon's links to its router: an unreachable router is a warning and a status field, and
the link comes back by itself when the router appears."""

from __future__ import annotations

import json
from pathlib import Path

import zenoh
from _support import DaemonProcess, client_session, daemon_config, poll, query
from support import free_port

from daemon.zenoh_session import loopback_defaults
from protocol import Status, robot_keys


def status_of(session: zenoh.Session, robot: str) -> Status | None:
    replies = query(session, robot_keys(robot).status)
    return next((m for ok, m in replies if ok and isinstance(m, Status)), None)


def log_events(daemon: DaemonProcess) -> list[dict[str, object]]:
    """The daemon's JSON log lines (each `<priority>{...}`), decoded."""
    events = []
    for line in daemon.logs().splitlines():
        if line.startswith("<") and ">{" in line:
            events.append(json.loads(line.split(">", 1)[1]))
    return events


def test_unreachable_router_is_warned_and_in_status_until_it_comes(tmp_path: Path) -> None:
    """A daemon told to connect to a router nobody runs starts (it is a peer), logs
    `zenoh_unreachable` as a warning naming the endpoint, and says `connected: false` in status;
    once a router listens there, status says connected and the log `zenoh_connected`."""
    listen_port, router_port = free_port(), free_port()
    router_endpoint = f"tcp/127.0.0.1:{router_port}"
    daemon = DaemonProcess(
        tmp_path, "z1", daemon_config("z1", listen_port, connect=(router_endpoint,))
    )
    router: zenoh.Session | None = None
    try:
        session = client_session(f"tcp/127.0.0.1:{listen_port}")
        status = poll(lambda: status_of(session, "z1"), timeout_s=20.0)
        assert status.zenoh.connect == [router_endpoint]
        assert status.zenoh.connected is False and status.zenoh.routers == 0

        def unreachable_warning() -> dict[str, object] | None:
            return next((e for e in log_events(daemon) if e["event"] == "zenoh_unreachable"), None)

        # Warned after 3 s of trying; generous for a loaded machine.
        warning = poll(unreachable_warning, timeout_s=20.0, interval_s=0.1)
        assert warning["level"] == "warning" and warning["connect"] == [router_endpoint]
        assert daemon.alive()

        router = zenoh.open(
            zenoh.Config.from_json5(
                json.dumps(loopback_defaults("router", listen=[router_endpoint]))
            )
        )

        def connected() -> Status | None:
            status = status_of(session, "z1")
            return status if status is not None and status.zenoh.connected else None

        status = poll(connected, timeout_s=20.0, interval_s=0.2)
        assert status.zenoh.routers == 1
        poll(
            lambda: any(e["event"] == "zenoh_connected" for e in log_events(daemon)),
            timeout_s=10.0,
        )
        session.close()
    finally:
        assert daemon.stop() == 0
        if router is not None:
            router.close()


def test_a_listening_daemon_has_nothing_to_warn_about(tmp_path: Path) -> None:
    """The loopback default connects nowhere: status `connect` is empty, a peer connecting in
    is counted but is not `connected` (that means reaching `connect`), and no warning is
    logged however long it runs."""
    listen_port = free_port()
    endpoint = f"tcp/127.0.0.1:{listen_port}"
    daemon = DaemonProcess(tmp_path, "z2", daemon_config("z2", listen_port))
    try:
        session = client_session(endpoint)
        peer = client_session(endpoint, mode="peer")

        def old_enough() -> Status | None:
            status = status_of(session, "z2")
            return status if status is not None and status.uptime_s > 4.0 else None

        status = poll(old_enough, timeout_s=30.0, interval_s=0.2)
        assert status.zenoh.connect == [] and status.zenoh.peers == 1
        assert status.zenoh.connected is False
        assert not any(e["event"] == "zenoh_unreachable" for e in log_events(daemon))
        peer.close()
        session.close()
    finally:
        assert daemon.stop() == 0
