"""Warehouse tracking on the simulator's named scenarios, truth-scored: fast turns and spins,
the featureless corridor, wheel odometry fused (the figures of `lidarloc bench tracking`)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from daemon.benchmarks.tracking_bench import consistency, track_scenario, window_errors
from drivers.sim.scenarios import make_scenario
from estimator.odometry import ABSURD, DUPLICATE, NON_FINITE, OUT_OF_ORDER, OdometryTrack
from estimator.robust import RobustEstimator
from estimator.types import Pose2


@pytest.mark.parametrize(
    ("name", "duration_s", "min_windows"),
    [
        # A 360° spin in place in the warehouse, the first thing the route does.
        ("warehouse-turns", 9.0, 30),
        # A 180° spin between two bare walls: all a 360° scan needs is not to renew its
        # keyframe for turning (each would add its error).
        ("corridor", 22.0, 20),
    ],
)
def test_spins_at_1_2_rad_s_keep_the_rotation(
    name: str, duration_s: float, min_windows: int
) -> None:
    """Spins at 1.2 rad/s (1.5 rad/s²) on the 10 Hz RPLIDAR, 7° of distortion within a sweep:
    over 1 s windows the rotation error is at most 0.1° on average and never above 1°, lidar
    alone."""
    scenario = make_scenario(name)
    run = track_scenario(scenario, "lidar", duration_s=duration_s)
    _, rot, t = window_errors(run, 1.0)
    spin = scenario.mask("spins", t) & scenario.mask("spins", t + 1.0)
    assert spin.sum() >= min_windows
    print(f"{name} spin rotation, 1 s windows: mean {rot[spin].mean():.3f}°, max {rot.max():.3f}°")
    assert rot[spin].mean() <= 0.1
    assert rot.max() <= 1.0


def test_turns_at_1_rad_s_keep_the_rotation() -> None:
    """The warehouse route's turns at every aisle end (1.0 rad/s, 1.5 rad/s²) on the 10 Hz
    RPLIDAR, lidar alone: at most 0.1° per 1 s window on average, never above 1°. The
    deskew's velocity is carried to the sweep's middle by the sustained acceleration
    (`ConstantVelocity.sweep_velocity`); taken from the last interval as it was, it lags a
    turn's ramp by one to two sweeps, and the turns measured 0.101°."""
    scenario = make_scenario("warehouse-turns")
    run = track_scenario(scenario, "lidar")
    _, rot, t = window_errors(run, 1.0)
    turns = scenario.mask("turns", t) & scenario.mask("turns", t + 1.0)
    assert turns.sum() >= 20
    print(f"turn rotation, 1 s windows: mean {rot[turns].mean():.3f}°, max {rot.max():.3f}°")
    assert rot[turns].mean() <= 0.1
    assert rot.max() <= 1.0


def test_a_featureless_corridor_invents_no_motion() -> None:
    """Two bare walls: lidar alone cannot see the axis. The estimate never moves faster than
    the true top speed + 20 %, says `degenerate`, and its covariance grows to cover the error;
    fused with the wheels it follows the robot down the corridor."""
    scenario = make_scenario("corridor")
    lidar = track_scenario(scenario, "lidar", duration_s=16.0)
    fused = track_scenario(scenario, "fused", duration_s=16.0)
    dt = np.diff(lidar.stamps_s)
    true_speed = np.hypot(*np.diff(lidar.truth[:, :2], axis=0).T) / dt
    for run in (lidar, fused):
        speed = np.hypot(*np.diff(run.poses[:, :2], axis=0).T) / dt
        assert speed.max() <= 1.2 * true_speed.max()
    assert lidar.degenerate > 0.8 * len(lidar.stamps_s)
    assert consistency(lidar) >= 0.9
    end_lidar = math.dist(lidar.truth[-1, :2], lidar.poses[-1, :2])
    end_fused = math.dist(fused.truth[-1, :2], fused.poses[-1, :2])
    assert end_lidar > 10.0  # the robot drove 20 m the lidar could not see
    assert end_fused < 0.05 * 20.0  # the wheels' 2 % scale error, no more
    assert fused.fused >= len(fused.stamps_s) - 3  # all but the first scans (no odometry yet)


def test_fused_beats_lidar_alone_over_one_second() -> None:
    """Turns and aisles with the wheels fused: the 1 s motion error is below lidar alone's
    and the wheel odometry's, in translation and rotation."""
    scenario = make_scenario("warehouse-turns")
    figures = {}
    for mode in ("lidar", "fused", "wheels"):
        trans, rot, _ = window_errors(track_scenario(scenario, mode, duration_s=32.0), 1.0)
        figures[mode] = (trans.mean(), rot.mean())
    print(figures)
    assert figures["fused"][0] < min(figures["lidar"][0], figures["wheels"][0])
    assert figures["fused"][1] < min(figures["lidar"][1], figures["wheels"][1])


def _scan_of(walls, pose: Pose2, stamp_ns: int):  # type: ignore[no-untyped-def]
    from synthetic_scenes import make_scan

    return make_scan(walls, pose, n_beams=360, fov_rad=2 * math.pi, stamp_ns=stamp_ns)


def _still_wheels(n: int, period_ns: int) -> OdometryTrack:
    track = OdometryTrack()
    for i in range(2 * n + 2):
        track.add(i * period_ns // 2, Pose2())
    return track


def test_a_view_the_keyframe_does_not_explain_is_rejected_when_the_wheels_disagree() -> None:
    """The wheels say the robot stands still; then the scan shows something the keyframe does
    not explain (a crowd, a pallet put down in front of the sensor): the lidar's answer
    disagrees with the wheels and matched poorly, so it is rejected for that scan and the
    odometry carries the pose."""
    from synthetic_scenes import polygon, room

    est = RobustEstimator()
    period_ns = 100_000_000
    track = _still_wheels(5, period_ns)
    for i in range(4):
        e = est.update(_scan_of(room(), Pose2(), i * period_ns), track)
        assert not e.lidar_rejected and e.odometry_fused == (i > 0)  # the first: no motion yet
    blocked = [*room(), *polygon((0.6, -0.5), (0.9, -0.5), (0.9, 0.5), (0.6, 0.5))]
    blocked += polygon((-0.9, -0.5), (-0.6, -0.5), (-0.6, 0.5), (-0.9, 0.5))
    e = est.update(_scan_of(blocked, Pose2(0.0, 0.0, 0.3), 4 * period_ns), track)
    assert e.lidar_rejected and e.odometry_fused
    assert math.hypot(e.pose.x_m, e.pose.y_m) < 0.01 and abs(e.pose.theta_rad) < 0.01
    assert np.all(np.isfinite(e.covariance))


def test_wheels_that_slip_do_not_override_a_clear_view() -> None:
    """The wheels say still, but the room plainly moved 0.15 m (the robot was pushed, or its
    wheels slipped): the scan matches the keyframe well and nothing near the wheels' answer
    fits as well, so the lidar's answer is kept."""
    from synthetic_scenes import room

    est = RobustEstimator()
    period_ns = 100_000_000
    track = _still_wheels(5, period_ns)
    for i in range(4):
        est.update(_scan_of(room(), Pose2(), i * period_ns), track)
    e = est.update(_scan_of(room(), Pose2(0.15, 0.0, 0.0), 4 * period_ns), track)
    assert not e.lidar_rejected and e.updated
    assert e.pose.x_m == pytest.approx(0.15, abs=0.01)


def test_odometry_that_cannot_be_fused_is_counted_and_dropped() -> None:
    """Out of order, duplicated, absurd jumps and non-finite poses are dropped with a reason;
    a clock that jumps back by more than a second restarts the track."""
    track = OdometryTrack()
    assert track.add(1_000_000_000, Pose2()) is None
    assert track.add(1_020_000_000, Pose2(0.02, 0.0, 0.0)) is None
    assert track.add(1_020_000_000, Pose2(0.02, 0.0, 0.0)) == DUPLICATE
    assert track.add(1_010_000_000, Pose2(0.01, 0.0, 0.0)) == OUT_OF_ORDER
    assert track.add(1_040_000_000, Pose2(5.0, 0.0, 0.0)) == ABSURD  # 250 m/s
    assert track.add(1_040_000_000, Pose2(math.nan, 0.0, 0.0)) == NON_FINITE
    assert track.add(1_040_000_000, Pose2(0.04, 0.0, 0.0)) is None
    assert dict(track.dropped) == {DUPLICATE: 1, OUT_OF_ORDER: 1, ABSURD: 1, NON_FINITE: 1}
    inc = track.laser_between(1_000_000_000, 1_030_000_000)
    assert inc is not None and inc.x_m == pytest.approx(0.03)
    assert track.add(10_000_000, Pose2()) is None  # the clock jumped back 1 s: restarted
    assert track.restarts == 1 and len(track) == 1
    assert track.laser_between(1_000_000_000, 1_030_000_000) is None


def test_the_track_answers_for_the_mounted_laser() -> None:
    """A laser mounted 0.3 m ahead of the base: a spin in place of the base moves the laser on
    a circle, and the track says so."""
    track = OdometryTrack(mount=Pose2(0.3, 0.0, 0.0))
    for i in range(11):
        track.add(i * 10_000_000, Pose2(0.0, 0.0, 0.1 * i))
    inc = track.laser_between(0, 100_000_000)
    assert inc is not None
    expected = Pose2(0.3, 0.0, 0.0).inverse().compose(Pose2(0, 0, 1.0)).compose(Pose2(0.3, 0, 0))
    assert (inc.x_m, inc.y_m, inc.theta_rad) == pytest.approx(
        (expected.x_m, expected.y_m, expected.theta_rad)
    )
    motion = track.laser_motion_during(0, np.array([0.05, 0.1]))
    assert motion is not None
    assert motion[1] == pytest.approx([expected.x_m, expected.y_m, expected.theta_rad])


def test_fused_beats_the_wheels_between_racks() -> None:
    """The rack aisle (uprights only, a few points each): the lidar's rotation per keyframe
    (about 0.09°) is worse than these wheels' on a straight, and fused rotation was worse
    than the wheels alone (0.138° against 0.080°) while the learnt noise could not go below
    the default model's. Learnt from the lidar alone's disagreement less its own variance, the
    wheels are trusted as much as they deserve: fused beats the wheels on both axes."""
    scenario = make_scenario("racks")
    figures = {}
    for mode in ("fused", "wheels"):
        trans, rot, _ = window_errors(track_scenario(scenario, mode), 1.0)
        figures[mode] = (trans.mean(), rot.mean())
    print(figures)
    assert figures["fused"][0] < figures["wheels"][0]
    assert figures["fused"][1] < figures["wheels"][1]


def test_fused_covariance_with_people_crossing_is_consistent() -> None:
    """People crossing the staging area, the wheels fused: the share of poses whose true error
    lies inside the published 95 % ellipse is that of a consistent covariance (it was 86 %:
    the wheels' learnt scale, trusted scan after scan, drifts the same way every scan, which
    a chain of keyframe covariances cannot say, and is now added as its own term)."""
    run = track_scenario(make_scenario("people"), "fused")
    inside = consistency(run)
    print(f"inside the 95 % ellipse: {inside:.1%}")
    assert 0.90 <= inside <= 0.99
