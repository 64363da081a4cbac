"""`lidarloc record --mcap F.mcap [--connect EP] [--robot ID | --key KEYEXPR] [--seconds S]`:
record live daemons over Zenoh into an MCAP file that Foxglove opens.

A Zenoh client on loopback (no scouting) subscribes to the robots' lidarloc keys and writes, per
robot, under `/robots/{robot}/` (see `daemon.mcap_out`): `pose` (foxglove.PoseInFrame) and `/tf`
(odom → base_link → laser, the laser's mount from the robot's status, or `--mount`), `features`
(foxglove.SceneUpdate: the scan's lines, and its corners as spheres, green when matched) and
`status` (JSON). With `--map DIR` the map is written once as a foxglove.Grid. Log times are the
messages' own stamps (sensor time of the scan for pose and corners). A daemon with `[daemon]
points_hz` set sends some scans' points, thinned (`corners.points`): they are written as `points`
(foxglove.PointCloud). A daemon with `[daemon] scan_hz` set publishes whole scans on its `scan`
key: each is written as `scan` (foxglove.LaserScan, frame `{robot}/laser`; see
`McapRecording.scan` for beams that are not equally spaced).

Stops after `--seconds` (default: at Ctrl-C or SIGTERM) and prints what it wrote. Exit codes: 0,
1 when nothing could be reached or nothing arrived, 78 for a bad argument file (map, mount).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from daemon.cli import EX_CONFIG

if TYPE_CHECKING:
    from estimator.scan import Scan
    from protocol.messages import Scan as ScanMessage

DEFAULT_CONNECT = "tcp/127.0.0.1:7447"
DEFAULT_KEY = "robots/*/lidarloc/**"
RETRY_S = 0.5
QUEUE_MAX = 10_000  # samples waiting for the writer; beyond, the newest are dropped and counted


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--mcap", type=Path, required=True, metavar="FILE", help="the file to write"
    )
    parser.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help=f"endpoint of a daemon or router (default {DEFAULT_CONNECT}); may be repeated",
    )
    who = parser.add_mutually_exclusive_group()
    who.add_argument("--robot", metavar="ID", help="record this robot only")
    who.add_argument("--key", metavar="KEYEXPR", help=f"key expression (default {DEFAULT_KEY})")
    parser.add_argument(
        "--seconds", type=float, default=0.0, metavar="S", help="stop after S s (0: at Ctrl-C)"
    )
    parser.add_argument(
        "--mount",
        metavar="X,Y,YAW",
        help="the laser's pose on the robot (m, m, rad) for base_link → laser (default: what "
        "each robot's status says, its [lidar.mount])",
    )
    parser.add_argument("--map", type=Path, metavar="DIR", help="a map folder to add as a grid")
    parser.add_argument(
        "--timeout",
        type=float,
        default=10.0,
        metavar="S",
        help="give up when no daemon answers within S s (default 10)",
    )


def run(args: argparse.Namespace) -> int:
    import contextlib
    import json
    import math
    import queue
    import signal
    import threading
    import time

    import zenoh

    from daemon.zenoh_session import error_text, loopback_defaults
    from estimator.types import Pose2
    from protocol.codec import Codec, CodecError, to_builtins
    from protocol.keys import InvalidKeyError, robot_keys, robot_of
    from protocol.messages import Corners, Pose, Status
    from protocol.messages import Scan as ScanMessage

    fixed_mount: Pose2 | None = None
    if args.mount is not None:
        try:
            mount_xyz = [float(v) for v in args.mount.split(",")]
            if len(mount_xyz) != 3 or not all(map(math.isfinite, mount_xyz)):
                raise ValueError
        except ValueError:
            print(
                f"lidarloc record: --mount {args.mount!r}: expected X,Y,YAW numbers",
                file=sys.stderr,
            )
            return 2
        fixed_mount = Pose2(*mount_xyz)
    mounts: dict[str, Pose2] = {}  # per robot, from its status (before the first: none)
    try:
        keyexpr = robot_keys(args.robot).all if args.robot else (args.key or DEFAULT_KEY)
    except InvalidKeyError as exc:
        print(f"lidarloc record: {exc}", file=sys.stderr)
        return 2
    map_ = None
    if args.map is not None:
        from daemon.plots.source import SourceError, load_map_dir

        try:
            map_ = load_map_dir(args.map)
        except SourceError as exc:
            print(f"lidarloc record: {exc}", file=sys.stderr)
            return EX_CONFIG
    try:
        from daemon.mcap_out import McapRecording

        recording = McapRecording(args.mcap, prefix_frames=True)
    except ImportError:
        print("lidarloc record: needs foxglove-sdk: pip install 'lidarloc[mcap]'", file=sys.stderr)
        return EX_CONFIG
    except OSError as exc:
        print(f"lidarloc record: {exc}", file=sys.stderr)
        return 1

    endpoints = args.connect or [DEFAULT_CONNECT]
    config = zenoh.Config.from_json5(json.dumps(loopback_defaults("client", connect=endpoints)))
    samples: queue.Queue[tuple[str, bytes, str]] = queue.Queue(maxsize=QUEUE_MAX)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    overflow = [0]

    def on_sample(sample: zenoh.Sample) -> None:
        item = (str(sample.key_expr), sample.payload.to_bytes(), str(sample.encoding))
        try:
            samples.put_nowait(item)
        except queue.Full:
            overflow[0] += 1  # the disk cannot keep up: count, never block Zenoh's thread

    where = ", ".join(endpoints)
    deadline = time.monotonic() + args.timeout
    session: zenoh.Session | None = None
    while session is None:
        try:
            session = zenoh.open(config)
        except zenoh.ZError as exc:
            if time.monotonic() + RETRY_S > deadline or stop.wait(RETRY_S):
                recording.close()
                print(f"lidarloc record: nothing at {where}: {error_text(exc)}", file=sys.stderr)
                return 1
    codec = Codec()
    undecodable = 0
    robots: set[str] = set()
    started = time.monotonic()
    try:
        sub = session.declare_subscriber(keyexpr, on_sample)
        while not stop.is_set():
            if args.seconds > 0 and time.monotonic() - started >= args.seconds:
                break
            try:
                key, payload, encoding = samples.get(timeout=0.1)
            except queue.Empty:
                continue
            robot = robot_of(key)
            if robot is None:
                continue
            try:
                msg = codec.decode(payload, encoding)
            except CodecError:
                undecodable += 1  # not one of ours, or a newer kind: skipped, counted
                continue
            if map_ is not None and not robots:
                recording.grid(map_, getattr(msg, "stamp_ns", 0), link_odom=False)
            robots.add(robot)
            if isinstance(msg, Pose):
                base = Pose2(msg.x, msg.y, msg.theta)
                mount = fixed_mount or mounts.get(robot, Pose2())
                recording.pose(robot, msg.stamp_ns, base, mount, frame=msg.frame)
            elif isinstance(msg, Corners):
                import numpy as np

                xy = np.array([(c.x, c.y, c.angle) for c in msg.corners]).reshape(-1, 3)
                matched = np.array([c.matched for c in msg.corners], dtype=bool)
                ends = np.array([(s.x1, s.y1, s.x2, s.y2) for s in msg.lines]).reshape(-1, 2, 2)
                recording.features(robot, msg.stamp_ns, ends, xy, matched)
                if msg.points:
                    recording.points(robot, msg.stamp_ns, np.array(msg.points, np.float64))
            elif isinstance(msg, ScanMessage):
                recording.scan(robot, laser_scan(msg))
            elif isinstance(msg, Status):
                mounts[robot] = Pose2(*msg.laser_mount)
                recording.status(robot, msg.stamp_ns, to_builtins(msg))
        sub.undeclare()  # type: ignore[no-untyped-call]
    finally:
        with contextlib.suppress(Exception):
            session.close()  # type: ignore[no-untyped-call]
        recording.close()
    total = sum(recording.counts.values())
    parts = ", ".join(f"{topic} {n}" for topic, n in sorted(recording.counts.items()))
    extra = f"; {undecodable} undecodable samples skipped" if undecodable else ""
    extra += f"; {overflow[0]} samples dropped (writer behind)" if overflow[0] else ""
    print(f"{args.mcap}: {total} messages from {len(robots)} robot(s): {parts or 'none'}{extra}")
    if total == 0:
        print(f"lidarloc record: nothing arrived on {keyexpr}", file=sys.stderr)
        return 1
    return 0


def laser_scan(message: ScanMessage) -> Scan:
    """A `scan` message as the estimator's `Scan` (what `McapRecording.scan` writes): range 0.0,
    no return, is an invalid beam."""
    import numpy as np

    from estimator.scan import Scan

    angles = np.frombuffer(message.angles_rad, dtype="<f4").astype(np.float64)
    ranges = np.frombuffer(message.ranges_m, dtype="<f4").astype(np.float64)
    intensities = (
        np.frombuffer(message.intensities, dtype="<f4").astype(np.float64)
        if message.intensities
        else None
    )
    return Scan(
        stamp_ns=message.stamp_ns,
        angles_rad=angles,
        ranges_m=ranges,
        valid=ranges > 0.0,
        intensities=intensities,
        max_range_m=message.range_max_m or math.inf,
        seq=message.scan_seq,
    )
