"""Leg-by-leg robot routes, the degenerate worlds and the named scenarios (drivers/sim)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.sim import SENSORS, Simulator
from drivers.sim.path import Arc, PathMotion, Spin, Straight, Wait
from drivers.sim.scenarios import SCENARIOS, Scenario, make_scenario
from drivers.sim.world import BAY_M, corridor_world, rack_aisle_world
from estimator.types import Pose2

ROUTE = PathMotion(
    [
        Wait(0.5),
        Straight(5.0),
        Arc(math.pi / 2, 1.0),
        Spin(math.pi),
        Straight(-2.0),  # reverse, too short to reach full speed
        Arc(-math.pi / 3, 2.5),  # wide: limited by the linear speed, not the turn rate
        Straight(0.0),
        Wait(1.0),
    ],
    start=Pose2(1.0, -2.0, 0.3),
    start_s=0.25,
)


def body_velocity_by_differences(motion: PathMotion, t: np.ndarray, h: float) -> np.ndarray:
    """Central differences of poses, rotated into the body frame: (n, 3) of vx, vy, ω."""
    before, after, mid = motion.poses_at(t - h), motion.poses_at(t + h), motion.poses_at(t)
    dx, dy = (after[:, 0] - before[:, 0]) / (2 * h), (after[:, 1] - before[:, 1]) / (2 * h)
    dth = np.angle(np.exp(1j * (after[:, 2] - before[:, 2]))) / (2 * h)
    c, s = np.cos(mid[:, 2]), np.sin(mid[:, 2])
    return np.column_stack((c * dx + s * dy, -s * dx + c * dy, dth))


@pytest.fixture(scope="module")
def scenarios() -> dict[str, Scenario]:
    return {name: make_scenario(name) for name in SCENARIOS}


class TestPathMotion:
    def test_velocities_are_the_derivative_of_poses(self) -> None:
        """Finite differences of poses_at give velocities_at everywhere, incl. reverse and arcs."""
        t = np.random.default_rng(1).uniform(-1.0, ROUTE.end_s + 1.0, 4000)
        numeric = body_velocity_by_differences(ROUTE, t, h=1e-5)
        # Where the acceleration steps (ramp ends), a central difference is off by ≤ a·h/2.
        np.testing.assert_allclose(numeric, ROUTE.velocities_at(t), atol=1e-5)
        assert ROUTE.velocity_at(float(t[0])) == pytest.approx(tuple(ROUTE.velocities_at(t[:1])[0]))

    def test_legs_end_where_they_should(self) -> None:
        """Straight(5) moves 5 m along the heading, Arc(π/2, 1) is a quarter circle, Spin(π) π."""
        start = ROUTE.start
        ends = [ROUTE.pose_at(lt.end_s) for lt in ROUTE.timings]
        straight = start.between(ends[1])
        assert (straight.x_m, straight.y_m, straight.theta_rad) == pytest.approx(
            (5.0, 0.0, 0.0), abs=1e-12
        )
        arc = ends[1].between(ends[2])  # a left quarter circle of radius 1
        assert (arc.x_m, arc.y_m, arc.theta_rad) == pytest.approx(
            (1.0, 1.0, math.pi / 2), abs=1e-12
        )
        spin = ends[2].between(ends[3])
        assert (spin.x_m, spin.y_m, abs(spin.theta_rad)) == pytest.approx(
            (0.0, 0.0, math.pi), abs=1e-12
        )
        back = ends[3].between(ends[4])
        assert (back.x_m, back.y_m) == pytest.approx((-2.0, 0.0), abs=1e-12)
        right = ends[4].between(ends[5])  # a right turn of 60° on r = 2.5
        chord = 2 * 2.5 * math.sin(math.pi / 6)
        assert math.hypot(right.x_m, right.y_m) == pytest.approx(chord, abs=1e-12)
        assert right.theta_rad == pytest.approx(-math.pi / 3, abs=1e-12)
        assert right.y_m < 0.0
        assert ROUTE.odometer_at([ROUTE.end_s])[0] == pytest.approx(
            5.0 + math.pi / 2 - 2.0 + 2.5 * math.pi / 3, abs=1e-12
        )

    def test_at_rest_before_and_after(self) -> None:
        """Before start_s it stands at the start, past the end at the final pose, not moving."""
        for t in (-5.0, 0.0, 0.25, 0.7):
            assert ROUTE.pose_at(t) == ROUTE.start
            assert ROUTE.velocity_at(t) == (0.0, 0.0, 0.0)
        for t in (ROUTE.end_s, ROUTE.end_s + 0.01, ROUTE.end_s + 1e4):
            assert ROUTE.pose_at(t) == pytest.approx(ROUTE.end)
            assert ROUTE.velocity_at(t) == (0.0, 0.0, 0.0)
        assert ROUTE.duration_s == pytest.approx(ROUTE.end_s - 0.25)
        # Every leg starts and ends at rest, so the velocity is continuous across them.
        joins = np.array([lt.start_s for lt in ROUTE.timings])
        np.testing.assert_array_equal(ROUTE.velocities_at(joins), 0.0)

    def test_profiles_respect_and_reach_the_limits(self) -> None:
        """Straights reach 1.5 m/s at 0.7 m/s², arcs 1.0 rad/s, spins 1.2 rad/s at 1.5 rad/s²."""
        dt = 1e-3
        route = PathMotion(
            [Straight(10.0), Arc(math.pi / 2, 1.0), Spin(-math.pi), Arc(math.pi / 2, 3.0)]
        )
        t = np.arange(0.0, route.end_s + dt, dt)
        v = route.velocities_at(t)
        accel = np.abs(np.diff(v, axis=0)) / dt
        assert np.all(v[:, 1] == 0.0)  # differential drive
        assert np.abs(v[:, 0]).max() == pytest.approx(1.5, abs=1e-12)
        assert accel[:, 0].max() <= 0.7 + 1e-9
        assert accel[:, 0].max() == pytest.approx(0.7, abs=1e-6)
        assert accel[:, 2].max() <= 1.5 + 1e-9
        for lt, rate in zip(route.timings, (0.0, 1.0, 1.2, 0.5), strict=True):
            inside = (t >= lt.start_s) & (t <= lt.end_s)
            omega = np.abs(v[inside, 2])
            if rate:
                assert omega.max() == pytest.approx(rate, abs=1e-12)
            if isinstance(lt.leg, Arc):
                # Linear speed is ω·r, so a wide arc is held to 1.5 m/s (0.5 rad/s at r = 3).
                np.testing.assert_allclose(v[inside, 0], omega * lt.leg.radius_m, atol=1e-12)
        spin = route.timings[2]
        assert spin.end_s - spin.start_s == pytest.approx(math.pi / 1.2 + 1.2 / 1.5)

    def test_short_leg_is_a_triangle(self) -> None:
        """A leg too short to reach the limit peaks at sqrt(d·a) and still ends exactly."""
        route = PathMotion([Straight(1.0)])
        t = np.linspace(0.0, route.end_s, 2001)
        assert np.abs(route.velocities_at(t)[:, 0]).max() == pytest.approx(math.sqrt(0.7), 1e-6)
        assert route.duration_s == pytest.approx(2.0 * math.sqrt(1.0 / 0.7))
        assert route.end.x_m == 1.0

    def test_many_times_are_fast(self) -> None:
        """A 1081-beam scan's worth of times costs well under a millisecond or so."""
        import time

        t = np.random.default_rng(0).uniform(0.0, ROUTE.end_s, 1081)
        start = time.perf_counter()
        for _ in range(100):
            ROUTE.poses_at(t)
        assert (time.perf_counter() - start) / 100 < 5e-3

    def test_bad_legs_are_rejected(self) -> None:
        with pytest.raises(ValueError):
            PathMotion([])
        with pytest.raises(ValueError):
            PathMotion([Arc(1.0, 0.0)])
        with pytest.raises(ValueError):
            PathMotion([Wait(-1.0)])
        with pytest.raises(ValueError):
            PathMotion([Straight(1.0, v_max_mps=0.0)])


class TestDegenerateWorlds:
    def test_corridor_is_two_walls_open_at_the_far_end(self) -> None:
        """Two parallel walls; past the open end a ray meets nothing at 30 m and more."""
        world = corridor_world(length_m=25.0, width_m=2.5)
        assert len(world.segments) == 2
        np.testing.assert_array_equal(np.abs(world.segments[:, [1, 3]]), 1.25)
        # From 1 m inside the end, rays within ±0.8 rad of the axis leave between the walls.
        far = world.cast(np.array([24.0, 0.0]), np.linspace(-0.8, 0.8, 81), max_range_m=60.0)
        assert np.all(np.isinf(far))

    def test_rack_aisle_is_periodic(self) -> None:
        """Without pallets, uprights every 2.7 m: a shift by one bay maps the scene to itself."""
        world = rack_aisle_world(n_bays=10, aisle_width_m=3.0)
        x = world.segments[:, [0, 2]].mean(axis=1)
        pitch = np.mod(x + 0.25 * BAY_M, BAY_M) - 0.25 * BAY_M  # upright centres at 0 mod 2.7
        assert np.abs(pitch).max() <= 0.05 + 1e-9
        origins = np.array([[10.0, 0.0], [10.0 + BAY_M, 0.0]])
        angles = np.linspace(-math.pi, math.pi, 721)
        a = world.cast(origins[0], angles, max_range_m=8.0)
        b = world.cast(origins[1], angles, max_range_m=8.0)
        np.testing.assert_allclose(a, b, atol=1e-9)
        assert len(rack_aisle_world(n_bays=10, pallets=True).segments) > len(world.segments)


class TestScenarios:
    def test_names_and_unknown_name(self, scenarios: dict[str, Scenario]) -> None:
        assert {"warehouse-turns", "corridor", "racks", "people"} <= set(SCENARIOS)
        with pytest.raises(ValueError, match="warehouse-turns"):
            make_scenario("nowhere")
        for name, sc in scenarios.items():
            assert sc.name == name
            assert sc.duration_s == pytest.approx(sc.motion.end_s)

    def test_collision_free(self, scenarios: dict[str, Scenario]) -> None:
        """Every route keeps ≥ 0.5 m from every static segment and circle, and 1 m from people."""
        for sc in scenarios.values():
            t = np.arange(0.0, sc.duration_s, 0.04)  # ≤ 6 cm apart at 1.5 m/s
            poses = sc.motion.poses_at(t)
            assert sc.world.clearance(poses[:, :2]).min() >= 0.5, sc.name
            if sc.world.movers:
                centres = sc.world.mover_centres(t)
                gap = np.hypot(
                    centres[..., 0] - poses[:, None, 0], centres[..., 1] - poses[:, None, 1]
                )
                assert gap.min() >= 1.0, sc.name

    def test_warehouse_turns(self, scenarios: dict[str, Scenario]) -> None:
        """60–95 s of aisles at 1.5 m/s, arcs at 1.0 rad/s and two spins (360°, 180°) at 1.2."""
        sc = scenarios["warehouse-turns"]
        assert 60.0 <= sc.duration_s <= 95.0
        t = np.arange(0.0, sc.duration_s, 0.005)
        v = sc.motion.velocities_at(t)
        assert np.abs(v[:, 0]).max() == pytest.approx(1.5)
        turns, spins = sc.mask("turns", t), sc.mask("spins", t)
        assert np.abs(v[turns, 2]).max() == pytest.approx(1.0)
        assert np.abs(v[spins, 2]).max() == pytest.approx(1.2)
        assert len(sc.intervals("turns")) >= 4
        spun = sorted(abs(lt.leg.angle_rad) for lt in sc.motion.timings if isinstance(lt.leg, Spin))
        assert spun == pytest.approx([math.pi, 2 * math.pi])
        assert not np.any(turns & spins)
        with pytest.raises(KeyError):
            sc.intervals("nothing")

    def test_corridor_scan_sees_only_two_walls(self, scenarios: dict[str, Scenario]) -> None:
        """In mid-corridor, at speed, every RPLIDAR return lies within a few cm of a wall line."""
        sc = scenarios["corridor"]
        sim = Simulator(sc.world, sc.motion, SENSORS["rplidar"], seed=3)
        t_mid = float(
            np.interp(
                12.5, sc.motion.poses_at(np.arange(0, 16, 0.01))[:, 0], np.arange(0, 16, 0.01)
            )
        )
        scan = sim.scan(sim.index_at(t_mid))
        assert sc.mask("corridor", [scan.start_s])[0]
        assert abs(sc.motion.velocity_at(scan.start_s)[0]) == pytest.approx(1.5)
        laser = sim.laser_poses_at(scan.start_s + scan.time_offsets_s)  # the per-beam poses
        ok = scan.valid
        assert ok.sum() > 250
        world_angle = laser[ok, 2] + scan.angles_rad[ok]
        y = laser[ok, 1] + scan.ranges_m[ok] * np.sin(world_angle)
        assert np.abs(np.abs(y) - 1.25).max() < 0.06
        assert np.sum(y > 0) > 100 and np.sum(y < 0) > 100

    def test_corridor_route(self, scenarios: dict[str, Scenario]) -> None:
        """In at 1.5 m/s for most of the 25 m, a 180° spin at 1.2 rad/s, back out."""
        sc = scenarios["corridor"]
        t = np.arange(0.0, sc.duration_s, 0.01)
        poses, v = sc.motion.poses_at(t), sc.motion.velocities_at(t)
        assert poses[:, 0].max() - poses[:, 0].min() >= 0.75 * 25.0
        assert np.abs(v[:, 0]).max() == pytest.approx(1.5)
        assert np.abs(v[:, 2]).max() == pytest.approx(1.2)
        assert sc.motion.end.theta_rad == pytest.approx(math.pi)
        fast = np.abs(v[:, 0]) > 1.49
        assert np.all(sc.mask("corridor", t[fast]))

    def test_racks_periodic_stretch(self, scenarios: dict[str, Scenario]) -> None:
        """Along the rack aisle at 1.5 m/s, with a stretch where both row ends are beyond 12 m."""
        sc = scenarios["racks"]
        t = np.arange(0.0, sc.duration_s, 0.01)
        x = sc.motion.poses_at(t)[:, 0]
        assert np.abs(sc.motion.velocities_at(t)[:, 0]).max() == pytest.approx(1.5)
        periodic = sc.mask("periodic", t)
        assert periodic.sum() * 0.01 > 15.0
        assert x[periodic].min() >= 12.0 - 0.02 and x[periodic].max() <= 16 * BAY_M - 12.0 + 0.02

    def test_people_cross_ahead(self, scenarios: dict[str, Scenario]) -> None:
        """Each crossing walker passes over the robot's line a few metres ahead of the robot."""
        sc = scenarios["people"]
        walkers = [m for m in sc.world.movers if m.a_xy[0] == m.b_xy[0] and m.a_xy[1] < 1.0]
        assert len(walkers) >= 3
        t = np.arange(0.0, sc.duration_s, 0.01)
        poses = sc.motion.poses_at(t)
        index = [sc.world.movers.index(m) for m in walkers]
        centres = sc.world.mover_centres(t)[:, index]
        for k, walker in enumerate(walkers):
            on_line = np.abs(centres[:, k, 1] - poses[:, 1]) < 0.1
            ahead_m = walker.a_xy[0] - poses[:, 0]
            assert np.any(on_line & (ahead_m > 2.0) & (ahead_m < 7.0)), walker
        # The people show up in the scans: with and without them, a crossing scan differs.
        start, end = sc.intervals("crossings")[0]
        with_people = Simulator(sc.world, sc.motion, SENSORS["rplidar"])
        without = Simulator(sc.world, sc.motion, SENSORS["rplidar"], people=False)
        i = with_people.index_at(0.5 * (start + end))
        assert np.sum(with_people.render(i) < without.render(i) - 0.1) >= 5
