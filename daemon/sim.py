"""`lidarloc sim`: serve a fake lidar on a pty in the simulated warehouse.

Prints the device path as the first line on stdout, then serves until SIGINT or SIGTERM and
exits 0. Any client can open the path as if it were the lidar's serial port:

    lidarloc sim --model rplidar --link /tmp/lidar &
    lidarloc run   # with lidar.model = "rplidar", lidar.port = "/tmp/lidar"
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from types import FrameType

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


def run(args: argparse.Namespace) -> int:
    from drivers.fake import Faults, PtyDevice, make_fake

    for name, value in (("--corrupt", args.corrupt), ("--drop", args.drop)):
        if not 0.0 <= value <= 1.0:
            print(f"lidarloc sim: {name} must be in [0, 1]", file=sys.stderr)
            return 2
    if (args.rate_hz is not None and args.rate_hz <= 0) or args.time_scale <= 0:
        print("lidarloc sim: --rate-hz and --time-scale must be positive", file=sys.stderr)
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
            return 78
        device = ReplayDevice(capture, pace=not args.fast, link=args.link, faults=faults)
    else:
        device = make_fake(
            args.model,
            seed=args.seed,
            rate_hz=args.rate_hz,
            link=args.link,
            faults=faults,
            time_scale=args.time_scale,
        )
    done = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        done.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        device.start()
    except OSError as exc:
        print(f"lidarloc sim: cannot create the device: {exc}", file=sys.stderr)
        return 78
    try:
        print(device.path, flush=True)
        while not done.wait(0.2):
            pass
    finally:
        device.stop()
    return 0
