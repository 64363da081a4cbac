"""RobustEstimator on synthetic scenes with exact truth: motion, stillness, corridors, seams,
motion distortion and bad scans."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from synthetic_scenes import cast, corridor, make_scan, polygon, pose_error, room

from estimator import make_estimator
from estimator.odometry import OdometryTrack
from estimator.robust import RobustEstimator
from estimator.scan import Scan
from estimator.types import Pose2, PoseEstimate

PERIOD_NS = 100_000_000  # 10 Hz


def run(walls, poses, **scan_kw) -> list[PoseEstimate]:  # type: ignore[no-untyped-def]
    """Feed the scans seen from `poses` (world) and return the estimates."""
    est = RobustEstimator()
    est.reset(poses[0])
    rng = np.random.default_rng(42)
    return [
        est.update(make_scan(walls, p, stamp_ns=i * PERIOD_NS, rng=rng, **scan_kw))
        for i, p in enumerate(poses)
    ]


def assert_sane(e: PoseEstimate) -> None:
    assert e.pose.is_finite()
    assert np.all(np.isfinite(e.covariance))
    assert np.allclose(e.covariance, e.covariance.T)
    assert np.all(np.linalg.eigvalsh(e.covariance) >= -1e-12)
    assert all(math.isfinite(v) for v in e.velocity)
    assert math.isfinite(e.residual_m)


@pytest.mark.parametrize(
    "step",
    [Pose2(0.05, 0.0, 0.0), Pose2(0.0, 0.0, math.radians(4.0)), Pose2(0.04, 0.01, 0.03)],
    ids=["translation", "rotation", "both"],
)
def test_known_motion_in_a_room_is_recovered(step: Pose2) -> None:
    """Pure translation, pure rotation and both: 40 noisy scans end within 3 cm and 0.5°."""
    poses = [Pose2(-1.0, 0.0, 0.2)]
    for _ in range(40):
        poses.append(poses[-1].compose(step))
    estimates = run(room(), poses, n_beams=360, fov_rad=math.pi * 1.5, noise_m=0.01)
    for e in estimates:
        assert e.updated
        assert_sane(e)
    dt, dr = pose_error(poses[-1], estimates[-1].pose)
    assert dt < 0.03
    assert dr < math.radians(0.5)


def test_a_still_robot_does_not_drift() -> None:
    """100 noisy scans from one pose: the keyframe holds, the pose stays within 5 mm / 0.05°."""
    poses = [Pose2(0.5, 0.5, 1.0)] * 100
    estimates = run(room(), poses, n_beams=360, fov_rad=math.pi, noise_m=0.01)
    for e in estimates:
        dt, dr = pose_error(poses[0], e.pose)
        assert dt < 0.005
        assert dr < math.radians(0.05)


def test_a_corridor_is_flagged_degenerate_and_keeps_the_predicted_motion() -> None:
    """Between two parallel walls nothing fixes the axis: the estimate says so, its covariance
    is large along the corridor, and the position along it follows the constant velocity
    instead of sticking."""
    step = Pose2(0.05, 0.0, 0.0)
    poses = [Pose2(0.0, 0.2, 0.0), Pose2(0.05, 0.2, 0.0)]
    walls = corridor()
    est = RobustEstimator()
    est.reset(poses[0])
    # Two scans in a room-like end section give the motion; then the corridor only.
    box = [*walls, (-1.0, -1.0, -1.0, 1.0)]
    est.update(make_scan(box, poses[0], n_beams=360, fov_rad=2 * math.pi, stamp_ns=0))
    est.update(make_scan(box, poses[1], n_beams=360, fov_rad=2 * math.pi, stamp_ns=PERIOD_NS))
    for i in range(2, 20):
        poses.append(poses[-1].compose(step))
        scan = make_scan(walls, poses[-1], n_beams=180, fov_rad=math.pi, stamp_ns=i * PERIOD_NS)
        e = est.update(scan)
        assert_sane(e)
        assert e.degenerate
        assert e.covariance[0, 0] > 100 * e.covariance[1, 1]
    dt, dr = pose_error(poses[-1], e.pose)
    assert abs(e.pose.y_m - poses[-1].y_m) < 0.01
    assert dr < math.radians(0.3)
    assert dt < 0.05  # along the axis: the prediction, not stuck at the start (0.9 m away)


def test_a_full_turn_scan_with_a_seam_registers() -> None:
    """360° beams starting mid-wall (the seam): motion through the room is still tracked."""
    poses = [Pose2(0.0, 0.0, 0.0)]
    for _ in range(30):
        poses.append(poses[-1].compose(Pose2(0.04, 0.0, math.radians(2.0))))
    walls = polygon((-3.0, -2.0), (4.0, -2.0), (4.0, 3.0), (-3.0, 3.0))
    estimates = run(walls, poses, n_beams=400, fov_rad=2 * math.pi, start_rad=0.0, noise_m=0.005)
    dt, dr = pose_error(poses[-1], estimates[-1].pose)
    assert all(e.updated for e in estimates)
    assert dt < 0.02
    assert dr < math.radians(0.3)
    assert estimates[-1].corners_seen == 4


def sweep_scan(walls, start: Pose2, velocity: tuple[float, float, float], stamp_ns: int) -> Scan:  # type: ignore[no-untyped-def]
    """A rotating lidar's scan: beam i is taken at τ_i, from the pose the robot has then."""
    n, sweep_s = 360, 0.1
    angles = np.arange(n) * (2 * math.pi / n)
    tau = np.arange(n) * (sweep_s / n)
    ranges = np.empty(n)
    vx, vy, w = velocity
    for i in range(n):
        at = start.compose(Pose2(vx * tau[i], vy * tau[i], w * tau[i]))
        ranges[i] = cast(walls, at, angles[i : i + 1], 30.0)[0]
    return Scan.from_ranges(stamp_ns, angles, ranges, time_offsets_s=tau)


def test_motion_distortion_is_corrected_with_the_beam_times() -> None:
    """Turning at 1 rad/s, a 10 Hz sweep bends by 0.1 rad; with per-beam times the error stays
    small, and far smaller than when the same scans are treated as instantaneous."""
    velocity = (0.3, 0.0, 1.0)
    walls = room()
    errors = {}
    for deskewed in (True, False):
        est = RobustEstimator()
        pose = Pose2(-1.0, 0.0, 0.0)
        est.reset(pose)
        truth, found = [], []
        for i in range(25):
            scan = sweep_scan(walls, pose, velocity, i * PERIOD_NS)
            if not deskewed:
                scan = Scan(scan.stamp_ns, scan.angles_rad, scan.ranges_m, scan.valid)
            found.append(est.update(scan).pose)
            truth.append(pose)
            pose = pose.compose(Pose2(0.03, 0.0, 0.1))
        # The motion from scan 5 to the last: by then the velocity, and so the deskew, is known
        # (the first scans, and their keyframe, are bent before any velocity is).
        errors[deskewed] = pose_error(truth[5].between(truth[-1]), found[5].between(found[-1]))
    assert errors[True][0] < 0.03
    assert errors[True][1] < math.radians(0.5)
    assert errors[True][1] < 0.3 * errors[False][1]


def bad_scans() -> dict[str, Scan]:
    n = 360
    angles = np.linspace(-math.pi / 2, math.pi / 2, n)
    one_wall = cast([(3.0, -20.0, 3.0, 20.0)], Pose2(), angles, 30.0)
    return {
        "empty": Scan.from_ranges(0, np.zeros(0), np.zeros(0)),
        "nan": Scan(0, angles, np.full(n, np.nan), np.ones(n, bool)),
        "inf": Scan(0, angles, np.full(n, np.inf), np.ones(n, bool)),
        "zeros": Scan(0, angles, np.zeros(n), np.ones(n, bool)),
        "max-range": Scan.from_ranges(0, angles, np.full(n, 30.0), max_range_m=30.0),
        "one wall": Scan.from_ranges(0, angles, one_wall),
        "identical points": Scan(0, np.zeros(n), np.full(n, 2.0), np.ones(n, bool)),
        "few points": Scan.from_ranges(0, angles[:5], np.full(5, 2.0)),
        "nan angles": Scan(0, np.full(n, np.nan), np.full(n, 2.0), np.ones(n, bool)),
    }


@pytest.mark.parametrize("name", list(bad_scans()))
def test_bad_scans_never_raise_nor_give_nan(name: str) -> None:
    """Each bad scan, first or amid good ones, gives a finite pose flagged not updated."""
    bad = bad_scans()[name]
    walls = room()
    est = RobustEstimator()
    e = est.update(bad)
    assert not e.updated
    assert_sane(e)
    est.update(make_scan(walls, Pose2(), stamp_ns=0))
    est.update(make_scan(walls, Pose2(0.05, 0, 0), stamp_ns=PERIOD_NS))
    bad_later = Scan(2 * PERIOD_NS, bad.angles_rad, bad.ranges_m, bad.valid)
    e = est.update(bad_later)
    assert not e.updated
    assert_sane(e)
    assert e.covariance[0, 0] >= 0.1  # inflated: the pose is a prediction
    # and tracking resumes afterwards
    e = est.update(make_scan(walls, Pose2(0.15, 0, 0), stamp_ns=3 * PERIOD_NS))
    assert e.updated
    assert pose_error(Pose2(0.15, 0, 0), e.pose)[0] < 0.02


def test_reset_continues_from_the_given_pose() -> None:
    """After reset(pose), the next scan's pose is that pose, whatever came before."""
    walls = room()
    est = make_estimator("robust")
    for i in range(5):
        est.update(make_scan(walls, Pose2(0.1 * i, 0, 0), stamp_ns=i * PERIOD_NS))
    est.reset(Pose2(10.0, -2.0, 1.0))
    e = est.update(make_scan(walls, Pose2(0.5, 0, 0), stamp_ns=5 * PERIOD_NS))
    assert pose_error(Pose2(10.0, -2.0, 1.0), e.pose)[0] < 1e-9
    e = est.update(make_scan(walls, Pose2(0.55, 0, 0), stamp_ns=6 * PERIOD_NS))
    expected = Pose2(10.0, -2.0, 1.0).compose(Pose2(0.05, 0.0, 0.0))
    assert pose_error(expected, e.pose)[0] < 0.01


def test_estimates_report_corners_time_and_velocity() -> None:
    """Corners come out in the laser frame with match flags, the estimator's own time and a
    velocity in the laser frame."""
    walls = polygon((-3.0, -2.0), (4.0, -2.0), (4.0, 3.0), (-3.0, 3.0))
    poses = [Pose2(0.02 * i, 0.0, 0.0) for i in range(6)]
    estimates = run(walls, poses, n_beams=360, fov_rad=2 * math.pi)
    last = estimates[-1]
    assert last.corners_seen == 4 == len(last.corners)
    assert last.corners_matched >= 2
    assert all(0 < c.angle_rad <= math.pi / 2 + 1e-9 for c in last.corners)
    assert last.compute_s > 0
    assert last.velocity[0] == pytest.approx(0.2, abs=0.02)  # 2 cm per 0.1 s


def test_wheel_odometry_fills_the_corridor_axis_that_constant_velocity_misses() -> None:
    """In a corridor (whose axis only the prediction fills) the robot speeds up: with the
    wheel odometry the position along the axis follows; with constant velocity it lags."""
    walls = corridor()
    box = [*walls, (-1.0, -1.0, -1.0, 1.0)]
    start = Pose2(0.0, 0.2, 0.0)
    ends = {}
    for use_odometry in (False, True):
        est = RobustEstimator()
        est.reset(start)
        track = OdometryTrack()
        poses = [start, start.compose(Pose2(0.05, 0.0, 0.0))]
        for i, p in enumerate(poses):
            track.add(i * PERIOD_NS, p)
        est.update(make_scan(box, poses[0], n_beams=360, fov_rad=2 * math.pi, stamp_ns=0))
        est.update(make_scan(box, poses[1], n_beams=360, fov_rad=2 * math.pi, stamp_ns=PERIOD_NS))
        for i in range(2, 20):
            step = Pose2(0.05 + 0.01 * i, 0.0, 0.0)  # accelerating
            poses.append(poses[-1].compose(step))
            track.add(i * PERIOD_NS, poses[-1])
            scan = make_scan(walls, poses[-1], n_beams=180, fov_rad=math.pi, stamp_ns=i * PERIOD_NS)
            e = est.update(scan, track if use_odometry else None)
            assert_sane(e)
            assert e.odometry_fused == use_odometry
            assert e.degenerate
        ends[use_odometry] = pose_error(poses[-1], e.pose)[0]
    assert ends[True] < 0.02
    assert ends[False] > 0.5  # constant velocity misses the acceleration along the axis
    # Odometry that does not cover the scan's time is not used: the estimator carries on alone.
    est = RobustEstimator()
    est.reset(start)
    stale = OdometryTrack()
    stale.add(0, start)
    stale.add(PERIOD_NS // 5, start)  # 80 ms before the next scan: too old to extrapolate
    est.update(make_scan(box, start, stamp_ns=0), stale)
    e = est.update(make_scan(box, start, stamp_ns=PERIOD_NS), stale)
    assert_sane(e)
    assert e.updated and not e.odometry_fused and pose_error(start, e.pose)[0] < 0.01


def test_finish_builds_the_keyframe_index_early_and_changes_nothing() -> None:
    """`finish()` does after an update the work the next update would do first (a new
    keyframe's index): the poses are the same, bit for bit, whether a caller calls it or not."""
    poses = [Pose2(-1.0, 0.0, 0.2)]
    for _ in range(30):
        poses.append(poses[-1].compose(Pose2(0.06, 0.0, 0.04)))
    rng = np.random.default_rng(7)
    scans = [
        make_scan(room(), p, stamp_ns=i * PERIOD_NS, rng=rng, n_beams=360, noise_m=0.01)
        for i, p in enumerate(poses)
    ]
    lazy, eager = RobustEstimator(), RobustEstimator()
    built_early = 0
    for s in scans:
        a, b = lazy.update(s), eager.update(s)
        eager.finish()
        kf = eager._keyframe
        built_early += kf is not None and kf._index is not None
        assert (a.pose, a.covariance.tolist()) == (b.pose, b.covariance.tolist())
    assert built_early == len(scans)  # every keyframe's index was ready before its first use


def test_beam_times_from_a_clock_gone_wrong_are_not_used_for_deskew() -> None:
    """Beam times a second or more from the stamp (a replay squeezed in time, a device clock
    resynchronising) are no sweep: the scan is taken as instantaneous, exactly as if it had no
    beam times, instead of its points being moved by kilometres."""
    walls = room()
    still = [
        sweep_scan(walls, Pose2(0.1 * k, 0.0, 0.0), (0.0, 0.0, 0.0), k * 100_000_000)
        for k in range(4)
    ]
    bad = [dataclasses.replace(s, time_offsets_s=s.time_offsets_s * 1e5) for s in still]
    plain = [dataclasses.replace(s, time_offsets_s=None) for s in still]
    with_bad, without = RobustEstimator(), RobustEstimator()
    for b, p in zip(bad, plain, strict=True):
        est_b, est_p = with_bad.update(b), without.update(p)
        assert est_b.updated and est_b.pose == est_p.pose
        assert np.all(np.abs(est_b.lines) < 20.0)
