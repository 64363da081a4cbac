"""`lidarloc map build LOG|CAPTURE [--out DIR]`: build a map offline from a recorded run.

The run is replayed through the tracker exactly as `lidarloc eval` replays it (file order, the
same `--odometry`, `--sweep-s` and `--stamp` options), its keyframes and loop closures are
solved as a robust pose graph (`estimator.mapping.builder`), and the result is written as a map
folder (`maps`): `map.yaml` + `map.pgm` for ROS map_server / Nav2 / RViz, and lidarloc's vector
layer. Building needs GTSAM (`pip install 'lidarloc[map]'`); loading and using a map does not.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from daemon.cli import EX_CONFIG


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="map_command", required=True, metavar="SUBCOMMAND")
    build = sub.add_parser("build", help="SLAM offline from a CARMEN log or a raw capture")
    build.add_argument("log", type=Path, help="CARMEN log (.clf/.log, .gz accepted) or capture")
    build.add_argument("--out", type=Path, default=Path("map"), help="map folder (default: map)")
    build.add_argument(
        "--odometry", action="store_true", help="fuse the log's wheel odometry (CARMEN logs)"
    )
    build.add_argument(
        "--sweep-s",
        type=float,
        default=0.0,
        help="duration of one sweep (as `lidarloc eval`; 0 = instantaneous)",
    )
    build.add_argument(
        "--stamp",
        choices=("first", "centre", "last"),
        default="centre",
        help="where the log's stamp sits in the sweep (with --sweep-s)",
    )
    build.add_argument(
        "--resolution", type=float, default=0.05, help="occupancy grid cell size (m)"
    )
    build.add_argument("--quiet", action="store_true", help="no progress bar on stderr")


def run(args: argparse.Namespace) -> int:
    if not math.isfinite(args.sweep_s) or not (0.005 <= args.resolution <= 1.0):
        print(
            "lidarloc map build: --sweep-s must be finite and --resolution in [0.005, 1] m",
            file=sys.stderr,
        )
        return 2
    try:
        from estimator.mapping.graph import import_gtsam

        import_gtsam()
    except RuntimeError as exc:
        print(f"lidarloc map build: {exc}", file=sys.stderr)
        return EX_CONFIG
    from daemon.progress import log_scan_count, progress
    from estimator.mapping.builder import Recorder
    from estimator.robust import RobustEstimator

    estimator = RobustEstimator()
    recorder = Recorder(estimator)
    started = time.perf_counter()
    cpu_started = time.process_time()
    first_s = last_s = None
    n = 0
    skipped: list[Any] = []
    # A log's scans are counted for the bar's total; a capture's are not (they are only known
    # once its driver has decoded them): a counter with a rate.
    try:
        bar = progress(
            None if _is_capture(args.log) else (lambda: log_scan_count(args.log)),
            desc=f"map {args.log.name}",
            unit="scan",
            enabled=not args.quiet,
        )
        with bar:
            scans = replay(args.log, args.odometry, args.sweep_s, args.stamp, skipped)
            for stamp_s, scan, track in scans:
                recorder.observe(estimator.update(scan, track))
                estimator.finish()
                first_s = stamp_s if first_s is None else first_s
                last_s = stamp_s
                n += 1
                bar.update()
    except ReplayError as exc:
        print(f"lidarloc map build: {exc}", file=sys.stderr)
        return EX_CONFIG
    from drivers.carmen import skipped_summary

    if skipped and n == 0:
        print(f"lidarloc map build: {skipped_summary(skipped)}", file=sys.stderr)
        return EX_CONFIG
    if skipped:
        print(f"lidarloc map build: warning: {skipped_summary(skipped)}", file=sys.stderr)
    if bar.shown:  # the graph's passes take a while too; the bar is gone, say what runs
        print(f"lidarloc map build: {n} scans tracked, optimising the pose graph", file=sys.stderr)
    if n == 0 or not recorder.keyframes:
        print(f"lidarloc map build: {args.log}: no usable scan", file=sys.stderr)
        return EX_CONFIG
    tracked_s = time.perf_counter() - started
    from estimator.mapping.builder import optimise_run
    from estimator.mapping.products import make_map
    from estimator.mapping.raster import GridTooLarge
    from maps import MapError, save_map

    slam = optimise_run(recorder)
    try:
        the_map = make_map(slam, recorder, resolution_m=args.resolution)
    except GridTooLarge as exc:
        print(f"lidarloc map build: {exc}", file=sys.stderr)
        return 1
    try:
        save_map(args.out, the_map)
    except MapError as exc:
        print(f"lidarloc map build: {exc}", file=sys.stderr)
        return EX_CONFIG
    total_s = time.perf_counter() - started
    cpu_s = time.process_time() - cpu_started
    # A capture replays as fast as it is read: its own records' clock says how long it played.
    duration_s = capture_duration_s(args.log) if _is_capture(args.log) else None
    if duration_s is None:
        duration_s = (last_s or 0.0) - (first_s or 0.0)
    rows, cols = the_map.grid.cells.shape
    print(
        f"map written to {args.out}: {len(slam.keyframes)} keyframes, {slam.closures} loop "
        f"closures kept ({len(slam.solution.rejected_edges)} rejected), {len(the_map.lines)} "
        f"lines, {len(the_map.corners)} corners, grid {cols}×{rows} at {args.resolution} m"
    )
    print(
        f"build time {total_s:.1f} s ({cpu_s:.1f} s CPU) for {n} scans "
        f"({1e3 * total_s / n:.2f} ms per scan; tracking {tracked_s:.1f} s) — the log plays "
        f"{duration_s:.1f} s ({duration_s / max(total_s, 1e-9):.1f}× faster than it plays)"
    )
    return 0


def slam_trajectory(recorder: Any) -> tuple[Any, dict[str, Any]]:
    """`lidarloc eval --slam`: the optimised trajectory of a recorded run, and its figures
    (an empty dict, after one line on stderr, when GTSAM is missing)."""
    from estimator.mapping.builder import optimise_run
    from estimator.mapping.graph import OptimiserMissing

    try:
        started = time.perf_counter()
        slam = optimise_run(recorder)
    except OptimiserMissing as exc:
        print(f"lidarloc eval: --slam: {exc}", file=sys.stderr)
        return None, {}
    return slam.scan_poses, {
        "keyframes": len(slam.keyframes),
        "closures_kept": slam.closures,
        "closures_rejected": len(slam.solution.rejected_edges),
        "candidates": slam.candidates,
        "seconds": round(time.perf_counter() - started, 2),
        "stages_s": {k: round(v, 2) for k, v in slam.seconds.items()},
    }


class ReplayError(Exception):
    """A log or capture that cannot be replayed (one readable line)."""


def replay(
    path: Path, odometry: bool, sweep_s: float, stamp: str, skipped: list[Any]
) -> Iterator[tuple[float, Any, Any]]:
    """(stamp_s, scan, odometry track or None) per scan of a CARMEN log or a capture, in
    acquisition order, as `lidarloc eval` feeds them to the estimator; a log's malformed lines
    are skipped into `skipped` (`drivers.carmen.LogError`s)."""
    if _is_capture(path):
        if odometry:
            raise ReplayError(f"{path}: a capture has no wheel odometry (drop --odometry)")
        yield from _capture_scans(path)
        return
    from daemon.replay import LogReplay
    from drivers.carmen import LogError

    log = LogReplay(path, sweep_s=sweep_s, stamp=stamp, odometry=odometry)  # type: ignore[arg-type]
    try:
        for item in log:
            yield item.log_stamp_s, item.scan, item.track
    except (OSError, LogError) as exc:
        raise ReplayError(str(exc)) from None
    skipped.extend(log.skipped)


def _is_capture(path: Path) -> bool:
    from drivers.capture import MAGIC

    try:
        with path.open("rb") as f:
            return f.read(len(MAGIC)) == MAGIC
    except OSError as exc:
        raise ReplayError(f"cannot read {path}: {exc.strerror or exc}") from None


def capture_duration_s(path: Path) -> float | None:
    """How long a capture's device talked (first to last record), or None if unreadable."""
    from drivers.capture import read_capture
    from drivers.errors import DriverConfigError

    try:
        records = read_capture(path).records
    except (OSError, DriverConfigError):
        return None
    return (records[-1].t_ns - records[0].t_ns) * 1e-9 if records else 0.0


def _capture_scans(path: Path) -> Iterator[tuple[float, Any, Any]]:
    """A raw capture's scans, decoded by the model's own driver from the bytes replayed on a
    pty as fast as the driver reads them (the way the daemon would have seen them)."""
    from drivers.capture import read_capture
    from drivers.driver import make_driver
    from drivers.errors import DeviceError, DriverConfigError
    from drivers.fake.replay import ReplayDevice

    try:
        capture = read_capture(path)
    except (OSError, DriverConfigError) as exc:
        raise ReplayError(f"cannot replay {path}: {exc}") from None
    device = ReplayDevice(capture, pace=False)
    device.start()
    try:
        driver = make_driver(capture.model, str(device.path), capture.baud)
        driver.open()
        try:
            idle = 0
            while idle < 20:
                try:
                    scans = driver.read_scans()
                except DeviceError:
                    if device.finished:
                        break  # the capture is over: the driver sees the line go quiet
                    raise
                idle = 0 if scans else idle + (1 if device.finished else 0)
                for scan in scans:
                    yield scan.stamp_ns * 1e-9, scan, None
        finally:
            driver.close()
    except (DeviceError, DriverConfigError) as exc:
        raise ReplayError(f"{path}: {exc}") from None
    finally:
        device.stop()
