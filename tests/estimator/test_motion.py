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
