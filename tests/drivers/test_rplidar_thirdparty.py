"""The PyPI `rplidar` client (a third party that never saw our code) against our fake RPLIDAR."""

from __future__ import annotations

import contextlib
import time

import numpy as np
import pytest
import serial

from drivers.fake import make_fake

rplidar = pytest.importorskip("rplidar")


@pytest.fixture
def pty_tolerant_dtr(monkeypatch: pytest.MonkeyPatch) -> None:
    """A pty has no modem lines: the library's setDTR motor call fails there (ENOTTY).

    The harness swallows only that error; the protocol bytes are untouched.
    """
    original = serial.Serial.setDTR

    def set_dtr(self: serial.Serial, value: bool = True) -> None:
        with contextlib.suppress(OSError):
            original(self, value)

    monkeypatch.setattr(serial.Serial, "setDTR", set_dtr)


def test_rplidar_package_reads_info_health_and_scans(pty_tolerant_dtr: None) -> None:
    """`RPLidar` connects, reads info and health, and iterates scans matching the simulator."""
    with make_fake("rplidar", time_scale=2.0, history=1024) as dev:
        lidar = rplidar.RPLidar(dev.path, baudrate=115200, timeout=1)
        try:
            info = lidar.get_info()
            assert info == {
                "model": 0x18,
                "firmware": (1, 29),
                "hardware": 7,
                "serialnumber": bytes(range(16)).hex().upper(),
            }
            assert lidar.get_health() == ("Good", 0)
            scans = []
            # max_buf_meas=0: never flush a lagging buffer mid-revolution (this machine is
            # shared; a flush would splice two revolutions into one "scan")
            for scan in lidar.iter_scans(max_buf_meas=0, min_len=100):
                scans.append(scan)
                if len(scans) == 3:
                    break
        finally:
            lidar.stop()
            lidar.stop_motor()
            lidar.disconnect()
        deadline = time.monotonic() + 2.0
        while dev.motor_pwm != 0 and time.monotonic() < deadline:
            time.sleep(0.01)  # the fake decodes the library's last commands on its own thread
        assert dev.motor_pwm == 0  # stop_motor sent SET_MOTOR_PWM(0), which the fake decoded
        history = dev.streamed()
        sigma = dev.simulator.sensor.range_sigma_m
        step_deg = np.rad2deg(dev.simulator.sensor.angle_step_rad)
        for scan in scans:
            quality, angle_deg, dist_mm = (np.array(col, float) for col in zip(*scan, strict=True))
            beam = np.round(angle_deg / step_deg).astype(int) % dev.simulator.sensor.n_beams
            # the revolution it came from: the one whose noisy ranges it reproduces exactly
            errors = [np.abs(h.ranges_m[beam] * 1000 - dist_mm).max() for h in history]
            truth = history[int(np.argmin(errors))]
            assert min(errors) <= 0.125 + 1e-6  # the wire's 0.25 mm unit
            assert set(quality.tolist()) == {47.0}
            assert len(scan) == int(truth.valid.sum())
            err_m = np.abs(dist_mm / 1000 - truth.true_ranges_m[beam])
            assert np.median(err_m) < 2 * sigma and np.quantile(err_m, 0.99) < 5 * sigma
