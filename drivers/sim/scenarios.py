"""Named scenarios: the warehouse's hard cases, each a world, a route and its named stretches.

`make_scenario("corridor")` gives the world, the robot's `PathMotion` and `segments`: named time
intervals ("corridor", "turns", "spins", ...) so that a benchmark can score the estimator only
where a case is hard. Every route keeps at least 0.5 m from every wall, rack and pillar.

| name            | world                             | route                                  |
|-----------------|-----------------------------------|----------------------------------------|
| warehouse-turns | `default_warehouse(seed)`         | a 360° spin, aisles 1–3 at 1.5 m/s,    |
|                 |                                   | 90° arcs at 1.0 rad/s, a 180° spin     |
| corridor        | `corridor_world()`: two walls     | in 20 m, spin 180°, out 20 m           |
| racks           | `rack_aisle_world()`: uprights    | 37 m along the aisle, spin, back       |
| people          | `default_warehouse(seed)` + three | 30 m through the staging area, people  |
|                 | people crossing                   | crossing 2.5–6.5 m ahead               |
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from drivers.sim.path import Arc, Leg, PathMotion, Spin, Straight, Wait
from drivers.sim.world import (
    AISLE_CENTRES_Y_M,
    BAY_M,
    Mover,
    World,
    corridor_world,
    default_warehouse,
    rack_aisle_world,
)
from estimator.scan import BoolArray
from estimator.types import Pose2

Intervals = tuple[tuple[float, float], ...]
# Range of the shortest-ranged sensor (RPLIDAR, LD06): what "out of view" means below.
_VIEW_M = 12.0


@dataclass(frozen=True, eq=False)
class Scenario:
    """A world, a robot route through it, and where along the route the hard parts are.

    Attributes:
        name: the key in `SCENARIOS`.
        description: one or two sentences on what the case tests.
        world: the scene (with its people).
        motion: the robot's route; it starts at t = 0 and rests after `duration_s`.
        duration_s: end of the route.
        segments: named time intervals [start_s, end_s) along the route, e.g. "straight",
            "turns" (arcs), "spins" (turns in place), "rest" (waits), and per scenario
            "corridor", "aisles", "periodic", "crossings".
    """

    name: str
    description: str
    world: World
    motion: PathMotion
    duration_s: float
    segments: dict[str, Intervals] = field(default_factory=dict)

    def intervals(self, segment: str) -> Intervals:
        """The time intervals of a named segment."""
        if segment not in self.segments:
            raise KeyError(
                f"{self.name} has no segment {segment!r}; it has {sorted(self.segments)}"
            )
        return self.segments[segment]

    def mask(self, segment: str, t_s: npt.ArrayLike) -> BoolArray:
        """Which of the times t_s fall inside the named segment, (n,)."""
        t = np.asarray(t_s, dtype=np.float64).reshape(-1)
        inside = np.zeros(t.shape, dtype=bool)
        for start_s, end_s in self.intervals(segment):
            inside |= (t >= start_s) & (t < end_s)
        return inside


def _leg_segments(motion: PathMotion) -> dict[str, Intervals]:
    """The route's legs by kind: straight, turns, spins, rest."""
    kinds: dict[str, list[tuple[float, float]]] = {
        "straight": [],
        "turns": [],
        "spins": [],
        "rest": [],
    }
    names = {Straight: "straight", Arc: "turns", Spin: "spins", Wait: "rest"}
    for lt in motion.timings:
        if lt.end_s > lt.start_s:
            kinds[names[type(lt.leg)]].append((lt.start_s, lt.end_s))
    return {k: tuple(v) for k, v in kinds.items()}


def _legs_where(motion: PathMotion, keep: Callable[[Leg], bool]) -> Intervals:
    return tuple((lt.start_s, lt.end_s) for lt in motion.timings if keep(lt.leg))


def _intervals_where(
    motion: PathMotion, inside: Callable[[npt.NDArray[np.float64]], BoolArray], step_s: float = 0.01
) -> Intervals:
    """Time intervals (to `step_s`) where `inside(poses)` holds along the route."""
    t = np.arange(0.0, motion.end_s + step_s, step_s)
    flags = np.concatenate(([False], inside(motion.poses_at(t)), [False]))
    edges = np.flatnonzero(np.diff(flags.astype(np.int8)))
    starts, ends = edges[0::2], edges[1::2] - 1
    return tuple((float(t[a]), float(t[b])) for a, b in zip(starts, ends, strict=True) if b > a)


def _warehouse_turns(seed: int) -> Scenario:
    a1, a2, _ = AISLE_CENTRES_Y_M
    # The turns sit between the rack ends (x = 6.45 and 30.85) and the pillars and walls beyond:
    # the robot goes north on x = 4.5 in the west cross aisle and x = 32.8 in the east one,
    # about 1.9 m from the racks and from the pillar at (35, 11.8).
    west_x, east_x, radius_m = 5.5, 31.8, 1.0
    aisle_m = east_x - west_x
    # The straight between a U-turn's two arcs (the aisles are evenly spaced).
    link_m = (a2 - a1) - 2.0 * radius_m
    quarter = math.pi / 2.0
    legs: list[Leg] = [
        Wait(1.0),
        Spin(2.0 * math.pi),  # a full turn in place at the west end of aisle 1
        Straight(aisle_m),  # aisle 1, east
        Arc(quarter, radius_m),
        Straight(link_m),
        Arc(quarter, radius_m),
        Straight(aisle_m),  # aisle 2, west
        Arc(-quarter, radius_m),
        Straight(link_m),
        Arc(-quarter, radius_m),
        Straight(aisle_m),  # aisle 3, east
        Spin(math.pi),  # about-turn at its east end
        Wait(1.0),
    ]
    motion = PathMotion(legs, start=Pose2(west_x, a1, 0.0))
    segments = _leg_segments(motion)
    segments["aisles"] = _legs_where(
        motion, lambda leg: isinstance(leg, Straight) and leg.distance_m > 10.0
    )
    return Scenario(
        name="warehouse-turns",
        description=(
            "The default warehouse's aisles 1–3 at up to 1.5 m/s, U-turns of two 90° arcs "
            "(r = 1 m, 1.0 rad/s) at the aisle ends, and spins in place at 1.2 rad/s "
            "(360° at the start, 180° at the end): fast rotation."
        ),
        world=default_warehouse(seed),
        motion=motion,
        duration_s=motion.end_s,
        segments=segments,
    )


def _corridor(seed: int) -> Scenario:
    del seed  # the corridor has nothing random in it
    length_m, drive_m, start_x = 25.0, 20.0, 2.5
    world = corridor_world(length_m=length_m, width_m=2.5)
    legs: list[Leg] = [
        Wait(1.0),
        Straight(drive_m),
        Wait(0.5),
        Spin(math.pi),
        Wait(0.5),
        Straight(drive_m),
        Wait(1.0),
    ]
    motion = PathMotion(legs, start=Pose2(start_x, 0.0, 0.0))
    segments = _leg_segments(motion)
    segments["corridor"] = _legs_where(motion, lambda leg: isinstance(leg, Straight))
    return Scenario(
        name="corridor",
        description=(
            "A 25 m × 2.5 m corridor of two bare walls, open at both ends: in 20 m at 1.5 m/s, "
            "a 180° spin at 1.2 rad/s, back out. Nothing in the scans fixes the position along "
            "the corridor."
        ),
        world=world,
        motion=motion,
        duration_s=motion.end_s,
        segments=segments,
    )


def _racks(seed: int) -> Scenario:
    n_bays, start_x = 16, 3.0
    rows_m = n_bays * BAY_M
    drive_m = rows_m - 2.0 * start_x
    world = rack_aisle_world(n_bays=n_bays, aisle_width_m=3.0, pallets=False, seed=seed)
    legs: list[Leg] = [Wait(1.0), Straight(drive_m), Spin(math.pi), Straight(drive_m), Wait(1.0)]
    motion = PathMotion(legs, start=Pose2(start_x, 0.0, 0.0))
    segments = _leg_segments(motion)
    segments["racks"] = _legs_where(motion, lambda leg: isinstance(leg, Straight))

    def deep_in(poses: npt.NDArray[np.float64]) -> BoolArray:
        # Both ends of the rows out of a 12 m lidar's view: only the periodic uprights.
        return np.asarray((poses[:, 0] >= _VIEW_M) & (poses[:, 0] <= rows_m - _VIEW_M))

    segments["periodic"] = _intervals_where(motion, deep_in)
    return Scenario(
        name="racks",
        description=(
            f"A {rows_m:.1f} m aisle between two rack rows of bare uprights every {BAY_M} m "
            "(no pallets): along it at 1.5 m/s, a 180° spin, back. The scene repeats every "
            "bay, so a matcher can lock onto the wrong one."
        ),
        world=world,
        motion=motion,
        duration_s=motion.end_s,
        segments=segments,
    )


# People crossing the staging area: x of the walk, and where in its walk (fraction u of the
# period, 0.5 = at the far end) each walker is when the robot passes its line.
_CROSSINGS: tuple[tuple[float, float], ...] = ((12.0, 0.5), (18.0, 0.42), (25.0, 0.08))
_CROSS_Y_M = (0.5, 4.8)  # from by the south wall to just short of the first rack row
_CROSS_PERIOD_S = 12.0  # 4.3 m there and back: up to π·4.3/12 ≈ 1.1 m/s


def _people(seed: int) -> Scenario:
    path_y, start_x, drive_m = 3.0, 3.5, 30.0
    legs: list[Leg] = [Wait(1.0), Straight(drive_m), Wait(1.0)]
    motion = PathMotion(legs, start=Pose2(start_x, path_y, 0.0))
    y0, y1 = _CROSS_Y_M
    # A walker is on the robot's line at fraction u_c of its period (and at 1 − u_c).
    frac = (path_y - y0) / (y1 - y0)
    u_cross = math.acos(1.0 - 2.0 * frac) / (2.0 * math.pi)
    t = np.linspace(0.0, motion.end_s, 20001)
    x = motion.poses_at(t)[:, 0]
    walkers: list[Mover] = []
    crossings: list[tuple[float, float]] = []
    for cross_x, u_pass in _CROSSINGS:
        t_pass = float(np.interp(cross_x, x, t))  # x only grows along this route
        phase_s = (u_pass * _CROSS_PERIOD_S - t_pass) % _CROSS_PERIOD_S
        walkers.append(Mover((cross_x, y0), (cross_x, y1), _CROSS_PERIOD_S, 0.25, phase_s))
        # The last time the walker crossed the line before the robot got there.
        ago = min((u_pass - u) % 1.0 for u in (u_cross, 1.0 - u_cross)) * _CROSS_PERIOD_S
        crossings.append((t_pass - ago, t_pass))
    base = default_warehouse(seed)
    world = World(base.segments, base.circles, (*base.movers, *walkers))
    segments = _leg_segments(motion)
    segments["crossings"] = tuple(crossings)
    return Scenario(
        name="people",
        description=(
            "The default warehouse's staging area, 30 m east at 1.5 m/s, while three people "
            "walk across the robot's path 2.5–6.5 m ahead of it (and a fourth walks along the "
            "docks): moving obstacles in the scans."
        ),
        world=world,
        motion=motion,
        duration_s=motion.end_s,
        segments=segments,
    )


_BUILDERS: dict[str, Callable[[int], Scenario]] = {
    "warehouse-turns": _warehouse_turns,
    "corridor": _corridor,
    "racks": _racks,
    "people": _people,
}
SCENARIOS: tuple[str, ...] = tuple(_BUILDERS)


def make_scenario(name: str, seed: int = 0) -> Scenario:
    """The named scenario; `seed` picks the warehouse's pallet details where there are any.

    Raises:
        ValueError: an unknown name (the message lists the known ones).
    """
    builder = _BUILDERS.get(name)
    if builder is None:
        raise ValueError(f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)}")
    return builder(seed)
