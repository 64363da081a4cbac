"""The embedded default with wheel odometry: `lidar.model = "sim"` and nothing else configured.

The simulated robot's base publishes its wheel odometry on robots/<id>/base/odom from the
daemon's own session, `[odometry] source = "auto"` subscribes to it, and the poses are fused.
"""

from __future__ import annotations

import itertools
import math
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass

import pytest
import zenoh
from _support import (
    ROOT,
    Collector,
    DaemonProcess,
    live_daemon,
    poll,
    query,
)

from drivers.sim import SENSORS, default_trajectory
from estimator.types import Pose2
from protocol import Codec, Pose, Status, robot_keys

ROBOT = "emb1"
KEYS = robot_keys(ROBOT)


@dataclass
class Rig:
    daemon: DaemonProcess
    client: zenoh.Session
    collector: Collector
    odometry: list[bytes]


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    tmp = tmp_path_factory.mktemp("embedded-odometry")
    odometry: list[bytes] = []
    with live_daemon(tmp, ROBOT, ready=lambda c: True) as live:
        sub = live.client.declare_subscriber(
            KEYS.base_odom, lambda s: odometry.append(s.payload.to_bytes())
        )
        try:
            poll(lambda: live.collector.messages(Pose), timeout_s=20.0)
            yield Rig(live.daemon, live.client, live.collector, odometry)
        finally:
            sub.undeclare()


def status(rig: Rig) -> Status:
    ((ok, message),) = query(rig.client, KEYS.status)
    assert ok and isinstance(message, Status)
    return message


def test_print_config_shows_the_odometry_section() -> None:
    """`lidarloc run --print-config` lists [odometry] (source auto) and the estimator limits."""
    out = subprocess.run(
        [sys.executable, "-m", "daemon", "run", "--print-config"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    ).stdout
    assert '[odometry]\nsource = "auto"' in out
    assert "max_speed_mps = 3.0" in out and "odometry_rate_hz = 50.0" in out


class TestEmbedded:
    def test_the_simulated_base_publishes_decodable_odometry(self, rig: Rig) -> None:
        """Anyone can subscribe to the simulated base's samples: ~50 Hz, plain JSON objects."""
        poll(lambda: len(rig.odometry) >= 20, timeout_s=5.0)
        codec = Codec()
        samples = [codec.decode_odometry(data, "application/json") for data in rig.odometry[-20:]]
        assert all(b.stamp_ns > a.stamp_ns for a, b in itertools.pairwise(samples))
        assert abs(samples[-1].stamp_ns - time.time_ns()) < 1e9

    def test_status_says_ok_and_counts_fused_scans(self, rig: Rig) -> None:
        """odometry.state ok, its key, samples accepted and scans fused; poses say "fused"."""
        poll(lambda: status(rig).odometry.fused >= 20, timeout_s=10.0)
        odometry = status(rig).odometry
        assert odometry.state == "ok" and odometry.key == KEYS.base_odom
        assert odometry.accepted >= 50 and odometry.dropped == 0
        assert status(rig).state == "ok"
        recent = rig.collector.messages(Pose)[-20:]
        assert sum(p.source == "fused" for p in recent) >= 15

    def test_poses_track_the_simulated_truth(self, rig: Rig) -> None:
        """Over 4 s of the default loop the fused poses' relative motion matches the truth.

        The embedded simulator runs inside the daemon; its revolution index is the pose's
        scan_seq plus the few revolutions before the driver's first complete one, found here as
        the offset that fits best."""
        poll(lambda: rig.collector.messages(Pose)[-1].vx > 0.5, timeout_s=20.0)
        since = time.monotonic()
        time.sleep(4.0)
        poses = [p for p in rig.collector.messages(Pose, since) if not p.discontinuity]
        assert len(poses) >= 30
        trajectory = default_trajectory()
        rate_hz = SENSORS["rplidar"].rate_hz
        rel_est = Pose2(poses[0].x, poses[0].y, poses[0].theta).between(
            Pose2(poses[-1].x, poses[-1].y, poses[-1].theta)
        )

        def error_m(offset: int) -> tuple[float, float, float]:
            a = trajectory.pose_at((poses[0].scan_seq + offset) / rate_hz)
            b = trajectory.pose_at((poses[-1].scan_seq + offset) / rate_hz)
            rel = a.between(b)
            dist = math.dist((rel.x_m, rel.y_m), (rel_est.x_m, rel_est.y_m))
            dtheta = abs(math.remainder(rel.theta_rad - rel_est.theta_rad, math.tau))
            return dist, dtheta, math.hypot(rel.x_m, rel.y_m)

        dist, dtheta, path = min((error_m(k) for k in range(5)), key=lambda e: e[0])
        degrees = math.degrees(dtheta)
        print(f"\nembedded sim + odometry: {dist:.3f} m, {degrees:.2f}° over {path:.2f} m")
        assert path > 2.0
        assert dist < 0.03 * path + 0.05
        assert dtheta < math.radians(2.0)
