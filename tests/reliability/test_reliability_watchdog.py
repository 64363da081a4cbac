"""The systemd watchdog, against a fake NOTIFY_SOCKET: pings stop when the worker hangs.

The test binds a unix datagram socket, as systemd does, and starts the daemon with NOTIFY_SOCKET
and WATCHDOG_USEC (WatchdogSec = 2 s, so the daemon pings every 1 s) and `daemon.stall_s = 1`.
The test hook (LIDARLOC_TEST_HOOKS=1: SIGUSR1 hangs the worker thread, SIGUSR2 releases it)
stands for a wedged estimator.
"""

from __future__ import annotations

import itertools
import signal
import socket
import threading
import time
from pathlib import Path

from reliability_support import Figures, poll, start_rig, stop_rig

WATCHDOG_S = 2.0  # WatchdogSec
PING_S = WATCHDOG_S / 2  # what the daemon derives from WATCHDOG_USEC
STALL_S = 1.0


class NotifySocket:
    """A bound AF_UNIX datagram socket recording (arrival time, field) for each sd_notify field."""

    def __init__(self, path: Path) -> None:
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(str(path))
        self.sock.settimeout(0.1)
        self.fields: list[tuple[float, str]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                continue
            now_s = time.monotonic()
            with self._lock:
                self.fields += [(now_s, field) for field in data.decode().split("\n")]

    def times(self, field: str) -> list[float]:
        with self._lock:
            return [t for t, f in self.fields if f == field]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()


def test_pings_stop_when_the_worker_hangs(tmp_path: Path, figures: Figures) -> None:
    """READY=1 first; WATCHDOG=1 every ~1 s while healthy; none from ≤ stall_s after the worker
    hangs (so systemd's 2 s watchdog fires); pings again once it is released; STOPPING=1 at exit."""
    notify = NotifySocket(tmp_path / "notify")
    env = {
        "NOTIFY_SOCKET": str(tmp_path / "notify"),
        "WATCHDOG_USEC": str(int(WATCHDOG_S * 1e6)),
        "LIDARLOC_TEST_HOOKS": "1",
    }
    rig = start_rig(tmp_path, "wd", env=env, extra=f"[daemon]\nstall_s = {STALL_S}")
    try:
        poll(lambda: rig.watch.first_status("ok", 0.0), timeout_s=30.0)
        poll(lambda: len(notify.times("WATCHDOG=1")) >= 3, timeout_s=10.0)
        ready = notify.times("READY=1")
        assert len(ready) == 1 and ready[0] < notify.times("WATCHDOG=1")[0]
        pings = notify.times("WATCHDOG=1")
        assert all(0.5 * PING_S < b - a < 1.5 * PING_S for a, b in itertools.pairwise(pings))

        hung = time.monotonic()
        rig.daemon.signal(signal.SIGUSR1)
        time.sleep(2 * WATCHDOG_S)  # long enough for systemd to have fired
        released = time.monotonic()
        rig.daemon.signal(signal.SIGUSR2)
        resumed = poll(
            lambda: next((t for t in notify.times("WATCHDOG=1") if t > released), None),
            timeout_s=5.0,
        )
        during = [t for t in notify.times("WATCHDOG=1") if hung < t < released]
        last_s = max([t for t in notify.times("WATCHDOG=1") if t <= released], default=hung)
        assert rig.daemon.alive()
        assert last_s - hung < STALL_S + 0.2, (last_s - hung, during)
        assert released - last_s > WATCHDOG_S  # the silence systemd acts on
        assert resumed - released < PING_S + 0.3
        poll(lambda: rig.watch.first_pose(released), timeout_s=3.0)  # the worker works again

        rig.daemon.signal(signal.SIGTERM)
        assert rig.daemon.wait(5.0) == 0
        stopping = poll(lambda: notify.times("STOPPING=1"), timeout_s=2.0)
        assert stopping[0] > resumed
        figures.add("watchdog (worker hung)", "last WATCHDOG=1 after the hang", last_s - hung)
        figures.add("watchdog (worker hung)", "first WATCHDOG=1 after release", resumed - released)
    finally:
        logs = rig.daemon.logs()
        rc = stop_rig(rig)
        notify.close()
    assert rc == 0, logs[-3000:]
