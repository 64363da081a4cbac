"""Where the daemon's lidar comes from: a real device, or the embedded simulated one.

`lidar.model = "sim"` starts the drivers' fake device (in this process, on a pty, in the
simulated warehouse) and then reads it exactly as hardware: `make_driver(sim.model, pty path)`,
through the serial transport and the real frame decoder. With `sim.odometry` its simulated base
also publishes wheel odometry on `[odometry] key` once the daemon's session is open.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from functools import partial
from typing import TYPE_CHECKING

from daemon.config import Config, ConfigError, LidarConfig, odometry_key, sim_publishes_odometry
from daemon.logging import get_logger

if TYPE_CHECKING:
    import zenoh

    from drivers.driver import LidarDriver
    from drivers.fake import SimDevice

log = get_logger(__name__)


@dataclass(frozen=True, slots=True)
class Device:
    """How to reach the lidar: a driver factory, the port and the error meaning "reconnect".

    `side_publisher`, when set, is called with the session once it is open and returns the
    function that stops it: the embedded simulator's wheel odometry. (Zenoh appears here in type
    hints only: choosing a device does not load it.)
    """

    make_driver: Callable[[], LidarDriver]
    port: str
    label: str
    device_error: type[Exception]
    side_publisher: Callable[[zenoh.Session], Callable[[], None]] | None = None


def line_baud(lidar: LidarConfig) -> int:
    """The line rate for a hardware lidar: `lidar.baud`, or the model's usual one when 0."""
    from drivers.driver import DEFAULT_BAUD

    return lidar.baud or DEFAULT_BAUD[lidar.model]


@contextmanager
def open_device_source(config: Config) -> Iterator[Device]:
    """The lidar to read for `config`; a simulated one lives as long as the context.

    Raises:
        ConfigError: the driver refuses the model, baud or options.
    """
    from drivers.driver import make_driver
    from drivers.errors import DeviceError, DriverConfigError

    lidar = config.lidar
    if lidar.model != "sim":
        factory = partial(make_driver, lidar.model, lidar.port, line_baud(lidar))
        try:
            factory()  # constructors do no I/O: this only validates model, port and baud
        except DriverConfigError as exc:
            raise ConfigError(f"lidar: {exc}") from None
        yield Device(factory, lidar.port, f"{lidar.model}:{lidar.port}", DeviceError)
        return

    sim = config.sim
    fake = make_sim_device(config)
    with fake:
        port = fake.path
        log.info(
            "sim_device",
            model=sim.model,
            port=port,
            rate_hz=fake.simulator.sensor.rate_hz,
            beams=fake.simulator.sensor.n_beams,
        )
        factory = partial(make_driver, sim.model, port, None)
        side = partial(_sim_odometry, config, fake) if sim_publishes_odometry(config) else None
        yield Device(factory, port, f"sim/{sim.model}:{port}", DeviceError, side)


def _sim_odometry(config: Config, fake: SimDevice, session: zenoh.Session) -> Callable[[], None]:
    """Start the simulated base's wheel odometry on the daemon's own session."""
    from daemon.sim_odometry import start_sim_odometry
    from protocol.codec import Codec

    key = odometry_key(config)
    log.info("sim_odometry", key=key, rate_hz=config.sim.odometry_rate_hz)
    return start_sim_odometry(
        session,
        fake,
        key,
        rate_hz=config.sim.odometry_rate_hz,
        seed=config.sim.seed,
        codec=Codec(config.zenoh.encoding),
    )


def make_sim_device(config: Config) -> SimDevice:
    """The (not started) fake lidar of `[sim]`, in the default warehouse, mounted as `[lidar]`.

    Raises:
        ConfigError: the sensor model refuses the rate or beam count.
    """
    import dataclasses

    from daemon.sim_odometry import sim_world_and_motion
    from drivers.fake.hokuyo import FakeHokuyo
    from drivers.fake.ld06 import FakeLd06
    from drivers.fake.rplidar import FakeRplidar
    from drivers.sim import SENSORS, Simulator
    from estimator.types import Pose2

    sim, mount = config.sim, config.lidar.mount
    sensor = SENSORS[sim.model]
    changes: dict[str, object] = {}
    if sim.rate_hz:
        changes["rate_hz"] = sim.rate_hz
    if sim.beams:
        changes["n_beams"] = sim.beams
    try:
        sensor = dataclasses.replace(sensor, **changes)  # type: ignore[arg-type]
    except ValueError as exc:
        raise ConfigError(f"sim: {exc}") from None
    try:
        world, motion = sim_world_and_motion(sim.scenario, sim.seed)
    except ValueError as exc:
        raise ConfigError(f"sim: {exc}") from None
    simulator = Simulator(
        world,
        motion,
        sensor,
        mount=Pose2(mount.x, mount.y, mount.yaw),
        seed=sim.seed,
        people=sim.people,
    )
    classes: dict[str, type[SimDevice]] = {
        "rplidar": FakeRplidar,
        "ld06": FakeLd06,
        "hokuyo": FakeHokuyo,
    }
    return classes[sim.model](simulator, link=sim.link or None)
