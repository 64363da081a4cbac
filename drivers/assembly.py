"""Samples → `Scan`: revolution framing, laser-frame angles, validity, stamps and beam times.

Spinning sensors (RPLIDAR, LD06/LD19) stream samples with device angles in degrees, clockwise;
`SweepAssembler` cuts the stream into revolutions (RPLIDAR: at the start flag; LD06: where the
angle wraps from above 340° to below 20°), drops the first, partial one, and builds `Scan`s in
the laser frame (counter-clockwise: θ_laser = −θ_device).

Stamps and beam times from the device's clock: a driver that knows each sample's device time
(the LD06's packet timestamps, the RPLIDAR's sample count × its fixed sample period) passes
them with `device_time_s` and a `clock.DeviceClock` at construction; a scan is then stamped
with the host time of its first beam through that clock, and each beam's offset is its device
time after the first beam's (in host seconds). A busy host or bursty reads cannot move either:
the clock follows the lowest delays only.

Without device times (the fallback), a scan is stamped with the host time at which its last
sample was read, minus the sweep time up to that sample. A read can hold several
revolutions (a late read, a burst after a busy moment), so that time is the read's time minus
the time of the samples that came after the revolution's last one in the same read: with the
device's fixed sample period (RPLIDAR), their count times it; else the angle they swept at the
revolution period. Drivers therefore push all the samples of one read in one call. Per-beam
offsets come from each beam's angle in the sweep and the revolution period (from the device: the
LD06's speed field, the RPLIDAR's sample duration times the samples in the revolution; else
measured from the spacing of completed revolutions).
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
import numpy.typing as npt

from drivers.clock import DeviceClock
from estimator.scan import FloatArray, Scan

BoolArray = npt.NDArray[np.bool_]


def laser_angles_rad(device_deg: FloatArray, *, clockwise: bool) -> FloatArray:
    """Device angles (degrees) → laser-frame angles (rad, counter-clockwise, (−π, π])."""
    rad = np.deg2rad(device_deg)
    if clockwise:
        rad = -rad
    return np.asarray(np.pi - np.mod(np.pi - rad, 2.0 * np.pi))


def valid_mask(ranges_m: FloatArray, min_range_m: float, max_range_m: float) -> BoolArray:
    """True for a measured range within [min, max] (0 is the protocols' "no return")."""
    if min_range_m > 0.0:  # then `>= min` implies `> 0` (NaN fails both): one test fewer
        return (ranges_m >= min_range_m) & (ranges_m <= max_range_m)
    return (ranges_m > 0.0) & (ranges_m >= min_range_m) & (ranges_m <= max_range_m)


class SweepAssembler:
    """Groups a spinning lidar's samples into revolutions and turns each into a `Scan`.

    Args:
        boundary: "flag" (the caller passes each sample's new-revolution flag) or "wrap"
            (a revolution starts where the angle goes from above 340° to below 20°).
        min_range_m, max_range_m: the sensor's range limits (outside: not valid).
        nominal_period_s: revolution period to assume until one has been measured.
        max_samples: a "revolution" longer than this is malformed and dropped.
        sample_period_s: the device's time per sample; a revolution's period is then its sample
            count times this (else measured, starting from `nominal_period_s`).
        clock: maps the device times given to `push` to host times (required for them).
    """

    WRAP_FROM_DEG = 340.0
    WRAP_TO_DEG = 20.0

    def __init__(
        self,
        *,
        boundary: Literal["flag", "wrap"],
        min_range_m: float,
        max_range_m: float,
        nominal_period_s: float,
        max_samples: int = 20_000,
        sample_period_s: float | None = None,
        clock: DeviceClock | None = None,
    ) -> None:
        self.sample_period_s = sample_period_s
        self.clock = clock
        self.boundary = boundary
        self.min_range_m = min_range_m
        self.max_range_m = max_range_m
        self.max_samples = max_samples
        self.scans = 0
        self.dropped = 0
        self._period_s = nominal_period_s
        self._measured = False
        self._device_clock = False
        self._last_stamp_ns = 0  # the device reports its own period (LD06 speed field)
        self._last_done_ns: int | None = None
        self._last_angle = math.nan
        self._have_start = False  # the pending samples begin at a revolution boundary
        # (angle, distance, intensity, device time or None) per pushed piece
        self._pending: list[tuple[FloatArray, FloatArray, FloatArray, FloatArray | None]] = []
        self._pending_n = 0

    @property
    def period_s(self) -> float:
        """The revolution period in use (measured once two revolutions completed)."""
        return self._period_s

    def reset(self) -> None:
        """Forget partial data (after a reconnect or a new scan command)."""
        self._pending.clear()
        self._pending_n = 0
        self._have_start = False
        self._last_angle = math.nan
        self._last_done_ns = None

    def push(
        self,
        angle_deg: FloatArray,
        distance_mm: FloatArray,
        intensity: FloatArray,
        recv_ns: int,
        *,
        start: BoolArray | None = None,
        period_s: float | None = None,
        device_time_s: FloatArray | None = None,
    ) -> list[Scan]:
        """Add samples read at host time `recv_ns`; return the revolutions they complete.

        Push all the samples of one read together: each revolution is stamped from its place
        among them (see the module docstring).

        Args:
            angle_deg: device angles, clockwise degrees.
            distance_mm: 0 where there was no return.
            intensity: quality or intensity per sample.
            recv_ns: host time (Unix ns) at which these bytes were read (the last sample's).
            start: new-revolution flags ("flag" boundary only).
            period_s: the device's own revolution period, if it reports one.
            device_time_s: each sample's device time (s, continuous); stamps and beam times
                then come from it through `clock` instead of from `recv_ns`.
        """
        if device_time_s is not None and self.clock is None:
            raise ValueError("device times need the assembler's clock")
        if period_s is not None and period_s > 0.0:
            self._period_s = period_s
            self._measured = self._device_clock = True
        n = angle_deg.shape[0]
        if n == 0:
            return []
        if self.boundary == "flag":
            if start is None:
                raise ValueError("flag boundary needs start flags")
            cuts = np.flatnonzero(start)
        else:
            prev = np.empty(n)
            prev[0] = self._last_angle
            prev[1:] = angle_deg[:-1]
            with np.errstate(invalid="ignore"):
                cuts = np.flatnonzero((prev > self.WRAP_FROM_DEG) & (angle_deg < self.WRAP_TO_DEG))
        prev_last_deg, self._last_angle = self._last_angle, float(angle_deg[-1])
        out: list[Scan] = []
        begin = 0
        cut_list = cuts.tolist()
        for k, cut in enumerate((*cut_list, None)):
            end = n if cut is None else cut
            if end > begin:
                dev = None if device_time_s is None else device_time_s[begin:end]
                self._pending.append(
                    (angle_deg[begin:end], distance_mm[begin:end], intensity[begin:end], dev)
                )
                self._pending_n += end - begin
            if cut is None:
                break
            # the samples from the cut on were read after this revolution's last one
            if not self._device_clock and self.sample_period_s:
                after_s = (n - cut) * self.sample_period_s
            else:
                last_deg = float(angle_deg[cut - 1]) if cut > 0 else prev_last_deg
                after_deg = (
                    0.0 if math.isnan(last_deg) else float(np.mod(angle_deg[-1] - last_deg, 360.0))
                )
                after_deg += 360.0 * (len(cut_list) - 1 - k)  # whole revolutions read after it
                after_s = after_deg / 360.0 * self._period_s
            scan = self._complete(recv_ns - round(after_s * 1e9))
            if scan is not None:
                out.append(scan)
            self._have_start = True
            begin = cut
        if self._pending_n > self.max_samples:
            self.dropped += 1
            self._pending.clear()
            self._pending_n = 0
            self._have_start = False
        return out

    def _complete(self, recv_ns: int) -> Scan | None:
        parts, self._pending = self._pending, []
        count, self._pending_n = self._pending_n, 0
        if not self._have_start or count < 2:
            if count:
                self.dropped += 1
            return None
        self._update_period(recv_ns)
        angle = np.concatenate([p[0] for p in parts])
        dist = np.concatenate([p[1] for p in parts])
        inten = np.concatenate([p[2] for p in parts])
        devs = [p[3] for p in parts]
        if self.clock is not None and all(d is not None for d in devs):
            # the device's clock: the first beam's host time, the others after it
            dev_s = np.concatenate([d for d in devs if d is not None])
            # never decreasing: a packet's smoothed time may step back by a few µs
            offsets = np.maximum.accumulate(np.maximum(dev_s - dev_s[0], 0.0)) * self.clock.rate
            stamp_ns = self.clock.host_ns(float(dev_s[0]))
        else:
            period_s = self._period_for(count)
            offsets = np.mod(angle - angle[0], 360.0) / 360.0 * period_s
            stamp_ns = recv_ns - round(float(offsets[-1]) * 1e9)
        ranges = dist / 1000.0
        # read jitter must not make stamps go backwards: the estimator needs them increasing
        stamp_ns = max(stamp_ns, self._last_stamp_ns + 1)
        self._last_stamp_ns = stamp_ns
        self.scans += 1
        return Scan(
            stamp_ns=stamp_ns,
            angles_rad=laser_angles_rad(angle, clockwise=True),
            ranges_m=ranges,
            valid=valid_mask(ranges, self.min_range_m, self.max_range_m),
            time_offsets_s=offsets,
            intensities=inten,
            max_range_m=self.max_range_m,
            seq=self.scans,
        )

    def _period_for(self, count: int) -> float:
        """The period to use for a revolution of `count` samples.

        The device's own clock wins over host timing, which jitters with the reads: its
        reported speed (LD06), else its fixed sample duration times the samples in the
        revolution (RPLIDAR: the laser samples at a fixed rate, the motor speed sets the count),
        else the measured spacing of completed revolutions.
        """
        if not self._device_clock and self.sample_period_s:
            return count * self.sample_period_s
        return self._period_s

    def _update_period(self, done_ns: int) -> None:
        last, self._last_done_ns = self._last_done_ns, done_ns
        if last is None or self._device_clock:
            return
        interval_s = (done_ns - last) / 1e9
        # a stall or a late read makes one interval long; don't let it skew the period
        if not self._measured:
            if 0.0 < interval_s < 4.0 * self._period_s:
                self._period_s, self._measured = interval_s, True
        elif 0.5 * self._period_s < interval_s < 2.0 * self._period_s:
            self._period_s += 0.2 * (interval_s - self._period_s)
