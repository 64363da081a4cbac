"""Fault injection for tests, installed by `lidarloc run` only with LIDARLOC_TEST_HOOKS=1.

SIGUSR1 hangs the worker (it stops making progress, as if the estimator were stuck), SIGUSR2
releases it. The hook is a wrapper around the estimator: the production worker and daemon know
nothing of it, and without the variable it does not exist.
"""

from __future__ import annotations

import signal
import threading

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


__all__ = ["HangingEstimator", "install_test_hooks"]
