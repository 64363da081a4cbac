"""The worker's guarantees, with an estimator that misbehaves on purpose.

The estimator here is a scripted stand-in (the real one is tested in tests/estimator); what is
under test is the worker: no NaN is ever published, a failing scan costs one pose and nothing
else, set_pose and gaps restart the estimator and flag the next pose.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest
from _support import poll

from daemon.frames import MountTransform
from daemon.slot import LatestSlot
from daemon.worker import SetPoseTicket, Worker
from estimator.odometry import OdometryTrack
from estimator.scan import Scan
from estimator.types import Pose2, PoseEstimate
from protocol import Codec, Corners, Pose

ORIGIN = Pose2()


class ScriptedEstimator:
    """Moves 0.1 m per scan along x; scans whose seq is in `nan_at` or `raise_at` misbehave."""

    def __init__(self, nan_at: set[int] = frozenset(), raise_at: set[int] = frozenset()) -> None:
        self.pose = Pose2()
        self.resets: list[Pose2] = []
        self.nan_at, self.raise_at = nan_at, raise_at
        self._fresh = True
        self.published: list[tuple[Pose, Corners]] = []  # the worker's output, when watched
        self.finished_after: list[int] = []  # poses already published at each finish()

    def update(self, scan: Scan, odometry: OdometryTrack | None = None) -> PoseEstimate:
        if scan.seq in self.raise_at:
            raise RuntimeError("boom")
        if not self._fresh:
            self.pose = self.pose.compose(Pose2(0.1, 0.0, 0.0))
        self._fresh = False
        if scan.seq in self.nan_at:
            return PoseEstimate(scan.stamp_ns, Pose2(math.nan, 0.0, 0.0))
        cov = np.eye(3) * 1e-4
        return PoseEstimate(scan.stamp_ns, self.pose, velocity=(1.0, 0.0, 0.0), covariance=cov)

    def finish(self) -> None:
        self.finished_after.append(len(self.published))
        time.sleep(0.005)  # the leftover work takes time

    def reset(self, pose: Pose2 = ORIGIN) -> None:
        self.pose = pose
        self.resets.append(pose)
        self._fresh = True


def scan(seq: int) -> Scan:
    return Scan.from_ranges(seq * 100_000_000, np.zeros(4), np.ones(4), seq=seq)


@pytest.fixture
def published() -> list[tuple[Pose, Corners]]:
    return []


def run_worker(
    estimator: ScriptedEstimator,
    published: list[tuple[Pose, Corners]],
    items: list[tuple[Scan, bool]],
    mount: Pose2 = ORIGIN,
    before: list[Pose2] | None = None,
) -> Worker:
    """Feed `items` one by one through a real worker thread and wait until each is handled."""
    stop = threading.Event()
    slot: LatestSlot[Scan] = LatestSlot()
    worker = Worker(
        "t", estimator, slot, MountTransform(mount), lambda p, c: published.append((p, c)), stop
    )
    for pose in before or []:
        worker.request_set_pose(pose)
    thread = threading.Thread(target=worker.run)
    thread.start()
    try:
        for value, gap in items:
            handled = len(published) + worker.errors
            slot.put(value, discontinuity=gap)
            poll(lambda h=handled: len(published) + worker.errors > h, timeout_s=5.0)
    finally:
        stop.set()
        slot.close()
        thread.join(2.0)
    return worker


class TestWorker:
    def test_a_nan_pose_is_never_published(self, published: list[tuple[Pose, Corners]]) -> None:
        """A non-finite estimate is dropped, the estimator restarts from the last good pose and
        the next pose is flagged; every published message encodes (no NaN anywhere)."""
        est = ScriptedEstimator(nan_at={2})
        worker = run_worker(est, published, [(scan(i), False) for i in range(5)])
        poses = [p for p, _ in published]
        assert [p.scan_seq for p in poses] == [0, 1, 3, 4]
        assert [p.discontinuity for p in poses] == [False, False, True, False]
        assert est.resets[-1] == Pose2(0.1, 0.0, 0.0)
        assert worker.errors == 1
        codec = Codec()
        for pose, corners in published:
            codec.encode(pose)
            codec.encode(corners)

    def test_leftover_work_runs_after_the_pose_is_out(
        self, published: list[tuple[Pose, Corners]]
    ) -> None:
        """What an update leaves for later (a new keyframe's index) runs once per scan after
        its pose is published, and counts in the estimator's time."""
        est = ScriptedEstimator()
        est.published = published
        worker = run_worker(est, published, [(scan(i), False) for i in range(3)])
        assert est.finished_after == [1, 2, 3]
        assert len(worker.compute_s) == 3 and min(worker.compute_s) >= 0.005

    def test_an_exception_costs_one_pose(self, published: list[tuple[Pose, Corners]]) -> None:
        """An estimator exception on one scan is counted; the stream goes on, flagged once."""
        worker = run_worker(
            ScriptedEstimator(raise_at={1}), published, [(scan(i), False) for i in range(4)]
        )
        assert [p.scan_seq for p, _ in published] == [0, 2, 3]
        assert [p.discontinuity for p, _ in published] == [False, True, False]
        assert worker.errors == 1 and "boom" in worker.last_error

    def test_gap_restarts_from_the_last_pose(self, published: list[tuple[Pose, Corners]]) -> None:
        """After a device gap the pose continues from where it was, flagged discontinuity."""
        run_worker(
            ScriptedEstimator(),
            published,
            [(scan(0), False), (scan(1), False), (scan(2), True), (scan(3), False)],
        )
        poses = [p for p, _ in published]
        assert [p.discontinuity for p in poses] == [False, False, True, False]
        assert poses[2].x == pytest.approx(poses[1].x)  # continues, no jump
        assert poses[3].x == pytest.approx(poses[1].x + 0.1)

    def test_set_pose_with_a_mount(self, published: list[tuple[Pose, Corners]]) -> None:
        """set_pose puts the robot (not the laser) at the pose, whatever the mount."""
        target = Pose2(5.0, -2.0, 1.0)
        run_worker(
            ScriptedEstimator(),
            published,
            [(scan(0), False)],
            mount=Pose2(0.3, 0.1, math.pi),
            before=[target],
        )
        pose = published[0][0]
        assert (pose.x, pose.y, pose.theta) == pytest.approx((5.0, -2.0, 1.0))
        assert pose.discontinuity

    def test_set_pose_tickets_settle_with_their_first_pose(
        self, published: list[tuple[Pose, Corners]]
    ) -> None:
        """A request's ticket settles once the first pose from there is published, with that
        pose's seq (and it is `latest_pose` by then); a request replaced before any scan took it
        settles as superseded; one whose scan failed is applied at the next scan instead."""
        stop = threading.Event()
        slot: LatestSlot[Scan] = LatestSlot()
        settled: list[tuple[int | None, bool, int | None]] = []
        worker = Worker(
            "t",
            ScriptedEstimator(raise_at={2}),
            slot,
            MountTransform(ORIGIN),
            lambda p, c: published.append((p, c)),
            stop,
        )

        def on_done(ticket: SetPoseTicket) -> None:
            latest = worker.latest_pose
            settled.append((ticket.seq, ticket.superseded, latest.seq if latest else None))

        old = worker.request_set_pose(Pose2(5.0, 0.0, 0.0), on_done)
        first = worker.request_set_pose(Pose2(7.0, 0.0, 0.0), on_done)
        assert old.done.is_set() and old.superseded and old.seq is None
        assert not first.done.is_set()
        thread = threading.Thread(target=worker.run)
        thread.start()
        try:
            for k in (0, 1):
                slot.put(scan(k))
                poll(lambda k=k: len(published) > k, timeout_s=5.0)
            assert first.done.is_set() and (first.seq, first.superseded) == (0, False)
            assert published[0][0].x == pytest.approx(7.0) and published[0][0].discontinuity
            again = worker.request_set_pose(Pose2(9.0, 0.0, 0.0), on_done)
            slot.put(scan(2))  # its update raises: no pose, the request waits for the next
            poll(lambda: worker.errors == 1, timeout_s=5.0)
            assert not again.done.is_set()
            slot.put(scan(3))
            poll(lambda: again.done.is_set(), timeout_s=5.0)
        finally:
            stop.set()
            slot.close()
            thread.join(2.0)
        pose = published[-1][0]
        assert again.seq == pose.seq == 2 and pose.x == pytest.approx(9.0) and pose.discontinuity
        # Settled in order, each when its pose was already the latest one.
        assert settled == [(None, True, None), (0, False, 0), (2, False, 2)]
