"""The daemon as a subprocess: `python -m daemon run --config FILE`, its log in a file.

The one launcher of the tests (daemon/, reliability/, deploy/): a test never talks to a real
systemd nor inherits the fault-injection hooks by accident, and a daemon that does not stop in
time fails the test with the end of its log.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

# Variables a test's daemon must not inherit from the test's own environment.
SCRUBBED_ENV = ("NOTIFY_SOCKET", "WATCHDOG_USEC", "WATCHDOG_PID", "LIDARLOC_TEST_HOOKS")
# The kernels a daemon runs as shipped (compiled when numba imports): for the tests that are
# about the product as installed. The others' processes run the numpy kernels (tests/conftest.py).
SHIPPED_KERNELS = {"LIDARLOC_KERNELS": "auto"}


class DaemonProcess:
    """`python -m daemon run --config FILE` as a subprocess; logs in a file; /proc counts.

    Args:
        tmp_path: where the configuration (when given as text) and the log are written.
        name: the stem of those files.
        config: the TOML text (written to `tmp_path/name.toml`), or the path of a file to use.
        env: variables set for the daemon over the test's environment (less SCRUBBED_ENV).
        wrapper: a command the daemon runs under (e.g. `strace -f -o FILE`).
    """

    def __init__(
        self,
        tmp_path: Path,
        name: str,
        config: str | Path,
        env: Mapping[str, str] | None = None,
        *,
        wrapper: Sequence[str] = (),
    ) -> None:
        if isinstance(config, Path):
            self.config_path = config
        else:
            self.config_path = tmp_path / f"{name}.toml"
            self.config_path.write_text(config)
        self.log_path = tmp_path / f"{name}.log"
        self._log = self.log_path.open("wb")
        full_env = dict(os.environ, PYTHONUNBUFFERED="1")
        for var in SCRUBBED_ENV:
            full_env.pop(var, None)
        full_env.update(env or {})
        self.proc = subprocess.Popen(
            [*wrapper, sys.executable, "-m", "daemon", "run", "--config", str(self.config_path)],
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
        """Everything the daemon printed so far (stdout and stderr)."""
        return self.log_path.read_text(errors="replace")

    output = logs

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

    def stop(self, timeout_s: float = 5.0) -> int:
        """SIGTERM, then SIGKILL if it does not exit within `timeout_s`; the exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)
        self._log.close()
        return int(self.proc.returncode)
