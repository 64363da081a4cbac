"""The daemon's configuration: one TOML file decoded into msgspec Structs.

Every key has a default that works (no file at all runs the embedded simulated lidar on loopback);
unknown keys are rejected so that a typo fails at start-up instead of being silently ignored.
`load_config` raises `ConfigError` with one readable line; only the CLI turns it into exit 78.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Literal

import msgspec

from protocol.keys import InvalidKeyError, validate_robot_id

PositiveSeconds = Annotated[float, msgspec.Meta(gt=0.0, le=3600.0)]
# Odometry noise figures: σ per unit of motion, and floors (NaN and inf fail the bounds too).
NoisePerUnit = Annotated[float, msgspec.Meta(ge=0.0, le=1.0)]
NoiseFloor = Annotated[float, msgspec.Meta(gt=0.0, le=1.0)]


class ConfigError(Exception):
    """The configuration cannot be used; the message is one line meant for the operator."""


class _Section(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    pass


class RobotConfig(_Section, frozen=True, kw_only=True):
    """[robot] id: one Zenoh key chunk naming this robot."""

    id: str = "z250-01"

    def __post_init__(self) -> None:
        try:
            validate_robot_id(self.id)
        except InvalidKeyError as exc:
            raise ValueError(str(exc)) from None


class Mount(_Section, frozen=True, kw_only=True):
    """The laser frame's pose on the robot (m, m, rad)."""

    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0

    def __post_init__(self) -> None:
        if not all(math.isfinite(v) and abs(v) < 100.0 for v in (self.x, self.y, self.yaw)):
            raise ValueError("mount x, y, yaw must be finite and within ±100")


class LidarConfig(_Section, frozen=True, kw_only=True):
    """[lidar]: which sensor and where.

    `model = "sim"` runs the simulated lidar of `[sim]` on a pty and reads it with the real driver
    of `sim.model`. `baud = 0` (the default) means the model's usual rate — 115200 for RPLIDAR
    A1/A2 and URG, 230400 for LD06/LD19 — so that changing only `model` gives a working line.
    """

    model: Literal["sim", "rplidar", "ld06", "hokuyo"] = "sim"
    port: str = "/dev/lidar"
    baud: Annotated[int, msgspec.Meta(ge=0, le=10_000_000)] = 0
    mount: Mount = msgspec.field(default_factory=Mount)


class SimConfig(_Section, frozen=True, kw_only=True):
    """[sim]: the simulated lidar used when `lidar.model = "sim"`.

    `rate_hz = 0` and `beams = 0` keep the sensor model's own figures; `link` is a stable symlink
    to the pty (like udev's /dev/lidar), "" for none. `scenario` names a route of
    `drivers.sim.scenarios` (e.g. "warehouse-turns"; it ends at rest), "" for the default loop.
    `odometry` makes the simulated base publish its wheel odometry on `[odometry] key` at
    `odometry_rate_hz`, as a real base would (and `[odometry] source = "auto"` then fuses it).
    """

    model: Literal["rplidar", "ld06", "hokuyo"] = "rplidar"
    rate_hz: Annotated[float, msgspec.Meta(ge=0.0, le=200.0)] = 0.0
    beams: Annotated[int, msgspec.Meta(ge=0, le=100_000)] = 0
    seed: int = 0
    people: bool = True
    link: str = ""
    scenario: str = ""
    odometry: bool = True
    odometry_rate_hz: Annotated[float, msgspec.Meta(ge=1.0, le=1000.0)] = 50.0

    def __post_init__(self) -> None:
        if self.scenario and not self.scenario.replace("-", "").replace("_", "").isalnum():
            raise ValueError(f"sim scenario {self.scenario!r} is not a scenario name")


class EstimatorConfig(_Section, frozen=True, kw_only=True):
    """[estimator] mode: robust (the default) or paper (the published method).

    `max_speed_mps` and `max_yaw_rate_rps` are the robot's physical limits: the robust estimator
    never reports a faster motion (an AMR: about 2 m/s and 3 rad/s; the defaults leave margin),
    and wheel odometry implying more than twice them is dropped as absurd.
    """

    mode: Literal["robust", "paper"] = "robust"
    max_speed_mps: Annotated[float, msgspec.Meta(gt=0.0, le=50.0)] = 3.0
    max_yaw_rate_rps: Annotated[float, msgspec.Meta(gt=0.0, le=50.0)] = 4.0


class OdometryConfig(_Section, frozen=True, kw_only=True):
    """[odometry]: the base's wheel odometry, fused with the scans.

    `source`: "zenoh" subscribes to `key`; "none" runs on the lidar alone; "auto" (the default)
    is "zenoh" when the embedded simulated lidar publishes its base's odometry (`lidar.model =
    "sim"` and `sim.odometry`), else "none" (a real base is the robot's choice). `key` defaults
    to robots/{robot}/base/odom (a literal `{robot}` in it is replaced by the robot id). No
    usable sample for `stale_s` makes status say stale. Samples stamped further than
    `max_clock_offset_s` from this host's clock cannot be aligned with the scans and are
    dropped (a base without a synchronised clock). The σ figures are the odometry's noise
    (`estimator.OdometryNoise`): per metre travelled, per radian turned, across the path per
    metre, and floors.
    """

    source: Literal["auto", "none", "zenoh"] = "auto"
    key: str = ""
    stale_s: Annotated[float, msgspec.Meta(gt=0.0, le=60.0)] = 0.5
    max_clock_offset_s: Annotated[float, msgspec.Meta(gt=0.0, le=3600.0)] = 2.0
    # estimator.OdometryNoise's defaults (written out: the config does not load numpy; a test
    # checks that they agree).
    sigma_m_per_m: NoisePerUnit = 0.1
    sigma_rad_per_rad: NoisePerUnit = 0.1
    sigma_rad_per_m: NoisePerUnit = 0.035
    sigma_m_per_rad: NoisePerUnit = 0.05
    sigma_across_m_per_m: NoisePerUnit = 0.02
    floor_m: NoiseFloor = 0.01
    floor_rad: NoiseFloor = 0.008726646259971648  # 0.5°

    def __post_init__(self) -> None:
        if self.key:
            check = self.key.replace("{robot}", "r")
            chunks = check.split("/")
            if any(not c for c in chunks) or any(ch in check for ch in "*$#?{} "):
                raise ValueError(
                    f"odometry key {self.key!r} must be a concrete Zenoh key: chunks separated "
                    "by '/', none empty, no '*', '$', '#', '?' or spaces"
                )


class ZenohConfig(_Section, frozen=True, kw_only=True):
    """[zenoh]: the session. Loopback only unless the operator says otherwise.

    `config_file` is an optional Zenoh JSON5 file merged over these keys (relative paths are
    relative to the TOML file). `encoding` chooses the wire: json or msgpack.
    """

    mode: Literal["peer", "client"] = "peer"
    listen: list[str] = msgspec.field(default_factory=lambda: ["tcp/127.0.0.1:7447"])
    connect: list[str] = msgspec.field(default_factory=list)
    config_file: str = ""
    encoding: Literal["json", "msgpack"] = "json"


class LogConfig(_Section, frozen=True, kw_only=True):
    """[log]: level, and format (auto = JSON lines when stdout is not a terminal)."""

    level: Literal["debug", "info", "warning", "error"] = "info"
    format: Literal["auto", "json", "console"] = "auto"


class DaemonConfig(_Section, frozen=True, kw_only=True):
    """[daemon]: timing of supervision.

    Attributes:
        status_period_s: how often status is published.
        backoff_min_s: first retry delay after the device fails to open or vanishes.
        backoff_max_s: the retry delay doubles up to this.
        stall_s: a reader or worker thread that made no progress for this long stops the
            watchdog pings (systemd then restarts the service).
        gap_s: scans further apart than this are a gap: status turns degraded and the next
            pose is flagged `discontinuity`.
        reopen_after_s: an open device that delivered no scan for this long is reopened.
        points_hz: how many scans a second carry their points on `corners` (for monitors, e.g.
            2; 0 = never, the default). Lines and corners go with every scan.
        scan_hz: how many scans a second are published whole, as the sensor gave them, on
            `robots/{robot}/lidarloc/scan` (for recordings and Foxglove, e.g. 10; 0 = never,
            the default).
    """

    status_period_s: PositiveSeconds = 1.0
    backoff_min_s: PositiveSeconds = 0.1
    backoff_max_s: PositiveSeconds = 2.0
    stall_s: PositiveSeconds = 2.0
    gap_s: PositiveSeconds = 0.5
    reopen_after_s: PositiveSeconds = 5.0
    # Off by default: a 360-beam scan's points are ~6 KB of JSON, ten times a corners message,
    # and only a monitor draws them; a robot watched by one turns it on.
    points_hz: Annotated[float, msgspec.Meta(ge=0.0, le=100.0)] = 0.0
    # Off by default too: a full scan is ~12 KB of JSON (1 081 beams), twenty times a pose.
    scan_hz: Annotated[float, msgspec.Meta(ge=0.0, le=100.0)] = 0.0

    def __post_init__(self) -> None:
        if self.backoff_max_s < self.backoff_min_s:
            raise ValueError("backoff_max_s must be >= backoff_min_s")


class MapConfig(_Section, frozen=True, kw_only=True):
    """[map] file: a map folder or its map.yaml (`map build`'s, or any ROS map_server map).

    With a map, `pose` is in the `map` frame, `odom` carries the continuous odometry pose, and
    the map's metadata is served on `robots/{robot}/lidarloc/map` (daemon/localisation.py).
    """

    file: str = ""


class Config(_Section, frozen=True, kw_only=True):
    """The whole configuration, one field per TOML table."""

    robot: RobotConfig = msgspec.field(default_factory=RobotConfig)
    lidar: LidarConfig = msgspec.field(default_factory=LidarConfig)
    sim: SimConfig = msgspec.field(default_factory=SimConfig)
    estimator: EstimatorConfig = msgspec.field(default_factory=EstimatorConfig)
    zenoh: ZenohConfig = msgspec.field(default_factory=ZenohConfig)
    log: LogConfig = msgspec.field(default_factory=LogConfig)
    daemon: DaemonConfig = msgspec.field(default_factory=DaemonConfig)
    odometry: OdometryConfig = msgspec.field(default_factory=OdometryConfig)
    map: MapConfig = msgspec.field(default_factory=MapConfig)


def odometry_source(config: Config) -> Literal["none", "zenoh"]:
    """`[odometry] source` with "auto" resolved (see `OdometryConfig`)."""
    source = config.odometry.source
    if source == "auto":
        return "zenoh" if sim_publishes_odometry(config) else "none"
    return source


def sim_publishes_odometry(config: Config) -> bool:
    """The embedded simulated lidar's base publishes wheel odometry."""
    return config.lidar.model == "sim" and config.sim.odometry


def odometry_key(config: Config) -> str:
    """The key of the base's wheel odometry: `[odometry] key`, or robots/{robot}/base/odom."""
    from protocol.keys import base_odom_key

    key = config.odometry.key
    if not key:
        return base_odom_key(config.robot.id)
    return key.replace("{robot}", config.robot.id)


def parse_config(
    text: str | bytes, source: str = "<config>", base_dir: Path | None = None
) -> Config:
    """Decode TOML text into a `Config`.

    Args:
        text: the TOML document.
        source: names the document in error messages.
        base_dir: relative `zenoh.config_file` paths are resolved against it.

    Raises:
        ConfigError: bad TOML, an unknown key, a wrong type or an out-of-range value.
    """
    try:
        config = msgspec.toml.decode(text, type=Config)
    except (msgspec.ValidationError, msgspec.DecodeError) as exc:
        raise ConfigError(f"{source}: {_one_line(exc)}") from None
    config_file = config.zenoh.config_file
    if config_file and base_dir is not None and not Path(config_file).is_absolute():
        zenoh_section = msgspec.structs.replace(
            config.zenoh, config_file=str((base_dir / config_file).resolve())
        )
        config = msgspec.structs.replace(config, zenoh=zenoh_section)
    return config


def load_config(path: str | Path | None) -> Config:
    """The configuration in file `path`, or the embedded default when `path` is None.

    Raises:
        ConfigError: unreadable file, bad TOML, unknown key, wrong type or value.
    """
    if path is None:
        return Config()
    file = Path(path)
    try:
        text = file.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{file}: cannot read: {exc.strerror or exc}") from None
    return parse_config(text, str(file), file.parent)


def check_paths(config: Config) -> None:
    """The files and folders the configuration names exist: what `lidarloc run` checks before it
    starts (decoding alone does not, so that `--print-config` works anywhere).

    `lidar.port` is not checked: a missing device is not a configuration error (the daemon waits
    for it, status says no_device). The files a Zenoh `config_file` names are checked with it
    (`daemon.zenoh_session.session_config`).

    Raises:
        ConfigError: one line naming the missing path.
    """
    if config.zenoh.config_file and not Path(config.zenoh.config_file).is_file():
        raise ConfigError(f"zenoh.config_file {config.zenoh.config_file} does not exist")
    if config.lidar.model == "sim" and config.sim.link:
        folder = Path(config.sim.link).parent
        if not folder.is_dir():
            raise ConfigError(f"sim.link {config.sim.link}: folder {folder} does not exist")
    if config.map.file and not Path(config.map.file).exists():
        raise ConfigError(f"map.file {config.map.file} does not exist")


def _one_line(exc: Exception) -> str:
    return " ".join(str(exc).split())


def to_toml(config: Config) -> str:
    """The configuration as a TOML document that `parse_config` reads back to an equal Config
    (written by `tomli-w`; the mount is its own `[lidar.mount]` table)."""
    import tomli_w

    return tomli_w.dumps(msgspec.to_builtins(config))


__all__ = [
    "Config",
    "ConfigError",
    "DaemonConfig",
    "EstimatorConfig",
    "LidarConfig",
    "LogConfig",
    "MapConfig",
    "Mount",
    "OdometryConfig",
    "RobotConfig",
    "SimConfig",
    "ZenohConfig",
    "check_paths",
    "load_config",
    "odometry_key",
    "odometry_source",
    "parse_config",
    "sim_publishes_odometry",
    "to_toml",
]
