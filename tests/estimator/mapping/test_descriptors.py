"""Corner-pair place descriptors: invariant to rigid motion, tolerant to small noise, and the
vote recovers the pose of a scan seen from elsewhere."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from estimator.mapping.descriptors import PlaceIndex, describe


def _scene(seed: int, m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """m corners spread over a room: positions, bisectors, corner angles."""
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-6.0, 6.0, size=(m, 2))
    return xy, rng.uniform(-math.pi, math.pi, m), rng.uniform(math.radians(45), math.pi / 2, m)


def _seen_from(pose: tuple[float, float, float], xy: np.ndarray, bis: np.ndarray):  # type: ignore[no-untyped-def]
    """The corners in the frame of a sensor at `pose` (x, y, θ) of the scene's frame."""
    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    d = xy - (x, y)
    local = np.column_stack((c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]))
    return local, np.remainder(bis - th + math.pi, math.tau) - math.pi


poses = st.tuples(st.floats(-5.0, 5.0), st.floats(-5.0, 5.0), st.floats(-math.pi, math.pi))


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 10**6), pose=poses)
def test_descriptor_is_invariant_to_rigid_motion(
    seed: int, pose: tuple[float, float, float]
) -> None:
    xy, bis, ang = _scene(seed, 8)
    a = describe(xy, bis, ang)
    local, bis_l = _seen_from(pose, xy, bis)
    b = describe(local, bis_l, ang)
    assert len(a) > 0
    # The same pairs (same order: pairs are listed by corner indices).
    assert np.array_equal(a.i, b.i) and np.array_equal(a.j, b.j)
    assert np.allclose(a.dist_m, b.dist_m, atol=1e-9)
    for u, v in ((a.phi_i, b.phi_i), (a.phi_j, b.phi_j)):
        assert np.allclose(np.remainder(u - v + math.pi, math.tau) - math.pi, 0.0, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 10**6),
    pose=poses,
    noise_m=st.floats(0.0, 0.015),
    noise_rad=st.floats(0.0, math.radians(1.0)),
)
def test_place_found_with_its_pose_under_small_noise(
    seed: int, pose: tuple[float, float, float], noise_m: float, noise_rad: float
) -> None:
    """A scan of the same corners from another pose, each corner off by up to 1.5 cm and 1°,
    finds the place among decoys and votes for its pose within 10 cm and 2°."""
    xy, bis, ang = _scene(seed, 7)
    index = PlaceIndex()
    index.add(5, xy, bis, ang)
    for k in range(3):  # other places
        d_xy, d_bis, d_ang = _scene(seed + 1000 + k, 7)
        index.add(10 + k, d_xy, d_bis, d_ang)
    local, bis_l = _seen_from(pose, xy, bis)
    rng = np.random.default_rng(seed + 1)
    local = local + rng.normal(0.0, noise_m / 2, local.shape).clip(-noise_m, noise_m)
    bis_l = bis_l + rng.uniform(-noise_rad, noise_rad, bis_l.shape)
    places = index.query(local, bis_l, ang, min_votes=3)
    assert places and places[0].key == 5
    x = places[0].x
    assert math.hypot(x[0] - pose[0], x[1] - pose[1]) < 0.10
    assert abs(math.remainder(x[2] - pose[2], math.tau)) < math.radians(2.0)


def test_unrelated_corners_recognise_no_place() -> None:
    """Random corner sets share no constellation: no place reaches the votes."""
    index = PlaceIndex()
    for k in range(20):
        xy, bis, ang = _scene(k, 6)
        index.add(k, xy, bis, ang)
    xy, bis, ang = _scene(999, 6)
    assert index.query(xy, bis, ang, min_votes=4) == []
