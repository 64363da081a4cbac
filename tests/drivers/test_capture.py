"""Raw captures: the file format, and capture → replay through a pty reproducing the scans."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from fake_support import read_scans

from drivers.capture import RX, TX, CaptureFormatError, CaptureWriter, read_capture
from drivers.driver import make_driver
from drivers.fake import make_fake
from drivers.fake.replay import ReplayDevice


class TestFormat:
    def test_header_and_records_round_trip(self, tmp_path: Path) -> None:
        """Header items (model, baud, date, notes) and records come back as written."""
        path = tmp_path / "a.cap"
        with CaptureWriter(path, "ld06", 230400, {"site": "bay 3", "firmware": "2.7"}) as w:
            w.write(RX, b"\x54\x2c", t_ns=10)
            w.write(TX, b"\x00" * 300, t_ns=20)
            w.write(RX, b"", t_ns=30)  # empty reads are not recorded
        cap = read_capture(path)
        assert path.read_bytes().startswith(
            b"LIDARLOC-CAPTURE 1\nmodel: ld06\nbaud: 230400\ndate: "
        )
        assert (cap.model, cap.baud, cap.header["site"], cap.header["firmware"]) == (
            "ld06",
            230400,
            "bay 3",
            "2.7",
        )
        assert [(r.t_ns, r.direction, len(r.data)) for r in cap.records] == [
            (10, RX, 2),
            (20, TX, 300),
        ]

    def test_truncated_tail_is_ignored_bad_magic_is_an_error(self, tmp_path: Path) -> None:
        """A capture cut mid-record loses only that record; a foreign file is refused."""
        path = tmp_path / "b.cap"
        with CaptureWriter(path, "rplidar", 115200) as w:
            w.write(RX, b"abc", t_ns=1)
            w.write(RX, b"defgh", t_ns=2)
        path.write_bytes(path.read_bytes()[:-2])
        assert [r.data for r in read_capture(path).records] == [b"abc"]
        other = tmp_path / "c.cap"
        other.write_bytes(b"#Serial: 115200 8N1\n")
        with pytest.raises(CaptureFormatError, match="magic"):
            read_capture(other)


@pytest.mark.parametrize(
    ("model", "options"), [("rplidar", {"scan_mode": "express"}), ("ld06", {}), ("hokuyo", {})]
)
def test_capture_then_replay_reproduces_scans(
    model: str, options: dict[str, object], tmp_path: Path
) -> None:
    """Scans read through a recorded session equal the scans read back from its replay."""
    path = tmp_path / f"{model}.cap"
    with (
        make_fake(model, time_scale=4.0) as dev,
        make_driver(model, dev.path, capture_path=path, **options) as drv,
    ):
        recorded = read_scans(drv, 4)
    capture = read_capture(path)
    assert capture.model == model and capture.rx_bytes()
    with (
        ReplayDevice(capture, pace=False) as replay,
        make_driver(model, replay.path, **options) as drv,
    ):
        replayed = read_scans(drv, len(recorded))
    assert len(replayed) >= len(recorded)
    for a, b in zip(recorded, replayed, strict=False):
        np.testing.assert_array_equal(a.angles_rad, b.angles_rad)
        np.testing.assert_array_equal(a.ranges_m, b.ranges_m)
        np.testing.assert_array_equal(a.valid, b.valid)


def test_paced_replay_keeps_the_recorded_rate(tmp_path: Path) -> None:
    """At the recorded pace, replayed scans arrive as far apart as they were recorded."""
    path = tmp_path / "ld06.cap"
    with (
        make_fake("ld06", time_scale=2.0) as dev,
        make_driver("ld06", dev.path, capture_path=path) as drv,
    ):
        recorded = read_scans(drv, 5)
    with (
        ReplayDevice(read_capture(path), pace=True) as replay,
        make_driver("ld06", replay.path) as drv,
    ):
        replayed = read_scans(drv, 4)
    gap_rec = np.median(np.diff([s.stamp_ns for s in recorded]))
    gap_rep = np.median(np.diff([s.stamp_ns for s in replayed]))
    assert gap_rep == pytest.approx(gap_rec, rel=0.2)


def test_record_tool_writes_a_capture_with_notes(tmp_path: Path) -> None:
    """`python -m drivers.record` records a device for N seconds with provenance notes."""
    import subprocess
    import sys

    out = tmp_path / "rec.cap"
    with make_fake("ld06", time_scale=2.0) as dev:
        proc = subprocess.run(
            [sys.executable, "-m", "drivers.record", "--model", "ld06", "--port", dev.path,
             "--seconds", "0.8", "--note", "site=bay 3", str(out)],
            capture_output=True, text=True, timeout=30,
        )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith(f"recorded {out}: ")
    cap = read_capture(out)
    assert cap.model == "ld06" and cap.header["site"] == "bay 3" and len(cap.rx_bytes()) > 1000
