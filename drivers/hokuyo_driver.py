"""The Hokuyo SCIP 2.0 driver: query the sensor, start MD scanning, one Scan per reply.

Beam times come from the sensor's clock. SCIP 2.0 (C-42-03320B, "Time Stamp") defines a
reply's 24-bit ms timestamp as the timer's value at step 0 of the scan, so step s was measured
`s` step times after it, whichever steps were asked for; the timestamp is unwrapped and mapped
to host time by a `DeviceClock` fed with each reply's last step (the earliest the reply can
have left the sensor; transfer time is taken as constant and folds into the clock's offset).
The scan's stamp is its first beam's host time. A reply whose time the clock holds as an early
suspect (a garbled timestamp that passed the line checksum, or a jump not yet confirmed) is
dropped; one merely late (read behind) keeps its own time.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np
import numpy.typing as npt

from drivers.assembly import valid_mask
from drivers.base import BaseDriver
from drivers.clock import DeviceClock, WrapCounter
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

FloatArray = npt.NDArray[np.float64]

_REQUIRED_PP = ("DMIN", "DMAX", "ARES", "AMIN", "AMAX", "AFRT", "SCAN")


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
        self.clock = DeviceClock()
        self._wrap = WrapCounter(TIMESTAMP_WRAP_MS)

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
        # the sensor may have restarted (its timer too): a new clock; stamps still increase
        self.clock.reset()
        self._wrap.reset()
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
        # all of the read's replies into the clock first: the last one, the least delayed,
        # may lower the envelope that the earlier ones' stamps come from
        timed = [(f, self._time_reply(f, recv_ns)) for f in replies]
        scans = [self._build_scan(f, step0_s) for f, step0_s in timed if step0_s is not None]
        self._stats.scans = self._seq
        return scans

    def _time_reply(self, frame: ScipScan, recv_ns: int) -> float | None:
        """The device time (s) of the reply's step 0, or None when the clock holds it as a
        suspect (it is dropped)."""
        step0_s = self._wrap.unwrap(frame.timestamp_ms) / 1000.0  # the timer at step 0
        last_step = frame.start_step + frame.cluster * frame.ranges_mm.shape[0] - 1
        device_s = step0_s + last_step * self._step_s
        if not self.clock.update(device_s, recv_ns) and recv_ns < self.clock.host_ns(device_s):
            # Held back and early: a garbled timestamp that passed the line checksum, or a jump
            # not yet confirmed. One held back for being late (a reader behind, a busy host)
            # still carries the sensor's own time, which the clock maps: it is kept.
            self._decoder.stats.rejected += 1
            return None
        return step0_s

    def _to_scan(self, frame: ScipScan, recv_ns: int) -> Scan | None:
        """The Scan of one reply read alone at `recv_ns` (None: its time is not trusted)."""
        step0_s = self._time_reply(frame, recv_ns)
        return None if step0_s is None else self._build_scan(frame, step0_s)

    def _build_scan(self, frame: ScipScan, step0_s: float) -> Scan:
        """The Scan of one reply whose step 0 was at device time `step0_s`."""
        p = self._params
        n = frame.ranges_mm.shape[0]
        angles_rad, offsets_s, first_step = self._beam_layout(
            frame.start_step, frame.cluster, n, p["AFRT"], p["ARES"], self._step_s
        )
        # (int64 / float is the float64 conversion, then the division: the same numbers)
        ranges_m = np.true_divide(frame.ranges_mm, 1000.0)
        max_m = p["DMAX"] / 1000.0
        if self.max_range_cap_m is not None:
            max_m = min(max_m, self.max_range_cap_m)
        # values below DMIN are error codes (no echo, low intensity, …), not distances; values on
        # a data line that failed its checksum are lost, not measured
        valid = valid_mask(ranges_m, p["DMIN"] / 1000.0, max_m) & frame.good
        offsets = offsets_s * self.clock.rate
        self._seq += 1
        stamp_ns = self.clock.host_ns(step0_s + first_step * self._step_s)
        stamp_ns = max(stamp_ns, self._last_stamp_ns + 1)  # also across a reconnect
        self._last_stamp_ns = stamp_ns
        return Scan(
            stamp_ns=stamp_ns,
            angles_rad=angles_rad.copy(),  # the caller's to keep (and to change)
            ranges_m=ranges_m,
            valid=valid,
            time_offsets_s=offsets,
            max_range_m=max_m,
            seq=self._seq,
            meta={
                "device_timestamp_ms": frame.timestamp_ms,
                "beams_lost": int(n - np.count_nonzero(frame.good)),
            },
        )

    @staticmethod
    @functools.lru_cache(maxsize=8)
    def _beam_layout(
        start_step: int, cluster: int, n: int, afrt: int, ares: int, step_s: float
    ) -> tuple[FloatArray, FloatArray, float]:
        """(beam angles, beam times after the first at the sensor's rate, the first beam's
        step): the same for every reply of one MD command, so computed once."""
        # a cluster's range is reported at the middle of its steps
        steps = start_step + cluster * np.arange(n) + (cluster - 1) / 2.0
        angles = np.asarray((steps - afrt) * (2.0 * math.pi / ares), np.float64)
        offsets = (steps - steps[0]) * step_s  # × the clock's rate, per scan
        angles.flags.writeable = offsets.flags.writeable = False
        return angles, offsets, float(steps[0])

    def _decoder_stats(self) -> FrameStats:
        return self._decoder.stats
