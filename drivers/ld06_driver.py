"""The LD06/LD19 driver: the device streams once powered; decode packets, cut at the wrap."""

from __future__ import annotations

from typing import Any

import numpy as np

from drivers.assembly import SweepAssembler
from drivers.base import BaseDriver
from drivers.errors import DriverConfigError
from drivers.ld06 import BAUD, POINT_RATE_HZ, Ld06Decoder, Points
from drivers.stats import FrameStats
from estimator.scan import Scan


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
        self._assembler = self._new_assembler()
        self._pending: list[Points] = []

    def _new_assembler(self) -> SweepAssembler:
        return SweepAssembler(
            boundary="wrap",
            min_range_m=self.min_range_m,
            max_range_m=self.max_range_m,
            nominal_period_s=0.1,
        )

    def _start(self) -> None:
        # counters and the stamp clock carry over a reconnect; partial data does not
        self._assembler.reset()
        self._decoder.reset()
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
            # one push for the whole read: each revolution is stamped by the samples after it
            speed = float(np.median(np.concatenate([p.speed_deg_s for p in batches])))
            scans = self._assembler.push(
                np.concatenate([p.angle_deg for p in batches]),
                np.concatenate([p.distance_mm for p in batches]),
                np.concatenate([p.intensity for p in batches]),
                recv_ns,
                period_s=360.0 / speed if speed > 0 else None,
            )
        self._stats.scans = self._assembler.scans
        self._stats.scans_dropped = self._assembler.dropped
        return scans

    def _decoder_stats(self) -> FrameStats:
        return self._decoder.stats
