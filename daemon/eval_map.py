"""`lidarloc eval LOG --map DIR [--initial x,y,theta] [--relations R] [--out F] [--json]`:
localise a recorded log in an existing map and score it.

The log runs through the estimator (the odometry, with the log's wheels under `--odometry`)
and every scan through the `Localiser` in the map: with `--initial` as a first pose (a hint,
checked against the scans like any `set_pose`), else by global localisation. The map-frame
trajectory is scored with the relations metric as `eval` scores the odometry (a relation is
relative, so the map frame does not matter; a relocalisation's jump does, as it should), and
the run reports how much of it was localized, when the first lock came and the cost per scan
of the localiser against the odometry's.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

from daemon.cli import EX_CONFIG


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """`--map` and `--initial` (the rest are `eval`'s own)."""
    parser.add_argument(
        "--map",
        type=Path,
        help="localise in this map (a folder or its map.yaml; any ROS map_server map)",
    )
    parser.add_argument(
        "--initial",
        metavar="X,Y,THETA",
        help="with --map: the first pose of the laser in the map (m, m, rad), checked, not "
        "believed; without it, global localisation",
    )


def parse_initial(text: str) -> tuple[float, float, float]:
    """`x,y,theta` as three finite floats.

    Raises:
        ValueError: anything else.
    """
    parts = text.split(",")
    if len(parts) != 3:
        raise ValueError(f"--initial {text!r}: expected x,y,theta")
    values = tuple(float(p) for p in parts)
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"--initial {text!r}: not finite")
    return values[0], values[1], values[2]


def run(args: argparse.Namespace) -> int:
    """`eval --map`: see the module doc."""
    import numpy as np

    from daemon.replay import LogReplay
    from drivers.carmen import LogError, read_laser_offset, read_relations
    from estimator.mapping.localiser import LOCALIZED, STATES, Localiser, MapReference
    from estimator.metrics import RelationScore, score
    from estimator.robust import RobustEstimator
    from estimator.types import Pose2

    name = "lidarloc eval"
    if args.map is None:
        print(f"{name}: --initial needs --map (a pose in which map?)", file=sys.stderr)
        return 2
    if args.mode != "robust":
        print(f"{name}: --map localises with the robust estimator only", file=sys.stderr)
        return 2
    if not math.isfinite(args.sweep_s) or args.max_scans < 0 or min(args.interlace, args.every) < 1:
        print(
            f"{name}: --sweep-s must be finite, --max-scans ≥ 0, --interlace and --every ≥ 1",
            file=sys.stderr,
        )
        return 2
    if args.relations is None and args.out is None:
        print(
            f"{name}: nothing to do: give --relations FILE to score the localisation, and/or "
            "--out FILE to write its map-frame trajectory",
            file=sys.stderr,
        )
        return 2
    initial: Pose2 | None = None
    if args.initial is not None:
        try:
            initial = Pose2(*parse_initial(args.initial))
        except ValueError as exc:
            print(f"{name}: {exc}", file=sys.stderr)
            return 2
    try:
        from maps import MapError, load_map
    except ImportError as exc:  # the maps package is part of lidarloc; a broken install
        print(f"{name}: cannot load maps: {exc}", file=sys.stderr)
        return EX_CONFIG
    try:
        the_map = load_map(args.map)
    except MapError as exc:
        print(f"{name}: {exc}", file=sys.stderr)
        return EX_CONFIG
    except OSError as exc:
        print(f"{name}: {args.map}: {exc.strerror or exc}", file=sys.stderr)
        return EX_CONFIG
    if not (the_map.grid.cells == 100).any() and not the_map.has_vectors:
        print(
            f"{name}: {args.map}: the map has no occupied cell to localise against", file=sys.stderr
        )
        return EX_CONFIG
    try:
        relations = read_relations(args.relations) if args.relations is not None else None
        read_laser_offset(args.log)  # a header that is no number: said before the run
    except (OSError, LogError) as exc:
        print(f"{name}: {exc}", file=sys.stderr)
        return 1

    reference = MapReference(the_map)
    estimator = RobustEstimator()
    localiser = Localiser(reference, initial=initial)
    stamps: list[float] = []
    poses: list[tuple[float, float, float]] = []
    states: list[str] = []
    odo_s: list[float] = []
    loc_s: list[float] = []
    hints: list[str] = []
    log = LogReplay.from_args(args)
    try:
        for item in log:
            scan = item.scan
            t0 = time.perf_counter()
            estimate = estimator.update(scan, item.track)
            estimator.finish()
            t1 = time.perf_counter()
            out = localiser.update(scan, estimate)
            t2 = time.perf_counter()
            odo_s.append(t1 - t0)
            loc_s.append(t2 - t1)
            stamps.append(item.log_stamp_s)
            poses.append((out.pose.x_m, out.pose.y_m, out.pose.theta_rad))
            states.append(out.state)
            if out.hint:
                hints.append(out.hint)
            if args.max_scans and len(stamps) >= args.max_scans:
                break
    except (OSError, LogError) as exc:
        print(f"{name}: {exc}", file=sys.stderr)
        return 1
    if not stamps:
        what = log.warning() or "no FLASER or ROBOTLASER1 line"
        print(f"{name}: {args.log}: {what}", file=sys.stderr)
        return 1
    if log.skipped:
        print(f"{name}: warning: {log.warning()}", file=sys.stderr)
    stamps_a, poses_a = np.array(stamps), np.array(poses)
    if not np.all(np.isfinite(poses_a)):
        print(f"{name}: the localiser produced a non-finite pose", file=sys.stderr)
        return 1
    if args.out:
        with args.out.open("w") as f:
            f.write("# t x y theta  (laser frame in the map)\n")
            for t, (x, y, th) in zip(stamps, poses, strict=True):
                f.write(f"{t:.6f} {x:.6f} {y:.6f} {th:.6f}\n")
    localized = np.array([s == LOCALIZED for s in states])
    first = int(np.argmax(localized)) if localized.any() else None
    odo_ms, loc_ms = np.array(odo_s) * 1e3, np.array(loc_s) * 1e3

    def block(s: RelationScore) -> dict[str, Any]:
        return {
            "n": s.n,
            "trans_m": {"mean": round(s.trans_m.mean, 6), "std": round(s.trans_m.std, 6)},
            "rot_deg": {"mean": round(s.rot_deg.mean, 6), "std": round(s.rot_deg.std, 6)},
        }

    result: dict[str, Any] = {
        "log": str(args.log),
        "map": str(args.map),
        "mode": "robust",
        "odometry_fused": args.odometry,
        "initial": list(parse_initial(args.initial)) if args.initial else None,
        "scans": len(stamps),
        "localized_share": round(float(localized.mean()), 4),
        "states": {s: states.count(s) for s in STATES},
        "first_localized_s": None if first is None else round(stamps[first] - stamps[0], 3),
        "hint": hints[0] if hints else None,
        "map_build_s": round(reference.build_s, 3),
        "time_ms": {
            "median": round(float(np.median(loc_ms)), 4),
            "p99": round(float(np.percentile(loc_ms, 99)), 4),
            "mean": round(float(np.mean(loc_ms)), 4),
            "odometry_mean": round(float(np.mean(odo_ms)), 4),
        },
    }
    if relations is not None:
        local, every, missing = score(stamps_a, poses_a, relations)
        result |= {"local": block(local), "all": block(every), "missing_relations": missing}
        if localized.any():
            # Only the relations between two localized scans: the lock's own accuracy, apart
            # from the unconfirmed poses while relocalizing.
            _, confirmed, _ = score(stamps_a[localized], poses_a[localized], relations)
            result["all_localized"] = block(confirmed)
    if args.out:
        result["out"] = str(args.out)
    print(json.dumps(result) if args.json else _table(result))
    return 0


def _table(r: dict[str, Any]) -> str:
    lines = [
        f"{r['log']} in {r['map']}  scans={r['scans']}  localized {r['localized_share']:.1%}"
        f"  first lock after {r['first_localized_s']} s"
        + (f"  (initial pose {r['hint'] or 'undecided'})" if r["initial"] else ""),
        f"localiser time per scan: median {r['time_ms']['median']:.3f} ms, p99 "
        f"{r['time_ms']['p99']:.3f} ms (odometry {r['time_ms']['odometry_mean']:.3f} ms)",
    ]
    for key, label in (("local", "local ≤ 5 s"), ("all", "all"), ("all_localized", "localized")):
        if key in r:
            t, q = r[key]["trans_m"], r[key]["rot_deg"]
            lines.append(
                f"{label:<14}{r[key]['n']:>6}  {t['mean']:>10.4f} ± {t['std']:<8.4f} m  "
                f"{q['mean']:>8.3f} ± {q['std']:<7.3f}°"
            )
    if "out" in r:
        lines.append(f"trajectory written to {r['out']}")
    return "\n".join(lines)
