"""`lidarloc eval LOG [--relations FILE] [--out FILE]`: run the estimator over a recorded log,
score it against the relations and/or write its trajectory.

Scans are processed in the file's order (the order of acquisition), without the log's wheel
odometry unless `--odometry` asks to fuse it; `--every N` keeps one scan in N (a slower scanner,
larger motion between scans). The laser-frame trajectory is scored
with the relations metric on local (|t2 − t1| ≤ 5 s) and on all relations. The log's raw wheel
odometry is scored on the same relations for comparison. Relations that do not fall on the
log's scans (another log's relations) are an error, not a row of zeros: at least
`MIN_RELATIONS_ON_LOG` of those within the part of the log read must name two of its scans.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

from daemon.cli import EX_CONFIG

# The share of the relations (within the time span of the scans read) whose two stamps must be
# scans of the log: a log's own relations all are; another log's hardly any.
MIN_RELATIONS_ON_LOG = 0.5


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", type=Path, help="CARMEN log (FLASER or ROBOTLASER1; .gz accepted)")
    parser.add_argument(
        "--relations", type=Path, help="ground-truth relations file: score the trajectory"
    )
    parser.add_argument("--mode", choices=("robust", "paper"), default="robust")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--out", type=Path, help="write the trajectory, one `t x y theta` per scan")
    parser.add_argument(
        "--sweep-s",
        type=float,
        default=0.0,
        help="duration of one sweep, to give each beam its time, centred on the stamp "
        "(negative: from the last beam to the first; 0 = instantaneous, as SICK nearly is)",
    )
    parser.add_argument(
        "--interlace",
        type=int,
        default=1,
        help="sweeps interleaved in one scan, a mirror revolution apart (SICK LMS at 0.5°: 2)",
    )
    parser.add_argument(
        "--stamp",
        choices=("first", "centre", "last"),  # drivers.carmen.STAMP_AT, without numpy here
        default="centre",
        help="where the log's stamp sits in the sweep (with --sweep-s; CARMEN SICK logs: centre)",
    )
    parser.add_argument(
        "--odometry",
        action="store_true",
        help="fuse the log's wheel odometry (default: lidar alone, constant-velocity prediction)",
    )
    parser.add_argument(
        "--every",
        type=int,
        default=1,
        metavar="N",
        help="keep one scan in N (as a scanner N times slower would deliver them)",
    )
    parser.add_argument("--max-scans", type=int, default=0, help="stop after N scans (0 = all)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar on stderr")
    parser.add_argument(
        "--mcap",
        type=Path,
        metavar="FILE",
        help="also write the run as an MCAP recording Foxglove opens (needs lidarloc[mcap])",
    )
    parser.add_argument(
        "--slam",
        action="store_true",
        help="score the map-build trajectory (loop closures, pose graph; needs lidarloc[map])",
    )
    from daemon import eval_map  # --map, --initial: localisation in a map

    eval_map.add_arguments(parser)


def run(args: argparse.Namespace) -> int:
    if getattr(args, "map", None) is not None or getattr(args, "initial", None) is not None:
        from daemon import eval_map

        return eval_map.run(args)
    import numpy as np

    from drivers.carmen import LogError, read_laser_offset, read_relations, skipped_summary
    from estimator import make_estimator

    if not math.isfinite(args.sweep_s) or args.max_scans < 0 or min(args.interlace, args.every) < 1:
        print(
            "lidarloc eval: --sweep-s must be finite, --max-scans ≥ 0, --interlace and --every ≥ 1",
            file=sys.stderr,
        )
        return 2
    if args.interlace > 1 and args.sweep_s == 0.0:
        print("lidarloc eval: --interlace needs the sweep time (--sweep-s)", file=sys.stderr)
        return 2
    if args.slam and args.mode != "robust":
        print("lidarloc eval: --slam builds on the robust tracker's keyframes", file=sys.stderr)
        return 2
    if args.relations is None and args.out is None and args.mcap is None:
        print(
            "lidarloc eval: nothing to do: give --relations FILE to score the log against its "
            "ground truth, and/or --out FILE to write its trajectory",
            file=sys.stderr,
        )
        return 2
    try:
        relations = read_relations(args.relations) if args.relations is not None else None
        read_laser_offset(args.log)  # a header that is no number: said before the run
    except (OSError, LogError) as exc:
        print(f"lidarloc eval: {exc}", file=sys.stderr)
        return 1

    estimator = make_estimator(args.mode)
    recorder = _slam_recorder(estimator) if args.slam else None
    mcap = _open_mcap(args) if args.mcap is not None else None
    if mcap is False:
        return EX_CONFIG
    try:
        run_ = _replay(args, estimator, recorder, mcap)
    except (OSError, LogError) as exc:
        print(f"lidarloc eval: {exc}", file=sys.stderr)
        return 1
    finally:
        if mcap:
            mcap.__exit__(None, None, None)
    skipped = run_.skipped
    if not run_.stamps:
        what = skipped_summary(skipped) if skipped else "no FLASER or ROBOTLASER1 line"
        print(f"lidarloc eval: {args.log}: {what}", file=sys.stderr)
        return 1
    if skipped:
        print(f"lidarloc eval: warning: {skipped_summary(skipped)}", file=sys.stderr)
    stamps, poses = run_.stamps, run_.poses

    poses_a = np.array(poses)
    slam: dict[str, Any] | None = None
    if recorder is not None:
        from daemon.map_cmd import slam_trajectory

        poses_a, slam = slam_trajectory(recorder)
        if not slam:
            return EX_CONFIG
        poses = [tuple(p) for p in poses_a.tolist()]
    if not np.all(np.isfinite(poses_a)):
        print("lidarloc eval: the estimator produced a non-finite pose", file=sys.stderr)
        return 1
    if args.out:
        with args.out.open("w") as f:
            f.write("# t x y theta  (laser frame, odom = laser at the first scan)\n")
            for t, (x, y, th) in zip(stamps, poses, strict=True):
                f.write(f"{t:.6f} {x:.6f} {y:.6f} {th:.6f}\n")
    if relations is not None:
        mismatch = _relations_off_the_log(np.array(run_.log_stamps), relations)
        if mismatch:
            print(f"lidarloc eval: {args.relations}: {mismatch}", file=sys.stderr)
            return 1
    result = _score(args, run_, poses_a, relations)
    if skipped:
        result["skipped"] = {"lines": len(skipped), "first": str(skipped[0])}
    if slam:
        result["slam"] = slam
    if args.out:
        result["out"] = str(args.out)
    if mcap:
        result["mcap"] = {"file": str(args.mcap), "messages": mcap.counts}
    if args.json:
        print(json.dumps(result))
    else:
        print(_table(result))
    return 0


def _times(ms: Any) -> dict[str, float]:
    """Median, p99 and mean of per-scan times (ms)."""
    import numpy as np

    return {
        "median": round(float(np.median(ms)), 4),
        "p99": round(float(np.percentile(ms, 99)), 4),
        "mean": round(float(np.mean(ms)), 4),
    }


def _score(args: argparse.Namespace, run_: _Replayed, poses: Any, relations: Any) -> dict[str, Any]:
    """The figures of a replay (`eval --json`'s object): time per scan, counts, and with
    `relations` the relations metric of `poses` and of the log's own wheel odometry."""
    import numpy as np

    from estimator.metrics import RelationScore, score

    stamps_a = np.array(run_.stamps)
    times_ms = np.array(run_.times_s) * 1e3
    cpu_ms = np.array(run_.cpu_s) * 1e3

    def block(s: RelationScore) -> dict[str, Any]:
        return {
            "n": s.n,
            "trans_m": _stat(s.trans_m),
            "rot_deg": _stat(s.rot_deg),
            "trans_sq_m2": _stat(s.trans_sq_m2),
            "rot_sq_deg2": _stat(s.rot_sq_deg2),
        }

    result = {
        "log": str(args.log),
        "mode": args.mode,
        "odometry_fused": args.odometry,
        "sweep_s": args.sweep_s,
        "interlace": args.interlace,
        "stamp": args.stamp,
        "every": args.every,
        "scans": len(run_.stamps),
        "updated": run_.updated,
        "fused": run_.fused,
        "lidar_rejected": run_.rejected,
        "time_ms": _times(times_ms),
        "cpu_ms": _times(cpu_ms),
    }
    if relations is not None:
        local, every, missing = score(stamps_a, poses, relations)
        odo_local, odo_all, _ = score(stamps_a, np.array(run_.odom_laser), relations)
        result |= {
            "local": block(local),
            "all": block(every),
            "missing_relations": missing,
            "odometry": {"local": block(odo_local), "all": block(odo_all)},
        }
    return result


@dataclasses.dataclass
class _Replayed:
    """What a replay of a log gave, scan by scan (the kept scans: `--every`)."""

    stamps: list[float] = dataclasses.field(default_factory=list)
    log_stamps: list[float] = dataclasses.field(default_factory=list)  # every scan read
    skipped: list[Any] = dataclasses.field(default_factory=list)  # lines that could not be read
    poses: list[tuple[float, float, float]] = dataclasses.field(default_factory=list)
    odom_laser: list[tuple[float, float, float]] = dataclasses.field(default_factory=list)
    times_s: list[float] = dataclasses.field(default_factory=list)
    cpu_s: list[float] = dataclasses.field(default_factory=list)  # the same, thread CPU time
    updated: int = 0
    fused: int = 0
    rejected: int = 0


def _replay(args: argparse.Namespace, estimator: Any, recorder: Any, mcap: Any) -> _Replayed:
    """Run the log's scans through `estimator` (with its odometry if `--odometry`), feeding the
    SLAM `recorder` and the `mcap` recording when given; malformed lines are skipped (and
    listed in `skipped`); raises what reading the log raises."""
    from daemon.progress import log_scan_count, progress
    from daemon.replay import LogReplay

    out = _Replayed()
    bar = progress(
        lambda: log_scan_count(args.log, limit=args.max_scans * args.every) // args.every,
        desc=args.log.name,
        unit="scan",
        enabled=not (args.quiet or args.json),
    )
    log = LogReplay.from_args(args)
    out.log_stamps, out.skipped = log.log_stamps, log.skipped
    try:
        for item in log:
            # Estimator's own time per scan, all of it (update and the work it leaves for
            # later), not the log parsing.
            # (By the thread's CPU time too: on a shared machine the wall clock's tail is
            # other processes' time slices.)
            t0, c0 = time.perf_counter(), time.thread_time()
            estimate = estimator.update(item.scan, item.track)
            estimator.finish()
            out.times_s.append(time.perf_counter() - t0)
            out.cpu_s.append(time.thread_time() - c0)
            if recorder is not None:
                recorder.observe(estimate)
            out.updated += estimate.updated
            out.fused += estimate.odometry_fused
            out.rejected += estimate.lidar_rejected
            p, o = estimate.pose, item.odom_laser
            out.stamps.append(item.log_stamp_s)
            out.poses.append((p.x_m, p.y_m, p.theta_rad))
            out.odom_laser.append((o.x_m, o.y_m, o.theta_rad))
            bar.update()
            if mcap:
                mcap.add(item.scan, estimate, item.mount)
            if args.max_scans and len(out.stamps) >= args.max_scans:
                break
    finally:
        bar.close()
    return out


def _open_mcap(args: argparse.Namespace) -> Any:
    """The `--mcap` recording, open (daemon.mcap_out.LogRecording), or False when it cannot be
    (the reason printed: the extra missing, the file not writable)."""
    from daemon.mcap_out import LogRecording
    from daemon.plots.source import SourceError, load_map_dir

    name = args.log.name.removesuffix(".gz").removesuffix(".clf").removesuffix(".log")
    try:
        # With `--map DIR` (localisation in a map), the map goes in as a grid too.
        map_dir = getattr(args, "map", None)
        map_ = load_map_dir(Path(map_dir)) if map_dir else None
        return LogRecording(args.mcap, robot=name or "log", mode=args.mode, map_=map_).__enter__()
    except ImportError:
        print(
            "lidarloc eval: --mcap needs foxglove-sdk: pip install 'lidarloc[mcap]'",
            file=sys.stderr,
        )
        return False
    except (OSError, SourceError) as exc:
        print(f"lidarloc eval: {exc}", file=sys.stderr)
        return False


def _slam_recorder(estimator: Any) -> Any:
    """The map builder's recorder of the tracker's keyframes (`--slam`)."""
    from estimator.mapping.builder import Recorder

    return Recorder(estimator)


def _relations_off_the_log(log_stamps_s: Any, relations: Any) -> str:
    """Why the relations are not this log's, or "" if they are.

    Only relations within the time span of the scans read count (`--max-scans` reads a part);
    of those, at least MIN_RELATIONS_ON_LOG must have both stamps on scans of the log.
    """
    from estimator.metrics import lookup_indices

    first_s, last_s = float(log_stamps_s.min()), float(log_stamps_s.max())
    t1, t2 = relations[:, 0], relations[:, 1]
    inside = (t1 >= first_s) & (t1 <= last_s) & (t2 >= first_s) & (t2 <= last_s)
    n_inside = int(inside.sum())
    if n_inside == 0:
        return (
            f"none of its {len(relations)} relations falls within the log's scans "
            f"({first_s:.3f}–{last_s:.3f} s): are they this log's relations?"
        )
    on = (lookup_indices(log_stamps_s, t1[inside]) >= 0) & (
        lookup_indices(log_stamps_s, t2[inside]) >= 0
    )
    n_on = int(on.sum())
    if n_on < MIN_RELATIONS_ON_LOG * n_inside:
        return (
            f"only {n_on} of its {n_inside} relations within the log's time span name two of "
            f"its scans (at least {MIN_RELATIONS_ON_LOG:.0%} should): are they this log's "
            "relations?"
        )
    return ""


def _stat(s: Any) -> dict[str, float]:
    return {"mean": round(s.mean, 6), "std": round(s.std, 6), "max": round(s.max, 6)}


def _table(r: dict[str, Any]) -> str:
    timing = f"  sweep {r['sweep_s']} s" if r["sweep_s"] else ""
    timing += f" ×{r['interlace']} interlaced" if r["interlace"] > 1 else ""
    timing += f"  every {r['every']}th scan" if r["every"] > 1 else ""
    lines = [
        f"{r['log']}  mode={r['mode']}{'  odometry fused' if r['odometry_fused'] else ''}"
        f"{timing}  scans={r['scans']} (updated {r['updated']}, fused {r['fused']}, "
        f"lidar rejected {r['lidar_rejected']})",
        f"estimator time per scan: median {r['time_ms']['median']:.3f} ms, "
        f"p99 {r['time_ms']['p99']:.3f} ms (CPU time: median {r['cpu_ms']['median']:.3f} ms, "
        f"p99 {r['cpu_ms']['p99']:.3f} ms)",
        f"{'relations':<22}{'n':>6}  {'trans (m) mean ± std':>22}  {'rot (deg) mean ± std':>22}",
    ]
    if "local" not in r:
        lines.pop()  # no relations: no score table
        if "out" in r:
            lines.append(f"trajectory written to {r['out']}")
        if "mcap" in r:
            lines.append(f"recording written to {r['mcap']['file']}")
        return "\n".join(lines)
    rows = [
        ("local ≤ 5 s", r["local"]),
        ("all", r["all"]),
        ("odometry, local", r["odometry"]["local"]),
        ("odometry, all", r["odometry"]["all"]),
    ]
    for name, b in rows:
        t, q = b["trans_m"], b["rot_deg"]
        lines.append(
            f"{name:<22}{b['n']:>6}  {t['mean']:>10.4f} ± {t['std']:<9.4f}  "
            f"{q['mean']:>10.3f} ± {q['std']:<9.3f}"
        )
    if r["missing_relations"]:
        lines.append(f"({r['missing_relations']} relations outside the scans processed)")
    if "slam" in r:
        s = r["slam"]
        lines.append(
            f"slam: the optimised trajectory above: {s['keyframes']} keyframes, "
            f"{s['closures_kept']} closures kept, {s['closures_rejected']} rejected, "
            f"{s['seconds']} s"
        )
    return "\n".join(lines)
