"""The CARMEN reader: FLASER and ROBOTLASER1 geometry, no-returns, file order, errors."""

from __future__ import annotations

import gzip
import math
from pathlib import Path

import numpy as np
import pytest
from sick_models import LMS_INTERLACED

from drivers.carmen import (
    LogError,
    beam_offsets_s,
    flaser_angles_rad,
    iter_log,
    read_laser_offset,
    read_relations,
    skipped_summary,
)
from estimator.types import Pose2


def flaser(ranges: list[float], pose: tuple[float, float, float], stamp: float) -> str:
    x, y, th = pose
    body = " ".join(f"{r:.2f}" for r in ranges)
    return f"FLASER {len(ranges)} {body} {x} {y} {th} {x} {y} {th} {stamp:.6f} bag 0.0\n"


class TestFlaser:
    def test_angles_follow_carmen(self) -> None:
        """180 beams span −90…+89° in 1° steps; 361 beams span −90…+90° in 0.5° steps."""
        a180, a361 = flaser_angles_rad(180), flaser_angles_rad(361)
        assert math.degrees(a180[0]) == pytest.approx(-90)
        assert math.degrees(a180[-1]) == pytest.approx(89)
        assert math.degrees(a361[-1]) == pytest.approx(90)

    def test_reads_gzip_in_file_order_and_masks_no_returns(self, tmp_path: Path) -> None:
        """Scans come in file order even when stamps step back; 81.83 m readings are invalid."""
        path = tmp_path / "log.clf.gz"
        ranges = [1.0] * 179 + [81.83]
        text = (
            "# laser offset in base frame x=0.040 y=0.000 th=0.0000\n"
            "ODOM 0 0 0 0 0 0 10.0 bag 0\n"
            + flaser(ranges, (1.0, 2.0, 0.5), 20.0)
            + flaser(ranges, (1.1, 2.0, 0.5), 19.5)
        )
        with gzip.open(path, "wt") as f:
            f.write(text)
        scans = list(iter_log(path))
        assert [s.stamp_s for s in scans] == [20.0, 19.5]
        assert scans[0].scan.valid.sum() == 179 and not scans[0].scan.valid[-1]
        assert scans[1].odom_robot.x_m == pytest.approx(1.1)
        assert read_laser_offset(path).x_m == pytest.approx(0.04)  # type: ignore[union-attr]

    def test_carmen_param_lines_and_a_distinct_laser_pose_give_the_offset(
        self, tmp_path: Path
    ) -> None:
        """CARMEN's PARAM robot_frontlaser_* lines state the offset; a FLASER line whose laser
        pose differs from its robot pose carries it per scan (inv(robot) ∘ laser); where the two
        poses are equal, the line says nothing (None) and the PARAM offset stands."""
        path = tmp_path / "carmen.log"
        ranges = " ".join(["2.0"] * 180)
        path.write_text(
            "PARAM robot_frontlaser_offset 0.22 host 0\n"
            "PARAM robot_frontlaser_angular_offset 0.1 host 0\n"
            f"FLASER 180 {ranges} 1.0 2.0 0.5 1.0 2.0 0.5 5.0 host 0\n"
            f"FLASER 180 {ranges} 1.22 2.0 0.0 1.0 2.0 0.0 5.2 host 0\n"
            "PARAM robot_frontlaser_side_offset 9.0 host 0\n"  # after the first scan: ignored
        )
        offset = read_laser_offset(path)
        assert offset == Pose2(0.22, 0.0, 0.1)
        same, moved = iter_log(path)
        assert same.laser_offset is None
        assert moved.laser_offset is not None
        assert (moved.laser_offset.x_m, moved.laser_offset.y_m) == pytest.approx((0.22, 0.0))
        path.write_text("PARAM robot_frontlaser_offset abc host 0\n")
        with pytest.raises(LogError, match="robot_frontlaser_offset"):
            read_laser_offset(path)
        path.write_text(f"FLASER 180 {ranges} 0 0 0 0 0 0 1.0 host 0\n")
        assert read_laser_offset(path) is None

    def test_sweep_gives_each_beam_its_time(self, tmp_path: Path) -> None:
        """--sweep-s spreads beam times over the sweep in beam order, centred on the stamp;
        a negative sweep runs from the last beam to the first."""
        path = tmp_path / "log.clf"
        path.write_text(flaser([2.0] * 180, (0, 0, 0), 1.0))
        (item,) = iter_log(path, sweep_s=0.1)
        offsets = item.scan.time_offsets_s
        assert offsets is not None and np.all(np.diff(offsets) == pytest.approx(0.1 / 180))
        assert offsets.mean() == pytest.approx(0.0, abs=1e-12)
        (reverse,) = iter_log(path, sweep_s=-0.1)
        assert reverse.scan.time_offsets_s == pytest.approx(offsets[::-1])
        (instant,) = iter_log(path)
        assert instant.scan.time_offsets_s is None

    def test_the_stamp_sits_where_it_is_told(self, tmp_path: Path) -> None:
        """`stamp`: at the first beam the offsets run 0 → sweep, at the last −sweep → 0, and at
        the centre (CARMEN's SICK logs) about zero; the spacing is the same."""
        path = tmp_path / "log.clf"
        path.write_text(flaser([2.0] * 180, (0, 0, 0), 1.0))
        at = {
            where: next(iter_log(path, sweep_s=0.1, stamp=where)).scan.time_offsets_s
            for where in ("first", "centre", "last")
        }
        first, centre, last = at["first"], at["centre"], at["last"]
        assert first is not None and centre is not None and last is not None
        assert first[0] == 0.0 and first[-1] == pytest.approx(0.1 * 179 / 180)
        assert last[-1] == 0.0 and last[0] == pytest.approx(-0.1 * 179 / 180)
        assert centre.mean() == pytest.approx(0.0, abs=1e-12)
        assert np.diff(first) == pytest.approx(np.diff(last))

    def test_interlaced_beams_are_the_simulated_sensors(self) -> None:
        """With --interlace, each beam's time is the one the simulator gives an interlaced SICK
        (up to the centring): the reader and the fake share one model of the mirror."""
        lms = LMS_INTERLACED
        truth = lms.beam_offsets_s()
        got = beam_offsets_s(lms.beam_angles_rad(), lms.n_beams * lms.beam_period_s, 2)
        assert got is not None
        assert got == pytest.approx(truth - truth.mean(), abs=1e-9)
        # Neighbouring beams are a mirror revolution and one beam period apart.
        assert got[1] - got[0] == pytest.approx(1 / 75 + lms.beam_period_s)

    def test_malformed_line_names_its_line(self, tmp_path: Path) -> None:
        """A truncated FLASER line raises LogError naming the file and line."""
        path = tmp_path / "bad.clf"
        path.write_text("# c\n" + "FLASER 180 1.0 2.0\n")
        with pytest.raises(LogError, match=r"bad.clf:2"):
            list(iter_log(path))

    def test_malformed_lines_can_be_skipped_and_counted(self, tmp_path: Path) -> None:
        """With `skipped`, bad lines (truncated, non-finite poses or stamps) are skipped and
        named, and the good ones around them all come through."""
        path = tmp_path / "some-bad.clf"
        good = [flaser([1.0] * 180, (0.1 * k, 0.0, 0.0), 10.0 + k) for k in range(4)]
        path.write_text(
            good[0]
            + "FLASER 180 1.0 2.0\n"
            + good[1]
            + flaser([1.0] * 180, (float("nan"), 0.0, 0.0), 12.5)
            + good[2]
            + flaser([1.0] * 180, (0.0, 0.0, 0.0), float("inf"))
            + good[3]
        )
        skipped: list[LogError] = []
        stamps = [item.stamp_s for item in iter_log(path, skipped=skipped)]
        assert stamps == [10.0, 11.0, 12.0, 13.0]
        assert [str(e).split(": bad")[0] for e in skipped] == [
            f"{path}:2",
            f"{path}:4",
            f"{path}:6",
        ]
        assert "non-finite pose 'nan'" in str(skipped[1])
        summary = skipped_summary(skipped)
        assert summary.startswith("3 malformed lines skipped (first: ")
        assert f"{path}:2" in summary
        with pytest.raises(LogError, match=r"some-bad.clf:2"):
            list(iter_log(path))

    def test_a_cut_gzip_keeps_what_it_holds(self, tmp_path: Path) -> None:
        """A compressed log cut short (a logger killed) yields its complete lines; with
        `skipped` the cut is reported instead of raised."""
        text = "".join(flaser([1.0] * 180, (0.0, 0.0, 0.0), 10.0 + k) for k in range(400))
        whole = gzip.compress(text.encode())
        path = tmp_path / "cut.clf.gz"
        path.write_bytes(whole[: len(whole) * 3 // 4])
        with pytest.raises(EOFError):
            list(iter_log(path))
        skipped: list[LogError] = []
        items = list(iter_log(path, skipped=skipped))
        assert 0 < len(items) < 400
        assert [item.stamp_s for item in items] == [10.0 + k for k in range(len(items))]
        assert len(skipped) == 1 and "ends mid-stream" in str(skipped[0])
        assert skipped_summary(skipped).startswith(f"{path}: ends mid-stream after line")

    def test_non_finite_relations_are_an_error(self, tmp_path: Path) -> None:
        path = tmp_path / "r.relations"
        path.write_text("1.0 2.0 0.1 nan 0 0 0 0.01\n")
        with pytest.raises(LogError, match=r"r.relations:1: non-finite relation field"):
            read_relations(path)


class TestRobotLaser1:
    def test_geometry_max_range_and_offset(self, tmp_path: Path) -> None:
        """Beam i is at start + i·res; max-range readings are invalid; offset = inv(robot)∘laser."""
        n = 5
        ranges = " ".join(["1.0", "2.0", "30.0", "3.0", "4.0"])
        line = (
            f"ROBOTLASER1 0 -1.0 2.0 0.5 30.0 0.01 0 {n} {ranges} 0 "
            "1.22 0.0 0.0 1.0 0.0 0.0 0 0 0 0 0 123.5 bag 0\n"
        )
        path = tmp_path / "r.log"
        path.write_text(line)
        (item,) = iter_log(path)
        assert np.allclose(item.scan.angles_rad, [-1.0, -0.5, 0.0, 0.5, 1.0])
        assert item.scan.valid.tolist() == [True, True, False, True, True]
        assert item.stamp_s == 123.5
        assert item.laser_offset is not None and item.laser_offset.x_m == pytest.approx(0.22)

    def test_interlace_without_a_field_of_view_names_its_line(self, tmp_path: Path) -> None:
        """Beams all at one angle (res 0) cannot be interlaced sweeps: a LogError with the line,
        not a division by zero."""
        line = (
            "ROBOTLASER1 0 -1.0 2.0 0.0 30.0 0.01 0 3 1.0 2.0 3.0 0 "
            "0 0 0 0 0 0 0 0 0 0 0 123.5 bag 0\n"
        )
        path = tmp_path / "r.log"
        path.write_text(line)
        with pytest.raises(LogError, match=r"r.log:1: .*field of view"):
            list(iter_log(path, sweep_s=0.01, interlace=2))
        (item,) = iter_log(path, sweep_s=0.01)  # one sweep needs no field of view
        assert item.scan.time_offsets_s is not None


class TestRelationsFile:
    def test_reads_and_skips_comments(self, tmp_path: Path) -> None:
        """Rows are (t1, t2, x, y, yaw); a `#` header is skipped."""
        path = tmp_path / "r.relations"
        path.write_text("# t1 t2 x y z r p yaw\n1.0 2.0 0.5 0.1 0 0 0 0.2\n")
        assert read_relations(path).tolist() == [[1.0, 2.0, 0.5, 0.1, 0.2]]

    def test_empty_file_is_an_error(self, tmp_path: Path) -> None:
        path = tmp_path / "r.relations"
        path.write_text("")
        with pytest.raises(LogError):
            read_relations(path)
