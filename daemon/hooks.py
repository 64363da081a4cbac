"""Fault injection for tests, installed by `lidarloc run` only with LIDARLOC_TEST_HOOKS=1.

SIGUSR1 hangs the worker (it stops making progress, as if the estimator were stuck), SIGUSR2
releases it. The hook is a wrapper around the estimator: the production worker and daemon know
nothing of it, and without the variable it does not exist.

With LIDARLOC_TEST_WALL_OFFSET_FILE as well, the daemon's wall clock is the system's plus the
offset (seconds) written in that file: a test steps it by rewriting the file, as NTP or
`date -s` steps the system's (which a test cannot do without stepping every process on the
machine; libfaketime 0.9.10, which could, breaks Python's `time.sleep` with EINVAL).
"""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path

from estimator import Estimator
from estimator.odometry import OdometryTrack
from estimator.scan import Scan
from estimator.types import Pose2, PoseEstimate


class HangingEstimator:
    """`inner`, except that while `hang` is set `update` does not return (until `stop` is set):
    a wedged estimator, for the watchdog test.

    Args:
        inner: the estimator that does the work.
        stop: the daemon's stop event; a hung update returns once it is set.
    """

    def __init__(self, inner: Estimator, stop: threading.Event) -> None:
        self.inner = inner
        self.stop = stop
        self.hang = threading.Event()

    def update(self, scan: Scan, odometry: OdometryTrack | None = None) -> PoseEstimate:
        while self.hang.is_set() and not self.stop.is_set():
            self.stop.wait(0.05)  # hung on purpose: the worker makes no progress meanwhile
        return self.inner.update(scan, odometry=odometry)

    def reset(self, pose: Pose2 = Pose2()) -> None:  # noqa: B008 (Pose2 is frozen)
        self.inner.reset(pose)

    def finish(self) -> None:
        self.inner.finish()


def install_test_hooks(estimator: Estimator, stop: threading.Event) -> Estimator:
    """`estimator` wrapped in a HangingEstimator that SIGUSR1 hangs and SIGUSR2 releases
    (call from the main thread: it installs the signal handlers)."""
    hung = HangingEstimator(estimator, stop)
    signal.signal(signal.SIGUSR1, lambda *_: hung.hang.set())
    signal.signal(signal.SIGUSR2, lambda *_: hung.hang.clear())
    return hung


def stepped_wall_clock(path: str) -> Callable[[], int]:
    """The system's wall clock (ns) plus the offset in seconds that `path` holds, re-read when
    the file changes (a missing or unreadable file: the last offset, initially 0)."""
    state = {"mtime_ns": -1, "offset_ns": 0}

    def wall_ns() -> int:
        try:
            mtime_ns = os.stat(path).st_mtime_ns
            if mtime_ns != state["mtime_ns"]:
                state["offset_ns"] = round(float(Path(path).read_text()) * 1e9)
                state["mtime_ns"] = mtime_ns
        except (OSError, ValueError):
            pass
        return time.time_ns() + state["offset_ns"]

    return wall_ns


__all__ = ["HangingEstimator", "install_test_hooks", "stepped_wall_clock"]
