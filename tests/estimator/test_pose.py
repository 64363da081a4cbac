"""Pose2's algebra: `between` is written out for speed, and must stay inv(a) ∘ b."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from estimator.types import Pose2

coords = st.floats(-1e3, 1e3, allow_nan=False)
angles = st.floats(-4 * math.pi, 4 * math.pi, allow_nan=False)
poses = st.builds(Pose2, coords, coords, angles)


@settings(max_examples=300, deadline=None)
@given(poses, poses)
def test_between_is_the_inverse_composed(a: Pose2, b: Pose2) -> None:
    """a.between(b) = a⁻¹ ∘ b, and a ∘ (a.between(b)) brings b back; angles wrapped."""
    d = a.between(b)
    ref = a.inverse().compose(b)
    assert math.isclose(d.x_m, ref.x_m, abs_tol=1e-9)
    assert math.isclose(d.y_m, ref.y_m, abs_tol=1e-9)
    assert abs(math.remainder(d.theta_rad - ref.theta_rad, math.tau)) < 1e-12
    assert -math.pi < d.theta_rad <= math.pi
    back = a.compose(d)
    assert math.isclose(back.x_m, b.x_m, abs_tol=1e-9)
    assert math.isclose(back.y_m, b.y_m, abs_tol=1e-9)
    assert abs(math.remainder(back.theta_rad - b.theta_rad, math.tau)) < 1e-12
