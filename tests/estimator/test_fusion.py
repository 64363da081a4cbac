"""Wheel odometry fused with the lidar when the wheels are wrong: the fusion must not make the
estimate worse than the lidar alone (wheels that report a reversing robot driving forward, as
FR079's do, or that keep disagreeing), and its learnt noise says how far the wheels are trusted."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from synthetic_scenes import Walls, make_scan, room

from drivers.carmen import iter_log, read_relations
from estimator.metrics import score
from estimator.odometry import OdometryTrack
from estimator.robust import RobustEstimator
from estimator.types import Pose2

PERIOD_NS = 100_000_000  # 10 Hz


def _hall() -> Walls:
    """A 2.4 m wide hall with door recesses every 3 m on alternating sides: its axis is seen,
    but weakly (the recesses' ends only)."""
    walls: Walls = []
    for k, x in enumerate(np.arange(-10.0, 10.0, 3.0).tolist()):
        y, s = (1.2, 1.0) if k % 2 else (-1.2, -1.0)
        walls += [(x, y, x + 2.0, y), (x + 2.0, y, x + 2.0, y + 0.3 * s)]
        walls += [(x + 2.0, y + 0.3 * s, x + 3.0, y + 0.3 * s), (x + 3.0, y + 0.3 * s, x + 3.0, y)]
        walls += [(x, -y, x + 3.0, -y)]
    return walls


def _drive(
    walls: Walls, steps: list[Pose2], wheel_steps: list[Pose2], fused: bool
) -> tuple[list[float], RobustEstimator]:
    """Drive the true `steps` (laser frame, one per 0.1 s scan) while the wheels report
    `wheel_steps`; the position error of every pose, and the estimator."""
    est = RobustEstimator()
    truth, wheels = Pose2(2.0, 0.1, 0.0), Pose2()
    est.reset(truth)
    track = OdometryTrack()
    errors = []
    for i, (step, wheel_step) in enumerate(zip(steps, wheel_steps, strict=True)):
        truth, wheels = truth.compose(step), wheels.compose(wheel_step)
        track.add(i * PERIOD_NS, wheels)
        rng = np.random.default_rng(i)
        scan = make_scan(
            walls, truth, n_beams=180, fov_rad=math.pi, stamp_ns=i * PERIOD_NS, rng=rng
        )
        e = est.update(scan, track if fused else None)
        assert e.pose.is_finite() and np.all(np.isfinite(e.covariance))
        errors.append(math.hypot(e.pose.x_m - truth.x_m, e.pose.y_m - truth.y_m))
    return errors, est


@pytest.mark.parametrize("speed_mps", [0.5, 1.0])
def test_wheels_that_report_reversing_as_forward_do_not_carry_the_pose(speed_mps: float) -> None:
    """The robot drives forward, then reverses down a hall whose axis the scan sees only weakly;
    the wheels (an unsigned encoder) report the reversing as forward motion. The lidar's step
    off the wheels is not taken for a wrong minimum once the wheels have shown they disagree:
    the fused pose follows the lidar, within a few centimetres of the truth (it followed the
    wheels before, metres off), and no worse than the lidar alone."""
    v = speed_mps * PERIOD_NS * 1e-9
    steps = [Pose2()] + [Pose2(0.05, 0.0, 0.0)] * 5 + [Pose2(-v, 0.0, 0.0)] * 34
    wheel_steps = [Pose2(abs(s.x_m), 0.0, 0.0) for s in steps]
    fused, est = _drive(_hall(), steps, wheel_steps, fused=True)
    alone, _ = _drive(_hall(), steps, wheel_steps, fused=False)
    print(f"max error: fused {max(fused):.3f} m, lidar alone {max(alone):.3f} m")
    assert max(fused) < 0.1
    assert max(fused) <= max(alone) + 0.01
    assert est._odometry_noise[0] > 5.0  # the wheels' translation is trusted less


def test_wheels_that_agree_are_trusted_more_than_the_model() -> None:
    """Wheels that agree with the lidar (exact here) are trusted more than the default model
    says (learnt noise well below 1, the lidar's own variance taken out of the disagreement),
    though never beyond what the lidar can confirm; a single scan's disagreement (a slip of
    15 cm) raises it at once, and then it decays back."""
    steps = [Pose2()] + [Pose2(0.03, 0.0, 0.02)] * 25
    _, est = _drive(room(), steps, steps, fused=True)
    assert np.all(est._odometry_noise < 0.5)
    assert np.all(est._odometry_noise >= est.params.motion.odometry_noise_floor)
    slipped = [*steps, Pose2(0.18, 0.0, 0.02), *[Pose2(0.03, 0.0, 0.02)] * 40]
    wheel_steps = [*steps, Pose2(0.03, 0.0, 0.02), *[Pose2(0.03, 0.0, 0.02)] * 40]
    errors, est = _drive(room(), slipped, wheel_steps, fused=True)
    assert max(errors) < 0.02  # the lidar's answer is kept through the slip
    assert est._odometry_noise[0] < 2.0  # and 40 scans later the wheels are trusted again


@pytest.mark.data
def test_fr079_reversing_with_forward_wheels_is_no_worse_fused(carmen_dir: Path) -> None:
    """FR079 around t = 1505–1525 s: the robot reverses down a corridor while its wheel
    odometry says it drives forward. Fused, the local relations there are no worse than the
    lidar alone's (before the wheels' disagreement was learnt and the lidar's own guess could
    compete, they were 0.5–0.8 m off)."""
    log = carmen_dir / "fr079" / "fr079.clf.gz"
    items = [it for it in iter_log(log) if 1490.0 <= it.stamp_s <= 1525.0]
    relations = read_relations(carmen_dir / "fr079" / "fr079.relations")
    means = {}
    for fused in (False, True):
        est = RobustEstimator()
        track: OdometryTrack | None = None
        stamps, poses = [], []
        for it in items:
            if fused:
                mount = it.laser_offset or Pose2()
                track = track if track is not None else OdometryTrack(mount=mount)
                track.add(it.scan.stamp_ns, it.odom_robot)
            e = est.update(it.scan, track)
            stamps.append(it.stamp_s)
            poses.append((e.pose.x_m, e.pose.y_m, e.pose.theta_rad))
        local, _, _ = score(np.array(stamps), np.array(poses), relations)
        assert local.n >= 20
        means[fused] = (local.trans_m.mean, local.rot_deg.mean)
    print(f"FR079 1490–1525 s, local: lidar alone {means[False]}, fused {means[True]}")
    assert means[True][0] <= 1.1 * means[False][0]
    assert means[True][1] <= 1.1 * means[False][1]
