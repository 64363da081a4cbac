"""Live recordings carry the laser scan: `record --mcap` of a daemon with `[daemon] scan_hz` has a
`scan` channel of foxglove.LaserScan, one per published scan, read back with the mcap reader; and
a spinning lidar's unequally spaced beams are put on a grid, none drawn over half a beam off."""

from __future__ import annotations

import math
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("foxglove", reason="lidarloc[mcap] is not installed")
pytest.importorskip("mcap_protobuf", reason="mcap-protobuf-support (test extra) is not installed")

from _support import ROOT, live_daemon
from test_mcap import RECORD, increasing, read_mcap, stamp_ns

from daemon.mcap_out import McapRecording, equal_spacing
from daemon.record_cmd import laser_scan
from estimator.scan import Scan
from protocol.messages import Pose
from protocol.messages import Scan as ScanMessage


def test_record_writes_every_published_scan_as_a_laser_scan(tmp_path: Path) -> None:
    robot = "rs-01"
    with live_daemon(
        tmp_path,
        robot,
        extra="[daemon]\nscan_hz = 10.0",
        ready=lambda c: c.messages(ScanMessage),
        timeout_s=30.0,
    ) as live:
        rec = tmp_path / "live.mcap"
        done = subprocess.run(
            [*RECORD, str(rec), "--robot", robot, "--seconds", "3", "--connect", live.endpoint],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=60,
        )
        time.sleep(0.2)
        published = {s.stamp_ns: s for s in live.collector.messages(ScanMessage)}
        n_published_poses = len(live.collector.messages(Pose))
    assert done.returncode == 0, done.stderr
    assert n_published_poses > 0
    channels, messages = read_mcap(rec)
    topic = f"/robots/{robot}/scan"
    assert channels[topic][:2] == ("foxglove.LaserScan", "protobuf")
    n_scan, n_pose = channels[topic][2], channels[f"/robots/{robot}/pose"][2]
    assert n_scan >= 10  # 3 s of a 10 Hz lidar, every scan at scan_hz = 10
    assert abs(n_scan - n_pose) <= 3  # one scan with (nearly) every pose
    assert f"scan {n_scan}" in done.stdout
    times = [t for t, _ in messages[topic]]
    assert increasing(times)
    for log_time, msg in messages[topic]:
        assert msg.frame_id == f"{robot}/laser"
        assert stamp_ns(msg.timestamp) == log_time
        sent = published[log_time]  # a scan the daemon published, at its sensor time
        angles = np.unwrap(np.frombuffer(sent.angles_rad, "<f4").astype(np.float64))
        ranges = np.frombuffer(sent.ranges_m, "<f4").astype(np.float64)
        assert len(msg.ranges) == len(ranges) == 360  # the sim's equally spaced beams, as sent
        want = np.where(ranges > 0, ranges, math.inf)  # no return: +inf, as Foxglove wants
        np.testing.assert_array_equal(np.array(msg.ranges), want)
        assert msg.start_angle == pytest.approx(angles[0], abs=1e-6)
        assert msg.end_angle == pytest.approx(angles[-1], abs=1e-6)
        assert msg.end_angle < msg.start_angle  # a RPLIDAR turns clockwise in the laser frame


def rplidar_like(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A real spinning lidar's revolution: beams a sample period apart while the motor speed
    wanders, so the angles are off any fixed grid and the count is not 360; clockwise, wrapped
    to (−π, π] as the driver gives them."""
    rng = np.random.default_rng(seed)
    step_deg = 360.0 / n * (1.0 + 0.03 * np.sin(np.linspace(0.0, 2 * np.pi, n)))
    device_deg = 0.4 + np.cumsum(step_deg + rng.normal(0.0, 0.05, n)) - step_deg[0]
    laser = -np.radians(device_deg)
    ranges = rng.uniform(0.3, 12.0, n)
    ranges[rng.random(n) < 0.1] = math.inf  # no return
    return np.angle(np.exp(1j * laser)), ranges


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_unequal_beams_go_to_a_grid_within_half_a_beam(seed: int) -> None:
    angles, ranges = rplidar_like(397, seed)
    unwrapped = np.unwrap(angles)
    step = (unwrapped[-1] - unwrapped[0]) / (len(angles) - 1)
    as_is = np.abs(unwrapped - (unwrapped[0] + step * np.arange(len(angles)))) / abs(step)
    assert as_is.max() > 1.0  # drawn as equally spaced, beams would be over a beam off

    beams = equal_spacing(angles, ranges)
    assert beams is not None
    cells = len(beams.ranges_m)
    grid = (beams.end_rad - beams.start_rad) / (cells - 1)
    assert beams.error_beams <= 0.5 and grid < 0
    assert beams.start_rad == pytest.approx(unwrapped[0])
    k = np.rint((unwrapped - beams.start_rad) / grid).astype(int)
    assert np.abs(beams.start_rad + k * grid - unwrapped).max() <= 0.5 * abs(grid) + 1e-12
    # Every beam's range is in its cell, or a nearer one sharing the cell is.
    for cell, r in zip(k, ranges, strict=True):
        assert beams.ranges_m[cell] <= r
    hit = np.zeros(cells, bool)
    hit[k] = True
    assert np.all(np.isinf(beams.ranges_m[~hit]))  # a cell no beam hit: no return
    assert hit.mean() > 0.9  # at the median spacing nearly every cell gets its beam


def test_equal_beams_are_kept_as_they_are() -> None:
    angles = np.radians(np.arange(0.0, -360.0, -1.0))
    ranges = np.linspace(1.0, 5.0, 360)
    beams = equal_spacing(np.angle(np.exp(1j * angles)), ranges)
    assert beams is not None and beams.error_beams < 1e-9
    np.testing.assert_array_equal(beams.ranges_m, ranges)
    assert (beams.start_rad, beams.end_rad) == pytest.approx((0.0, math.radians(-359.0)))


def test_a_recorded_scan_message_keeps_no_return_and_intensities(tmp_path: Path) -> None:
    """In process: a wire `scan` → estimator Scan → LaserScan, range 0 as +inf, the sensor's
    intensities kept, beams off the grid put on it."""
    from daemon.worker import scan_message

    angles, ranges = rplidar_like(380, 5)
    intensities = np.arange(380, dtype=np.float64)
    driver = Scan.from_ranges(7_000_000_000, angles, ranges, intensities=intensities, seq=3)
    wire = scan_message("r", 4, driver.stamp_ns, driver)
    scan = laser_scan(wire)
    assert np.array_equal(scan.valid, driver.valid)
    with McapRecording(tmp_path / "one.mcap") as rec:
        rec.scan("r", scan)
    channels, messages = read_mcap(tmp_path / "one.mcap")
    assert channels == {"/robots/r/scan": ("foxglove.LaserScan", "protobuf", 1)}
    ((t, msg),) = messages["/robots/r/scan"]
    assert t == 7_000_000_000 and msg.frame_id == "laser"
    r = np.array(msg.ranges)
    assert np.isinf(r).sum() >= (~driver.valid).sum() * 0.9
    finite = r[np.isfinite(r)]
    assert np.all(np.isin(finite.astype(np.float32), ranges[driver.valid].astype(np.float32)))
    assert len(msg.intensities) == len(r)
    assert set(np.array(msg.intensities)) <= set(intensities) | {0.0}
