"""Fake lidars on ptys, byte-exact from the device side, for tests and `lidarloc sim`.

    with make_fake("rplidar") as dev:      # a FakeRplidar in the default warehouse
        drv = make_driver("rplidar", dev.path)

`dev.simulator` gives the truth; `dev.streamed()` the revolutions sent so far; `dev.unplug()`,
`dev.replug()`, `dev.stall(s)` and `Faults(...)` inject failures.
"""

from __future__ import annotations

import os
from typing import Any

from drivers.fake.pty import Faults, PtyDevice
from drivers.fake.stream import SimDevice, default_simulator

FAKE_MODELS = ("rplidar", "ld06", "hokuyo")


def make_fake(
    model: str,
    *,
    seed: int = 0,
    rate_hz: float | None = None,
    link: str | os.PathLike[str] | None = None,
    faults: Faults | None = None,
    **kwargs: Any,
) -> SimDevice:
    """A fake `model` device (not started) in the default simulated warehouse."""
    from drivers.fake.hokuyo import FakeHokuyo
    from drivers.fake.ld06 import FakeLd06
    from drivers.fake.rplidar import FakeRplidar

    classes: dict[str, type[SimDevice]] = {
        "rplidar": FakeRplidar,
        "ld06": FakeLd06,
        "hokuyo": FakeHokuyo,
    }
    if model not in classes:
        raise ValueError(f"no fake for {model!r}; expected one of {', '.join(FAKE_MODELS)}")
    sim = default_simulator(model, seed=seed, rate_hz=rate_hz)
    return classes[model](sim, link=link, faults=faults, **kwargs)


__all__ = ["FAKE_MODELS", "Faults", "PtyDevice", "SimDevice", "default_simulator", "make_fake"]
