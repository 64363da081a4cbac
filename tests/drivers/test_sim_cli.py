"""`lidarloc sim`: the device path comes first on stdout, a client reads scans, SIGTERM exits 0."""

from __future__ import annotations

import select
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from fake_support import read_scans

from drivers.driver import make_driver
from drivers.fake import make_fake


def start_sim(*args: str) -> tuple[subprocess.Popen[str], str]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "daemon", "sim", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    ready = select.select([proc.stdout], [], [], 20.0)[0]
    if not ready:
        proc.kill()
        pytest.fail("lidarloc sim printed no path within 20 s")
    return proc, proc.stdout.readline().strip()


@pytest.mark.parametrize("model", ["rplidar", "ld06", "hokuyo"])
def test_sim_serves_a_readable_device(model: str, tmp_path: Path) -> None:
    """The first line is the (link) path; our driver reads scans from it; SIGTERM → exit 0."""
    link = tmp_path / "lidar"
    proc, path = start_sim("--model", model, "--link", str(link), "--time-scale", "3")
    try:
        assert path == str(link) and link.is_symlink()
        with make_driver(model, path) as drv:
            scans = read_scans(drv, 2, timeout_s=10.0)
        assert all(len(s) > 100 for s in scans)
    finally:
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=10)
    assert rc == 0
    assert not link.exists()  # the pty is gone, and with it the link


def test_sim_rejects_bad_probabilities() -> None:
    """A fault probability outside [0, 1] is a usage error (exit 2) with one line on stderr."""
    out = subprocess.run(
        [sys.executable, "-m", "daemon", "sim", "--corrupt", "2"],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert out.returncode == 2 and "--corrupt" in out.stderr


def test_sim_replays_a_capture(tmp_path: Path) -> None:
    """`lidarloc sim --replay FILE --fast` serves a recorded session's bytes to a new client."""
    path = tmp_path / "rp.cap"
    with (
        make_fake("rplidar", time_scale=4.0) as dev,
        make_driver("rplidar", dev.path, capture_path=path) as drv,
    ):
        recorded = read_scans(drv, 3)
    proc, port = start_sim("--replay", str(path), "--fast")
    try:
        with make_driver("rplidar", port) as drv:
            replayed = read_scans(drv, 3, timeout_s=10.0)
    finally:
        proc.send_signal(signal.SIGINT)
        rc = proc.wait(timeout=10)
    assert rc == 0
    assert [s.ranges_m.tolist() for s in replayed[:3]] == [s.ranges_m.tolist() for s in recorded]


def test_sim_refuses_a_bad_capture(tmp_path: Path) -> None:
    """A file that is not a capture: exit 78 with one readable line."""
    bogus = tmp_path / "x.cap"
    bogus.write_text("hello\n")
    out = subprocess.run(
        [sys.executable, "-m", "daemon", "sim", "--replay", str(bogus)],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert out.returncode == 78 and "not a lidarloc capture" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
