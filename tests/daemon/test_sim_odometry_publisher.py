"""The simulated base's wheel odometry: stamps on the scans' clock, a continuous pose across the
generated windows, and `lidarloc sim --odometry` publishing it for any client."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import zenoh
from _support import ROOT, poll
from support import free_port

from daemon.sim_odometry import WINDOW_S, SimOdometry
from daemon.zenoh_session import loopback_defaults
from drivers.fake import make_fake
from protocol import Codec, Odometry

CODEC = Codec()


class Sink:
    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.samples: list[Odometry] = []

    def put(self, data: bytes) -> None:
        with self.lock:
            self.samples.append(CODEC.decode_odometry(data, "application/json"))


class TestSimOdometry:
    def test_stamps_follow_the_device_clock(self) -> None:
        """Each sample is stamped with the epoch time at which the fake lidar's simulated robot
        was there (the clock the driver stamps scans with), within a few ms."""
        fake = make_fake("rplidar")
        fake.start_stream(time.monotonic())  # stream without a client: the clock runs
        sink = Sink()
        odometry = SimOdometry(fake, sink.put, rate_hz=50.0)
        t0 = time.monotonic()
        for k in range(1, 40):
            odometry.tick(t0 + 0.05 * k)
        samples = sink.samples
        assert len(samples) >= 90  # 2 s at 50 Hz, minus the phase
        epoch_minus_mono = time.time() - time.monotonic()
        origin = fake.wall_time(0.0)
        # The last tick's simulated time: the stream started before t0 (by however long a
        # loaded machine took between the two calls), so it is not 0.05 · 39 from the origin.
        last_sim_s = (t0 + 0.05 * 39 - origin) * fake.time_scale
        for sample in samples:
            mono_s = sample.stamp_ns / 1e9 - epoch_minus_mono
            sim_s = (mono_s - origin) * fake.time_scale
            # (the epoch − monotonic offset is read twice, here and by the publisher: a
            # preemption between its two clock reads moves it, hence the few ms)
            assert -3e-3 <= sim_s <= last_sim_s + 3e-3
        stamps = np.array([s.stamp_ns for s in samples])
        assert np.all(np.diff(stamps) > 0)
        assert 0.015 < float(np.median(np.diff(stamps))) / 1e9 < 0.025

    def test_the_pose_is_continuous_across_windows(self) -> None:
        """Odometry generated a window at a time chains into one continuous pose with the
        motion's increments (2 % scale error: within a few % of the truth's)."""
        fake = make_fake("rplidar")
        sink = Sink()
        odometry = SimOdometry(fake, sink.put, rate_hz=50.0)
        stamps, poses = odometry._samples_between(0.0, 2.5 * WINDOW_S)
        assert np.all(np.diff(stamps) > 0)
        steps = np.hypot(np.diff(poses[:, 0]), np.diff(poses[:, 1]))
        assert steps.max() < 1.5 * 1.2 / 50.0  # never a jump: at most 1.2 m/s × a period
        assert np.abs(np.diff(poses[:, 2])).max() < 0.1
        truth = fake.simulator.trajectory.poses_at(stamps)
        path_truth = np.hypot(np.diff(truth[:, 0]), np.diff(truth[:, 1])).sum()
        assert abs(steps.sum() / path_truth - 1.0) < 0.05

    def test_paused_publishes_nothing(self) -> None:
        fake = make_fake("rplidar")
        fake.start_stream(time.monotonic())
        sink = Sink()
        odometry = SimOdometry(fake, sink.put)
        odometry.paused.set()
        t0 = time.monotonic()
        for k in range(1, 10):
            odometry.tick(t0 + 0.05 * k)
        assert sink.samples == []


def test_lidarloc_sim_odometry_publishes_for_any_client(tmp_path: Path) -> None:
    """`lidarloc sim --odometry` prints the device path, then its base publishes wheel odometry
    to the Zenoh peer it connects to (loopback, no scouting) once a client reads the device."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    listener = zenoh.open(
        zenoh.Config.from_json5(json.dumps(loopback_defaults("peer", listen=[endpoint])))
    )
    got: list[Odometry] = []
    sub = listener.declare_subscriber(
        "robots/simr/base/odom",
        lambda s: got.append(CODEC.decode_odometry(s.payload.to_bytes(), str(s.encoding))),
    )
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "daemon",
            "sim",
            "--odometry",
            "--robot",
            "simr",
            "--zenoh-connect",
            endpoint,
            "--link",
            str(tmp_path / "lidar"),
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        path = proc.stdout.readline().strip()
        assert path == str(tmp_path / "lidar")
        from drivers.driver import make_driver

        driver = make_driver("rplidar", path, None)
        driver.open()  # the fake's clock starts when a client starts a scan
        try:
            deadline = time.monotonic() + 10.0
            while len(got) < 20 and time.monotonic() < deadline:
                driver.read_scans()
        finally:
            driver.close()
        assert len(got) >= 20
        assert all(math.isfinite(s.x) for s in got)
        assert abs(got[-1].stamp_ns - time.time_ns()) < 1e9
    finally:
        proc.terminate()
        assert proc.wait(10.0) == 0, proc.stderr.read() if proc.stderr else ""
        sub.undeclare()
        listener.close()
    poll(lambda: proc.returncode is not None, timeout_s=1.0)
