"""Device clock → host clock: a minimum-delay (lower-envelope) filter, and counter unwrapping.

A device that stamps its data (LD06/LD19 packets, Hokuyo SCIP replies) or samples at a fixed
rate (RPLIDAR: sample count × sample period) gives a device time for every byte it sends. The
host sees each read at

    host = device · (1 + skew) + offset + delay,    delay ≥ 0,

where the delay (UART and USB transfer, a busy CPU, reads that batch) is bursty and never
negative. The smallest delays are the honest ones, so the offset is the lower envelope of the
implied offsets `host − device`: bursts of late reads sit above it and cannot move it.

`DeviceClock` keeps that envelope as the minimum implied offset per `bin_s` of device time
over the last `window_s`, fits a line under those minima (the lower convex hull's edge under
their mean time: the supporting line of least total delay) whose slope is the skew, clipped to
`max_skew`, and maps device times to host times through it. A sample that cannot be a delay
(more than `early_s` below the line, or a device time that went backwards) or one late by
more than `jump_s` is held as a suspect instead of being used: a single garbled timestamp must
not drag the envelope down (until the envelope spans `min_skew_span_s`, only a sample
`jump_s` early is: its first samples may all have come late). Two agreeing early suspects in
a row (or three that disagree), or `hold_s` of host time of nothing but very late ones, are a
discontinuity (a device restart, a mishandled wrap, a host clock step, a reconnect): the
filter restarts from them.

`host_ns` never goes backwards for increasing device times (the estimator needs increasing
stamps); across a restart it stays above its last answer, so after a host clock step back it
holds until time catches up. Device times far outside the samples (more than `jump_s` before
the first or after the last: a suspect's) get an extrapolated answer that holds nothing back.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

IntArray = npt.NDArray[np.int64]
CONFIRM_SUSPECTS = 3  # early suspects in a row that are a discontinuity, agreeing or not


class WrapCounter:
    """Unwraps a counter that wraps at `modulus` (LD06 ms: 30000; SCIP ms: 2**24) into a count
    that keeps increasing.

    A step of half the modulus or more is read as a step back: a counter read that often
    (every few ms against a wrap of 30 s) never moves that far forward between two reads.
    """

    def __init__(self, modulus: int) -> None:
        if modulus < 2:
            raise ValueError(f"modulus must be at least 2, got {modulus}")
        self.modulus = modulus
        self._raw: int | None = None
        self._count = 0

    def reset(self) -> None:
        """Forget the history: the next value starts the count (a reconnect, a restart)."""
        self._raw = None
        self._count = 0

    def unwrap(self, raw: int) -> int:
        """The unwrapped count of one raw reading (`unwrap_array`'s arithmetic on plain ints:
        a dozen numpy calls for one number cost more than the rest of a reply's timing)."""
        value = int(raw) % self.modulus
        if self._raw is None:
            self._raw, self._count = value, value
        step = (value - self._raw) % self.modulus
        if step >= (self.modulus + 1) // 2:
            step -= self.modulus
        self._raw, self._count = value, self._count + step
        return self._count

    def unwrap_array(self, raw: npt.ArrayLike) -> IntArray:
        """The unwrapped counts of consecutive raw readings (vectorised `unwrap`)."""
        values = np.asarray(raw, np.int64) % self.modulus
        if values.shape[0] == 0:
            return np.zeros(0, np.int64)
        if self._raw is None:
            self._raw, self._count = int(values[0]), int(values[0])
        prev = np.empty_like(values)
        prev[0] = self._raw
        prev[1:] = values[:-1]
        step = (values - prev) % self.modulus
        step[step >= (self.modulus + 1) // 2] -= self.modulus
        counts = self._count + np.cumsum(step)
        self._raw, self._count = int(values[-1]), int(counts[-1])
        return np.asarray(counts, np.int64)


@dataclass(slots=True)
class _Bin:
    """The lowest and second-lowest implied offsets seen in one bin of device time."""

    t1_s: float
    a1_s: float
    t2_s: float = math.nan
    a2_s: float = math.inf

    def add(self, t_s: float, a_s: float) -> bool:
        """Take a sample; True when the bin's representative point changed."""
        if a_s < self.a1_s:
            self.t2_s, self.a2_s = self.t1_s, self.a1_s
            self.t1_s, self.a1_s = t_s, a_s
            return True
        if a_s < self.a2_s:
            self.t2_s, self.a2_s = t_s, a_s
            return True
        return False

    def point(self) -> tuple[float, float]:
        # the second lowest: one stray early sample (a garbled stamp that passed its check)
        # does not set the envelope; with a single sample, that one
        return (self.t1_s, self.a1_s) if math.isinf(self.a2_s) else (self.t2_s, self.a2_s)


class DeviceClock:
    """Maps device times (seconds, continuous) to host times (ns) by the minimum delay.

    Args:
        bin_s: device time per envelope bin (one minimum per bin).
        window_s: device time of bins kept for the fit.
        max_skew: the largest rate difference believed (crystals: a few hundred ppm).
        min_skew_span_s: fit a skew only once the bins span this much device time (before,
            two nearby bins with different delay floors would fake one).
        early_s: a sample this far below the envelope cannot be a delay: a suspect.
        jump_s: a sample this far above it is a suspect too (a restart, a clock step).
        hold_s: host time of nothing but very late suspects that is a discontinuity.
    """

    def __init__(
        self,
        *,
        bin_s: float = 0.5,
        window_s: float = 30.0,
        max_skew: float = 1e-3,
        min_skew_span_s: float = 1.5,
        early_s: float = 0.005,
        jump_s: float = 1.0,
        hold_s: float = 3.0,
    ) -> None:
        if not 0.0 < bin_s < window_s or max_skew < 0.0 or not 0.0 < early_s < jump_s:
            raise ValueError("need 0 < bin_s < window_s, max_skew >= 0, 0 < early_s < jump_s")
        self.bin_s = bin_s
        self.window_s = window_s
        self.max_skew = max_skew
        self.min_skew_span_s = min_skew_span_s
        self.early_s = early_s
        self.jump_s = jump_s
        self.hold_s = hold_s
        self.resets = 0  # discontinuities seen (not counting the first sample)
        self.suspects = 0  # samples held back as suspects
        self._last_dev_s = -math.inf  # the last device time queried, and its answer
        self._last_out_ns = -(2**62)
        self.reset()

    # -- state

    def reset(self) -> None:
        """Forget the envelope (a reconnect: the device may have restarted). Answers stay
        above the last one given before it."""
        # device times of the next epoch may be anything: keep only the answers' floor
        self._last_dev_s = -math.inf
        self._dev0_s: float | None = None  # device and host times of the epoch's first sample
        self._host0_ns = 0
        self._bins: dict[int, _Bin] = {}
        self._skew = 0.0
        self._c_s = 0.0  # line: implied offset = c + skew · t (t: device s since dev0)
        self._dirty = False
        self._last_t_s = -math.inf  # the last accepted sample's device time (since dev0)
        self._early: list[tuple[float, int]] = []  # consecutive early suspects (device, host)
        self._late: list[tuple[float, int]] = []  # consecutive very late suspects
        self._late_since_ns = 0

    @property
    def ready(self) -> bool:
        """True once a sample has been taken (before, `host_ns` cannot answer)."""
        return self._dev0_s is not None

    @property
    def skew(self) -> float:
        """Host seconds per device second, minus 1."""
        self._refit()
        return self._skew

    @property
    def rate(self) -> float:
        """Host seconds per device second (multiply device durations by it)."""
        return 1.0 + self.skew

    # -- samples

    def update(self, device_s: float, host_ns: int) -> bool:
        """Take a (device time, host receive time) pair.

        Returns False when the sample is held back as a suspect (not used, or not yet).
        """
        if self._dev0_s is None:
            self._restart([(device_s, host_ns)])
            return True
        t_s, a_s = self._implied(device_s, host_ns)
        resid_s = a_s - self._line(t_s)
        backwards = t_s < self._last_t_s - 1e-3
        # while the envelope is young its first samples may all have been late (read in one
        # batch): a lower one is then no surprise, unless far lower
        young = self._last_t_s < self.min_skew_span_s
        early_s = self.jump_s if young else self.early_s
        if backwards or resid_s < -early_s:
            self._late.clear()
            return self._early_suspect(device_s, host_ns)
        self._early.clear()
        if resid_s > self.jump_s:
            return self._late_suspect(device_s, host_ns)
        self._late.clear()
        self._take(t_s, a_s)
        return True

    def host_ns(self, device_s: float) -> int:
        """The host time (ns) of device time `device_s`; never earlier than an answer for an
        earlier device time. Raises RuntimeError before the first `update`."""
        if self._dev0_s is None:
            raise RuntimeError("DeviceClock.host_ns before the first update")
        t_s = device_s - self._dev0_s
        est_ns = self._host0_ns + round((t_s + self._line(t_s)) * 1e9)
        if not -self.jump_s <= t_s <= self._last_t_s + self.jump_s:
            # far outside the samples (a suspect's time, another epoch's): a guess that must
            # not hold later answers back
            return max(est_ns, self._last_out_ns)
        if device_s > self._last_dev_s:
            est_ns = max(est_ns, self._last_out_ns + 1)
            self._last_dev_s, self._last_out_ns = device_s, est_ns
        elif device_s == self._last_dev_s:
            est_ns = self._last_out_ns
        else:
            est_ns = min(est_ns, self._last_out_ns)
        return est_ns

    # -- internals

    def _implied(self, device_s: float, host_ns: int) -> tuple[float, float]:
        assert self._dev0_s is not None
        t_s = device_s - self._dev0_s
        return t_s, (host_ns - self._host0_ns) / 1e9 - t_s

    def _restart(self, samples: list[tuple[float, int]]) -> None:
        if self._dev0_s is not None:
            self.resets += 1
        self.reset()
        self._dev0_s, self._host0_ns = samples[0]
        for device_s, host_ns in samples:
            self._take(*self._implied(device_s, host_ns))

    def _early_suspect(self, device_s: float, host_ns: int) -> bool:
        self.suspects += 1
        early = self._early
        if early:
            # two in a row that agree (by implied offset and device order) are a real shift
            prev_dev_s, prev_host_ns = early[-1]
            prev_a_s = (prev_host_ns - host_ns) / 1e9 - (prev_dev_s - device_s)
            gap_s = device_s - prev_dev_s
            agree = 0.0 <= gap_s < self.jump_s and abs(prev_a_s) < self.early_s + 0.05
            if agree or len(early) >= CONFIRM_SUSPECTS - 1:
                self._restart([*early, (device_s, host_ns)])
                return True
        early.append((device_s, host_ns))
        return False

    def _late_suspect(self, device_s: float, host_ns: int) -> bool:
        self.suspects += 1
        if not self._late:
            self._late_since_ns = host_ns
        self._late.append((device_s, host_ns))
        if host_ns - self._late_since_ns >= self.hold_s * 1e9 and len(self._late) >= 3:
            self._restart(sorted(self._late))
            return True
        return False

    def _take(self, t_s: float, a_s: float) -> None:
        self._last_t_s = max(self._last_t_s, t_s)
        key = math.floor(t_s / self.bin_s)
        b = self._bins.get(key)
        if b is None:
            self._bins[key] = _Bin(t_s, a_s)
            oldest = key - math.ceil(self.window_s / self.bin_s)
            for k in [k for k in self._bins if k < oldest]:
                del self._bins[k]
            self._dirty = True
        elif b.add(t_s, a_s):
            self._dirty = True

    def _line(self, t_s: float) -> float:
        self._refit()
        return self._c_s + self._skew * t_s

    def _refit(self) -> None:
        if not self._dirty:
            return
        self._dirty = False
        pts = sorted(b.point() for b in self._bins.values())
        ts = np.array([p[0] for p in pts])
        a = np.array([p[1] for p in pts])
        skew = 0.0
        # the slope from complete bins: the newest one is on the hull however late its few
        # samples so far were, and would tilt the line by its delay over one bin
        done = ts.shape[0] - 1
        if done >= 2 and ts[done - 1] - ts[0] >= self.min_skew_span_s:
            skew = _support_slope(ts[:done], a[:done], self.max_skew)
        self._skew = skew
        self._c_s = float(np.min(a - skew * ts))


def _support_slope(
    ts: npt.NDArray[np.float64], a: npt.NDArray[np.float64], max_skew: float
) -> float:
    """The slope of the line under all points (`ts` sorted) with the least total distance to
    them: the lower convex hull's edge above their mean time, within ±`max_skew`.

    The hull's end points are always on it, however late: an end edge steeper than any real
    skew is such a point (a bin that was all late) and is left out first.
    """
    # The hull's loop on Python floats: the same IEEE operations as on numpy's scalars, each of
    # which costs several times more (the refit runs after most scans' samples).
    t_list: list[float] = ts.tolist()
    a_list: list[float] = a.tolist()
    hull: list[int] = []
    for i in range(len(t_list)):
        t_i, a_i = t_list[i], a_list[i]
        while len(hull) >= 2:
            j, k = hull[-2], hull[-1]
            t_j, a_j = t_list[j], a_list[j]
            cross = (t_list[k] - t_j) * (a_i - a_j) - (a_list[k] - a_j) * (t_i - t_j)
            if cross > 0.0:
                break
            hull.pop()
        hull.append(i)

    def slope(j: int, k: int) -> float:
        rise, run = a_list[k] - a_list[j], t_list[k] - t_list[j]
        if run == 0.0:  # numpy's division by zero (±inf or NaN), not Python's exception
            return float(np.float64(rise) / np.float64(run))
        return rise / run

    while len(hull) >= 2 and slope(hull[0], hull[1]) < -max_skew:
        hull.pop(0)
    while len(hull) >= 2 and slope(hull[-2], hull[-1]) > max_skew:
        hull.pop()
    if len(hull) < 2:
        return 0.0
    inside = ts[hull[0] : hull[-1] + 1]
    mean_t = float(inside.mean())
    for j, k in itertools.pairwise(hull):
        if t_list[k] >= mean_t:
            return min(max(slope(j, k), -max_skew), max_skew)
    return 0.0
