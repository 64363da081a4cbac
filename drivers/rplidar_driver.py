"""The RPLIDAR driver: start the device, decode its stream, assemble revolutions into Scans."""

from __future__ import annotations

from typing import Any

import numpy as np

from drivers.assembly import SweepAssembler
from drivers.base import BaseDriver
from drivers.errors import DeviceError, DriverConfigError
from drivers.rplidar import (
    LEGACY_SAMPLE_US,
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
from estimator.scan import Scan

# scan mode -> (request bytes given the express working mode, expected stream type)
SCAN_MODES = ("standard", "express", "dense")
_HEALTH = {0: "ok", 1: "warning", 2: "error"}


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
        # counters and the stamp clock carry over a reconnect; partial revolutions do not
        self._assembler.reset()
        self._assembler.sample_period_s = sample_us * 1e-6
        self._decoder.reset()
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
            # one push for the whole read: each revolution is stamped by the samples after it
            scans = self._assembler.push(
                np.concatenate([b.angle_deg for b in batches]),
                np.concatenate([b.distance_mm for b in batches]),
                np.concatenate([b.quality for b in batches]).astype(np.float64),
                recv_ns,
                start=np.concatenate([b.start for b in batches]),
            )
        self._stats.scans = self._assembler.scans
        self._stats.scans_dropped = self._assembler.dropped
        return scans

    def _decoder_stats(self) -> FrameStats:
        return self._decoder.stats
