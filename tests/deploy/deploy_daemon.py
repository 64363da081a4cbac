"""Helpers for the deploy/ tests that run the real daemon: start it, wait for poses, stop it."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import zenoh
from deploy_support import DEPLOY
from support import SHIPPED_KERNELS, DaemonProcess

CHECKOUT = DEPLOY.parent
# The environment lidarloc.service gives the daemon.
UNIT_ENV = {
    "PYTHONUNBUFFERED": "1",
    "PYTHONFAULTHANDLER": "1",
    "PYTHONDONTWRITEBYTECODE": "1",
    "OPENBLAS_NUM_THREADS": "1",
    **SHIPPED_KERNELS,  # the unit sets none: the compiled kernels, in their W^X-relaxed sandbox
}


# The one launcher of the tests (support.DaemonProcess), here with the unit's environment.
Running = DaemonProcess


@contextmanager
def daemon(config: Path, wrapper: Sequence[str] = ()) -> Iterator[Running]:
    """`lidarloc run --config CONFIG` as a subprocess, optionally under `wrapper` (e.g. strace),
    with the environment of lidarloc.service; its output in `daemon.log` beside CONFIG; stopped
    on exit (SIGTERM, then SIGKILL after 10 s)."""
    running = DaemonProcess(config.parent, "daemon", config, env=UNIT_ENV, wrapper=wrapper)
    try:
        yield running
    finally:
        running.stop(timeout_s=10.0)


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
