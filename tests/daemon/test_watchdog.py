"""systemd seen from a fake NOTIFY_SOCKET: READY, WATCHDOG only while healthy, STOPPING."""

from __future__ import annotations

import signal
import socket
import threading
import time
from pathlib import Path

from _support import DaemonProcess, daemon_config, poll
from conftest import free_port


class NotifySocket:
    """A datagram socket standing in for systemd's notify socket; records what arrives."""

    def __init__(self, path: Path) -> None:
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(str(path))
        self.sock.settimeout(0.1)
        self.messages: list[tuple[float, str]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                continue
            self.messages.append((time.monotonic(), data.decode()))

    def pings(self, since: float, until: float = float("inf")) -> int:
        return sum(1 for t, m in self.messages if "WATCHDOG=1" in m and since <= t < until)

    def has(self, field: str) -> bool:
        return any(field in m.split("\n") for _, m in self.messages)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()


def test_watchdog_pings_stop_while_the_worker_hangs(tmp_path: Path) -> None:
    """READY once up; WATCHDOG at half of WatchdogSec while healthy; none while the worker is
    hung (test hook); pings again once it recovers; STOPPING on SIGTERM."""
    notify = NotifySocket(tmp_path / "notify")
    daemon = DaemonProcess(
        tmp_path,
        "wd",
        daemon_config("wd", free_port(), extra="[daemon]\nstall_s = 1.0\n"),
        env={
            "NOTIFY_SOCKET": str(tmp_path / "notify"),
            "WATCHDOG_USEC": "1000000",
            "LIDARLOC_TEST_HOOKS": "1",
        },
    )
    try:
        poll(lambda: notify.has("READY=1"), timeout_s=20.0)
        start = time.monotonic()
        poll(lambda: notify.pings(start) >= 3, timeout_s=5.0)  # every 0.5 s

        daemon.signal(signal.SIGUSR1)  # hang the worker
        hung = time.monotonic()
        time.sleep(3.0)  # stall_s (1 s) + one ping interval, then a quiet stretch to observe
        assert notify.pings(hung + 1.6, time.monotonic()) == 0

        daemon.signal(signal.SIGUSR2)  # release it
        released = time.monotonic()
        poll(lambda: notify.pings(released) >= 2, timeout_s=5.0)

        daemon.signal(signal.SIGTERM)
        assert daemon.wait(5.0) == 0
        poll(lambda: notify.has("STOPPING=1"), timeout_s=2.0)
    finally:
        daemon.stop()
        notify.close()
