"""`lidarloc plot scan|trajectory|map … --out F.png`: pictures of what lidarloc sees.

* `plot scan SOURCE --scan N`: scan N of a CARMEN log (or `sim:SCENARIO`, the simulator) in the
  paper's Figure 4 style: the points and the lines fitted to them, the corners, the matches
  against the keyframe and the pose change. The real estimator runs over scans 0..N.
* `plot trajectory TRAJ [--reference REF]`: a path (`t x y theta` per line: eval's `--out`, or
  a log's corrected poses) against a reference, in Figure 5's style, with the error beside it.
* `plot map DIR`: a map folder: the grid as an image, its lines, corners and keyframe path.

matplotlib is an optional extra (`pip install 'lidarloc[plot]'`); without it every plot says so
in one line and exits 78.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from daemon.cli import EX_CONFIG

if TYPE_CHECKING:
    from daemon.plots.draw import Drawn
    from estimator.scan import FloatArray

EXTRA_HINT = "lidarloc plot: matplotlib is not installed: pip install 'lidarloc[plot]'"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="what", required=True, metavar="WHAT")
    scan = sub.add_parser("scan", help="one scan: points, lines, corners, matches, pose change")
    scan.add_argument("source", help="a CARMEN log (.gz accepted) or sim:SCENARIO")
    scan.add_argument("--scan", type=int, required=True, metavar="N", help="scan number, from 0")
    scan.add_argument("--mode", choices=("robust", "paper"), default="robust")
    traj = sub.add_parser("trajectory", help="a path against a reference, with its error")
    traj.add_argument("trajectory", type=Path, help="`t x y theta` per line (eval --out)")
    traj.add_argument("--reference", type=Path, help="the reference path, same format")
    traj.add_argument("--mode", default="", help="the mode that made the path, for the title")
    mp = sub.add_parser("map", help="a map folder: grid, lines, corners, keyframes")
    mp.add_argument("map", type=Path, help="the map folder (map.yaml + map.pgm)")
    for p in (scan, traj, mp):
        p.add_argument("--out", type=Path, required=True, help="the PNG to write")
        p.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    try:
        import matplotlib  # noqa: F401 (a broken install is as missing as none)
    except ImportError:
        print(EXTRA_HINT, file=sys.stderr)
        return EX_CONFIG
    from daemon.plots.source import SourceError

    try:
        drawn = {"scan": _scan, "trajectory": _trajectory, "map": _map}[args.what](args)
    except (SourceError, ValueError) as exc:
        print(f"lidarloc plot {args.what}: {exc}", file=sys.stderr)
        return EX_CONFIG
    except OSError as exc:
        print(f"lidarloc plot {args.what}: {args.out}: {exc.strerror or exc}", file=sys.stderr)
        return 1
    counts = ", ".join(f"{k} {v}" for k, v in drawn.counts.items())
    w, h = drawn.size_px
    print(f"{drawn.path}: {w}×{h} px; {counts}")
    return 0


def _scan(args: argparse.Namespace) -> Drawn:
    from daemon.plots.draw import draw_scan
    from daemon.plots.found import Replay
    from daemon.plots.source import SourceError, iter_source, source_name
    from daemon.progress import progress

    n = args.scan
    if n < 0:
        raise ValueError("--scan must be ≥ 0")
    found = None
    skipped: list[Exception] = []
    with (
        Replay(args.mode) as replay,
        progress(n + 1, desc=f"scan {n}", unit="scan", enabled=not args.quiet) as bar,
    ):
        for k, item in enumerate(iter_source(args.source, limit=n + 1, skipped=skipped)):
            found = replay.step(item.scan, detail=k == n)
            bar.update()
    from drivers.carmen import skipped_summary

    if found is None:
        also = f" ({skipped_summary(skipped)})" if skipped else ""
        raise SourceError(f"{args.source} has fewer than {n + 1} scans{also}")
    if skipped:
        print(f"lidarloc plot: warning: {skipped_summary(skipped)}", file=sys.stderr)
    title = (
        f"{source_name(args.source)} — scan {n} (t = {found.stamp_ns * 1e-9:.3f} s), "
        f"mode {args.mode}: {len(found.segments)} lines, {len(found.corners)} corners, "
        f"{int(found.matched.sum())} matched"
    )
    return draw_scan(found, args.out, title=title)


def _trajectory(args: argparse.Namespace) -> Drawn:
    from daemon.plots.draw import draw_trajectory

    path = _read_path(args.trajectory)
    reference = _read_path(args.reference) if args.reference is not None else None
    mode = f", mode {args.mode}" if args.mode else ""
    against = f" against {args.reference.name}" if args.reference is not None else ""
    title = f"{args.trajectory.name}{mode}{against}: {len(path)} poses"
    return draw_trajectory(
        path,
        args.out,
        title=title,
        reference=reference,
        path_label=args.trajectory.name,
        reference_label=args.reference.name if args.reference is not None else "",
    )


def _map(args: argparse.Namespace) -> Drawn:
    from daemon.plots.draw import draw_map
    from daemon.plots.source import load_map_dir

    m = load_map_dir(args.map)
    rows, cols = m.grid.cells.shape
    title = (
        f"map {args.map.name}: {cols}×{rows} cells of {m.grid.resolution_m:g} m, "
        f"{len(m.lines)} lines, {len(m.corners)} corners, {len(m.keyframes)} keyframes"
    )
    return draw_map(m, args.out, title=title)


def _read_path(path: Path) -> FloatArray:
    """(n, 4) t, x, y, theta from a `t x y theta` file ('#' comments); ValueError if it is not
    one, OSError if unreadable."""
    import numpy as np

    try:
        data = np.loadtxt(path, comments="#", ndmin=2, dtype=np.float64)
    except ValueError as exc:
        raise ValueError(f"{path}: not `t x y theta` lines: {exc}") from None
    except OSError as exc:
        raise ValueError(f"{path}: {exc.strerror or exc}") from None
    if data.shape[0] < 2 or data.shape[1] < 4:
        raise ValueError(f"{path}: need at least two `t x y theta` lines, found {data.shape}")
    data = data[:, :4]
    if not np.all(np.isfinite(data)):
        raise ValueError(f"{path}: holds a non-finite number")
    return data
