"""The Hokuyo SCIP 2.0 driver: query the sensor, start MD scanning, one Scan per reply."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from drivers.assembly import valid_mask
from drivers.base import BaseDriver
from drivers.errors import DeviceError, DriverConfigError
from drivers.hokuyo import ScipDecoder, ScipReply, ScipScan, encode_command, encode_scan_command
from drivers.stats import FrameStats
from estimator.scan import Scan

_REQUIRED_PP = ("DMIN", "DMAX", "ARES", "AMIN", "AMAX", "AFRT", "SCAN")


class HokuyoDriver(BaseDriver):
    """Hokuyo URG/UTM (SCIP 2.0) over USB serial: MD (3-char ranges) continuous scanning.

    Args:
        port, baud: as `BaseDriver` (USB models ignore the baud; RS-232 URG-04LX: 19200).
        cluster: steps grouped per reported range (1 = full resolution).
        start_step, end_step: the step range to scan; default AMIN..AMAX from PP.
        max_range_m: cap below the sensor's DMAX (default: DMAX).
        **base: `BaseDriver` options.
    """

    model = "hokuyo"

    def __init__(
        self,
        port: str,
        baud: int = 115200,
        *,
        cluster: int = 1,
        start_step: int | None = None,
        end_step: int | None = None,
        max_range_m: float | None = None,
        **base: Any,
    ) -> None:
        if not 1 <= cluster <= 99:
            raise DriverConfigError(f"cluster must be 1..99, got {cluster}")
        super().__init__(port, baud, **base)
        self.cluster = cluster
        self.start_step = start_step
        self.end_step = end_step
        self.max_range_cap_m = max_range_m
        self._decoder = ScipDecoder()
        self._pending: list[Any] = []
        self._params: dict[str, int] = {}
        self._step_s = 0.0
        self._seq = 0
        self._last_stamp_ns = 0

    def _command(self, line: str, name: str, timeout_s: float | None = None) -> ScipReply:
        self._transport.write(encode_command(line))
        reply, rest = self._await(
            lambda data: list(self._decoder.feed(data)),
            lambda f: f if isinstance(f, ScipReply) and f.command == name else None,
            f"{name} reply",
            timeout_s,
        )
        self._pending = rest
        return reply

    def _start(self) -> None:
        self._decoder.reset()
        self._transport.reset_input()
        self._command("SCIP2.0", "SCIP2.0")  # older URG firmware boots in SCIP 1.1
        self._command("QT", "QT")  # a sensor left streaming by someone else
        vv = self._command("VV", "VV")
        pp = self._command("PP", "PP")
        try:
            params = {k: int(pp.info[k]) for k in _REQUIRED_PP}
        except (KeyError, ValueError) as exc:
            raise DeviceError(f"hokuyo PP reply lacks or garbles {exc}") from exc
        if params["ARES"] <= 0 or params["SCAN"] <= 0:
            raise DeviceError(f"hokuyo PP reply is implausible: {params}")
        self._params = params
        self._step_s = 60.0 / (params["SCAN"] * params["ARES"])
        self._info.update(
            device_model=pp.info.get("MODL", "?"),
            firmware=vv.info.get("FIRM", "?"),
            serial=vv.info.get("SERI", "?"),
            vendor=vv.info.get("VEND", "?"),
        )
        start = params["AMIN"] if self.start_step is None else self.start_step
        end = params["AMAX"] if self.end_step is None else self.end_step
        if not params["AMIN"] <= start <= end <= params["AMAX"]:
            raise DriverConfigError(
                f"hokuyo steps {start}..{end} outside the sensor's "
                f"{params['AMIN']}..{params['AMAX']}"
            )
        self._transport.write(encode_scan_command("MD", start, end, self.cluster, 0, 0))
        ack, rest = self._await(
            lambda data: list(self._decoder.feed(data)),
            lambda f: f if isinstance(f, ScipReply) and f.command == "MD" else None,
            "MD acknowledgement",
        )
        if ack.status != "00":
            raise DeviceError(f"hokuyo refused MD with status {ack.status!r}")
        self._pending = rest

    def _stop(self) -> None:
        self._transport.write(encode_command("QT"))

    def _handle(self, data: bytes, recv_ns: int) -> list[Scan]:
        frames = self._pending + list(self._decoder.feed(data))
        self._pending = []
        replies = [f for f in frames if isinstance(f, ScipScan) and f.status == "99"]
        # replies read together arrived one scan period apart, the last one just now
        period_ns = round(60e9 / self._params["SCAN"]) if self._params else 0
        scans = [
            self._to_scan(f, recv_ns - (len(replies) - 1 - i) * period_ns)
            for i, f in enumerate(replies)
        ]
        self._stats.scans = self._seq
        return scans

    def _to_scan(self, frame: ScipScan, recv_ns: int) -> Scan:
        p = self._params
        n = frame.ranges_mm.shape[0]
        # a cluster's range is reported at the middle of its steps
        steps = frame.start_step + frame.cluster * np.arange(n) + (frame.cluster - 1) / 2.0
        angles = np.asarray((steps - p["AFRT"]) * (2.0 * math.pi / p["ARES"]), np.float64)
        ranges_m = frame.ranges_mm.astype(np.float64) / 1000.0
        max_m = p["DMAX"] / 1000.0
        if self.max_range_cap_m is not None:
            max_m = min(max_m, self.max_range_cap_m)
        # values below DMIN are error codes (no echo, low intensity, …), not distances
        valid = valid_mask(ranges_m, p["DMIN"] / 1000.0, max_m)
        offsets = (steps - steps[0]) * self._step_s
        self._seq += 1
        # read jitter must not make stamps go backwards: the estimator needs them increasing
        stamp_ns = max(recv_ns - round(float(offsets[-1]) * 1e9), self._last_stamp_ns + 1)
        self._last_stamp_ns = stamp_ns
        return Scan(
            stamp_ns=stamp_ns,
            angles_rad=angles,
            ranges_m=ranges_m,
            valid=valid,
            time_offsets_s=offsets,
            max_range_m=max_m,
            seq=self._seq,
            meta={"device_timestamp_ms": frame.timestamp_ms},
        )

    def _decoder_stats(self) -> FrameStats:
        return self._decoder.stats
