"""Verifying loop closures on the simulator, against exact truth: a corridor closure is kept
with its axis free, a guess outside the solver's basin is searched from, and a periodic aisle
seen from a guess between two of its repeats is refused as ambiguous, unless the neighbours
along the chain at both ends widen the view enough to tell the repeats apart."""

from __future__ import annotations

import math

import numpy as np

from drivers.sim.sensor import SENSORS
from drivers.sim.simulator import Simulator
from drivers.sim.trajectory import ConstantTwist
from drivers.sim.world import World, corridor_world, default_warehouse, rack_aisle_world
from estimator.covariance import LEVER_SCALE
from estimator.keyframe import Keyframe
from estimator.mapping.closure import verify
from estimator.mapping.graph import between
from estimator.params import RobustParams
from estimator.robust import RobustEstimator
from estimator.types import Pose2

PARAMS = RobustParams()
# What `verify` takes of the tracker's parameters.
GROUPS = (PARAMS.registration, PARAMS.matching, PARAMS.covariance, PARAMS.range_sigma_m)


def keyframe_at(world: World, x_m: float, y_m: float, theta_rad: float) -> Keyframe:
    """The keyframe the tracker makes of one simulated scan taken at this pose (its own
    frame: the tracker's first pose)."""
    sim = Simulator(world, ConstantTwist(Pose2(x_m, y_m, theta_rad)), SENSORS["rplidar"], seed=1)
    est = RobustEstimator(PARAMS)
    est.update(sim.scan(0).to_scan())
    est.finish()
    kf = est._keyframe
    assert kf is not None
    return kf


def truth(a: tuple[float, float, float], b: tuple[float, float, float]) -> np.ndarray:
    return np.asarray(between(np.array([a]), np.array([b]))[0])


def sigmas(info: np.ndarray) -> np.ndarray:
    """Standard deviations of x, y and θ (θ in metres at the 1 m lever)."""
    return np.asarray(np.sqrt(np.diag(np.linalg.inv(info))) * LEVER_SCALE)


def test_a_corridor_closure_is_kept_with_its_axis_free() -> None:
    """Two bare walls: a loop closure fixes the cross-axis and the heading to millimetres and
    is kept with the axis left free (not the inverse of its near-zero information); the same
    registration as a sequence edge is refused."""
    world = corridor_world(60.0, 2.5)
    a, b = (20.0, 0.1, 0.0), (21.0, -0.2, 0.4)
    ka, kb = keyframe_at(world, *a), keyframe_at(world, *b)
    x_true = truth(a, b)
    v = verify(kb, ka, x_true, *GROUPS, loop=True)
    assert v.accepted and not v.ambiguous
    assert v.min_ratio < 0.02  # a corridor: the axis is unseen
    assert abs(v.x[1] - x_true[1]) < 0.01
    assert abs(v.x[2] - x_true[2]) < math.radians(0.2)
    sd = sigmas(v.info)
    assert sd[0] >= 0.5  # the axis: free
    assert sd[1] <= 0.05 and sd[2] <= 0.05
    assert not verify(kb, ka, x_true, *GROUPS, vote=False).accepted


def test_a_loop_closure_guess_outside_the_basin_is_searched_from() -> None:
    """The warehouse, a guess 0.8 m and 3° off (a drifted estimate): the closure lands on the
    true relative pose."""
    world = default_warehouse(0)
    a, b = (25.0, 10.0, 1.0), (25.5, 10.5, 1.2)
    ka, kb = keyframe_at(world, *a), keyframe_at(world, *b)
    x_true = truth(a, b)
    for off in ((0.55, -0.58, math.radians(3.0)), (-0.6, 0.5, math.radians(-3.0))):
        guess = x_true + np.array(off)
        # From the guess alone the solver settles short of the place.
        plain = verify(kb, ka, guess, *GROUPS, vote=False)
        assert not plain.accepted
        v = verify(kb, ka, guess, *GROUPS, loop=True)
        assert v.accepted
        err = between(x_true[None], v.x[None])[0]
        assert math.hypot(err[0], err[1]) < 0.03
        assert abs(err[2]) < math.radians(0.3)


def test_a_periodic_aisle_is_never_closed_on_a_repeat() -> None:
    """Racks at a regular pitch (2.7 m bays) and nothing else, guesses up to half a bay off:
    a closure is either on the true place or refused as ambiguous (the true place and its
    repeat a bay along explain the scan alike), never accepted on a repeat."""
    world = rack_aisle_world(16, 3.0)
    a, b = (20.0, 0.0, 0.0), (21.0, 0.2, 0.2)
    ka, kb = keyframe_at(world, *a), keyframe_at(world, *b)
    x_true = truth(a, b)
    ambiguous = 0
    for offset_m in (-1.35, -0.9, 0.9, 1.35):
        v = verify(kb, ka, x_true + np.array([offset_m, 0.0, 0.0]), *GROUPS, loop=True)
        ambiguous += v.ambiguous
        if v.accepted:
            assert abs(v.x[0] - x_true[0]) < 0.05, offset_m
    assert ambiguous >= 1


def test_a_wider_view_closes_a_periodic_aisle_on_the_true_place() -> None:
    """The same aisle, where one scan cannot tell the true place from its repeat a bay along:
    with each end's neighbours along the chain (6 m either way, where the aisle's ends come
    into view) every guess up to half a bay off is closed on the true place."""
    world = rack_aisle_world(16, 3.0)
    a, b = (20.0, 0.0, 0.0), (21.0, 0.2, 0.2)
    ka, kb = keyframe_at(world, *a), keyframe_at(world, *b)
    x_true = truth(a, b)

    def view(p: tuple[float, float, float]) -> list[tuple[Keyframe, np.ndarray]]:
        near = [(p[0] + d_m, p[1], p[2]) for d_m in (-6.0, 6.0)]
        return [(keyframe_at(world, *q), truth(p, q)) for q in near]

    views = (view(b), view(a))
    ambiguous_alone = 0
    for offset_m in (-1.35, -0.9, 0.9, 1.35):
        guess = x_true + np.array([offset_m, 0.0, 0.0])
        ambiguous_alone += verify(kb, ka, guess, *GROUPS, loop=True).ambiguous
        v = verify(kb, ka, guess, *GROUPS, loop=True, views=views)
        assert v.accepted and not v.ambiguous, offset_m
        assert abs(v.x[0] - x_true[0]) < 0.05, offset_m
    assert ambiguous_alone >= 1  # the scan alone is ambiguous: the view decides
