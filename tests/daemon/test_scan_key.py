"""The opt-in `scan` key end to end: a daemon on a fake RPLIDAR pty with `[daemon] scan_hz`
publishes whole scans at that rate, beam for beam what the fake sent; `echo` prints them as
numbers; a daemon without it publishes none; a bad `scan_hz` is exit 78 with one line."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from _support import (
    ROOT,
    Collector,
    DaemonProcess,
    FakeRig,
    client_session,
    daemon_config,
    fake_rig,
    poll,
)
from support import free_port

from daemon.config import ConfigError, parse_config
from drivers.fake import SimDevice
from drivers.sim import SimScan
from protocol import Pose, robot_keys
from protocol.messages import Scan

ROBOT = "sk1"
KEYS = robot_keys(ROBOT)
SCAN_HZ = 5.0  # of a 10 Hz lidar: every other scan


Rig = FakeRig


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    tmp = tmp_path_factory.mktemp("scan-key")
    with fake_rig(
        tmp,
        ROBOT,
        history=200,
        extra=f"[daemon]\nscan_hz = {SCAN_HZ}",
        ready=lambda c: c.messages(Scan),
        timeout_s=30.0,
    ) as rig:
        yield rig


def revolution_of(fake: SimDevice, scan: Scan) -> SimScan:
    """The simulated revolution a scan message came from, matched by its first-beam time."""
    stamp_mono_s = scan.stamp_ns / 1e9 - (time.time() - time.monotonic())
    best = min(fake.streamed(), key=lambda s: abs(fake.wall_time(s.start_s) - stamp_mono_s))
    assert abs(fake.wall_time(best.start_s) - stamp_mono_s) < 0.05, "no revolution matches"
    return best


def beams(scan: Scan) -> tuple[np.ndarray, np.ndarray]:
    return (
        np.frombuffer(scan.angles_rad, "<f4").astype(np.float64),
        np.frombuffer(scan.ranges_m, "<f4").astype(np.float64),
    )


def test_scans_come_at_scan_hz_with_their_poses(rig: Rig) -> None:
    """About `scan_hz` scans a second (never more), each stamped and numbered as the pose
    computed from it, on the `scan` key, in the laser frame."""
    since = time.monotonic()
    time.sleep(3.0)
    items = [(k, m) for k, m, t in rig.collector.items() if t >= since]
    scans = [m for k, m in items if isinstance(m, Scan)]
    assert {k for k, m in items if isinstance(m, Scan)} == {KEYS.scan}
    assert len(scans) >= 8  # 3 s at 5 Hz, on a busy machine
    span_s = (scans[-1].stamp_ns - scans[0].stamp_ns) / 1e9
    rate_hz = (len(scans) - 1) / span_s
    assert 0.7 * SCAN_HZ < rate_hz <= SCAN_HZ * 1.05, rate_hz
    gaps_s = [(b.stamp_ns - a.stamp_ns) / 1e9 for a, b in itertools.pairwise(scans)]
    assert min(gaps_s) > 0.5 / SCAN_HZ  # never two scans in one period
    poses = {p.seq: p for p in rig.collector.messages(Pose)}
    for scan in scans:
        assert scan.robot == ROBOT and scan.frame == "laser"
        pose = poses[scan.seq]
        assert (scan.stamp_ns, scan.scan_seq) == (pose.stamp_ns, pose.scan_seq)
        assert scan.range_max_m > 5.0 and 0.05 < scan.sweep_s < 0.1  # a 10 Hz revolution


def test_the_beams_are_what_the_device_sent(rig: Rig) -> None:
    """Every beam of the revolution, in order: its angle, its range (0 for no return), and the
    ranges agree with the simulated world's geometry within the sensor's noise."""
    scans = rig.collector.messages(Scan)[-4:]
    assert scans
    for scan in scans:
        sim = revolution_of(rig.fake, scan)
        angles, ranges = beams(scan)
        assert angles.shape == sim.angles_rad.shape  # the full scan, not thinned
        off = np.angle(np.exp(1j * (angles - sim.angles_rad)))
        assert np.abs(off).max() < 1e-3  # RPLIDAR angles are 1/64°
        sent = np.where(sim.valid, sim.ranges_m, 0.0)
        assert np.abs(ranges - sent).max() < 1e-3  # 0.25 mm units, as float32
        returned = ranges > 0
        assert returned.mean() > 0.5
        assert not np.any(np.isnan(ranges)) and not np.any(np.isinf(ranges))
        err = np.abs(ranges[returned] - sim.true_ranges_m[returned])
        assert np.median(err) < 0.03  # the world, through the sensor's noise
        intensities = np.frombuffer(scan.intensities, "<f4")
        assert intensities.shape in {(0,), angles.shape}


def test_echo_prints_the_beams_as_numbers(rig: Rig) -> None:
    """`lidarloc echo` decodes a scan and prints its packed arrays as lists of numbers."""
    echo = [sys.executable, "-m", "daemon", "echo", KEYS.scan, "--connect", rig.endpoint]
    done = subprocess.run(
        [*echo, "--count", "1", "--timeout", "20"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    line = json.loads(done.stdout.splitlines()[0])
    assert line["key"] == KEYS.scan
    message = line["message"]
    assert message["kind"] == "scan" and message["robot"] == ROBOT
    assert len(message["angles_rad"]) == len(message["ranges_m"]) == 360
    assert all(isinstance(r, float) and r >= 0.0 for r in message["ranges_m"])
    assert message["angles_rad"][0] == pytest.approx(0.0, abs=0.02)


def test_a_daemon_without_scan_hz_publishes_no_scan(tmp_path: Path) -> None:
    """The default (scan_hz = 0): poses and corners flow, nothing on the scan key."""
    port = free_port()
    daemon = DaemonProcess(tmp_path, "noscan", daemon_config("ns1", port))
    session = None
    try:
        session = client_session(f"tcp/127.0.0.1:{port}")
        seen = Collector(session, robot_keys("ns1").all)
        poll(lambda: len(seen.messages(Pose)) >= 5, timeout_s=30.0)
        time.sleep(1.5)
        keys = {k for k, _, _ in seen.items()}
        seen.close()
    finally:
        if session is not None:
            session.close()
        assert daemon.stop() == 0
    assert robot_keys("ns1").pose in keys
    assert robot_keys("ns1").scan not in keys


@pytest.mark.parametrize(
    ("value", "why"),
    [("-1.0", ">= 0.0"), ("nan", ">= 0.0"), ("1000", "<= 100.0"), ("'x'", "float")],
)
def test_a_bad_scan_hz_is_one_line(value: str, why: str) -> None:
    with pytest.raises(ConfigError, match=r"robot\.toml: ") as info:
        parse_config(f"[daemon]\nscan_hz = {value}\n", "robot.toml")
    assert why in str(info.value) and "scan_hz" in str(info.value)
    assert "\n" not in str(info.value)
    assert parse_config("[daemon]\nscan_hz = 10\n").daemon.scan_hz == 10.0


def test_a_bad_scan_hz_exits_78(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[daemon]\nscan_hz = -5\n")
    done = subprocess.run(
        [sys.executable, "-m", "daemon", "run", "--config", str(bad)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert done.returncode == 78, done.stderr
    assert done.stdout == ""
    (line,) = done.stderr.strip().splitlines()
    assert "scan_hz" in line and "Traceback" not in done.stderr
