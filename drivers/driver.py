"""What the daemon uses: the `LidarDriver` protocol and `make_driver`.

    with make_driver("rplidar", "/dev/lidar") as drv:
        while not stop.is_set():
            for scan in drv.read_scans():   # blocks ≤ ~0.1 s; raises DeviceError when unplugged
                ...

A driver is built without I/O; `open()` opens the port and starts the device (motor, scan
command), `close()` stops and closes it (idempotent). Reconnecting after a `DeviceError` is
`close()` then `open()` on the same object (or a new one), typically with backoff.
"""

from __future__ import annotations

from typing import Any, Protocol

from drivers.errors import DriverConfigError
from drivers.stats import DriverStats
from estimator.scan import Scan

DEFAULT_BAUD = {"rplidar": 115200, "ld06": 230400, "ld19": 230400, "hokuyo": 115200}
MODELS = tuple(DEFAULT_BAUD)


class LidarDriver(Protocol):
    """One lidar on one port."""

    def open(self) -> None: ...
    def close(self) -> None: ...
    def read_scans(self) -> list[Scan]: ...
    @property
    def stats(self) -> DriverStats: ...
    @property
    def info(self) -> dict[str, str]: ...
    def __enter__(self) -> Any: ...
    def __exit__(self, *exc: object) -> None: ...


def make_driver(model: str, port: str, baud: int | None = None, **options: Any) -> LidarDriver:
    """Build (not open) the driver for `model` on `port`.

    Args:
        model: rplidar | ld06 | ld19 | hokuyo.
        port: a device path or a pyserial URL.
        baud: the line speed; None picks the model's usual one.
        **options: model options (see each driver class), e.g. `scan_mode="express"`,
            `capture_path="run.cap"`, `stall_timeout_s=2.0`.

    Raises:
        DriverConfigError: unknown model or option, or a bad value.
    """
    from drivers.hokuyo_driver import HokuyoDriver
    from drivers.ld06_driver import Ld06Driver
    from drivers.rplidar_driver import RplidarDriver

    classes: dict[str, Any] = {
        "rplidar": RplidarDriver,
        "ld06": Ld06Driver,
        "ld19": Ld06Driver,
        "hokuyo": HokuyoDriver,
    }
    if model not in classes:
        raise DriverConfigError(
            f"unknown lidar model {model!r}; expected one of {', '.join(MODELS)}"
        )
    try:
        driver: LidarDriver = classes[model](
            port, DEFAULT_BAUD[model] if baud is None else baud, **options
        )
    except TypeError as exc:  # an unknown keyword
        raise DriverConfigError(f"{model}: {exc}") from exc
    return driver
