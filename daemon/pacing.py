"""Picking at most `hz` events a second out of a stream, by the events' own times.

The worker sends a scan's points (`[daemon] points_hz`) and whole scans (`[daemon] scan_hz`)
for a few of the scans. Pacing by the scans' sensor stamps, not by when the worker gets to
them, keeps a scan that waited behind a slow one from making the next one early; and the
picks must be even: at `hz` equal to the lidar's rate every scan goes, whatever the jitter of
its stamps, and at a fifth of it every fifth scan goes, from the first.
"""

from __future__ import annotations

import math

# How fast the stream's own interval is learnt (an average over about ten events).
INTERVAL_GAIN = 0.1
# No two picks closer than this share of a period: just over half, so that of a stream at
# twice `hz` every other event goes (never two neighbours after a late pick), while a stream at
# `hz` whose stamps jitter by up to ±20 % still has every event taken.
MIN_GAP = 0.55


class Pacer:
    """At most `hz` picks a second: the k-th pick is the first event at or after the grid time
    `t0 + k / hz`, less half the stream's own interval (so that an event due on the grid but
    stamped a little early is not put off to the next one), and never two picks within
    `MIN_GAP` of a period; a pick later than that allowance moves the grid on with it.

    A gap longer than a period restarts the grid at the next pick; a time that goes back (a
    device reopened on another clock) starts afresh.
    """

    def __init__(self, hz: float) -> None:
        self.period_s = 1.0 / hz if hz > 0.0 else math.inf
        self._due_s: float | None = None  # the grid time of the next pick
        self._last_s: float | None = None
        self._last_pick_s: float | None = None
        self._interval_s = 0.0

    def take(self, t_s: float) -> bool:
        """True when the event at `t_s` (seconds, any steady clock) is picked."""
        if math.isinf(self.period_s) or not math.isfinite(t_s):
            return False
        last, self._last_s = self._last_s, t_s
        if last is not None and t_s < last:
            self._due_s, self._last_pick_s, self._interval_s = None, None, 0.0
        elif last is not None:
            # (a gap longer than a period says nothing of the jitter: it counts as one period)
            dt_s = min(t_s - last, self.period_s)
            gain = 1.0 if self._interval_s == 0.0 else INTERVAL_GAIN
            self._interval_s += gain * (dt_s - self._interval_s)
        # An event this much before its grid time is taken for it (its stamp's jitter).
        early_s = 0.5 * self._interval_s
        due, last_pick = self._due_s, self._last_pick_s
        if due is not None and (
            t_s < due - early_s
            or (last_pick is not None and t_s - last_pick < MIN_GAP * self.period_s)
        ):
            return False
        if due is None or t_s - due > self.period_s:  # the first, or after a gap: a new grid
            due = t_s
        # A pick later than its grid time by more than the early allowance moves the grid on
        # with it: otherwise the picks after it could catch up, taking their events early, and
        # give more than `hz` in a stretch of ten periods (a 10 Hz stream with ±25 % jitter
        # paced at 9 Hz: 12 picks in 1.11 s).
        due = max(due, t_s - early_s)
        self._due_s = due + self.period_s
        self._last_pick_s = t_s
        return True
