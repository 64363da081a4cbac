"""The RPLIDAR driver: start the device, decode its stream, assemble revolutions into Scans.

The RPLIDAR has no clock, but it samples at a fixed rate (GET_SAMPLERATE): a sample's device
time is its number in the stream times the sample period, counting the samples a gap in the
angles shows were lost. A `DeviceClock` maps that to host time from the lowest-delay reads (a
filtered arrival clock), fed once per read with the last sample received (plus its frame's
time on the wire), so bursty reads and a busy host cannot move the stamps.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from drivers.assembly import SweepAssembler
from drivers.base import BaseDriver
from drivers.clock import DeviceClock
from drivers.errors import DeviceError, DriverConfigError
from drivers.numeric import median
from drivers.rplidar import (
    CAPSULE_SIZE,
    LEGACY_SAMPLE_US,
    NODE_SIZE,
    AnsType,
    Command,
    Descriptor,
    DeviceHealth,
    DeviceInfo,
    Measurements,
    RplidarDecoder,
    SampleRate,
    encode_express_scan,
    encode_request,
    encode_set_motor_pwm,
)
from drivers.stats import FrameStats
from drivers.transport import SerialTransport, Transport
from estimator.scan import FloatArray, Scan

# scan mode -> (request bytes given the express working mode, expected stream type)
SCAN_MODES = ("standard", "express", "dense")
_HEALTH = {0: "ok", 1: "warning", 2: "error"}
BITS_PER_BYTE = 10  # 8N1
# a step between consecutive samples' angles this many times the usual one means samples were
# lost; express angles carry per-sample compensation offsets (up to ~8°), so only a whole lost
# capsule shows there
LOST_GAP_STEPS = {"standard": 1.75, "express": 16.0, "dense": 1.75}
RUN_MAX_SAMPLES = 32  # the longest misaligned run whose way back is recognised as such


class SampleCounter:
    """Numbers the samples of a fixed-rate stream, counting those an angle gap shows lost.

    Args:
        gap_steps: a step between two samples' angles over this many times the median step is
            abnormal; where it is a loss and how many samples it lost, `lost_samples` says.
    """

    def __init__(self, gap_steps: float) -> None:
        self.gap_steps = gap_steps
        self.count = 0  # samples so far (device time: count × sample period)
        self.lost = 0
        self._last_deg: float | None = None
        self._pending: WayOut | None = None  # a loss near the last read's end, not yet counted

    def reset(self) -> None:
        self.count = 0
        self._last_deg = None
        self._pending = None

    def number(self, angle_deg: FloatArray) -> FloatArray:
        """The stream numbers of these consecutive samples."""
        n = angle_deg.shape[0]
        prev = np.empty(n)
        prev[1:] = angle_deg[:-1]
        prev[0] = angle_deg[0] if self._last_deg is None else self._last_deg
        step = np.mod(angle_deg - prev, 360.0)
        typical = median(step[1:]) if n > 8 else 0.0
        advance = np.ones(n)
        if self._last_deg is None:
            advance[0] = 0.0
        pending, self._pending = self._pending, None
        if typical > 0.0:
            lost_at, self._pending = lost_samples(
                angle_deg, prev[0], step, typical, self.gap_steps, pending
            )
        else:  # too short a read to judge: what was pending is counted
            lost_at = {0: pending.lost} if pending is not None else {}
        for j, lost in lost_at.items():
            advance[j] += lost
            self.lost += int(lost)
        numbers = self.count + np.cumsum(advance) - (0.0 if self._last_deg is None else 1.0)
        self.count = int(numbers[-1]) + 1
        self._last_deg = float(angle_deg[-1])
        return np.asarray(numbers, np.float64)


@dataclass(frozen=True, slots=True)
class WayOut:
    """A step off the track near the end of a read, whose way back may come in the next.

    Attributes:
        from_deg: the angle before it (the track it left).
        since: the samples from it to the read's end, itself included.
        lost: the samples it would count as lost if no way back comes.
    """

    from_deg: float
    since: int
    lost: float


def lost_samples(
    angle_deg: FloatArray,
    before_deg: float,
    step_deg: FloatArray,
    typical_deg: float,
    gap_steps: float,
    pending: WayOut | None = None,
) -> tuple[dict[int, float], WayOut | None]:
    """The samples lost before each sample of one read, where any were (index → count), and a
    loss near its end left for the next read to settle.

    Args:
        angle_deg: the read's consecutive sample angles; `before_deg` the one before them.
        step_deg: each sample's step from the one before, mod 360°.
        typical_deg: the usual step; a step over `gap_steps` times it is abnormal.
        pending: the last read's unsettled loss: settled here (by a way back, or counted at
            this read's first sample).
    """
    n = angle_deg.shape[0]
    normal = step_deg <= gap_steps * typical_deg
    # A gap only between normal steps: a garbled angle (standard nodes have no checksum)
    # steps out and back at random, and must not count as lost samples; a gap at either end
    # of a read is not counted (rare), nor one of half a revolution or more (a step back:
    # bytes lost in the middle of a read are a few frames).
    abnormal = np.flatnonzero(~normal).tolist()  # usually none
    gaps = {j for j in abnormal if 0 < j < n - 1 and normal[j - 1] and normal[j + 1]}
    # A misaligned run of several samples can look normal inside (281°, then 48.9°, 49.9°,
    # 49.5°, 50.3°, then 289°): its way out and its way back can both pass that test. Counted,
    # they put the device time a revolution ahead (a scan spanning 0.2 s, stamped a
    # revolution early). A gap that lands where the track from before a recent way out would
    # be by now, or a few samples on (the bytes the decoder skipped to find its frames
    # again), is such a way back: the run's steps do not count, only the samples the way
    # back lands ahead. The oldest way out is tried first: a garbled sample can look like a
    # track of its own (0°, 10°, 11°, 0°: 10° → 11° is a normal step), and measured from it a
    # way back lands anywhere; from the track before the run, the count takes in every loss
    # since (a real gap before the run as well). The way out may be in the last read
    # (`pending`), its way back as early as this read's first sample.
    tol_deg = gap_steps * typical_deg
    outs = [(k, float(angle_deg[k - 1] if k > 0 else before_deg)) for k in abnormal]
    outs = [(k, f) for k, f in outs if k == 0 or normal[k - 1]]
    if pending is not None:
        outs.insert(0, (-pending.since, pending.from_deg))
    backs = [j for j in abnormal if 0 < j < n - 1 and normal[j + 1]]
    if pending is not None:
        backs.insert(0, 0)  # back already: the last read's end was the way back
    lost_at: dict[int, float] = {}
    settled = pending is None
    resolved: list[tuple[int, int]] = []  # (way out, way back) pairs found
    for j in backs:
        for k, from_deg in outs:
            if not j - RUN_MAX_SAMPLES <= k < j:
                continue
            if any(a <= k - 1 < b for a, b in resolved):
                continue  # it leaves from inside a run: not from a track
            ahead_deg = (angle_deg[j] - from_deg - (j - k + 1) * typical_deg + tol_deg) % 360.0
            ahead_deg -= tol_deg
            if ahead_deg <= RUN_MAX_SAMPLES * typical_deg:
                gaps -= {g for g in gaps if k <= g <= j}
                lost_at = {g: v for g, v in lost_at.items() if g < k}
                lost_at[j] = max(0.0, round(ahead_deg / typical_deg))
                settled = settled or k < 0
                resolved.append((k, j))
                break
    for j in gaps:
        if step_deg[j] < 180.0:
            lost_at[j] = max(round(step_deg[j] / typical_deg), 1.0) - 1.0
    if not settled:
        assert pending is not None
        lost_at[0] = lost_at.get(0, 0.0) + pending.lost
    # A way out near the end with no way back after it yet waits for the next read, with the
    # losses counted from it on: counted now, the samples after a run's way out would be
    # numbered ahead for good, and a way back in the next read must find the track it left.
    late = [
        k
        for k, _ in outs
        if k > 0 and k >= n - RUN_MAX_SAMPLES and not any(a <= k <= b for a, b in resolved)
    ]
    if not late:
        return lost_at, None
    first = late[0]
    lost = sum(lost_at.pop(g) for g in [g for g in lost_at if g >= first])
    return lost_at, WayOut(float(angle_deg[first - 1]), n - first, lost)


class RplidarDriver(BaseDriver):
    """Slamtec RPLIDAR over serial (A1/A2/A3 standard and express scans, dense capsules).

    Args:
        port, baud: as `BaseDriver` (A1/A2M8: 115200; A2M12/A3/S1: 256000; S2: 1000000).
        scan_mode: "standard" (SCAN, 5-byte nodes), "express" (EXPRESS_SCAN mode 0, legacy
            capsules) or "dense" (EXPRESS_SCAN with `express_mode`, dense capsules).
        express_mode: the working-mode id sent with EXPRESS_SCAN for "dense" (device specific).
        motor_pwm: SET_MOTOR_PWM value sent at start for accessory-board models (0: do not send).
            The A1's motor runs while DTR is low, which the driver sets before opening.
        min_range_m, max_range_m: readings outside are marked invalid.
        **base: `BaseDriver` options.
    """

    model = "rplidar"

    def __init__(
        self,
        port: str,
        baud: int = 115200,
        *,
        scan_mode: str = "standard",
        express_mode: int = 2,
        motor_pwm: int = 660,
        min_range_m: float = 0.15,
        max_range_m: float = 12.0,
        **base: Any,
    ) -> None:
        if scan_mode not in SCAN_MODES:
            raise DriverConfigError(
                f"rplidar scan_mode must be one of {SCAN_MODES}, got {scan_mode!r}"
            )
        if not 0 <= motor_pwm <= 1023:
            raise DriverConfigError(f"motor_pwm must be 0..1023, got {motor_pwm}")
        if not 0 <= min_range_m < max_range_m:
            raise DriverConfigError("need 0 <= min_range_m < max_range_m")
        super().__init__(port, baud, **base)
        self.scan_mode = scan_mode
        self.express_mode = express_mode
        self.motor_pwm = motor_pwm
        self.min_range_m = min_range_m
        self.max_range_m = max_range_m
        self._decoder = RplidarDecoder()
        self._pending: list[Any] = []  # frames that arrived with the scan descriptor
        self.clock = DeviceClock()
        self._counter = SampleCounter(LOST_GAP_STEPS[scan_mode])
        self._frame_wire_s = 0.0
        self._assembler = self._new_assembler(LEGACY_SAMPLE_US * 1e-6)
        self._info.update(scan_mode=scan_mode)

    def _make_transport(self, port: str, baud: int, timeout_s: float) -> Transport:
        # DTR low before open: the A1's motor runs (and a pty accepts it silently)
        return SerialTransport(port, baud, timeout_s, dtr=False)

    def _new_assembler(self, sample_period_s: float) -> SweepAssembler:
        return SweepAssembler(
            boundary="flag",
            min_range_m=self.min_range_m,
            max_range_m=self.max_range_m,
            nominal_period_s=0.1,
            sample_period_s=sample_period_s,
            clock=self.clock,
        )

    def _request(self, cmd: int, want: type[Any], what: str, timeout_s: float | None = None) -> Any:
        self._decoder.reset()
        self._transport.write(encode_request(cmd))
        found, _ = self._await(
            self._decoder.feed, lambda f: f if isinstance(f, want) else None, what, timeout_s
        )
        return found

    def _start(self) -> None:
        t = self._transport
        # a device left scanning by a previous process: stop it and drop what it sent
        t.write(encode_request(Command.STOP))
        self._drain(0.02)
        t.reset_input()
        info: DeviceInfo = self._request(Command.GET_INFO, DeviceInfo, "GET_INFO reply")
        self._info.update(
            device_model=f"0x{info.model:02X}",
            firmware=f"{info.firmware_major}.{info.firmware_minor:02d}",
            hardware=str(info.hardware),
            serial=info.serial_hex,
        )
        health: DeviceHealth = self._request(Command.GET_HEALTH, DeviceHealth, "GET_HEALTH reply")
        if health.status == 2:
            t.write(encode_request(Command.RESET))
            self._drain(0.5)
            health = self._request(Command.GET_HEALTH, DeviceHealth, "GET_HEALTH reply")
            if health.status == 2:
                raise DeviceError(
                    f"rplidar reports a hardware error, code 0x{health.error_code:04X}"
                )
        self._info["health"] = _HEALTH.get(health.status, str(health.status))
        sample_us = float(LEGACY_SAMPLE_US)
        try:
            rate: SampleRate = self._request(
                Command.GET_SAMPLERATE, SampleRate, "GET_SAMPLERATE reply", timeout_s=0.3
            )
            sample_us = float(rate.standard_us if self.scan_mode == "standard" else rate.express_us)
            self._info["sample_us"] = f"{sample_us:g}"
        except DeviceError:
            pass  # old firmware: keep the legacy sample duration
        t.set_dtr(False)
        if self.motor_pwm:
            t.write(encode_set_motor_pwm(self.motor_pwm))
        # counters carry over a reconnect; partial revolutions and the sample clock do not
        self._assembler.reset()
        self._assembler.sample_period_s = sample_us * 1e-6
        self._decoder.reset()
        self._counter.reset()
        self.clock.reset()
        frame_bytes = NODE_SIZE if self.scan_mode == "standard" else CAPSULE_SIZE
        self._frame_wire_s = frame_bytes * BITS_PER_BYTE / self.baud
        if self.scan_mode == "standard":
            t.write(encode_request(Command.SCAN))
            expected = AnsType.MEASUREMENT
        elif self.scan_mode == "express":
            t.write(encode_express_scan(0))
            expected = AnsType.MEASUREMENT_CAPSULED
        else:
            t.write(encode_express_scan(self.express_mode))
            expected = AnsType.MEASUREMENT_DENSE_CAPSULED
        desc, rest = self._await(
            self._decoder.feed,
            lambda f: f if isinstance(f, Descriptor) and f.send_mode == 1 else None,
            "scan descriptor",
        )
        if desc.ans_type != expected:
            raise DeviceError(
                f"rplidar answered {self.scan_mode} scan with stream type 0x{desc.ans_type:02X}"
            )
        self._pending = rest

    def _stop(self) -> None:
        t = self._transport
        t.write(encode_request(Command.STOP))
        if self.motor_pwm:
            t.write(encode_set_motor_pwm(0))
        t.set_dtr(True)

    def _handle(self, data: bytes, recv_ns: int) -> list[Scan]:
        frames: list[Any] = self._pending + list(self._decoder.feed(data))
        self._pending = []
        batches = [f for f in frames if isinstance(f, Measurements) and len(f)]
        scans: list[Scan] = []
        if batches:
            angle = _joined([b.angle_deg for b in batches])
            distance_mm = _joined([b.distance_mm for b in batches])
            quality = _joined([b.quality for b in batches])
            start = _joined([b.start for b in batches])
            sample_s = self._assembler.sample_period_s or LEGACY_SAMPLE_US * 1e-6
            device_s = self._counter.number(angle) * sample_s
            # the last sample received: a held capsule's, after those returned
            last_s = (self._counter.count - 1 + self._decoder.held_samples) * sample_s
            self.clock.update(last_s + self._frame_wire_s, recv_ns)
            scans = self._assembler.push(
                angle,
                distance_mm,
                quality.astype(np.float64),
                recv_ns,
                start=start,
                device_time_s=device_s,
            )
        self._stats.scans = self._assembler.scans
        self._stats.scans_dropped = self._assembler.dropped
        return scans

    def _decoder_stats(self) -> FrameStats:
        return self._decoder.stats


def _joined(arrays: list[npt.NDArray[Any]]) -> npt.NDArray[Any]:
    """The read's batches of one field end to end; the usual single batch as it is, uncopied."""
    return arrays[0] if len(arrays) == 1 else np.concatenate(arrays)
