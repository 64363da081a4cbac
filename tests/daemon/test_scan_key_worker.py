"""The worker's side of the `scan` key, in process with a real worker thread: pacing by the
scans' own stamps at `scan_hz`, the full scan after its pose, and no NaN or infinity on the wire
whatever the driver's scan holds (bad beams become 0.0, no return; pointless beams are left out)."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest
from _support import poll
from test_worker import ScriptedEstimator

from daemon.frames import MountTransform
from daemon.slot import LatestSlot
from daemon.worker import Worker, scan_message
from estimator.scan import Scan
from estimator.types import Pose2
from protocol import Codec, Corners, Pose
from protocol.messages import MAX_SCAN_BEAMS
from protocol.messages import Scan as ScanMessage

BEAMS = 360


def driver_scan(seq: int, stamp_ns: int) -> Scan:
    angles = -np.radians(np.arange(BEAMS, dtype=np.float64))
    ranges = 1.0 + 0.01 * np.arange(BEAMS)
    offsets = np.linspace(0.0, 0.099, BEAMS)
    return Scan.from_ranges(stamp_ns, angles, ranges, time_offsets_s=offsets, seq=seq)


def run(
    scan_hz: float,
    stamps_s: list[float],
    nan_at: frozenset[int] = frozenset(),
    estimator: ScriptedEstimator | None = None,
    fail_scan_at: frozenset[int] = frozenset(),
) -> tuple[list[Pose], list[ScanMessage], Worker]:
    """Feed scans stamped `stamps_s` through a real worker thread; (poses, scans) published.
    Publishing the scans of `fail_scan_at` (scan seqs) raises, as a broken link might."""
    poses: list[Pose] = []
    scans: list[ScanMessage] = []
    order: list[str] = []

    def on_pose(pose: Pose, corners: Corners) -> None:
        poses.append(pose)
        order.append("pose")

    def on_scan(message: ScanMessage) -> None:
        if message.scan_seq in fail_scan_at:
            raise RuntimeError("the scan's publisher broke")
        scans.append(message)
        order.append("scan")

    stop = threading.Event()
    slot: LatestSlot[Scan] = LatestSlot()
    worker = Worker(
        "w1",
        estimator or ScriptedEstimator(nan_at=set(nan_at)),  # type: ignore[arg-type]
        slot,
        MountTransform(Pose2()),
        on_pose,
        stop,
        publish_scan=on_scan,
        scan_hz=scan_hz,
    )
    thread = threading.Thread(target=worker.run)
    thread.start()
    try:
        for i, t in enumerate(stamps_s):
            handled = len(poses) + worker.errors
            slot.put(driver_scan(i, round(t * 1e9)))
            poll(lambda h=handled: len(poses) + worker.errors > h, timeout_s=5.0)
    finally:
        stop.set()
        slot.close()
        thread.join(2.0)
    # Each scan follows its own pose: the pose is never delayed by the scan.
    for k, what in enumerate(order):
        if what == "scan":
            assert order[k - 1] == "pose"
    return poses, scans, worker


def jittered(n: int, rate_hz: float, jitter_s: float, seed: int = 0) -> list[float]:
    rng = np.random.default_rng(seed)
    return list(100.0 + np.arange(n) / rate_hz + rng.uniform(-jitter_s, jitter_s, n))


def test_at_the_lidars_rate_every_scan_goes_whatever_the_jitter() -> None:
    """scan_hz = 10 of a 10 Hz lidar whose stamps jitter by ±20 ms: every scan is sent, with
    its pose's seq and stamp."""
    poses, scans, _ = run(10.0, jittered(30, 10.0, 0.02))
    assert len(scans) == len(poses) == 30
    for pose, scan in zip(poses, scans, strict=True):
        assert (scan.seq, scan.stamp_ns, scan.scan_seq) == (pose.seq, pose.stamp_ns, pose.scan_seq)
        assert scan.beams == BEAMS and scan.sweep_s == pytest.approx(0.099)


@pytest.mark.parametrize(("lidar_hz", "scan_hz"), [(10.0, 4.0), (40.0, 10.0), (10.0, 2.5)])
def test_never_more_than_scan_hz_by_the_scans_stamps(lidar_hz: float, scan_hz: float) -> None:
    stamps = jittered(int(4 * lidar_hz), lidar_hz, 0.2 / lidar_hz, seed=int(scan_hz))
    _, scans, _ = run(scan_hz, stamps)
    t = np.array([s.stamp_ns for s in scans]) / 1e9
    span_s = stamps[-1] - stamps[0]
    assert len(scans) <= span_s * scan_hz + 1.5
    assert len(scans) >= 0.8 * span_s * scan_hz
    assert np.diff(t).min() >= 0.5 / scan_hz - 1e-9  # never two within half a period


def test_off_sends_nothing() -> None:
    poses, scans, _ = run(0.0, jittered(10, 10.0, 0.0))
    assert len(poses) == 10 and scans == []


def test_a_scan_whose_pose_is_refused_is_not_sent() -> None:
    """A non-finite estimate publishes no pose, so no scan claims that pose's seq."""
    poses, scans, worker = run(10.0, jittered(5, 10.0, 0.0), nan_at=frozenset({2}))
    assert worker.errors == 1
    assert [s.scan_seq for s in scans] == [p.scan_seq for p in poses] == [0, 1, 3, 4]


def test_a_stamp_going_back_starts_the_pacing_afresh() -> None:
    """A device reopened on another clock origin: scans flow again at once, not after the
    old clock's due time."""
    stamps = [*jittered(10, 10.0, 0.0), *(50.0 + np.arange(10) / 10.0)]
    _, scans, _ = run(5.0, stamps)
    later = [s for s in scans if s.stamp_ns < 60e9]
    assert len(later) >= 4  # 1 s at 5 Hz


def test_bad_beams_become_no_return_and_the_message_encodes() -> None:
    """NaN, inf, negative or absurd ranges, and beams the driver marked invalid, go as 0.0;
    a beam with a NaN angle is left out; the message encodes on both wires."""
    angles = np.radians([0.0, -1.0, -2.0, -3.0, -4.0, -5.0, -6.0, -7.0])
    angles[6] = math.nan
    ranges = np.array([1.0, math.nan, math.inf, -2.0, 5000.0, 0.01, 3.0, 4.0])
    valid = np.array([True, True, True, True, True, False, True, True])
    intensities = np.array([10.0, math.nan, 3.0, 4.0, 5.0, 6.0, 7.0, math.inf])
    scan = Scan(1, angles, ranges, valid, intensities=intensities, max_range_m=math.inf, seq=9)
    message = scan_message("w1", 3, 1, scan)
    got_a = np.frombuffer(message.angles_rad, "<f4")
    got_r = np.frombuffer(message.ranges_m, "<f4")
    got_i = np.frombuffer(message.intensities, "<f4")
    keep = [0, 1, 2, 3, 4, 5, 7]
    np.testing.assert_allclose(got_a, angles[keep], rtol=1e-6)
    np.testing.assert_array_equal(got_r, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 4.0])
    np.testing.assert_array_equal(got_i, [10.0, 0.0, 3.0, 4.0, 5.0, 6.0, 0.0])
    assert message.range_max_m == 0.0  # unknown (not finite): 0
    for wire in ("json", "msgpack"):
        codec = Codec(wire)  # type: ignore[arg-type]
        assert codec.decode(codec.encode(message), codec.encoding) == message


def test_a_huge_scan_is_thinned_to_fit() -> None:
    n = 3 * MAX_SCAN_BEAMS + 5
    scan = Scan.from_ranges(1, np.linspace(-3.0, 3.0, n), np.full(n, 2.0))
    message = scan_message("w1", 0, 1, scan)
    assert MAX_SCAN_BEAMS // 2 < message.beams <= MAX_SCAN_BEAMS


def test_a_failing_scan_costs_nothing_but_that_scan() -> None:
    """Publishing a scan that raises is counted and logged; the poses go on, unflagged, and the
    estimator is not reset (the scan is extra, the pose is what the robot needs)."""
    est = ScriptedEstimator()
    poses, scans, worker = run(
        10.0, jittered(6, 10.0, 0.0), estimator=est, fail_scan_at=frozenset({2, 3})
    )
    assert len(poses) == 6 and not any(p.discontinuity for p in poses)
    assert [s.scan_seq for s in scans] == [0, 1, 4, 5]
    assert worker.scan_errors == 2 and worker.errors == 0
    assert est.resets == []
