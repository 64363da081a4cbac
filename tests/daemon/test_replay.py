"""`daemon.replay`: a CARMEN log as eval, eval --map and map build feed it to the estimator."""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest

from daemon.replay import LogReplay, MonotonicClock
from drivers.carmen import LogError
from estimator.types import Pose2


def flaser(x: float, stamp: float) -> str:
    return f"FLASER 3 1.0 1.0 1.0 {x} 0 0 {x} 0 0 {stamp:.6f} host 0.0\n"


def test_every_other_scan_with_odometry_on_a_clock_that_moves_on(tmp_path: Path) -> None:
    """`every` keeps one scan in N but `log_stamps` holds all; with odometry the stamps that
    step back are moved on, the mount is the header's and each kept scan's odometry is in."""
    path = tmp_path / "log.clf"
    stamps = [10.0, 10.1, 10.2, 10.05, 10.4, 10.5]  # the fourth steps back
    path.write_text(
        "# laser offset in base frame x=0.040 y=0.000 th=0.0000\n"
        + "".join(flaser(0.1 * k, t) for k, t in enumerate(stamps))
    )
    replay = LogReplay(path, odometry=True, every=1)
    items = list(replay)
    assert replay.log_stamps == stamps and not replay.skipped
    assert [i.log_stamp_s for i in items] == stamps
    ns = [i.scan.stamp_ns for i in items]
    assert all(b > a for a, b in itertools.pairwise(ns))
    assert ns[:3] == [round(t * 1e9) for t in stamps[:3]]
    assert all(i.mount == Pose2(0.04, 0.0, 0.0) for i in items)
    assert items[-1].track is not None and items[-1].track.mount == Pose2(0.04, 0.0, 0.0)
    assert items[2].odom_laser.x_m == pytest.approx(0.2 + 0.04)

    halves = LogReplay(path, every=2)
    assert [i.log_stamp_s for i in halves] == stamps[::2]
    assert halves.log_stamps == stamps
    assert all(i.track is None for i in LogReplay(path))


def test_bad_lines_are_skipped_or_raised(tmp_path: Path) -> None:
    path = tmp_path / "log.clf"
    path.write_text(flaser(0.0, 1.0) + "FLASER 3 1.0\n" + flaser(0.1, 2.0))
    replay = LogReplay(path)
    assert [i.log_stamp_s for i in replay] == [1.0, 2.0]
    assert replay.warning() == (
        f"1 malformed line skipped (first: {path}:2: bad FLASER line: "
        "3 readings announced, 1 present)"
    )
    with pytest.raises(LogError, match=r"log\.clf:2"):
        list(LogReplay(path, tolerant=False))
    assert LogReplay(tmp_path / "unread.clf").warning() is None  # nothing read, nothing skipped


def test_a_header_offset_that_is_no_number_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "log.clf"
    path.write_text("# laser offset in base frame x=0.04 y=abc th=0\n" + flaser(0.0, 1.0))
    with pytest.raises(LogError, match="bad laser offset in the header"):
        list(LogReplay(path))


def test_the_clock_moves_on_by_the_usual_period() -> None:
    clock = MonotonicClock()
    got = [clock.tick(t) for t in (0, 100, 200, 150, 201, 300)]
    assert got[:3] == [0, 100, 200]
    assert got[3] > 200 and got[4] > got[3] and got[5] >= got[4]
