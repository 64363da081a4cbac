"""Wheel odometry end to end: a fake RPLIDAR on a pty, its simulated base publishing odometry over
Zenoh from this process (the publisher `lidarloc sim --odometry` uses), the daemon as a
subprocess fusing both, and its poses compared with the simulator's truth.

The route is the "warehouse-turns" scenario: a 360° spin in place at 1.2 rad/s first, then aisles
with U-turns. One daemon serves the module; the test that stops the odometry comes last.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import statistics
import time
from collections.abc import Iterator
from dataclasses import dataclass

import pytest
import zenoh
from _support import (
    Collector,
    DaemonProcess,
    live_daemon,
    poll,
    query,
)
from support import percentile

from daemon.sim_odometry import SimOdometry, sim_world_and_motion
from drivers.fake.rplidar import FakeRplidar
from drivers.sim import SENSORS, Simulator
from drivers.sim.scenarios import make_scenario
from estimator.types import Pose2
from protocol import Pose, Status, robot_keys

ROBOT = "odo1"
KEYS = robot_keys(ROBOT)
SCENARIO = "warehouse-turns"


@dataclass
class Rig:
    fake: FakeRplidar
    odometry: SimOdometry
    daemon: DaemonProcess
    client: zenoh.Session
    collector: Collector


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    tmp = tmp_path_factory.mktemp("odometry-e2e")
    link = tmp / "lidar"
    world, motion = sim_world_and_motion(SCENARIO, 0)
    sensor = dataclasses.replace(SENSORS["rplidar"])
    fake = FakeRplidar(Simulator(world, motion, sensor, seed=0), link=link, history=600)
    fake.start()
    extra = '[odometry]\nsource = "zenoh"\n'
    try:
        # The base starts publishing before the first pose: the daemon fuses from its start.
        with live_daemon(tmp, ROBOT, lidar=str(link), extra=extra, ready=lambda c: True) as live:
            publisher = live.client.declare_publisher(
                KEYS.base_odom, encoding=zenoh.Encoding.APPLICATION_JSON, express=True
            )
            odometry = SimOdometry(fake, publisher.put, rate_hz=50.0, seed=1)
            odometry.start()
            try:
                poll(lambda: live.collector.messages(Pose), timeout_s=20.0)
                yield Rig(fake, odometry, live.daemon, live.client, live.collector)
            finally:
                odometry.stop()
                publisher.undeclare()
    finally:
        fake.stop()


def sim_time_of(fake: FakeRplidar, pose: Pose) -> float | None:
    """The simulation time of the revolution a pose was computed from (its first beam)."""
    stamp_mono_s = pose.stamp_ns / 1e9 - (time.time() - time.monotonic())
    history = fake.streamed()
    best = min(history, key=lambda s: abs(fake.wall_time(s.start_s) - stamp_mono_s))
    if abs(fake.wall_time(best.start_s) - stamp_mono_s) > 0.03:
        return None
    return best.start_s


def status(rig: Rig) -> Status:
    ((ok, message),) = query(rig.client, KEYS.status)
    assert ok and isinstance(message, Status)
    return message


class TestFusion:
    def test_odometry_is_ok_and_fused(self, rig: Rig) -> None:
        """With the base publishing, status says odometry ok and counts fused scans; poses say
        "fused"; the samples arrive within milliseconds of their stamps."""
        poll(lambda: status(rig).odometry.fused >= 10, timeout_s=10.0)
        odometry = status(rig).odometry
        assert odometry.state == "ok" and odometry.key == KEYS.base_odom
        assert odometry.accepted > 20 and odometry.dropped == 0
        assert 0.0 <= odometry.age_s < 0.5
        assert abs(odometry.latency_s) < 0.1
        sources = {p.source for p in rig.collector.messages(Pose)[-10:]}
        assert "fused" in sources

    def test_spin_at_1_2_rad_s_tracks_the_truth(self, rig: Rig) -> None:
        """Through the 360° spin in place at 1.2 rad/s and on into the aisle, the rotation over
        every 1 s window matches the simulator's truth to within 1° (mean and 95th percentile
        printed)."""
        scenario = make_scenario(SCENARIO, 0)
        ((spin_start, spin_end), *_) = scenario.intervals("spins")
        poll(lambda: rig.fake.streamed()[-1].start_s > spin_end + 1.5, timeout_s=30.0)
        motion = rig.fake.simulator.trajectory
        timed = [
            (t, p)
            for p in rig.collector.messages(Pose)
            if not p.discontinuity and (t := sim_time_of(rig.fake, p)) is not None
        ]
        timed = [(t, p) for t, p in timed if spin_start - 0.5 <= t <= spin_end + 1.5]
        assert len(timed) > 40, "poses through the spin"
        errors_deg: list[float] = []
        fast_rates: list[float] = []
        for (t0, p0), (t1, p1) in itertools.pairwise(timed[::10]):  # ~1 s apart at 10 Hz
            if not 0.8 <= t1 - t0 <= 1.2:
                continue
            truth = motion.pose_at(t0).between(motion.pose_at(t1))
            est = Pose2(p0.x, p0.y, p0.theta).between(Pose2(p1.x, p1.y, p1.theta))
            errors_deg.append(math.degrees(abs(truth.theta_rad - est.theta_rad)))
            fast_rates.append(abs(truth.theta_rad) / (t1 - t0))
        assert len(errors_deg) >= 4 and max(fast_rates) > 1.0, "windows at spinning speed"
        mean_deg = statistics.fmean(errors_deg)
        p95_deg = percentile(errors_deg, 0.95)
        print(
            f"\nspin at up to 1.2 rad/s, odometry fused: rotation error over 1 s windows "
            f"mean {mean_deg:.3f}°, p95 {p95_deg:.3f}°, max {max(errors_deg):.3f}° "
            f"(n={len(errors_deg)}, peak true rate {max(fast_rates):.2f} rad/s)"
        )
        assert mean_deg <= 1.0
        assert p95_deg <= 2.0


class TestLosingTheOdometry:
    def test_stopped_base_turns_stale_and_poses_go_on(self, rig: Rig) -> None:
        """The base stops publishing: status says stale within about a second, poses keep
        coming from the lidar alone; when it resumes, state is ok again and fusion resumes."""
        rig.odometry.paused.set()
        stopped = time.monotonic()
        poll(lambda: status(rig).odometry.state == "stale", timeout_s=3.0)
        assert time.monotonic() - stopped < 2.5  # stale_s = 0.5 s, status reacts at 20 Hz
        since = time.monotonic()
        time.sleep(1.5)
        poses = rig.collector.messages(Pose, since)
        assert len(poses) >= 8, "poses keep coming without odometry"
        assert all(p.source != "fused" for p in poses)
        assert all(math.isfinite(v) for p in poses for v in (p.x, p.y, p.theta))
        stale_fused = status(rig).odometry.fused
        published = rig.collector.messages(Status, since)
        assert any(s.odometry.state == "stale" for s in published)

        rig.odometry.paused.clear()
        poll(lambda: status(rig).odometry.state == "ok", timeout_s=3.0)
        poll(lambda: status(rig).odometry.fused > stale_fused, timeout_s=5.0)
