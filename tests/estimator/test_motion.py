"""The constant-velocity model's sweep velocity: a velocity measured over an interval is that of
its middle, and the deskew wants the sweep's; the sustained acceleration carries it there."""

from __future__ import annotations

import math

import pytest

from estimator.motion import ConstantVelocity, SustainedAcceleration
from estimator.params import MotionParams
from estimator.types import Pose2

PERIOD_NS = 100_000_000  # 10 Hz
PERIOD_S = PERIOD_NS * 1e-9


def _spun_up(alpha_rps2: float, n: int, w0_rps: float = 0.0) -> tuple[ConstantVelocity, float]:
    """A model fed n scans of a spin accelerating at `alpha_rps2` from `w0_rps` (each increment
    the exact rotation over its interval); returns it and the last stamp's time (s)."""
    model = ConstantVelocity(MotionParams())
    for k in range(n):
        t0, t1 = (k - 1) * PERIOD_S, k * PERIOD_S
        turned = w0_rps * (t1 - t0) + 0.5 * alpha_rps2 * (t1 * t1 - t0 * t0) if k else 0.0
        model.update(Pose2(0.0, 0.0, turned), k * PERIOD_NS)
    return model, (n - 1) * PERIOD_S


def test_a_steady_acceleration_is_carried_to_the_sweeps_middle() -> None:
    """At 1.5 rad/s² the last interval's mean rate is two intervals behind the next sweep's
    middle (stamped at its first beam, beams over the period): the carried velocity is the
    true mean rate over that sweep, where the plain constant velocity is 0.3 rad/s short."""
    alpha = 1.5
    model, t_last = _spun_up(alpha, 20)  # 3 rad/s by then; the average has forgotten its 0
    stamp_ns = round((t_last + PERIOD_S) * 1e9)
    mean_tau_s = 0.5 * PERIOD_S
    true_mean_rate = alpha * (t_last + PERIOD_S + mean_tau_s)
    assert model.velocity[2] == pytest.approx(true_mean_rate - 2 * alpha * PERIOD_S, abs=1e-9)
    assert model.sweep_velocity(stamp_ns, mean_tau_s)[2] == pytest.approx(true_mean_rate, abs=1e-5)
    # With the scan's own increment (the redeskew): its interval's middle is one behind.
    own = Pose2(0.0, 0.0, alpha * 0.5 * ((t_last + PERIOD_S) ** 2 - t_last**2))
    carried = model.sweep_velocity(stamp_ns, mean_tau_s, own)[2]
    assert carried == pytest.approx(true_mean_rate, abs=1e-5)


def test_a_constant_rate_or_a_wobble_is_not_extrapolated() -> None:
    """A steady turn has no acceleration to carry; changes that flip sign from scan to scan
    (a registration's noise) are not sustained, and the velocity is left as measured."""
    model, t_last = _spun_up(0.0, 6, w0_rps=1.2)
    stamp_ns = round((t_last + PERIOD_S) * 1e9)
    assert model.sweep_velocity(stamp_ns, 0.05) == pytest.approx(model.velocity, abs=1e-12)
    wobbly = ConstantVelocity(MotionParams())
    for k in range(8):
        wobbly.update(Pose2(0.0, 0.0, 0.1 + (0.01 if k % 2 else -0.01)), k * PERIOD_NS)
    assert wobbly.sweep_velocity(8 * PERIOD_NS, 0.05) == wobbly.velocity


def test_a_coast_or_a_reset_forgets_the_acceleration() -> None:
    """A lost scan damps the velocity (not an acceleration of the robot's); a reset forgets."""
    model, t_last = _spun_up(1.5, 6)
    stamp_ns = round((t_last + PERIOD_S) * 1e9)
    assert model.sweep_velocity(stamp_ns, 0.05) != model.velocity
    model.coast(stamp_ns)
    assert model.sweep_velocity(stamp_ns + PERIOD_NS, 0.05) == model.velocity
    # Nor is the step from the damped velocity back to a measured one an acceleration: two
    # measured scans after it give one change (none sustained yet), three give two.
    for k, turned in enumerate((0.25, 0.30), start=1):
        model.update(Pose2(0.0, 0.0, turned), stamp_ns + k * PERIOD_NS)
    assert model.sweep_velocity(stamp_ns + 3 * PERIOD_NS, 0.05) == model.velocity
    model.update(Pose2(0.0, 0.0, 0.35), stamp_ns + 3 * PERIOD_NS)
    assert model.sweep_velocity(stamp_ns + 4 * PERIOD_NS, 0.05)[2] > model.velocity[2]
    model, _ = _spun_up(1.5, 6)
    model.reset()
    assert model.sweep_velocity(stamp_ns, 0.05) == (0.0, 0.0, 0.0)


def test_the_carried_velocity_stays_within_the_robots_limits() -> None:
    """However hard it accelerated, the carried rate and speed never exceed the limits."""
    params = MotionParams()
    model, t_last = _spun_up(30.0, 6)  # 30 rad/s²: implausible, but the limit holds
    w = model.sweep_velocity(round((t_last + PERIOD_S) * 1e9), 0.05)[2]
    assert w == pytest.approx(params.max_yaw_rate_rps)
    fast = ConstantVelocity(params)
    for k in range(6):
        fast.update(Pose2(0.05 * k * k, 0.0, 0.0), k * PERIOD_NS)
    vx, vy, _ = fast.sweep_velocity(6 * PERIOD_NS, 0.05)
    assert math.hypot(vx, vy) <= params.max_speed_mps + 1e-9


def test_the_average_halves_the_past_and_needs_two_changes_of_one_sign() -> None:
    """One change is not yet sustained; two of one sign are, at the average (each new change
    weighs half); a component whose last two changes disagree gives none."""
    acc = SustainedAcceleration()
    acc.add((1.0, -2.0, 0.5))
    assert acc.sustained() == (0.0, 0.0, 0.0)
    acc.add((1.0, -2.0, -0.5))
    assert acc.sustained() == (0.75, -1.5, 0.0)
    acc.add((1.0, 3.0, -0.5))
    assert acc.sustained() == (0.875, 0.0, -0.3125)


def test_the_sweep_is_deskewed_with_its_acceleration_exactly() -> None:
    """A laser spinning up at 1.5 rad/s² (from 0.6 rad/s at the stamp) sees a square room; with
    the sweep's mean rate and its acceleration every point lands where it lies at the stamp
    (a pure turn is exact); with the mean rate alone the middle of the sweep is bent by
    α T² / 8 (0.11°, 5 mm at 3 m)."""
    import numpy as np

    from estimator.deskew import deskew

    alpha, w0, period = 1.5, 0.6, 0.1
    tau = np.linspace(0.0, period, 360, endpoint=False)
    bearing = np.linspace(-math.pi, math.pi, 360, endpoint=False)  # at the stamp's frame
    truth = 3.0 * np.column_stack((np.cos(bearing), np.sin(bearing)))
    turned = w0 * tau + 0.5 * alpha * tau**2  # the laser's heading at each beam
    c, s = np.cos(-turned), np.sin(-turned)
    seen = np.column_stack((c * truth[:, 0] - s * truth[:, 1], s * truth[:, 0] + c * truth[:, 1]))
    mean_rate = w0 + alpha * float(tau.mean())
    exact = deskew(seen, tau, (0.0, 0.0, mean_rate), (0.0, 0.0, alpha))
    assert np.abs(exact - truth).max() < 1e-12
    bent = np.hypot(*(deskew(seen, tau, (0.0, 0.0, mean_rate)) - truth).T)
    assert bent.max() == pytest.approx(3.0 * alpha * period**2 / 8, rel=0.05)
    # No acceleration: the same arithmetic as before it was known (bit for bit).
    assert np.array_equal(
        deskew(seen, tau, (0.1, 0.0, mean_rate), (0.0, 0.0, 0.0)),
        deskew(seen, tau, (0.1, 0.0, mean_rate)),
    )


def test_the_sweep_acceleration_is_the_sustained_one_within_the_limits() -> None:
    model, _ = _spun_up(1.5, 20)
    assert model.sweep_acceleration()[2] == pytest.approx(1.5, abs=1e-4)  # (its average)
    steady, _ = _spun_up(0.0, 6, w0_rps=1.2)
    assert steady.sweep_acceleration() == (0.0, 0.0, 0.0)
    params = MotionParams()
    wild, _ = _spun_up(8.0, 4)  # below the rate limit still, above the acceleration limit
    assert wild.sweep_acceleration()[2] == pytest.approx(params.max_yaw_accel_rps2)
    fast = ConstantVelocity(params)
    for k in range(6):
        fast.update(Pose2(0.05 * k, 0.0, 0.0), k * PERIOD_NS)  # 5 m/s², up to 2.5 m/s
    ax, ay, _ = fast.sweep_acceleration()
    assert math.hypot(ax, ay) == pytest.approx(params.max_accel_mps2)
