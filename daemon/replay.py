"""A CARMEN log replayed as the estimator sees it: one place for `eval`, `eval --map` and
`map build`.

Scans come in file order, the order of acquisition. With `odometry`, each line's wheel pose goes
into an `OdometryTrack` at the laser's mount, and the scan and its odometry share a clock that
only moves on: a line's odometry is the base's pose at the line's scan whatever its stamp says,
and some logs' stamps step back or bunch 1 ms apart (Intel). Malformed lines, and a compressed
log cut short, are skipped and collected in `skipped` (a 45-minute log is not lost to one bad
line); the commands say so in one line.
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from drivers.carmen import LogError, StampAt, iter_log, read_laser_offset, skipped_summary
from estimator.odometry import OdometryTrack
from estimator.scan import Scan
from estimator.types import Pose2


@dataclass(frozen=True, slots=True, eq=False)
class ReplayedScan:
    """One kept scan of the log.

    Attributes:
        log_stamp_s: the line's own stamp (the relations files' clock).
        scan: the scan, laser frame; with odometry, stamped on the replay's moving-on clock.
        mount: the laser's pose on the robot (the line's, else the log header's, else none).
        odom_laser: the laser's pose by the log's wheel odometry.
        track: the wheel odometry up to this scan, when fused.
    """

    log_stamp_s: float
    scan: Scan
    mount: Pose2
    odom_laser: Pose2
    track: OdometryTrack | None


class LogReplay:
    """Iterate a log's scans (one in `every`); `log_stamps` holds every line's stamp read,
    kept or not, and `skipped` what could not be read (not `tolerant`: raised instead).

    Raises (while iterating): OSError for an unreadable file, LogError for a header whose laser
    offset is no number (the mount is not guessed); not `tolerant`, LogError for a malformed
    line and EOFError for a compressed log cut short.
    """

    def __init__(
        self,
        path: Path,
        *,
        sweep_s: float = 0.0,
        interlace: int = 1,
        stamp: StampAt = "centre",
        odometry: bool = False,
        every: int = 1,
        tolerant: bool = True,
    ) -> None:
        self.path = path
        self.sweep_s = sweep_s
        self.interlace = interlace
        self.stamp = stamp
        self.odometry = odometry
        self.every = every
        self.tolerant = tolerant
        self.log_stamps: list[float] = []
        self.skipped: list[LogError] = []

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> LogReplay:
        """The replay `lidarloc eval` asks for (its LOG, --sweep-s, --interlace, --stamp,
        --odometry and --every)."""
        return cls(
            args.log,
            sweep_s=args.sweep_s,
            interlace=args.interlace,
            stamp=args.stamp,
            odometry=args.odometry,
            every=args.every,
        )

    def __iter__(self) -> Iterator[ReplayedScan]:
        header = read_laser_offset(self.path)
        track: OdometryTrack | None = None
        clock = MonotonicClock()
        lines = iter_log(
            self.path,
            sweep_s=self.sweep_s,
            interlace=self.interlace,
            stamp=self.stamp,
            skipped=self.skipped if self.tolerant else None,
        )
        for k, item in enumerate(lines):
            self.log_stamps.append(item.stamp_s)
            if k % self.every:
                continue
            mount = item.laser_offset or header or Pose2()
            scan = item.scan
            if self.odometry:
                if track is None or track.mount != mount:
                    track = OdometryTrack(mount=mount)
                scan = dataclasses.replace(scan, stamp_ns=clock.tick(scan.stamp_ns))
                track.add(scan.stamp_ns, item.odom_robot)
            yield ReplayedScan(item.stamp_s, scan, mount, item.odom_robot.compose(mount), track)

    def warning(self) -> str | None:
        """One line on what was skipped, or None."""
        return skipped_summary(self.skipped) if self.skipped else None


class MonotonicClock:
    """Log stamps made to move on: a stamp that steps back or comes less than a quarter of the
    usual period after the last is put one usual period after it."""

    def __init__(self) -> None:
        self._last_ns: int | None = None
        self._period_ns = 0

    def tick(self, stamp_ns: int) -> int:
        last = self._last_ns
        if last is None:
            self._last_ns = stamp_ns
            return stamp_ns
        step = stamp_ns - last
        if step > 0 and (self._period_ns == 0 or step >= self._period_ns // 4):
            # The usual period: a slow average of the plausible steps.
            self._period_ns = step if self._period_ns == 0 else (7 * self._period_ns + step) // 8
        else:
            stamp_ns = last + max(self._period_ns, 1_000_000)
        self._last_ns = stamp_ns
        return stamp_ns
