"""The wheels' noise model and the drift their learnt scale adds to the published covariance.

A differential drive's increment is uncertain along its path (scale, slip) and across it by the
heading error accrued on the way, which is therefore correlated with the final heading's; the
scale's error accumulates with the signed motion the wheels carried, not the distance driven."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from estimator.covariance import rotate_covariance
from estimator.odometry import OdometryNoise
from estimator.robust import ODOMETRY_SCALE_RATE, Prediction, RobustEstimator
from estimator.types import Pose2

finite = st.floats(-3.0, 3.0, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(finite, finite, st.floats(-math.pi, math.pi))
def test_every_increment_gets_a_symmetric_positive_definite_covariance(
    x_m: float, y_m: float, theta_rad: float
) -> None:
    cov = OdometryNoise().covariance(Pose2(x_m, y_m, theta_rad))
    assert np.allclose(cov, cov.T, atol=0.0)
    assert np.linalg.eigvalsh(cov).min() > 0.0


def test_a_straight_increment_is_sure_across_its_path_and_couples_it_with_the_heading() -> None:
    noise = OdometryNoise()
    d = 0.5
    cov = noise.covariance(Pose2(d, 0.0, 0.0))
    along = noise.floor_m + noise.sigma_m_per_m * d
    across = noise.floor_m + noise.sigma_across_m_per_m * d
    path = noise.sigma_rad_per_m * d  # the heading's error accrued on the way
    assert cov[0, 0] == pytest.approx(along**2)
    assert cov[1, 1] == pytest.approx(across**2 + (d / 2 * path) ** 2)
    assert cov[1, 1] < 0.2 * cov[0, 0]
    assert cov[2, 2] == pytest.approx((noise.floor_rad + path) ** 2)
    # Driving forward, a heading error to the left has put the robot to the left: positive.
    assert cov[1, 2] == pytest.approx(d / 2 * path**2)
    assert cov[0, 2] == pytest.approx(0.0, abs=1e-18)
    # Backwards, the same error puts it to the right.
    assert noise.covariance(Pose2(-d, 0.0, 0.0))[1, 2] == pytest.approx(-d / 2 * path**2)


@settings(max_examples=200, deadline=None)
@given(st.floats(0.01, 2.0), st.floats(-math.pi, math.pi), st.floats(-0.5, 0.5))
def test_the_covariance_turns_with_the_direction_of_travel(
    d_m: float, bearing_rad: float, theta_rad: float
) -> None:
    """The same increment driven in another direction of the start frame (a base driving
    sideways from the laser's view, a mounted laser) has the same covariance, turned."""
    noise = OdometryNoise()
    ahead = noise.covariance(Pose2(d_m, 0.0, theta_rad))
    turned = Pose2(d_m * math.cos(bearing_rad), d_m * math.sin(bearing_rad), theta_rad)
    assert noise.covariance(turned) == pytest.approx(
        rotate_covariance(ahead, bearing_rad), abs=1e-15
    )


def _drift_after(steps: list[Pose2], gain: np.ndarray | None) -> np.ndarray:
    """The scale drift's covariance after the wheels carried `steps` from the origin."""
    est = RobustEstimator()
    est._odometry_scale_var[:] = (1e-4, 1e-4)  # the scale known to 1 %, both components
    pred = Prediction(Pose2(), Pose2(), Pose2(), None, np.eye(3), np.eye(3), True)
    pose = Pose2()
    drift = np.zeros((3, 3))
    for step in steps:
        pose = pose.compose(step)
        drift = est._drift_cov(step, pred, pose.theta_rad, gain).copy()
    return drift


def _ar1_variance(motion: list[float], var: float) -> float:
    """Var(Σ e_k m_k) for an AR(1) error e of variance `var` and coefficient 1 − the scale's
    learning rate: σ² Σ_i Σ_j ρ^|i−j| m_i m_j, written out."""
    rho = 1.0 - ODOMETRY_SCALE_RATE
    m = np.array(motion)
    k = np.arange(m.size)
    return float(var * m @ (rho ** np.abs(k[:, None] - k[None, :])) @ m)


def test_the_scale_drift_grows_with_the_net_motion_the_wheels_carried() -> None:
    out = [Pose2(0.1, 0.0, 0.0)] * 50
    back = [Pose2(-0.1, 0.0, 0.0)] * 50
    straight = _drift_after(out + out, np.eye(3))
    out_and_back = _drift_after(out + back, np.eye(3))
    # Exactly the AR(1) error's variance, along the path, none across it.
    assert straight[0, 0] == pytest.approx(_ar1_variance([0.1] * 100, 1e-4))
    assert out_and_back[0, 0] == pytest.approx(_ar1_variance([0.1] * 50 + [-0.1] * 50, 1e-4))
    assert straight[1, 1] == pytest.approx(0.0, abs=1e-12)
    # Out and back, the scale error undoes on the way back what it did on the way out, but
    # for the part of it that changed meanwhile: less than straight on (the distance's
    # measure, unsigned, said the same for both).
    assert out_and_back[0, 0] < 0.65 * straight[0, 0]
    # Turning left then right: the rotation scale's error cancels the same way.
    left, right = [Pose2(0.0, 0.0, 0.05)] * 30, [Pose2(0.0, 0.0, -0.05)] * 30
    assert _drift_after(left + right, np.eye(3))[2, 2] == pytest.approx(
        _ar1_variance([0.05] * 30 + [-0.05] * 30, 1e-4)
    )
    assert (
        _drift_after(left + right, np.eye(3))[2, 2] < 0.65 * _drift_after(left + left, None)[2, 2]
    )
    # Where the scan alone decided the motion, the wheels' scale did not make it.
    assert np.allclose(_drift_after(out + out, np.zeros((3, 3))), 0.0)
    # Carried only along the path (a corridor's axis): the drift grows there only.
    along = np.diag([1.0, 0.0, 0.0])
    assert _drift_after(out + out, along)[0, 0] == pytest.approx(straight[0, 0])
    assert _drift_after([Pose2(0.0, 0.1, 0.0)] * 100, along)[1, 1] == pytest.approx(0.0)


def test_the_scale_drift_stays_a_covariance_when_the_heading_turns() -> None:
    """A loop driven by the wheels: the 2×2 block stays positive semi-definite throughout."""
    est = RobustEstimator()
    est._odometry_scale_var[:] = (1e-4, 1e-4)
    pred = Prediction(Pose2(), Pose2(), Pose2(), None, np.eye(3), np.eye(3), True)
    pose = Pose2()
    rng = np.random.default_rng(3)
    for k in range(400):
        est._odometry_scale_var[0] = 1e-4 * (1.0 + 0.5 * math.sin(k / 7.0))  # σ² learnt anew
        step = Pose2(float(rng.uniform(-0.05, 0.15)), 0.0, float(rng.uniform(-0.1, 0.1)))
        pose = pose.compose(step)
        drift = est._drift_cov(step, pred, pose.theta_rad, np.eye(3))
        assert np.linalg.eigvalsh(drift[:2, :2]).min() >= -1e-15
        assert drift[2, 2] >= 0.0
