"""Helpers for the deploy/ tests that run the real daemon: start it, wait for poses, stop it."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import zenoh
from deploy_support import DEPLOY

CHECKOUT = DEPLOY.parent
# The environment lidarloc.service gives the daemon.
UNIT_ENV = {
    "PYTHONUNBUFFERED": "1",
    "PYTHONFAULTHANDLER": "1",
    "PYTHONDONTWRITEBYTECODE": "1",
    "OPENBLAS_NUM_THREADS": "1",
}


class Running:
    """A daemon subprocess and everything it printed so far."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self.proc = proc
        self._lines: list[str] = []
        # Drain the output so that a chatty daemon never blocks on a full pipe.
        self._drain = threading.Thread(target=self._read, daemon=True)
        self._drain.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self._lines.append(line)

    def output(self) -> str:
        return "".join(self._lines)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout_s: float = 10.0) -> int:
        """SIGTERM, then the exit code; SIGKILL if it has not stopped within `timeout_s`."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)
        self._drain.join(timeout=5)
        return self.proc.returncode


@contextmanager
def daemon(config: Path, wrapper: Sequence[str] = ()) -> Iterator[Running]:
    """`lidarloc run --config CONFIG` as a subprocess, optionally under `wrapper` (e.g. strace),
    with the environment of lidarloc.service; stopped on exit."""
    cmd = [*wrapper, sys.executable, "-m", "daemon", "run", "--config", str(config)]
    proc = subprocess.Popen(
        cmd,
        cwd=CHECKOUT,
        env=dict(os.environ, **UNIT_ENV),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    running = Running(proc)
    try:
        yield running
    finally:
        running.stop()


class Poses:
    """Collects decoded pose messages from a subscriber callback."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._items: list[dict[str, object]] = []

    def __call__(self, sample: zenoh.Sample) -> None:
        message = json.loads(sample.payload.to_bytes())
        with self._lock:
            self._items.append(message)

    def items(self) -> list[dict[str, object]]:
        with self._lock:
            return list(self._items)

    def wait(self, count: int, running: Running, within_s: float) -> list[dict[str, object]]:
        """At least `count` poses, polling until `within_s` passes or the daemon dies."""
        deadline = time.monotonic() + within_s
        while len(self.items()) < count:
            assert running.alive(), f"daemon exited early:\n{running.output()[-3000:]}"
            assert time.monotonic() < deadline, f"only {len(self.items())} poses in {within_s} s"
            time.sleep(0.05)
        return self.items()
