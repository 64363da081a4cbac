"""Choosing the lidar (`daemon.device`): a real model is validated without I/O, and nothing of it
loads Zenoh (the CLI's cheap commands and the device checks stay free of the transport)."""

from __future__ import annotations

import subprocess
import sys

from support import ROOT

CHOOSE_AND_CHECK = """
import sys
from daemon.config import Config, LidarConfig
from daemon.device import Device, open_device_source
config = Config(lidar=LidarConfig(model="ld06", port="/dev/lidar-that-is-not-there"))
with open_device_source(config) as device:
    assert isinstance(device, Device), device
    assert device.label == "ld06:/dev/lidar-that-is-not-there", device.label
    driver = device.make_driver()  # built, not opened: no I/O yet
    assert type(driver).__name__ == "Ld06Driver", driver
with open_device_source(Config()) as device:  # the embedded simulator, on a pty
    assert device.label.startswith("sim/rplidar:"), device.label
print(sorted(m for m in sys.modules if m == "zenoh" or m.startswith("zenoh.")))
"""


def test_choosing_a_device_does_not_load_zenoh() -> None:
    """In a fresh interpreter, `open_device_source` for a hardware model gives its Device
    (label, a driver factory), so does the embedded simulator, and `zenoh` is still not in
    sys.modules."""
    out = subprocess.run(
        [sys.executable, "-c", CHOOSE_AND_CHECK],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "[]", out.stdout
