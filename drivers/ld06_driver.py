"""The LD06/LD19 driver: the device streams once powered; decode packets, cut at the wrap.

Beam times come from the packets' own clock (u16 ms, wrapping at 30000): each packet's
timestamp is taken as the time of its first point (the data sheet does not say; a packet
spans 12 points, 2.7 ms at 10 Hz, so any other choice is a constant of at most that). The
timestamps are unwrapped, and their 1 ms steps smoothed by a line fit against the swept angle
over the last `FIT_PACKETS` packets (the head turns at a steady, regulated speed), which also
times the 12 points of a packet by their angles. The host time of those device times comes
from a `DeviceClock` fed, once per read, with the last packet's end: its last point plus the
packet's time on the wire. The scan's stamp is its first beam's host time, its beams' offsets
their device times after it, so the revolution period is the device's, not the reads'.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np
import numpy.typing as npt

from drivers.assembly import SweepAssembler
from drivers.base import BaseDriver
from drivers.clock import DeviceClock, WrapCounter
from drivers.errors import DriverConfigError
from drivers.ld06 import (
    BAUD,
    PACKET_SIZE,
    POINT_RATE_HZ,
    POINTS_PER_PACKET,
    TIMESTAMP_WRAP_MS,
    Ld06Decoder,
    Points,
)
from drivers.numeric import median
from drivers.stats import FrameStats
from estimator.scan import FloatArray, Scan

FIT_PACKETS = 128  # packets in the timestamp fit: ~340 ms at 10 Hz; fits 1 ms steps to ~0.03 ms
FIT_OUTLIER_MS = 3.0  # a timestamp this far off the fit is left out of it
BITS_PER_BYTE = 10  # 8N1


class PacketTimer:
    """Device times (s) of LD06 points from the packets' ms timestamps, de-quantised.

    Each packet's timestamp (unwrapped) is fitted as a line of the angle swept since the
    fit began, over the last `FIT_PACKETS` packets; a point's time is the line at its angle.
    A gap in the timestamps of half a revolution or more (a stall, lost bytes) or a step back
    restarts the fit: across it the swept angle is not known.
    """

    def __init__(self) -> None:
        self._wrap = WrapCounter(TIMESTAMP_WRAP_MS)
        self._fit: deque[tuple[float, float]] = deque(maxlen=FIT_PACKETS)  # (swept °, ms)
        self._swept_deg = 0.0
        self._last_start_deg = 0.0
        self._last_ms: int | None = None

    def reset(self) -> None:
        self._wrap.reset()
        self._fit.clear()
        self._last_ms = None

    def times_s(self, points: Points) -> FloatArray:
        """The device time of every point of consecutive packets (12 per packet)."""
        angle = points.angle_deg.reshape(-1, POINTS_PER_PACKET)
        speed = points.speed_deg_s.reshape(-1, POINTS_PER_PACKET)[:, 0]
        ms = self._wrap.unwrap_array(points.timestamp_ms.reshape(-1, POINTS_PER_PACKET)[:, 0])
        swept = np.empty(angle.shape)
        within_deg = np.mod(angle - angle[:, :1], 360.0)
        out = np.empty(angle.shape)
        seg = 0  # the first packet of the current run without a gap
        for k in range(angle.shape[0]):
            start_deg, stamp_ms = float(angle[k, 0]), int(ms[k])
            if self._last_ms is not None:
                gap_ms = stamp_ms - self._last_ms
                half_rev_ms = 180e3 / speed[k] if speed[k] > 0 else 50.0
                if not 0 <= gap_ms < half_rev_ms:
                    if k > seg:
                        out[seg:k] = self._line_ms(swept[seg:k], float(speed[k - 1])) / 1e3
                    self._fit.clear()
                    seg = k
            if self._fit:
                self._swept_deg += float(np.mod(start_deg - self._last_start_deg, 360.0))
            self._last_start_deg, self._last_ms = start_deg, stamp_ms
            self._fit.append((self._swept_deg, float(stamp_ms)))
            swept[k] = self._swept_deg + within_deg[k]
            if k + 1 - seg >= FIT_PACKETS // 2:  # a long read: time its packets in pieces
                out[seg : k + 1] = self._line_ms(swept[seg : k + 1], float(speed[k])) / 1e3
                seg = k + 1
        n = angle.shape[0]
        if n > seg:
            out[seg:] = self._line_ms(swept[seg:], float(speed[-1])) / 1e3
        return out.ravel()

    def _line_ms(self, swept_deg: FloatArray, speed_deg_s: float) -> FloatArray:
        """The fitted device time (ms) at swept angles."""
        pts = np.array(self._fit)
        x, y = pts[:, 0] - pts[-1, 0], pts[:, 1]
        slope = 1000.0 / speed_deg_s if speed_deg_s > 0 else 0.0
        for _ in range(2):  # fit, then refit without the outliers
            if x.shape[0] >= 4 and float(np.ptp(x)) > 0.0:
                slope, icpt = np.polyfit(x, y, 1)
            else:
                icpt = float(np.mean(y - slope * x))
            keep = np.abs(y - (icpt + slope * x)) <= FIT_OUTLIER_MS
            if keep.all() or keep.sum() < 2:
                break
            x, y = x[keep], y[keep]
        rel: npt.NDArray[np.float64] = swept_deg - pts[-1, 0]
        return np.asarray(icpt + slope * rel, np.float64)


class Ld06Driver(BaseDriver):
    """LDROBOT LD06 / LD19 over serial (230400 8N1, no commands).

    `open()` waits for the first valid packet, so a wrong port or baud fails there with a
    `DeviceTimeout` instead of silently producing nothing.

    Args:
        port, baud: as `BaseDriver`.
        point_rate_hz: the model's sample rate (4500 for LD06/LD19).
        min_range_m, max_range_m: readings outside are marked invalid.
        **base: `BaseDriver` options.
    """

    model = "ld06"

    def __init__(
        self,
        port: str,
        baud: int = BAUD,
        *,
        point_rate_hz: float = POINT_RATE_HZ,
        min_range_m: float = 0.02,
        max_range_m: float = 12.0,
        **base: Any,
    ) -> None:
        if point_rate_hz <= 0 or not 0 <= min_range_m < max_range_m:
            raise DriverConfigError("need point_rate_hz > 0 and 0 <= min_range_m < max_range_m")
        super().__init__(port, baud, **base)
        self.min_range_m = min_range_m
        self.max_range_m = max_range_m
        self._decoder = Ld06Decoder(point_rate_hz)
        self.clock = DeviceClock()
        self._timer = PacketTimer()
        self._assembler = self._new_assembler()
        self._pending: list[Points] = []
        # a packet is on the wire this long after its last point was measured
        self._wire_s = PACKET_SIZE * BITS_PER_BYTE / baud

    def _new_assembler(self) -> SweepAssembler:
        return SweepAssembler(
            boundary="wrap",
            min_range_m=self.min_range_m,
            max_range_m=self.max_range_m,
            nominal_period_s=0.1,
            clock=self.clock,
        )

    def _start(self) -> None:
        # counters carry over a reconnect; partial data and the device clock do not (the
        # device may have restarted: its timestamps begin again)
        self._assembler.reset()
        self._decoder.reset()
        self._timer.reset()
        self.clock.reset()
        first, rest = self._await(
            lambda data: list(self._decoder.feed(data)),
            lambda f: f if isinstance(f, Points) else None,
            "LD06 packet",
            timeout_s=max(self.reply_timeout_s, 1.0),
        )
        self._pending = [first, *[p for p in rest if isinstance(p, Points)]]

    def _stop(self) -> None:
        """The LD06 takes no commands."""

    def _handle(self, data: bytes, recv_ns: int) -> list[Scan]:
        batches = self._pending + self._decoder.feed(data)
        self._pending = []
        scans: list[Scan] = []
        if batches:
            device_s = np.concatenate([self._timer.times_s(p) for p in batches])
            # the read's last packet left the device after its last point, then the wire
            self.clock.update(float(device_s[-1]) + self._wire_s, recv_ns)
            speed = median(np.concatenate([p.speed_deg_s for p in batches]))
            scans = self._assembler.push(
                np.concatenate([p.angle_deg for p in batches]),
                np.concatenate([p.distance_mm for p in batches]),
                np.concatenate([p.intensity for p in batches]),
                recv_ns,
                period_s=360.0 / speed if speed > 0 else None,
                device_time_s=device_s,
            )
        self._stats.scans = self._assembler.scans
        self._stats.scans_dropped = self._assembler.dropped
        return scans

    def _decoder_stats(self) -> FrameStats:
        return self._decoder.stats
