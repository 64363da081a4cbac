"""Test harness shared by the test folders: free loopback ports, polling with a deadline, the
daemon as a subprocess. Import it by name (`from harness import ...`): `tests/` is on sys.path
through its conftest, while `import conftest` would name whichever folder's conftest came last."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

T = TypeVar("T")
ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nobody listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def poll(probe: Callable[[], T | None], timeout_s: float, interval_s: float = 0.02) -> T:
    """Call `probe` until it returns something truthy (not None, False, [], 0) and return that;
    fail at the deadline."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = probe()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"condition not met within {timeout_s} s: {probe}")
        time.sleep(interval_s)


class DaemonProcess:
    """`python -m daemon run --config FILE` as a subprocess; logs in a file; /proc counts."""

    def __init__(
        self, tmp_path: Path, name: str, config_text: str, env: dict[str, str] | None = None
    ) -> None:
        self.config_path = tmp_path / f"{name}.toml"
        self.config_path.write_text(config_text)
        self.log_path = tmp_path / f"{name}.log"
        self._log = self.log_path.open("wb")
        full_env = dict(os.environ, PYTHONUNBUFFERED="1")
        # Never talk to a real systemd from a test, nor inherit the test hooks by accident.
        for var in ("NOTIFY_SOCKET", "WATCHDOG_USEC", "WATCHDOG_PID", "LIDARLOC_TEST_HOOKS"):
            full_env.pop(var, None)
        full_env.update(env or {})
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "daemon", "run", "--config", str(self.config_path)],
            cwd=ROOT,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            env=full_env,
        )

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def logs(self) -> str:
        return self.log_path.read_text(errors="replace")

    def threads(self) -> int:
        return len(os.listdir(f"/proc/{self.pid}/task"))

    def fds(self) -> int:
        return len(os.listdir(f"/proc/{self.pid}/fd"))

    def counts(self) -> tuple[int, int]:
        """(threads, open file descriptors) of the daemon process now."""
        return self.threads(), self.fds()

    def signal(self, signum: int) -> None:
        self.proc.send_signal(signum)

    def wait(self, timeout_s: float) -> int:
        """The exit code; fails naming the daemon's last log lines when it does not exit in time."""
        try:
            return self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            # Leave it running for a moment: a stuck shutdown dumps its threads' stacks.
            time.sleep(1.0)
            raise AssertionError(
                f"daemon did not exit within {timeout_s} s; its log ends:\n{self.logs()[-6000:]}"
            ) from None

    def stop(self) -> int:
        """SIGTERM, then SIGKILL if it does not exit in time; the exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(5.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)
        self._log.close()
        return int(self.proc.returncode)
