"""`lidarloc bench estimator`: the estimator's own time per scan, median and p99, both modes.

Runs the 180-beam Intel and 360-beam Freiburg 079 logs (first scans of each; skipped with a
note when the shared data is absent) and a simulated 1081-beam 270° Hokuyo drive through the
default warehouse. Times the estimator's calls alone (`update()` and `finish()`), as
`lidarloc eval` does, on one core.

`--kernels numpy,numba` times the robust mode once per kernel implementation (`estimator.kernels`:
the numpy reference and the compiled one) in the same run; `--cpu` times by the thread's CPU
time instead of the wall clock (on a shared machine another process's load then moves the
figures less); `--peers` times, on the same scans, two other scan matchers registering each scan
against the previous one: small_gicp's point-to-point ICP (C++, one thread; `pip install
small_gicp`, a benchmark-only dependency, skipped when absent) and a textbook numpy
point-to-line ICP (`_numpy_point_to_line_icp` below).
"""

from __future__ import annotations

import argparse
import gc
import itertools
import math
import os
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

LOGS = (("intel", "intel/intel.clf.gz", "180 beams"), ("fr079", "fr079/fr079.clf.gz", "360 beams"))


class DataError(Exception):
    """The data folder the operator named has no CARMEN logs."""


def carmen_data_dir(given: str | None) -> Path | None:
    """The carmen/ folder: of `given` (--data), else of $LIDARLOC_DATA, else of ../shared/data;
    None when only the default was tried and it is absent (the logs are then skipped).

    Raises:
        DataError: --data or $LIDARLOC_DATA names a folder without carmen/ in it: a figure
            measured without the logs the operator asked for would be misread.
    """
    for source, chosen in (("--data", given), ("$LIDARLOC_DATA", os.environ.get("LIDARLOC_DATA"))):
        if chosen:
            if not (Path(chosen) / "carmen").is_dir():
                raise DataError(f"{source} {chosen}: no carmen/ folder in it")
            return Path(chosen) / "carmen"
    default = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "carmen"
    return default if default.is_dir() else None


def _clock(cpu: bool) -> Callable[[], float]:
    """The clock a scan is timed by: the thread's CPU time, or the wall clock."""
    return time.thread_time if cpu else time.perf_counter


def _time(
    mode: str, scans: Iterable[object], kernel: str | None = None, cpu: bool = False
) -> tuple[int, float, float]:
    import numpy as np

    from estimator import kernels, make_estimator

    if kernel is not None:
        kernels.select(kernel)
        kernels.warm_up()  # compiled (or loaded from the cache) before the clock starts
    clock = _clock(cpu)
    est = make_estimator(mode)  # type: ignore[arg-type]
    times = []
    for scan in scans:
        # All of the estimator's work per scan: the update and what it leaves for later.
        t0 = clock()
        est.update(scan)  # type: ignore[arg-type]
        est.finish()
        times.append(clock() - t0)
    ms = np.array(times) * 1e3
    return len(ms), float(np.median(ms)), float(np.percentile(ms, 99))


def _simulated(n_scans: int) -> list[object]:
    from drivers.sim.sensor import SENSORS
    from drivers.sim.simulator import Simulator
    from drivers.sim.trajectory import default_trajectory
    from drivers.sim.world import default_warehouse

    sim = Simulator(default_warehouse(), default_trajectory(), SENSORS["hokuyo"])
    return [sim.scan(i).to_scan() for i in range(n_scans)]


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="lidarloc bench estimator", description=__doc__)
    parser.add_argument("--scans", type=int, default=2000, help="scans per log (default 2000)")
    parser.add_argument("--sim-scans", type=int, default=300, help="simulated 1081-beam scans")
    parser.add_argument(
        "--data", help="shared data folder (default $LIDARLOC_DATA or ../shared/data)"
    )
    parser.add_argument("--modes", default="robust,paper", help="comma-separated modes")
    parser.add_argument(
        "--stages",
        action="store_true",
        help="also print where the robust mode's time goes: each stage's CPU ms per scan and "
        "share of the whole, timed alone",
    )
    parser.add_argument(
        "--kernels",
        default="",
        help="comma-separated estimator kernels for the robust mode: numpy, numba "
        "(default: the active ones, $LIDARLOC_KERNELS or auto)",
    )
    parser.add_argument(
        "--cpu", action="store_true", help="time by the thread's CPU time, not the wall clock"
    )
    parser.add_argument(
        "--peers",
        action="store_true",
        help="also time small_gicp's point-to-point ICP and a numpy point-to-line ICP on the "
        "same scans (scan to previous scan)",
    )
    args = parser.parse_args(argv)

    from drivers.carmen import iter_log
    from estimator import kernels

    modes = [m for m in args.modes.split(",") if m]
    chosen = [k for k in args.kernels.split(",") if k]
    for k in chosen:
        if k not in kernels.available():
            print(
                f"lidarloc bench estimator: --kernels {k}: not available here "
                f"(available: {', '.join(kernels.available())})",
                file=sys.stderr,
            )
            return 2
    try:
        carmen = carmen_data_dir(args.data)
    except DataError as exc:
        print(f"lidarloc bench estimator: {exc}", file=sys.stderr)
        return 2
    clock = "thread CPU time" if args.cpu else "wall clock"
    print(f"kernels: {args.kernels or kernels.name()}; timed by the {clock}")
    print(f"{'input':34s} {'mode':14s} {'scans':>6s} {'median ms':>10s} {'p99 ms':>8s}")
    inputs: list[tuple[str, list[object]]] = []
    for name, rel, beams in LOGS:
        if carmen is None or not (carmen / rel).is_file():
            label = f"{name} ({beams})"
            print(f"{label:34s} skipped: log not found (set --data or $LIDARLOC_DATA)")
            continue
        scans: list[object] = []
        for item in iter_log(carmen / rel):
            scans.append(item.scan)
            if len(scans) >= args.scans:
                break
        inputs.append((f"{name} ({beams})", scans))
    inputs.append(("sim hokuyo (1081 beams, 270°)", _simulated(args.sim_scans)))
    # The inputs held here (thousands of scans) are no garbage: a full collection walking them
    # would be charged to whichever scan triggered it, as a daemon never pays it.
    gc.collect()
    gc.freeze()
    default_kernel = kernels.name()
    for label, scans in inputs:
        medians: dict[str, float] = {}
        for mode in modes:
            runs = chosen if mode == "robust" and chosen else [None]
            for kernel in runs:
                n, median, p99 = _time(mode, scans, kernel, args.cpu)
                row = mode if kernel is None else f"{mode}/{kernel}"
                medians[row] = median
                print(f"{label:34s} {row:14s} {n:6d} {median:10.3f} {p99:8.3f}")
                sys.stdout.flush()
        kernels.select(default_kernel)
        if args.peers:
            for peer in PEERS:
                result = _time_peer(peer, scans, _clock(args.cpu))
                if isinstance(result, str):
                    print(f"{label:34s} {peer:14s} skipped: {result}")
                    continue
                n, median, p99 = result
                ratios = ", ".join(
                    f"{row} {median / m:.1f}×" for row, m in medians.items() if "robust" in row
                )
                print(
                    f"{label:34s} {peer:14s} {n:6d} {median:10.3f} {p99:8.3f}"
                    f"   (its time / robust's: {ratios})"
                )
                sys.stdout.flush()
    if args.stages:
        for kernel in chosen or [default_kernel]:
            kernels.select(kernel)
            kernels.warm_up()
            for label, scans in inputs:
                # By CPU time whatever --cpu says: a share of the work, not of another
                # process's time slices (a preemption in a short run would be most of it).
                times = _stage_times(scans, _clock(True))
                total = times[-1][1] or 1.0
                print(f"\n{label}, robust mode, {kernel} kernels, share of the time per stage:")
                for stage, ms in times[:-1]:
                    print(f"  {stage:58s} {100.0 * ms / total:5.1f} %")
                print(f"{label}, robust mode, {kernel} kernels, CPU ms per scan of each stage:")
                for stage, ms in times:
                    print(f"    {stage:56s} {ms:7.3f} ms")
        kernels.select(default_kernel)
    return 0


# The robust pipeline's steps, by the function that runs each (see estimator/robust.py).
STAGES = (
    ("estimator/robust.py", "_points", "valid points"),
    ("estimator/features.py", "extract", "line and corner extraction (per scan)"),
    ("estimator/features.py", "refit", "refit of a keyframe deskewed again"),
    ("estimator/robust.py", "_match_corners", "corner matching and RANSAC"),
    ("estimator/robust.py", "_starts", "starts: rotation vote, corner fit"),
    ("estimator/robust.py", "_register", "point-to-line registration"),
    ("estimator/robust.py", "_refine", "refinement from one start (redeskew, settle)"),
    ("estimator/registration.py", "register", "  of which the Gauss-Newton runs"),
    ("estimator/features.py", "index", "keyframe index build"),
    ("estimator/robust.py", "_constrained", "covariance and unseen directions"),
    ("estimator/robust.py", "_accept", "the estimate's message"),
)
# Where each stage's function lives, to time it alone (module, owner class or "", name).
_STAGE_TARGETS = {
    "_points": ("estimator.robust", "RobustEstimator"),
    "extract": ("estimator.robust", ""),
    "refit": ("estimator.robust", ""),
    "_match_corners": ("estimator.robust", "RobustEstimator"),
    "_starts": ("estimator.robust", "RobustEstimator"),
    "_register": ("estimator.robust", "RobustEstimator"),
    "_refine": ("estimator.robust", "RobustEstimator"),
    "register": ("estimator.robust", ""),
    "index": ("estimator.features", "Features"),
    "_constrained": ("estimator.robust", "RobustEstimator"),
    "_accept": ("estimator.robust", "RobustEstimator"),
}


def _stage_times(scans: list[object], clock: Callable[[], float]) -> list[tuple[str, float]]:
    """Time of each stage's function per scan, by wrapping it with the clock, and last that of
    the whole (`update()` and `finish()`). No profiler: its cost per call would weigh on the
    numpy kernels' many small calls, and it misattributes time around compiled calls."""
    import importlib

    from estimator import make_estimator

    spent: dict[str, float] = dict.fromkeys(_STAGE_TARGETS, 0.0)
    saved: list[tuple[object, str, object]] = []

    def timed(name: str, func: Callable[..., Any]) -> Callable[..., Any]:
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            t0 = clock()
            try:
                return func(*args, **kwargs)
            finally:
                spent[name] += clock() - t0

        return wrapper

    for name, (module_name, owner_name) in _STAGE_TARGETS.items():
        module = importlib.import_module(module_name)
        owner = getattr(module, owner_name) if owner_name else module
        original = getattr(owner, name)
        saved.append((owner, name, original))
        setattr(owner, name, timed(name, original))
    est = make_estimator("robust")
    total = 0.0
    try:
        for scan in scans:
            t0 = clock()
            est.update(scan)  # type: ignore[arg-type]
            est.finish()
            total += clock() - t0
    finally:
        for owner, name, original in reversed(saved):
            setattr(owner, name, original)
    n = max(len(scans), 1)
    rows = [(label, 1e3 * spent[func] / n) for _file, func, label in STAGES]
    return [*rows, ("all of update() and finish()", 1e3 * total / n)]


# --- peers: other scan matchers on the same scans ------------------------------------------------

PEERS = ("small_gicp-icp", "numpy-p2l-icp")
# Both register each scan against the previous one from the previous motion, on the same valid
# points the estimator uses (in metres, laser frame), with a 0.5 m correspondence gate.
PEER_MAX_CORRESPONDENCE_M = 0.5
PEER_MAX_ITERATIONS = 20


def _peer_points(scan: Any) -> Any:
    """The scan's valid, in-range points, (n, 2)."""
    import numpy as np

    from estimator.scan import MAX_PLAUSIBLE_RANGE_M

    with np.errstate(invalid="ignore"):
        ok = (
            scan.valid
            & np.isfinite(scan.ranges_m)
            & (scan.ranges_m > 0.0)
            & (scan.ranges_m < min(scan.max_range_m, MAX_PLAUSIBLE_RANGE_M))
        )
    r, a = scan.ranges_m[ok], scan.angles_rad[ok]
    return np.column_stack((r * np.cos(a), r * np.sin(a)))


def _time_peer(
    peer: str, scans: list[object], clock: Callable[[], float]
) -> tuple[int, float, float] | str:
    """(scans, median ms, p99 ms) of `peer` registering each scan against the previous one
    (preparing both clouds included), or why it was skipped."""
    import numpy as np

    points = [_peer_points(scan) for scan in scans]
    if peer == "small_gicp-icp":
        try:
            import small_gicp
        except ImportError:
            return "small_gicp is not installed (pip install small_gicp)"

        def register(target: Any, source: Any, init: Any) -> Any:
            # Point-to-point ICP, one thread; every point kept (the voxel grid finer than
            # any beam spacing here), as the estimator keeps them.
            z_t = np.zeros((target.shape[0], 1))
            z_s = np.zeros((source.shape[0], 1))
            t4 = np.eye(4)
            t4[:2, :2], t4[:2, 3] = init[:2, :2], init[:2, 2]
            result = small_gicp.align(
                np.hstack((target, z_t)),
                np.hstack((source, z_s)),
                t4,
                registration_type="ICP",
                downsampling_resolution=0.01,
                max_correspondence_distance=PEER_MAX_CORRESPONDENCE_M,
                num_threads=1,
                max_iterations=PEER_MAX_ITERATIONS,
            )
            out = np.eye(3)
            out[:2, :2], out[:2, 2] = result.T_target_source[:2, :2], result.T_target_source[:2, 3]
            return out

    elif peer == "numpy-p2l-icp":
        register = _numpy_point_to_line_icp
    else:
        raise ValueError(peer)
    times = []
    motion = np.eye(3)
    for prev, cur in itertools.pairwise(points):
        if prev.shape[0] < 10 or cur.shape[0] < 10:
            continue
        t0 = clock()
        motion = register(prev, cur, motion)
        times.append(clock() - t0)
        if not np.all(np.isfinite(motion)):
            motion = np.eye(3)
    if not times:
        return "no pair of usable scans"
    ms = np.array(times) * 1e3
    return len(ms), float(np.median(ms)), float(np.percentile(ms, 99))


def _numpy_point_to_line_icp(target: Any, source: Any, init: Any) -> Any:
    """A textbook point-to-line ICP in numpy: the target's normals from its neighbours in beam
    order, nearest neighbours by brute force, Gauss-Newton on the point-to-line distances within
    the gate, until the step is below 1 mm and 0.1° or after 20 iterations. Returns the 3×3
    homogeneous transform source → target."""
    import numpy as np

    d = np.roll(target, -1, axis=0) - np.roll(target, 1, axis=0)
    normal = np.column_stack((-d[:, 1], d[:, 0]))
    normal /= np.maximum(np.hypot(normal[:, 0], normal[:, 1]), 1e-12)[:, None]
    x = np.array([init[0, 2], init[1, 2], math.atan2(init[1, 0], init[0, 0])])
    gate2 = PEER_MAX_CORRESPONDENCE_M**2
    for _ in range(PEER_MAX_ITERATIONS):
        c, s = math.cos(x[2]), math.sin(x[2])
        p = source @ np.array([[c, s], [-s, c]]) + x[:2]
        d2 = ((p[:, None, :] - target[None, :, :]) ** 2).sum(axis=2)
        nn = d2.argmin(axis=1)
        ok = d2[np.arange(p.shape[0]), nn] < gate2
        p, q, n = p[ok], target[nn[ok]], normal[nn[ok]]
        if p.shape[0] < 3:
            break
        r = ((p - q) * n).sum(axis=1)
        # ∂r/∂θ = n · (R' s) with R' s = (−(p − t)_y, (p − t)_x).
        rel = p - x[:2]
        jac = np.column_stack((n[:, 0], n[:, 1], n[:, 1] * rel[:, 0] - n[:, 0] * rel[:, 1]))
        h = jac.T @ jac + 1e-9 * np.eye(3)
        step = -np.linalg.solve(h, jac.T @ r)
        x = x + step
        if math.hypot(step[0], step[1]) < 1e-3 and abs(step[2]) < math.radians(0.1):
            break
    c, s = math.cos(x[2]), math.sin(x[2])
    return np.array([[c, -s, x[0]], [s, c, x[1]], [0.0, 0.0, 1.0]])
