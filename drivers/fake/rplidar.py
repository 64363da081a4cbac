"""A fake Slamtec RPLIDAR (A1 class by default), byte-exact from the device side, on a pty.

Answers GET_INFO, GET_HEALTH, GET_SAMPLERATE; SCAN and FORCE_SCAN stream standard nodes;
EXPRESS_SCAN streams legacy express capsules (working mode 0) or dense capsules (any other
mode, as the S-series' "DenseBoost"); STOP and RESET end a stream; SET_MOTOR_PWM is recorded.
All frames come from the encoders in `drivers.rplidar`, the ones the tests round-trip.
"""

from __future__ import annotations

import os
import struct
import time
from collections import deque
from typing import Any

import numpy as np

from drivers.fake.pty import Faults
from drivers.fake.stream import SampleGrouper, SimDevice, device_angles_deg, ranges_mm
from drivers.rplidar import (
    CAPSULE_SIZE,
    DENSE_SAMPLES,
    EXPRESS_SAMPLES,
    NODE_SIZE,
    AnsType,
    Command,
    RequestDecoder,
    SendMode,
    encode_dense_capsules,
    encode_descriptor,
    encode_express_capsules,
    encode_health,
    encode_info,
    encode_nodes,
    encode_samplerate,
)
from drivers.sim import SimScan, Simulator

NODES_PER_CHUNK = 16  # ≈ 4 ms of standard-mode nodes per write


class FakeRplidar(SimDevice):
    """Args:
    simulator: the scene and sensor (`SENSORS["rplidar"]`); see `SimDevice`.
    model, firmware, hardware, serial: what GET_INFO reports (A1M8-like by default).
    health: (status, error code) for GET_HEALTH.
    **kwargs: `SimDevice` options (time_scale, link, faults, history).
    """

    def __init__(
        self,
        simulator: Simulator,
        *,
        model: int = 0x18,
        firmware: tuple[int, int] = (1, 29),
        hardware: int = 7,
        serial: bytes = bytes(range(16)),
        health: tuple[int, int] = (0, 0),
        link: str | os.PathLike[str] | None = None,
        faults: Faults | None = None,
        **kwargs: Any,
    ) -> None:
        kwargs.setdefault("baud", 115200)  # A1/A2M8
        super().__init__(simulator, link=link, faults=faults, **kwargs)
        self.device_model = model
        self.firmware = firmware
        self.hardware = hardware
        self.serial = serial
        self.health = health
        self.motor_pwm = 0
        self.commands: deque[int] = deque(maxlen=256)  # the last request codes, for tests
        self._requests = RequestDecoder()
        self._mode = AnsType.MEASUREMENT
        self._grouper = SampleGrouper(EXPRESS_SAMPLES)
        self._first_capsule = True

    @property
    def sample_period_s(self) -> float:
        return self.simulator.sensor.beam_period_s / self.time_scale

    def on_data(self, data: bytes) -> None:
        for req in self._requests.feed(data):
            self.commands.append(req.cmd)
            self._handle(req.cmd, req.payload, time.monotonic())

    def _handle(self, cmd: int, payload: bytes, now_s: float) -> None:
        if cmd in (Command.STOP, Command.RESET):
            self.stop_stream()
        elif cmd == Command.GET_INFO:
            self.send(encode_info(self.device_model, self.firmware, self.hardware, self.serial))
        elif cmd == Command.GET_HEALTH:
            self.send(encode_health(*self.health))
        elif cmd == Command.GET_SAMPLERATE:
            us = max(1, round(self.sample_period_s * 1e6))
            self.send(encode_samplerate(us, us))
        elif cmd == Command.SET_MOTOR_PWM and len(payload) == 2:
            self.motor_pwm = struct.unpack("<H", payload)[0]
        elif cmd in (Command.SCAN, Command.FORCE_SCAN):
            self._begin(AnsType.MEASUREMENT, NODE_SIZE, now_s)
        elif cmd == Command.EXPRESS_SCAN and len(payload) == 5:
            if payload[0] == 0:
                self._begin(AnsType.MEASUREMENT_CAPSULED, CAPSULE_SIZE, now_s)
            else:
                self._begin(AnsType.MEASUREMENT_DENSE_CAPSULED, CAPSULE_SIZE, now_s)
        # anything else (GET_LIDAR_CONF, ACC board flag, autobaud 0x41…): an A1 stays silent

    def _begin(self, mode: AnsType, size: int, now_s: float) -> None:
        self.stop_stream()
        self._mode = mode
        self._grouper = SampleGrouper(
            DENSE_SAMPLES if mode == AnsType.MEASUREMENT_DENSE_CAPSULED else EXPRESS_SAMPLES
        )
        self._first_capsule = True
        self.send(encode_descriptor(size, SendMode.MULTIPLE, mode))
        self.start_stream(now_s)

    def render(self, scan: SimScan) -> list[tuple[float, bytes]]:
        angle = device_angles_deg(scan, clockwise=True)
        dist = ranges_mm(scan)
        times = scan.start_s + scan.time_offsets_s
        if self._mode == AnsType.MEASUREMENT:
            quality = np.where(scan.valid, 47, 0)
            start = np.zeros(angle.shape[0], bool)
            start[0] = True
            nodes = encode_nodes(angle, dist, quality, start)
            step = NODES_PER_CHUNK
            # a node leaves as it is measured: the chunk is in once its last node's bytes are
            node_wire_s = self.wire_s(NODE_SIZE) * self.time_scale
            return [
                (
                    float(times[min(i + step, angle.shape[0]) - 1]) + node_wire_s,
                    nodes[i * NODE_SIZE : (i + step) * NODE_SIZE],
                )
                for i in range(0, angle.shape[0], step)
            ]
        angles, dists, t = self._grouper.push(angle, dist, times)
        if angles.shape[0] == 0:
            return []
        new_scan = np.zeros(angles.shape[0], bool)
        new_scan[0] = self._first_capsule
        self._first_capsule = False
        if self._mode == AnsType.MEASUREMENT_CAPSULED:
            data = encode_express_capsules(angles[:, 0], dists, None, new_scan)
        else:
            data = encode_dense_capsules(angles[:, 0], dists, new_scan)
        capsule_wire_s = self.wire_s(CAPSULE_SIZE) * self.time_scale  # sent after its samples
        return [
            (float(t[i, -1]) + capsule_wire_s, data[i * CAPSULE_SIZE : (i + 1) * CAPSULE_SIZE])
            for i in range(angles.shape[0])
        ]

    def on_unplug(self) -> None:
        super().on_unplug()
        self._requests = RequestDecoder()
        self.motor_pwm = 0
