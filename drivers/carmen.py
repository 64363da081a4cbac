"""CARMEN log reader: `FLASER` and `ROBOTLASER1` lines → `Scan`s, and relation files.

The benchmark logs (Intel, ACES, Freiburg 079, ...) are read in *file order*: that is the order
of acquisition, while the timestamps of some logs step backwards (Intel: 631 times).
"""

from __future__ import annotations

import gzip
import math
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Literal

import numpy as np

from estimator.scan import FloatArray, Scan
from estimator.types import Pose2

# Where a log line's stamp sits in its sweep.
StampAt = Literal["first", "centre", "last"]
STAMP_AT: tuple[StampAt, ...] = ("first", "centre", "last")

# SICK scanners report "no echo" as 81.83/81.91 m and ACES clips at 50 m: FLASER carries no
# max-range field, so readings at or beyond this are no-returns (evaluation notes §2).
FLASER_NO_RETURN_M = 49.9

# "...laser offset in base frame x=0.040 y=0.000 th=0.0000" in the rebuilt logs' header.
_OFFSET_RE = re.compile(r"laser offset in base frame x=(\S+) y=(\S+) th=(\S+)")
# CARMEN's parameters for the same: forward, left (m) and yaw (rad) of the laser on the robot.
_OFFSET_PARAMS = (
    "robot_frontlaser_offset",
    "robot_frontlaser_side_offset",
    "robot_frontlaser_angular_offset",
)


class LogError(ValueError):
    """A log or relations file that cannot be read."""


class LogCut(LogError):
    """A compressed log that ends mid-stream: what came before it was read."""


@dataclass(frozen=True, slots=True, eq=False)
class LogScan:
    """One laser reading of a log.

    Attributes:
        stamp_s: the ipc timestamp (seconds; the clock of the relations files).
        scan: the scan in the laser frame.
        odom_robot: the robot's wheel-odometry pose from the line (the estimator does not use it).
        laser_offset: the laser's pose on the robot, when the line says (ROBOTLASER1).
    """

    stamp_s: float
    scan: Scan
    odom_robot: Pose2
    laser_offset: Pose2 | None = None


def flaser_angles_rad(n_beams: int) -> FloatArray:
    """Beam angles of an n-beam FLASER line, as CARMEN guesses them.

    The first beam is at −90° (rightmost), angles increase counter-clockwise; 180/181 beams are 1°
    apart, 360/361 beams 0.5°, 720/721 beams 0.25°; any other count spans 180°.
    """
    steps_deg = {180: 1.0, 181: 1.0, 360: 0.5, 361: 0.5, 720: 0.25, 721: 0.25}
    if n_beams in steps_deg:
        step_rad = math.radians(steps_deg[n_beams])
    else:
        step_rad = math.pi / max(n_beams - 1, 1)
    return -math.pi / 2 + step_rad * np.arange(n_beams, dtype=np.float64)


def _open_text(path: Path) -> IO[str]:
    if path.suffix == ".gz":
        return gzip.open(path, "rt", encoding="ascii", errors="replace")
    return path.open("rt", encoding="ascii", errors="replace")


def read_laser_offset(path: str | Path) -> Pose2 | None:
    """The front laser's offset on the robot as the log states it before its first scan, if it
    does: CARMEN's `PARAM robot_frontlaser_offset` (and `_side_offset`, `_angular_offset`) lines,
    or the header comment of the rebuilt benchmark logs."""
    param: dict[str, float] = {}
    with _open_text(Path(path)) as f:
        for line in f:
            if line.startswith(("FLASER ", "ROBOTLASER1 ")):
                break
            match = _OFFSET_RE.search(line) if line.startswith("#") else None
            if match:
                try:
                    return _pose(list(match.groups()))
                except ValueError as exc:
                    raise LogError(f"{path}: bad laser offset in the header: {exc}") from None
            fields = line.split()
            if len(fields) >= 3 and fields[0] == "PARAM" and fields[1] in _OFFSET_PARAMS:
                try:
                    param[fields[1]] = _finite(fields[2], fields[1])
                except ValueError:
                    raise LogError(f"{path}: bad {fields[1]}: {fields[2]!r}") from None
    if not param:
        return None
    x, y, th = (param.get(name, 0.0) for name in _OFFSET_PARAMS)
    return Pose2(x, y, th)


def iter_log(
    path: str | Path,
    *,
    sweep_s: float = 0.0,
    interlace: int = 1,
    stamp: StampAt = "centre",
    skipped: list[LogError] | None = None,
) -> Iterator[LogScan]:
    """Yield the log's laser readings in file order.

    Args:
        path: a `.clf`/`.log` file, or the same gzip-compressed.
        sweep_s: the duration of one sweep across the field of view; each beam then gets its
            time (see `beam_offsets_s`). Negative: the sweep runs from the last beam to the
            first. 0: no beam times (CARMEN has none, and SICK scanners nearly are instant).
        interlace: the number of sweeps a scan interleaves (a SICK LMS 2xx at 0.5°: 2).
        stamp: where the line's stamp sits in the sweep: at the first beam, the centre (what
            CARMEN's SICK logs match best) or the last beam.
        skipped: when given, a malformed line is appended here and skipped instead of raised,
            and a compressed log that ends mid-stream (a logger killed, a download cut short)
            ends the iteration with one more entry: a long real log is not lost to one bad line.
            The caller says so (see `skipped_summary`).

    Raises:
        LogError: a malformed FLASER or ROBOTLASER1 line (with its line number), without
            `skipped`.
        EOFError: a compressed log that ends mid-stream, without `skipped`.
    """
    path = Path(path)
    lineno = 0
    with _open_text(path) as f:
        try:
            for lineno, line in enumerate(f, 1):
                if line.startswith("FLASER "):
                    parse = _parse_flaser
                elif line.startswith("ROBOTLASER1 "):
                    parse = _parse_robotlaser1
                else:
                    continue
                try:
                    item = parse(line.split(), sweep_s, interlace, stamp)
                except (ValueError, IndexError) as exc:
                    error = LogError(f"{path}:{lineno}: bad {line.split()[0]} line: {exc}")
                    if skipped is None:
                        raise error from None
                    skipped.append(error)
                    continue
                yield item
        except EOFError as exc:
            if skipped is None:
                raise
            skipped.append(LogCut(f"{path}: ends mid-stream after line {lineno} ({exc})"))


def skipped_summary(skipped: Sequence[Exception]) -> str:
    """One line on what `iter_log` skipped: how many lines, the first (its file and line), and
    where a cut log ended."""
    bad = [e for e in skipped if not isinstance(e, LogCut)]
    parts = [f"{len(bad)} malformed line{'s' * (len(bad) != 1)} skipped"] if bad else []
    parts += [str(e) for e in skipped if isinstance(e, LogCut)]
    return "; ".join(parts) + (f" (first: {bad[0]})" if bad else "")


def beam_offsets_s(
    angles_rad: FloatArray, sweep_s: float, interlace: int = 1, stamp: StampAt = "centre"
) -> FloatArray | None:
    """Each beam's time relative to the scan's stamp, for a scanner with a spinning mirror.

    The mirror passes beam i of n at the fraction i/n of a sweep of `sweep_s`. A scan that
    interleaves K sweeps (a SICK LMS 2xx at 0.5° or 0.25°: 2 or 4, each shifted by one beam)
    takes beam i in sweep i mod K, one mirror revolution (`sweep_s` · 2π / field of view)
    after the previous sweep. CARMEN stamps do not say which beam they belong to: by default
    the times are centred on the stamp, the scan's middle, which is also when the raw scan is
    taken to be by anyone matching it undeskewed (the logs' reference poses); `stamp` puts it
    at the first or the last beam instead.

    Returns:
        (n,) offsets in seconds, or None when `sweep_s` is 0.

    Raises:
        ValueError: interlaced beams that all point one way (no field of view to sweep).
    """
    n = angles_rad.shape[0]
    if sweep_s == 0.0 or n == 0:
        return None
    i = np.arange(n)
    offsets = sweep_s * i / n
    if interlace > 1 and n > 1:
        fov_rad = abs(float(angles_rad[-1] - angles_rad[0])) * n / (n - 1)
        if not fov_rad > 0.0:
            raise ValueError("interlaced beams need a field of view: all beams at one angle")
        revolution_s = abs(sweep_s) * math.tau / fov_rad
        offsets += (i % interlace) * revolution_s
    at = {"first": offsets.min(), "centre": offsets.mean(), "last": offsets.max()}[stamp]
    return np.asarray(offsets - at)


def _parse_flaser(fields: list[str], sweep_s: float, interlace: int, stamp: StampAt) -> LogScan:
    # FLASER n r_1 … r_n x y theta odom_x odom_y odom_theta ipc_ts host logger_ts
    n = int(fields[1])
    ranges = np.array(fields[2 : 2 + n], dtype=np.float64)
    if ranges.shape[0] != n:
        raise ValueError(f"{n} readings announced, {ranges.shape[0]} present")
    rest = fields[2 + n :]
    # CARMEN writes the laser's pose, then the robot's; where the two are the same (the
    # classic logs: raw odometry twice) the line says nothing of the laser's offset.
    laser = _pose(rest[0:3])
    odom = _pose(rest[3:6])
    stamp_s = _finite(rest[6], "stamp")
    angles_rad = flaser_angles_rad(n)
    scan = Scan.from_ranges(
        round(stamp_s * 1e9),
        angles_rad,
        ranges,
        max_range_m=FLASER_NO_RETURN_M,
        time_offsets_s=beam_offsets_s(angles_rad, sweep_s, interlace, stamp),
    )
    return LogScan(stamp_s, scan, odom, None if laser == odom else odom.between(laser))


def _parse_robotlaser1(
    fields: list[str], sweep_s: float, interlace: int, stamp: StampAt
) -> LogScan:
    # ROBOTLASER1 type start_angle fov res max_range accuracy remission_mode n r… n_rem rem…
    #   laser_x laser_y laser_theta robot_x robot_y robot_theta tv rv fsd ssd turn_axis ipc host ts
    start_rad, res_rad = _finite(fields[2], "start angle"), _finite(fields[4], "resolution")
    max_range_m = _finite(fields[5], "maximum range")
    n = int(fields[8])
    ranges = np.array(fields[9 : 9 + n], dtype=np.float64)
    n_rem = int(fields[9 + n])
    rest = fields[10 + n + n_rem :]
    laser = _pose(rest[0:3])
    robot = _pose(rest[3:6])
    stamp_s = _finite(rest[11], "stamp")
    angles_rad = start_rad + res_rad * np.arange(n, dtype=np.float64)
    scan = Scan.from_ranges(
        round(stamp_s * 1e9),
        angles_rad,
        ranges,
        max_range_m=max_range_m if max_range_m > 0 else FLASER_NO_RETURN_M,
        time_offsets_s=beam_offsets_s(angles_rad, sweep_s, interlace, stamp),
    )
    return LogScan(stamp_s, scan, robot, laser_offset=robot.between(laser))


def _finite(field: str, what: str) -> float:
    # float() takes "nan" and "inf": a pose or stamp made of them would poison the run
    value = float(field)
    if not math.isfinite(value):
        raise ValueError(f"non-finite {what} {field!r}")
    return value


def _pose(fields: list[str]) -> Pose2:
    if len(fields) < 3:
        raise ValueError("the line ends before its poses")
    return Pose2(*(_finite(v, "pose") for v in fields[:3]))


def read_relations(path: str | Path) -> FloatArray:
    """A relations file as an (m, 5) array of (t1, t2, x, y, yaw): pose at t2 in the frame at t1.

    Lines are `t1 t2 x y z roll pitch yaw`; `#` lines are skipped. t2 < t1 occurs (Intel).
    """
    rows: list[tuple[float, float, float, float, float]] = []
    with _open_text(Path(path)) as f:
        for lineno, line in enumerate(f, 1):
            fields = line.split()
            if not fields or fields[0].startswith("#"):
                continue
            if len(fields) < 8:
                raise LogError(f"{path}:{lineno}: a relation has 8 fields, found {len(fields)}")
            try:
                t1, t2, x, y, _z, _roll, _pitch, yaw = (
                    _finite(v, "relation field") for v in fields[:8]
                )
            except ValueError as exc:
                raise LogError(f"{path}:{lineno}: {exc}") from None
            rows.append((t1, t2, x, y, yaw))
    if not rows:
        raise LogError(f"{path}: no relations")
    return np.array(rows, dtype=np.float64)
