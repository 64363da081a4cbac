"""The daemon's clock: the monotonic clock for every interval, the wall clock only for the epoch.

A robot's system clock steps: NTP corrects a wrong RTC minutes after boot, an operator sets the
date, a VM resumes. Stamped straight from `time.time_ns()`, a step back of an hour would make
the driver's device-clock filter hold every scan stamp at its last value for that hour (its
stamps never go backwards), and a step forward would give the estimator one interval an hour
long; either way the motion model would see nonsense.

`EpochClock` keeps two things apart:

  * `now_ns()`, the pipeline's clock: the monotonic clock plus one offset captured at start,
    so it reads as Unix-epoch nanoseconds but never steps. The drivers stamp their reads with
    it, so the scans' stamps and every interval the estimator sees come from the monotonic
    clock (and the device's own clock, which the drivers' filter maps onto it).
  * the wall-clock correction: how far the wall clock has moved from that offset since start.
    Published stamps are `to_wall_ns(stamp)` (what other hosts, synchronised to the same wall
    clock, expect), and incoming wall-clock stamps (the base's odometry) are brought onto the
    pipeline's clock with `to_steady_ns`.

`check()` (the daemon's main loop calls it every 50 ms) re-reads the wall clock's offset; a
change larger than `step_threshold_s` since the previous check is a step: counted, logged once
(`wall_clock_stepped`, with its size) and returned, and the correction re-anchored on the new
offset. Smaller changes (NTP slewing, a few ppm) are followed silently. A step therefore moves
the published epoch once, and never a pose: the estimator never sees it.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from daemon.logging import get_logger

log = get_logger(__name__)

STEP_THRESHOLD_S = 0.5  # a change of the wall clock's offset larger than this between checks


@dataclass(frozen=True, slots=True)
class ClockStep:
    """One step of the wall clock, as `check()` saw it."""

    step_s: float  # how far the wall clock jumped (negative: back)
    monotonic_s: float  # when it was seen, on the monotonic clock
    steps: int  # steps seen since start, this one included


class EpochClock:
    """The pipeline's epoch clock (monotonic, never steps) and the wall clock's correction.

    Args:
        wall_ns: the system's wall clock, Unix epoch ns (injected by tests).
        monotonic_ns: the monotonic clock, ns (injected by tests).
        step_threshold_s: an offset change above this between two checks is a step.
    """

    def __init__(
        self,
        *,
        wall_ns: Callable[[], int] = time.time_ns,
        monotonic_ns: Callable[[], int] = time.monotonic_ns,
        step_threshold_s: float = STEP_THRESHOLD_S,
    ) -> None:
        if step_threshold_s <= 0.0:
            raise ValueError(f"step_threshold_s must be positive, got {step_threshold_s}")
        self._wall_ns = wall_ns
        self._monotonic_ns = monotonic_ns
        self._threshold_ns = int(step_threshold_s * 1e9)
        self._anchor_ns = self._offset_now_ns()  # wall − monotonic at start: fixed for good
        self._lock = threading.Lock()  # the main thread checks; drivers and Zenoh threads read
        self._correction_ns = 0  # wall − pipeline clock, as of the last check
        self._last_offset_ns = self._anchor_ns
        self.steps = 0
        self.last_step_s = 0.0

    def _offset_now_ns(self) -> int:
        # read the monotonic clock on both sides of the wall clock: the offset of their midpoint
        before = self._monotonic_ns()
        wall = self._wall_ns()
        after = self._monotonic_ns()
        return wall - (before + after) // 2

    def now_ns(self) -> int:
        """The pipeline's clock: Unix-epoch ns as at start, advancing with the monotonic clock."""
        return self._monotonic_ns() + self._anchor_ns

    def to_wall_ns(self, steady_ns: int) -> int:
        """A pipeline stamp on the wall clock as of the last check (for publishing)."""
        with self._lock:
            return steady_ns + self._correction_ns

    def to_steady_ns(self, wall_ns: int) -> int:
        """A wall-clock stamp (another host's, NTP-synchronised) on the pipeline's clock."""
        with self._lock:
            return wall_ns - self._correction_ns

    @property
    def correction_s(self) -> float:
        """How far the wall clock is from the pipeline's clock now (steps and slew), s."""
        with self._lock:
            return self._correction_ns * 1e-9

    def check(self) -> ClockStep | None:
        """Re-read the wall clock; the step when it jumped since the last check, else None."""
        offset_ns = self._offset_now_ns()
        with self._lock:
            change_ns = offset_ns - self._last_offset_ns
            self._last_offset_ns = offset_ns
            self._correction_ns = offset_ns - self._anchor_ns
            if abs(change_ns) <= self._threshold_ns:
                return None
            self.steps += 1
            self.last_step_s = change_ns * 1e-9
            step = ClockStep(self.last_step_s, self._monotonic_ns() * 1e-9, self.steps)
        log.warning(
            "wall_clock_stepped",
            step_s=round(step.step_s, 3),
            steps=step.steps,
            correction_s=round(self.correction_s, 3),
        )
        return step


__all__ = ["STEP_THRESHOLD_S", "ClockStep", "EpochClock"]
