"""`lidarloc sim`: serve a fake lidar on a pty in the simulated warehouse.

Prints the device path as the first line on stdout, then serves until SIGINT or SIGTERM and
exits 0. Any client can open the path as if it were the lidar's serial port:

    lidarloc sim --model rplidar --link /tmp/lidar &
    lidarloc run   # with lidar.model = "rplidar", lidar.port = "/tmp/lidar"

With `--odometry` the simulated robot's base also publishes its wheel odometry on Zenoh
(robots/<robot>/base/odom, stamped on the same clock as the scans), from a peer session that
connects to `--zenoh-connect` (default tcp/127.0.0.1:7447, the daemon's default listener) with
multicast scouting and gossip off:

    lidarloc sim --link /tmp/lidar --odometry --robot z250-01 &
    lidarloc run   # with [odometry] source = "zenoh"
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Callable
from types import FrameType
from typing import TYPE_CHECKING

from daemon.cli import EX_CONFIG

if TYPE_CHECKING:
    from drivers.fake import Faults, PtyDevice, SimDevice

MODELS = ("rplidar", "ld06", "hokuyo")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--model", choices=MODELS, default="rplidar", help="which lidar to fake")
    parser.add_argument(
        "--link",
        metavar="PATH",
        help="keep a stable symlink to the pty here (like udev's /dev/lidar)",
    )
    parser.add_argument(
        "--rate-hz", type=float, metavar="HZ", help="revolutions per second (default: the model's)"
    )
    parser.add_argument("--seed", type=int, default=0, help="world and noise seed")
    parser.add_argument(
        "--time-scale", type=float, default=1.0, metavar="K", help="run device time K× faster"
    )
    parser.add_argument(
        "--corrupt", type=float, default=0.0, metavar="P", help="per-byte bit-flip probability"
    )
    parser.add_argument(
        "--drop", type=float, default=0.0, metavar="P", help="per-byte drop probability"
    )
    parser.add_argument(
        "--replay", metavar="CAPTURE", help="replay this capture file instead of simulating"
    )
    parser.add_argument("--fast", action="store_true", help="with --replay: as fast as possible")
    parser.add_argument(
        "--scenario",
        metavar="NAME",
        default="",
        help="a route of drivers.sim.scenarios (e.g. warehouse-turns); default: the loop",
    )
    odometry = parser.add_argument_group("wheel odometry of the simulated base")
    odometry.add_argument(
        "--odometry", action="store_true", help="publish the base's wheel odometry on Zenoh"
    )
    odometry.add_argument("--robot", default="z250-01", help="robot id of the key (z250-01)")
    odometry.add_argument("--odometry-key", metavar="KEY", help="default: robots/<robot>/base/odom")
    odometry.add_argument(
        "--odometry-rate", type=float, default=50.0, metavar="HZ", help="samples per second (50)"
    )
    odometry.add_argument(
        "--zenoh-connect",
        action="append",
        metavar="ENDPOINT",
        help="Zenoh endpoint to connect to (repeatable; default tcp/127.0.0.1:7447)",
    )
    odometry.add_argument(
        "--zenoh-listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="Zenoh endpoint to listen on (repeatable; default: none)",
    )
    odometry.add_argument(
        "--encoding", choices=("json", "msgpack"), default="json", help="payload wire (json)"
    )


def run(args: argparse.Namespace) -> int:
    from drivers.fake import Faults

    for name, value in (("--corrupt", args.corrupt), ("--drop", args.drop)):
        if not 0.0 <= value <= 1.0:
            print(f"lidarloc sim: {name} must be in [0, 1]", file=sys.stderr)
            return 2
    if (args.rate_hz is not None and args.rate_hz <= 0) or args.time_scale <= 0:
        print("lidarloc sim: --rate-hz and --time-scale must be positive", file=sys.stderr)
        return 2
    if args.odometry and args.replay:
        print("lidarloc sim: --odometry needs the simulator, not --replay", file=sys.stderr)
        return 2
    if not 0.0 < args.odometry_rate <= 1000.0:
        print("lidarloc sim: --odometry-rate must be in (0, 1000]", file=sys.stderr)
        return 2
    faults = Faults(corrupt_prob=args.corrupt, drop_prob=args.drop, seed=args.seed)
    device: PtyDevice
    if args.replay:
        from drivers.capture import read_capture
        from drivers.errors import DriverConfigError
        from drivers.fake.replay import ReplayDevice

        try:
            capture = read_capture(args.replay)
        except (OSError, DriverConfigError) as exc:
            print(f"lidarloc sim: cannot replay {args.replay}: {exc}", file=sys.stderr)
            return EX_CONFIG
        device = ReplayDevice(capture, pace=not args.fast, link=args.link, faults=faults)
    else:
        try:
            device = _make_sim(args, faults)
        except ValueError as exc:
            print(f"lidarloc sim: {exc}", file=sys.stderr)
            return 2
    done = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        done.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        device.start()
    except OSError as exc:
        print(f"lidarloc sim: cannot create the device: {exc}", file=sys.stderr)
        return EX_CONFIG
    stop_odometry = None
    try:
        if args.odometry:
            try:
                stop_odometry = _start_odometry(args, device)
            except (ValueError, RuntimeError) as exc:
                print(f"lidarloc sim: {exc}", file=sys.stderr)
                return EX_CONFIG
        print(device.path, flush=True)
        while not done.wait(0.2):
            pass
    finally:
        if stop_odometry is not None:
            stop_odometry()
        device.stop()
    return 0


def _make_sim(args: argparse.Namespace, faults: Faults) -> SimDevice:
    """The fake lidar of the options: the default loop via `make_fake`, or a scenario's route."""
    from drivers.fake import make_fake

    if not args.scenario:
        return make_fake(
            args.model,
            seed=args.seed,
            rate_hz=args.rate_hz,
            link=args.link,
            faults=faults,
            time_scale=args.time_scale,
        )
    import dataclasses

    from daemon.sim_odometry import sim_world_and_motion
    from drivers.fake.hokuyo import FakeHokuyo
    from drivers.fake.ld06 import FakeLd06
    from drivers.fake.rplidar import FakeRplidar
    from drivers.sim import SENSORS, Simulator

    world, motion = sim_world_and_motion(args.scenario, args.seed)
    sensor = SENSORS[args.model]
    if args.rate_hz is not None:
        sensor = dataclasses.replace(sensor, rate_hz=args.rate_hz)
    classes: dict[str, type[SimDevice]] = {
        "rplidar": FakeRplidar,
        "ld06": FakeLd06,
        "hokuyo": FakeHokuyo,
    }
    simulator = Simulator(world, motion, sensor, seed=args.seed)
    return classes[args.model](simulator, link=args.link, faults=faults, time_scale=args.time_scale)


def _start_odometry(args: argparse.Namespace, device: PtyDevice) -> Callable[[], None]:
    """Open a loopback-safe Zenoh peer and publish the device's base odometry; the stopper.

    Raises:
        ValueError: a bad robot id or key.
        RuntimeError: the Zenoh session could not be opened.
    """
    import json

    import zenoh

    from daemon.sim_odometry import start_sim_odometry
    from daemon.zenoh_session import error_text, loopback_defaults
    from drivers.fake import SimDevice
    from protocol.codec import Codec
    from protocol.keys import base_odom_key

    if not isinstance(device, SimDevice):
        raise ValueError("--odometry needs a simulated device")
    key = args.odometry_key or base_odom_key(args.robot)
    connect = args.zenoh_connect or ["tcp/127.0.0.1:7447"]
    config = loopback_defaults("peer", listen=args.zenoh_listen, connect=connect)
    # Start at once and keep trying in the background: the daemon may come up later.
    config["connect"] |= {"timeout_ms": -1, "exit_on_failure": False}
    try:
        session = zenoh.open(zenoh.Config.from_json5(json.dumps(config)))
        stop_publisher = start_sim_odometry(
            session,
            device,
            key,
            rate_hz=args.odometry_rate,
            seed=args.seed,
            codec=Codec(args.encoding),
        )
    except zenoh.ZError as exc:
        raise RuntimeError(f"cannot open the Zenoh session: {error_text(exc)}") from None

    def stop() -> None:
        stop_publisher()
        session.close()  # type: ignore[no-untyped-call]

    return stop
