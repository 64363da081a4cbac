"""`lidarloc bench estimator`: the estimator's own time per scan, median and p99, both modes.

Runs the 180-beam Intel and 360-beam Freiburg 079 logs (first scans of each; skipped with a
note when the shared data is absent) and a simulated 1081-beam 270° Hokuyo drive through the
default warehouse. Times the estimator's calls alone (`update()` and `finish()`), as
`lidarloc eval` does, on one core.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Iterable
from pathlib import Path

LOGS = (("intel", "intel/intel.clf.gz", "180 beams"), ("fr079", "fr079/fr079.clf.gz", "360 beams"))


class DataError(Exception):
    """The data folder the operator named has no CARMEN logs."""


def _data_dir(given: str | None) -> Path | None:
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


def _time(mode: str, scans: Iterable[object]) -> tuple[int, float, float]:
    import numpy as np

    from estimator import make_estimator

    est = make_estimator(mode)  # type: ignore[arg-type]
    times = []
    for scan in scans:
        # All of the estimator's work per scan: the update and what it leaves for later.
        t0 = time.perf_counter()
        est.update(scan)  # type: ignore[arg-type]
        est.finish()
        times.append(time.perf_counter() - t0)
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
        help="also print where the robust mode's time goes (under cProfile: shares, not times)",
    )
    args = parser.parse_args(argv)

    from drivers.carmen import iter_log

    modes = [m for m in args.modes.split(",") if m]
    try:
        carmen = _data_dir(args.data)
    except DataError as exc:
        print(f"lidarloc bench estimator: {exc}", file=sys.stderr)
        return 2
    print(f"{'input':34s} {'mode':7s} {'scans':>6s} {'median ms':>10s} {'p99 ms':>8s}")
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
    for label, scans in inputs:
        for mode in modes:
            n, median, p99 = _time(mode, scans)
            print(f"{label:34s} {mode:7s} {n:6d} {median:10.3f} {p99:8.3f}")
            sys.stdout.flush()
    if args.stages:
        for label, scans in inputs:
            print(f"\n{label}, robust mode, share of the estimator's time per stage:")
            for stage, share in _stage_shares(scans):
                print(f"  {stage:58s} {100.0 * share:5.1f} %")
    return 0


# The robust pipeline's steps, by the function that runs each (see estimator/robust.py).
STAGES = (
    ("estimator/robust.py", "_points", "valid points"),
    ("estimator/features.py", "extract", "line and corner extraction (per scan)"),
    ("estimator/segments.py", "split", "  of which split-and-merge"),
    ("estimator/features.py", "refit", "refit of a keyframe deskewed again"),
    ("estimator/robust.py", "_match_corners", "corner matching and RANSAC"),
    ("estimator/robust.py", "_starts", "starts: rotation vote, corner fit"),
    ("estimator/robust.py", "_register", "point-to-line registration"),
    ("estimator/line_index.py", "lookup", "  of which the projective lookup"),
    ("estimator/features.py", "index", "keyframe index build"),
    ("estimator/covariance.py", "covariance_from_information", "covariance"),
    ("estimator/robust.py", "_accept", "the estimate's message"),
)
# A scan's whole cost: its update and the work it leaves for later (a keyframe's index).
TOTAL = (("estimator/robust.py", "update"), ("estimator/robust.py", "finish"))


def _stage_shares(scans: list[object]) -> list[tuple[str, float]]:
    """Cumulative time of each stage's function over `update()` and `finish()`, under cProfile."""
    import cProfile
    import pstats

    from estimator import make_estimator

    est = make_estimator("robust")
    profile = cProfile.Profile()
    profile.enable()
    for scan in scans:
        est.update(scan)  # type: ignore[arg-type]
        est.finish()
    profile.disable()
    cumulative: dict[tuple[str, str], float] = {}
    # pstats keeps (file, line, function) -> (calls, primitive calls, own, cumulative, callers).
    table = pstats.Stats(profile).stats  # type: ignore[attr-defined]
    for (file, _line, function), (_cc, _nc, _tt, ct, _callers) in table.items():
        for suffix, name in (*((suffix, name) for suffix, name, _ in STAGES), *TOTAL):
            if function == name and file.endswith(suffix):
                cumulative[(suffix, name)] = cumulative.get((suffix, name), 0.0) + ct
    total = sum(cumulative.get(key, 0.0) for key in TOTAL) or 1.0
    return [(label, cumulative.get((f, n), 0.0) / total) for f, n, label in STAGES]
