"""The daemon's lifetime seen from outside: liveliness, clean SIGTERM/SIGINT, SIGKILL, restart."""

from __future__ import annotations

import signal
import time
from pathlib import Path

import pytest
import zenoh
from _support import Collector, DaemonProcess, client_session, daemon_config, poll
from support import free_port

from protocol import Pose, Status, robot_keys

KEYS = robot_keys("life")


class LivelinessWatch:
    """Records PUT/DELETE liveliness samples on a key expression."""

    def __init__(self, session: zenoh.Session, keyexpr: str) -> None:
        self.events: list[tuple[str, bool, float]] = []
        self.sub = session.liveliness().declare_subscriber(keyexpr, self._on, history=True)

    def _on(self, sample: zenoh.Sample) -> None:
        self.events.append(
            (str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT, time.monotonic())
        )

    def alive(self) -> bool:
        return bool(self.events) and self.events[-1][1]

    def gone_since(self, t: float) -> float | None:
        return next((ts for _, alive, ts in self.events if not alive and ts >= t), None)


@pytest.mark.parametrize("how", ["SIGTERM", "SIGINT", "SIGKILL"])
def test_liveliness_follows_the_process(tmp_path: Path, how: str) -> None:
    """The token appears while the daemon runs and disappears at once when it ends.

    SIGTERM and SIGINT are clean: exit 0 within 2 s, a last status saying "stopping", the
    token undeclared. SIGKILL is not, yet the monitor sees the token go with the TCP link.
    """
    port = free_port()
    daemon = DaemonProcess(tmp_path, "life", daemon_config("life", port))
    try:
        monitor = client_session(f"tcp/127.0.0.1:{port}")
        watch = LivelinessWatch(monitor, "robots/*/lidarloc/alive")
        collector = Collector(monitor, KEYS.all)
        poll(watch.alive, timeout_s=20.0)
        assert watch.events[-1][0] == KEYS.alive
        poll(lambda: collector.messages(Pose), timeout_s=20.0)

        sent = time.monotonic()
        daemon.signal(getattr(signal, how))
        rc = daemon.wait(5.0)
        exited = time.monotonic() - sent
        gone = poll(lambda: watch.gone_since(sent), timeout_s=3.0)
        if how == "SIGKILL":
            assert rc == -signal.SIGKILL
        else:
            assert rc == 0, daemon.logs()[-2000:]
            assert exited < 2.0
            states = [s.state for s in collector.messages(Status)]
            assert states[-1] == "stopping"
        assert gone - sent < 2.0
        collector.close()
        monitor.close()
    finally:
        daemon.stop()
