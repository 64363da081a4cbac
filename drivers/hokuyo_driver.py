"""The Hokuyo SCIP 2.0 driver: query the sensor, start MD scanning, one Scan per reply."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from drivers.assembly import valid_mask
from drivers.base import BaseDriver
from drivers.errors import DeviceError, DriverConfigError
from drivers.hokuyo import (
    TIMESTAMP_WRAP_MS,
    ScipDecoder,
    ScipReply,
    ScipScan,
    encode_command,
    encode_scan_command,
    scan_params,
)
from drivers.stats import FrameStats
from estimator.scan import Scan

_REQUIRED_PP = ("DMIN", "DMAX", "ARES", "AMIN", "AMAX", "AFRT", "SCAN")
# replies read together further apart than this by the device clock: the clock is not trusted
MAX_GAP_PERIODS = 8


class HokuyoDriver(BaseDriver):
    """Hokuyo URG/UTM (SCIP 2.0) over USB serial: MD (3-char ranges) continuous scanning.

    Args:
        port, baud: as `BaseDriver` (USB models ignore the baud; RS-232 URG-04LX: 19200).
        cluster: steps grouped per reported range (1 = full resolution).
        start_step, end_step: the step range to scan; default AMIN..AMAX from PP.
        max_range_m: cap below the sensor's DMAX (default: DMAX).
        min_good_fraction: a scan whose data lines partly fail their checksum is kept, its lost
            beams invalid, while at least this share of its beams survives.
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
        min_good_fraction: float = 0.25,
        **base: Any,
    ) -> None:
        if not 1 <= cluster <= 99:
            raise DriverConfigError(f"cluster must be 1..99, got {cluster}")
        if not 0.0 <= min_good_fraction <= 1.0:
            raise DriverConfigError(f"min_good_fraction must be in [0, 1], got {min_good_fraction}")
        super().__init__(port, baud, **base)
        self.cluster = cluster
        self.start_step = start_step
        self.end_step = end_step
        self.max_range_cap_m = max_range_m
        self._decoder = ScipDecoder(min_good_fraction)
        self._pending: list[Any] = []
        self._params: dict[str, int] = {}
        self._step_s = 0.0
        self._seq = 0
        self._last_stamp_ns = 0
        self._md_echo = ""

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
        self._md_echo = scan_params("MD", start, end, self.cluster, 0, 0)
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
        # The echo has no checksum: a garbled digit that keeps the value count would shift
        # every angle. MD scans echo our command, but with the remaining count (its last 2 of
        # 15 characters).
        echo_ok = [f for f in replies if f.echo[:13] == self._md_echo[:13]]
        self._decoder.stats.rejected += len(replies) - len(echo_ok)
        replies = echo_ok
        # The last reply read ended just now; each earlier one ended as much earlier as the
        # device's clock says (a lost reply between two leaves a gap of two periods).
        done_ns = [recv_ns] * len(replies)
        for i in range(len(replies) - 2, -1, -1):
            done_ns[i] = done_ns[i + 1] - self._reply_gap_ns(replies[i], replies[i + 1])
        scans = [self._to_scan(f, t) for f, t in zip(replies, done_ns, strict=True)]
        self._stats.scans = self._seq
        return scans

    def _reply_gap_ns(self, earlier: ScipScan, later: ScipScan) -> int:
        """The time between two scans' replies: their device timestamps' difference when it is
        plausible (a garbled or restarted clock is not), else one scan period."""
        period_ns = round(60e9 / self._params["SCAN"])
        gap_ns = ((later.timestamp_ms - earlier.timestamp_ms) % TIMESTAMP_WRAP_MS) * 1_000_000
        if period_ns // 2 <= gap_ns <= MAX_GAP_PERIODS * period_ns:
            return gap_ns
        return period_ns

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
        # values below DMIN are error codes (no echo, low intensity, …), not distances; values on
        # a data line that failed its checksum are lost, not measured
        valid = valid_mask(ranges_m, p["DMIN"] / 1000.0, max_m) & frame.good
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
            meta={
                "device_timestamp_ms": frame.timestamp_ms,
                "beams_lost": int(n - int(frame.good.sum())),
            },
        )

    def _decoder_stats(self) -> FrameStats:
        return self._decoder.stats
