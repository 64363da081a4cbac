"""The daemon end to end: a subprocess on a fake RPLIDAR pty, watched over real Zenoh sessions.

One daemon and one fake device serve the whole module (starting them is the slow part); the
tests run in file order and the device unplug test comes last.
"""

from __future__ import annotations

import itertools
import math
import os
import re
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from _support import (
    DaemonProcess,
    FakeRig,
    client_session,
    daemon_config,
    fake_rig,
    poll,
    query,
    scan_of,
    zenoh_cli,
    zenoh_cli_get,
)
from support import SHIPPED_KERNELS, free_port

from daemon.service import SET_POSE_REPLY_S
from estimator.types import Pose2
from protocol import Corners, ErrorReply, Pose, SetPoseReply, Status, robot_keys

KEYS = robot_keys("r1")


Rig = FakeRig


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    tmp = tmp_path_factory.mktemp("e2e")
    # The daemon as shipped, compiled kernels included (the other tests' run the numpy ones).
    with fake_rig(tmp, "r1", extra="[daemon]\npoints_hz = 2.0", env=SHIPPED_KERNELS) as rig:
        yield rig


def as_pose2(pose: Pose) -> Pose2:
    return Pose2(pose.x, pose.y, pose.theta)


class TestStream:
    def test_liveliness_token_is_declared(self, rig: Rig) -> None:
        """A liveliness get finds robots/r1/lidarloc/alive while the daemon runs."""
        replies = rig.client.liveliness().get("robots/*/lidarloc/alive", timeout=5.0)
        assert [str(r.ok.key_expr) for r in replies if r.ok] == [KEYS.alive]

    def test_poses_at_scan_rate_follow_the_truth(self, rig: Rig) -> None:
        """Over a stretch of motion, poses arrive at ~10 Hz and their motion matches the truth.

        The window starts once the simulated robot moves; the relative motion between its first
        and last pose, and the path length, are compared with the simulator's robot poses.
        """
        sim = rig.fake.simulator

        def moving() -> bool:
            history = rig.fake.history
            return bool(history) and sim.trajectory.velocity_at(history[-1].start_s)[0] > 0.3

        poll(moving, timeout_s=20.0)
        since = time.monotonic()
        time.sleep(4.0)  # collect: the subscriber runs meanwhile
        poses = [p for p in rig.collector.messages(Pose, since) if not p.discontinuity]
        rate_hz = (len(poses) - 1) / ((poses[-1].stamp_ns - poses[0].stamp_ns) / 1e9)
        assert 9.0 < rate_hz < 11.0
        assert all(b.seq > a.seq for a, b in itertools.pairwise(poses))

        truth = [sim.truth_robot_pose(scan_of(rig.fake, p).start_s) for p in poses]
        # Path length over every 5th pose (0.5 s): long enough steps that per-scan jitter of a
        # few cm does not dominate, short enough to follow the turns.
        est_xy = [(p.x, p.y) for p in poses[::5]]
        truth_xy = [(t.x_m, t.y_m) for t in truth[::5]]
        path_truth = sum(math.dist(a, b) for a, b in itertools.pairwise(truth_xy))
        path_est = sum(math.dist(a, b) for a, b in itertools.pairwise(est_xy))
        assert path_truth > 0.5, "the robot should have moved in the window"
        assert path_est == pytest.approx(path_truth, rel=0.15)

        rel_truth = truth[0].between(truth[-1])
        rel_est = as_pose2(poses[0]).between(as_pose2(poses[-1]))
        error_m = math.dist((rel_truth.x_m, rel_truth.y_m), (rel_est.x_m, rel_est.y_m))
        assert error_m < 0.05 * path_truth + 0.05
        assert abs(math.remainder(rel_truth.theta_rad - rel_est.theta_rad, math.tau)) < 0.05

    def test_every_pose_is_finite_and_well_formed(self, rig: Rig) -> None:
        """No NaN, theta wrapped to (−π, π], a symmetric 3×3 covariance, frame odom."""
        for pose in rig.collector.messages(Pose):
            values = [pose.x, pose.y, pose.theta, pose.vx, pose.vy, pose.omega, *pose.covariance]
            assert all(math.isfinite(v) for v in values)
            assert -math.pi < pose.theta <= math.pi
            cov = pose.covariance
            assert (cov[1], cov[2], cov[5]) == (cov[3], cov[6], cov[7])
            assert pose.frame == "odom"

    def test_corners_carry_the_lines_and_a_few_times_a_second_the_points(self, rig: Rig) -> None:
        """Every corners message has its scan's lines; about `points_hz` (2 here) a second carry
        the scan's points, thinned to at most 360, all finite; the lines lie on those points."""
        since = time.monotonic()
        time.sleep(3.0)
        corners = rig.collector.messages(Corners, since)
        assert len(corners) >= 15
        assert sum(1 for c in corners if c.lines) >= 0.8 * len(corners)
        with_points = [c for c in corners if c.points]
        # 2 Hz over 3 s: 6 nominal; a loaded machine delays scans but never adds any.
        assert 2 <= len(with_points) <= 8
        for c in with_points:
            assert 50 <= len(c.points) <= 360
            xy = np.array(c.points)
            assert np.all(np.isfinite(xy)) and np.all(np.hypot(xy[:, 0], xy[:, 1]) < 13.0)
            for s in c.lines:
                for end in ((s.x1, s.y1), (s.x2, s.y2)):
                    # (within the deskew: lines come from points corrected for the motion)
                    assert np.min(np.hypot(*(xy - end).T)) < 0.25, (end, c.seq)

    def test_status_is_published_and_queryable(self, rig: Rig) -> None:
        """Status arrives at ~1 Hz; a query answers it at once; the counters move."""
        since = time.monotonic()
        poll(lambda: len(rig.collector.messages(Status, since)) >= 2, timeout_s=5.0)
        ((ok, status),) = query(rig.client, KEYS.status)
        assert ok and isinstance(status, Status)
        assert status.state == "ok"
        assert status.scan_rate_hz == pytest.approx(10.0, rel=0.25)  # a loaded 2-core CI box
        assert status.counters.scans > 10 and status.counters.frames_good > 1000
        assert status.counters.poses > 10 and status.counters.bad_checksum == 0
        assert status.device.startswith("rplidar:")

    def test_pose_is_queryable(self, rig: Rig) -> None:
        """A get on the pose key answers the latest pose."""
        ((ok, pose),) = query(rig.client, KEYS.pose)
        assert ok and isinstance(pose, Pose) and pose.robot == "r1"

    def test_zenoh_cli_decodes_a_pose(self, rig: Rig) -> None:
        """The `zenoh` tool with the shipped loopback client config reads a pose as JSON."""
        cli = zenoh_cli()
        if cli is None:
            pytest.skip("the zenoh CLI (zenoh-cli, a test dependency) is not installed")
        pose = zenoh_cli_get(cli, rig.endpoint, KEYS.pose, "json")
        assert pose["kind"] == "pose" and pose["robot"] == "r1" and math.isfinite(pose["x"])


class TestSetPose:
    def test_set_pose_moves_the_pose(self, rig: Rig) -> None:
        """After set_pose the next pose is there (flagged discontinuity); poses go on from it."""
        # Taken before the query: the reply comes once the first pose from there is published.
        since = time.monotonic()
        ((ok, reply),) = query(rig.client, KEYS.set_pose, b'{"x": 10.0, "y": -3.0, "theta": 7.0}')
        assert ok and isinstance(reply, SetPoseReply)
        assert reply.theta == pytest.approx(math.remainder(7.0, math.tau))
        poll(lambda: len(rig.collector.messages(Pose, since)) >= 5, timeout_s=5.0)
        after = rig.collector.messages(Pose, since)
        jump = next(p for p in after if p.discontinuity)
        assert (jump.x, jump.y) == pytest.approx((10.0, -3.0), abs=0.15)
        later = after[-1]
        assert math.dist((later.x, later.y), (10.0, -3.0)) < 1.0

    def test_a_pose_read_right_after_the_reply_is_the_new_one(self, rig: Rig) -> None:
        """The reply comes once the pose is in effect: it says `applied` and the `seq` of the
        first pose from there, and a pose query sent at once returns that pose or a later one,
        at the new place. Five times, each to a new place 20 m from the last."""
        for k in range(5):
            x_m, y_m = (-20.0 if k % 2 else 20.0), 5.0 * k
            request = f'{{"x": {x_m}, "y": {y_m}, "theta": 0.5}}'.encode()
            ((ok, reply),) = query(rig.client, KEYS.set_pose, request)
            assert ok and isinstance(reply, SetPoseReply) and reply.applied, reply
            ((ok, pose),) = query(rig.client, KEYS.pose)
            assert ok and isinstance(pose, Pose)
            assert pose.seq >= reply.seq >= 0
            # 20 m from the previous place: only a pose from the new one is within 2 m.
            assert math.dist((pose.x, pose.y), (x_m, y_m)) < 2.0, (k, pose, reply)
            if pose.seq == reply.seq:  # the very first pose from there
                assert pose.discontinuity
                assert (pose.x, pose.y) == pytest.approx((x_m, y_m), abs=0.15)

    @pytest.mark.parametrize(
        "payload",
        [
            b'{"x": 1, "y": 2}',
            b'{"x": "1", "y": 2, "theta": 0}',
            b'{"x": 1e12, "y": 0, "theta": 0}',
            b'{"x": NaN, "y": 0, "theta": 0}',
            b"not json",
            b"",
            b'{"x": 1, "y": 2, "theta": 0, "pad": "' + b"a" * 10000 + b'"}',
        ],
        ids=["missing", "wrong-type", "huge", "nan", "garbage", "empty", "oversized"],
    )
    def test_bad_payload_gets_an_error_and_changes_nothing(self, rig: Rig, payload: bytes) -> None:
        """A bad set_pose request gets one error reply and the pose stream does not jump."""
        # The daemon's pose now, asked (the last one the subscriber holds may still be from
        # before the previous test's set_pose: its reply comes once the pose is in effect, not
        # once every subscriber has it), and only the poses after it.
        ((ok, before),) = query(rig.client, KEYS.pose)
        assert ok and isinstance(before, Pose)
        ((ok, reply),) = query(rig.client, KEYS.set_pose, payload)
        assert not ok and isinstance(reply, ErrorReply) and reply.error

        def newer() -> list[Pose]:
            return [p for p in rig.collector.messages(Pose) if p.seq > before.seq]

        poll(lambda: len(newer()) >= 3, timeout_s=5.0)
        after = newer()
        assert not any(p.discontinuity for p in after)
        assert math.dist((after[0].x, after[0].y), (before.x, before.y)) < 1.0


class TestDevice:
    def test_unplug_is_reported_and_replug_recovers(self, rig: Rig) -> None:
        """Unplugged: status says no_device within 1 s. Replugged: poses resume, flagged; the
        reconnects leak neither file descriptors nor threads."""
        pid = rig.daemon.proc.pid
        fds_before, threads_before = open_fds(pid), threads(pid)
        rig.fake.unplug()
        unplugged = time.monotonic()
        no_device = poll(
            lambda: next(
                (s for s in rig.collector.messages(Status, unplugged) if s.state == "no_device"),
                None,
            ),
            timeout_s=3.0,
        )
        assert no_device.last_error
        assert time.monotonic() - unplugged < 1.5
        time.sleep(1.0)  # stay unplugged over a few reconnect attempts
        ((ok, status),) = query(rig.client, KEYS.status)
        assert ok and status.state == "no_device" and status.counters.device_errors >= 1

        rig.fake.replug()
        replugged = time.monotonic()
        first = poll(
            lambda: next(iter(rig.collector.messages(Pose, replugged)), None), timeout_s=5.0
        )
        assert first.discontinuity
        assert time.monotonic() - replugged < 2.0
        poll(
            lambda: any(ok and m.state == "ok" for ok, m in query(rig.client, KEYS.status)),
            timeout_s=3.0,
        )
        ((_, status),) = query(rig.client, KEYS.status)
        assert status.counters.device_opens >= 2
        assert open_fds(pid) == fds_before
        # No thread more than before (one may have ended: the kernels' loader, which can
        # outlive the first pose while it loads the rest).
        assert not Counter(threads(pid)) - Counter(threads_before), threads(pid)


def test_set_pose_without_scans_is_answered_within_the_bound(tmp_path: Path) -> None:
    """With no scan flowing (the device is absent) set_pose still gets its reply, after the
    daemon's bound (SET_POSE_REPLY_S): `applied` false, `seq` -1 (it applies at the next scan)."""
    port = free_port()
    absent = tmp_path / "no-lidar"
    daemon = DaemonProcess(tmp_path, "r9", daemon_config("r9", port, port=str(absent)))
    client = client_session(f"tcp/127.0.0.1:{port}")
    try:
        keys = robot_keys("r9")
        poll(lambda: any(ok for ok, _ in query(client, keys.status)), timeout_s=20.0)
        sent = time.monotonic()
        ((ok, reply),) = query(client, keys.set_pose, b'{"x": 1.0, "y": 2.0, "theta": 0.0}')
        waited_s = time.monotonic() - sent
        assert ok and isinstance(reply, SetPoseReply), reply
        assert (reply.applied, reply.seq, reply.x, reply.y) == (False, -1, 1.0, 2.0)
        # Not before the bound (it did wait for a scan), and well within the query's 5 s.
        assert SET_POSE_REPLY_S <= waited_s < SET_POSE_REPLY_S + 3.0, waited_s
        ((ok, status),) = query(client, keys.status)
        assert ok and status.state == "no_device"
    finally:
        client.close()
        rc = daemon.stop()
    assert rc == 0, daemon.logs()[-3000:]


def open_fds(pid: int) -> int:
    return len(os.listdir(f"/proc/{pid}/fd"))


# Zenoh's runtime pools (acc-N, app-N, net-N, rx-N, tx-N) grow with the links clients open and
# shrink when idle threads time out, on their own schedule: not the daemon's threads to count.
ZENOH_POOL_THREAD = re.compile(r"(acc|app|net|rx|tx)-\d+")


def threads(pid: int) -> list[str]:
    """The OS names of the process's threads less Zenoh's runtime pools, sorted: the reader,
    the worker, the main thread and whatever Python or the libraries start (a reconnect that
    leaks shows here)."""
    task = Path(f"/proc/{pid}/task")
    names = [(task / tid / "comm").read_text().strip() for tid in os.listdir(task)]
    return sorted(name for name in names if not ZENOH_POOL_THREAD.fullmatch(name))
