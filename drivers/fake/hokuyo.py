"""A fake Hokuyo (UTM-30LX by default) speaking SCIP 2.0 on a pty.

Answers SCIP2.0, VV, PP, II, BM, QT, RS, GD/GS (one scan) and MD/MS (continuous scans, with
the remaining-count echo), and `0E` to anything else. Its PP parameters are derived from the
simulator's sensor (UTM-30LX: ARES 1440, AMIN 0, AMAX 1080, AFRT 540, SCAN 2400 rpm).
"""

from __future__ import annotations

import math
import os
import re
import time
from collections import deque
from typing import Any

import numpy as np

from drivers.fake.pty import Faults
from drivers.fake.stream import SimDevice
from drivers.hokuyo import CommandDecoder, encode_reply, encode_scan_reply, scan_params
from drivers.sim import SimScan, Simulator

NO_ECHO = 1  # an error code below DMIN: no reflection within range
_SCAN_CMD = re.compile(r"^([MG][DS])(\d{4})(\d{4})(\d{2})(?:(\d)(\d{2}))?$")


class FakeHokuyo(SimDevice):
    """Args:
    simulator: scene and sensor (`SENSORS["hokuyo"]`); see `SimDevice` for the rest.
    product: the PROD/MODL strings.
    """

    def __init__(
        self,
        simulator: Simulator,
        *,
        product: str = "UTM-30LX",
        link: str | os.PathLike[str] | None = None,
        faults: Faults | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(simulator, link=link, faults=faults, **kwargs)
        s = simulator.sensor
        step = s.angle_step_rad
        self.params = {
            "MODL": product,
            "DMIN": str(round(s.min_range_m * 1000)),
            "DMAX": str(round(s.max_range_m * 1000)),
            "ARES": str(round(2 * math.pi / step)),
            "AMIN": "0",
            "AMAX": str(s.n_beams - 1),
            "AFRT": str(round(-s.first_angle_rad / step)),
            # a device running time_scale× faster spins that much faster
            "SCAN": str(round(s.rate_hz * 60 * self.time_scale)),
        }
        self.product = product
        self.laser_on = False
        self.commands: deque[str] = deque(maxlen=256)  # the last command lines, for tests
        self._lines = CommandDecoder()
        self._md: tuple[str, int, int, int, int] | None = (
            None  # kind, start, end, cluster, interval
        )
        self._remaining = 0  # MD scans still to send (-1: until QT)
        self._skip = 0

    def on_data(self, data: bytes) -> None:
        for cmd in self._lines.feed(data):
            self.commands.append(cmd.text)
            self._handle(cmd.text, time.monotonic())

    def _handle(self, text: str, now_s: float) -> None:
        name = text[:2]
        if text.startswith("SCIP2.0"):
            self.send(encode_reply(text, "00"))
        elif name == "VV":
            self.send(
                encode_reply(
                    text,
                    "00",
                    {
                        "VEND": "Hokuyo Automatic Co.,Ltd.",
                        "PROD": f"SOKUIKI Sensor TOP-URG {self.product}",
                        "FIRM": "1.18.03(04/Mar./2010)",
                        "PROT": "SCIP 2.0",
                        "SERI": "00000000",
                    },
                )
            )
        elif name == "PP":
            self.send(encode_reply(text, "00", self.params))
        elif name == "II":
            self.send(
                encode_reply(
                    text,
                    "00",
                    {
                        "MODL": self.product,
                        "LASR": "ON" if self.laser_on else "OFF",
                        "SCSP": f"Standard motor speed {self.params['SCAN']}[rpm]",
                        "MESM": "Measuring by Normal Mode",
                        "SBPS": "USB only",
                        "TIME": f"{round(now_s * 1000) % (1 << 24):06X}",
                        "STAT": "Sensor works well.",
                    },
                )
            )
        elif name == "BM":
            self.send(encode_reply(text, "02" if self.laser_on else "00"))
            self.laser_on = True
        elif name in ("QT", "RS"):
            self.stop_stream()
            self._md = None
            self.laser_on = False
            self.send(encode_reply(text, "00"))
        elif (match := _SCAN_CMD.match(text)) is not None:
            self._scan_command(text, match, now_s)
        else:
            self.send(encode_reply(text, "0E"))

    def _scan_command(self, text: str, match: re.Match[str], now_s: float) -> None:
        kind, start, end, cluster = match[1], int(match[2]), int(match[3]), int(match[4])
        amax = int(self.params["AMAX"])
        continuous = kind[0] == "M"
        if continuous != (match[5] is not None) or not 0 <= start <= end <= amax:
            self.send(encode_reply(text, "0E"))
            return
        cluster = max(cluster, 1)
        if not continuous:
            if not self.laser_on:
                self.send(encode_reply(text, "10"))  # laser is off: send BM first
                return
            scan = self.simulator.scan(self._next_index)
            self._next_index += 1
            self.history.append(scan)
            self.send(self._scan_reply(text, "00", scan, kind, start, end, cluster))
            return
        self.stop_stream()
        self.send(encode_reply(text, "00"))
        self.laser_on = True  # MD switches the laser on by itself
        count = int(match[6])
        self._md = (kind, start, end, cluster, int(match[5]))
        self._remaining = count if count else -1
        self._skip = 0
        self.start_stream(now_s)

    def _scan_reply(
        self, echo: str, status: str, scan: SimScan, kind: str, start: int, end: int, cluster: int
    ) -> bytes:
        mm = np.where(scan.valid, np.round(scan.ranges_m * 1000.0), NO_ECHO)[start : end + 1]
        if kind[1] == "S":  # 2-char encoding: 12 bits
            mm = np.where(mm > 4095, NO_ECHO, mm)
        n = -(-mm.shape[0] // cluster)
        padded = np.full(n * cluster, np.inf)
        padded[: mm.shape[0]] = np.where(mm < int(self.params["DMIN"]), np.inf, mm)
        # a cluster reports its nearest valid range, or an error code if it has none
        nearest = padded.reshape(n, cluster).min(axis=1)
        values = np.where(np.isfinite(nearest), nearest, NO_ECHO).astype(np.int64)
        # SCIP: the sensor's 24-bit ms timer at step 0 of the scan (the simulated beam 0)
        stamp_ms = math.floor(self.device_ms(scan.start_s))
        return encode_scan_reply(echo, status, stamp_ms, values)

    def render(self, scan: SimScan) -> list[tuple[float, bytes]]:
        if self._md is None or self._remaining == 0:
            self.streaming = False
            return []
        kind, start, end, cluster, interval = self._md
        if self._skip:
            self._skip -= 1
            return []
        self._skip = interval
        if self._remaining > 0:
            self._remaining -= 1
        left = max(self._remaining, 0)
        echo = scan_params(kind, start, end, cluster, interval, left)
        # the reply leaves once the sweep is complete
        due = scan.start_s + float(scan.time_offsets_s[-1])
        return [(due, self._scan_reply(echo, "99", scan, kind, start, end, cluster))]

    def on_unplug(self) -> None:
        super().on_unplug()
        self._lines = CommandDecoder()
        self._md = None
        self.laser_on = False
