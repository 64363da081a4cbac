"""Sensor models and simulated scans (drivers/sim/sensor.py, drivers/sim/simulator.py)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from drivers.sim import (
    SENSORS,
    ConstantTwist,
    Mover,
    SensorModel,
    Simulator,
    World,
    default_trajectory,
    default_warehouse,
)
from estimator.types import Pose2

WALL_X5 = np.array([[5.0, -100.0, 5.0, 100.0]])  # a long wall along x = 5
# A UTM-30LX-like sweep, noise-free and unquantised, so that ranges are pure geometry.
EXACT = dataclasses.replace(
    SENSORS["hokuyo"], range_sigma_m=0.0, dropout_prob=0.0, range_resolution_m=0.0
)


class TestSensorModels:
    def test_catalogue(self) -> None:
        """RPLIDAR, LD06 and UTM-30LX have their datasheet beam counts, rates and limits."""
        rp, ld, hk = SENSORS["rplidar"], SENSORS["ld06"], SENSORS["hokuyo"]
        assert (rp.n_beams, rp.rate_hz, rp.min_range_m, rp.max_range_m) == (360, 10.0, 0.15, 12.0)
        assert ld.samples_per_s == pytest.approx(4500.0)
        assert (ld.n_beams, ld.min_range_m, ld.max_range_m) == (450, 0.02, 12.0)
        assert math.degrees(hk.angle_step_rad) == pytest.approx(0.25)
        assert hk.beam_period_s == pytest.approx(1.0 / 40.0 / 1440.0)
        assert rp.clockwise and ld.clockwise and not hk.clockwise

    def test_angles_in_acquisition_order(self) -> None:
        """Clockwise sensors acquire at decreasing laser-frame angles, the UTM-30LX from −135°
        upwards; all angles are wrapped to (−π, π] and a 360° scan repeats no angle."""
        rp = SENSORS["rplidar"].beam_angles_rad()
        assert rp[0] == 0.0 and rp[1] == pytest.approx(-math.radians(1.0))
        steps = np.angle(np.exp(1j * np.diff(rp)))
        np.testing.assert_allclose(steps, -math.radians(1.0), atol=1e-12)
        assert len(np.unique(np.round(rp, 9))) == 360
        hk = SENSORS["hokuyo"].beam_angles_rad()
        assert (math.degrees(hk[0]), math.degrees(hk[540]), math.degrees(hk[-1])) == pytest.approx(
            (-135.0, 0.0, 135.0)
        )
        for sensor in SENSORS.values():
            angles = sensor.beam_angles_rad()
            assert angles.min() > -math.pi and angles.max() <= math.pi

    def test_invalid_models_are_rejected(self) -> None:
        """Nonsense parameters raise ValueError at construction."""
        with pytest.raises(ValueError):
            dataclasses.replace(SENSORS["ld06"], min_range_m=20.0)
        with pytest.raises(ValueError):
            dataclasses.replace(SENSORS["ld06"], dropout_prob=1.5)


class TestDistortion:
    def test_spinning_robot_sweep(self) -> None:
        """Spinning at ω, beam i looks along a_i + ω·t_i: in front of a wall at 5 m its range is
        5 / cos(a_i + ω·t_i), which differs from the static render by the expected amount."""
        omega = 2.0
        world = World(WALL_X5)
        spinning = Simulator(world, ConstantTwist(omega_radps=omega), EXACT)
        static = Simulator(world, ConstantTwist(), EXACT)
        scan, still = spinning.scan(0), static.scan(0)
        looking = scan.angles_rad + omega * scan.time_offsets_s
        ahead = np.abs(looking) < math.radians(80.0)
        np.testing.assert_allclose(scan.ranges_m[ahead], 5.0 / np.cos(looking[ahead]), atol=1e-9)
        np.testing.assert_allclose(
            still.ranges_m[ahead], 5.0 / np.cos(scan.angles_rad[ahead]), atol=1e-9
        )
        # The sweep turns by ω·(scan duration) ≈ 2 rad/s · 18.75 ms over the 270° sweep.
        assert scan.time_offsets_s[-1] == pytest.approx(1080 / (40.0 * 1440.0))
        assert np.abs(scan.ranges_m - still.ranges_m)[ahead].max() > 0.05

    def test_translating_robot_with_mount(self) -> None:
        """Driving at v towards the wall with the laser mounted 0.3 m ahead and turned 90°, beam
        i sees the wall at (5 − 0.3 − v·t_i) / cos(a_i + 90°), and truth is robot ∘ mount."""
        v = 1.0
        mount = Pose2(0.3, 0.0, math.pi / 2)
        sim = Simulator(World(WALL_X5), ConstantTwist(vx_mps=v), EXACT, mount=mount)
        scan = sim.scan(3)
        times = scan.start_s + scan.time_offsets_s
        looking = scan.angles_rad + math.pi / 2
        ahead = np.abs(looking) < math.radians(80.0)
        expected = (5.0 - 0.3 - v * times) / np.cos(looking)
        np.testing.assert_allclose(scan.ranges_m[ahead], expected[ahead], atol=1e-9)
        assert scan.start_s == pytest.approx(3 / 40.0)
        assert scan.truth == sim.truth_robot_pose(scan.start_s).compose(mount)
        assert scan.truth == sim.truth_laser_pose(scan.start_s)
        expected_truth = (0.3 + v * 0.075, math.pi / 2)
        assert (scan.truth.x_m, scan.truth.theta_rad) == pytest.approx(expected_truth)


@pytest.fixture(scope="module")
def warehouse() -> World:
    return default_warehouse()


class TestNoiseAndValidity:
    def test_noise_statistics_and_dropout_rate(self, warehouse: World) -> None:
        """Range errors are zero-mean with the model's σ; dropouts happen at the model's rate."""
        sensor = dataclasses.replace(SENSORS["hokuyo"], range_sigma_m=0.02, dropout_prob=0.1)
        sim = Simulator(warehouse, default_trajectory(), sensor, seed=7)
        errors, dropped, hits = [], 0, 0
        for index in range(0, 400, 20):
            scan = sim.scan(index)
            in_range = (scan.true_ranges_m > 0.5) & (scan.true_ranges_m < 29.0)
            errors.append((scan.ranges_m - scan.true_ranges_m)[in_range & scan.valid])
            dropped += int((in_range & ~scan.valid).sum())
            hits += int(in_range.sum())
        err = np.concatenate(errors)
        assert abs(err.mean()) < 4 * 0.02 / math.sqrt(len(err))
        assert err.std() == pytest.approx(0.02, rel=0.03)
        # Binomial: 4 standard deviations around p = 0.1.
        assert abs(dropped / hits - 0.1) < 4 * math.sqrt(0.1 * 0.9 / hits)

    @pytest.mark.parametrize("model", sorted(SENSORS))
    def test_scans_are_clean(self, warehouse: World, model: str) -> None:
        """No NaN or inf anywhere; invalid beams read 0; valid ones lie within the sensor's
        limits in whole range units; the shapes follow the model."""
        sensor = SENSORS[model]
        sim = Simulator(warehouse, default_trajectory(), sensor, seed=1)
        for index in (0, 37, 411, 1203):
            scan = sim.scan(index)
            assert scan.ranges_m.shape == scan.angles_rad.shape == (sensor.n_beams,)
            assert np.all(np.isfinite(scan.ranges_m))
            assert not np.any(np.isnan(scan.true_ranges_m))
            np.testing.assert_array_equal(scan.ranges_m[~scan.valid], 0.0)
            valid = scan.ranges_m[scan.valid]
            assert valid.min() >= sensor.min_range_m and valid.max() <= sensor.max_range_m
            units = valid / sensor.range_resolution_m
            np.testing.assert_allclose(units, np.round(units), rtol=0, atol=1e-6)
            assert scan.valid.mean() > 0.5
            np.testing.assert_allclose(np.diff(scan.time_offsets_s), sensor.beam_period_s)

    def test_too_close_and_too_far_are_no_returns(self) -> None:
        """A wall closer than min range or beyond max range gives range 0 and valid False."""
        sensor = dataclasses.replace(EXACT, min_range_m=1.0, max_range_m=4.0)
        near = Simulator(World(np.array([[0.5, -9, 0.5, 9]])), ConstantTwist(), sensor).scan(0)
        far = Simulator(World(WALL_X5), ConstantTwist(), sensor).scan(0)
        for scan in (near, far):
            front = np.abs(scan.angles_rad) < 0.1
            assert not scan.valid[front].any()
            np.testing.assert_array_equal(scan.ranges_m[front], 0.0)
        assert np.all(np.isinf(far.true_ranges_m[np.abs(far.angles_rad) < 0.1]))


class TestReproducibility:
    def test_same_seed_and_index_same_scan(self, warehouse: World) -> None:
        """(seed, index) fixes a scan whatever was rendered before; another seed changes the
        noise but not the geometry."""
        a = Simulator(warehouse, default_trajectory(), SENSORS["ld06"], seed=3)
        b = Simulator(warehouse, default_trajectory(), SENSORS["ld06"], seed=3)
        c = Simulator(warehouse, default_trajectory(), SENSORS["ld06"], seed=4)
        for index in (5, 2, 9):
            a.scan(index)
        first, second, other = a.scan(42), b.scan(42), c.scan(42)
        np.testing.assert_array_equal(first.ranges_m, second.ranges_m)
        np.testing.assert_array_equal(first.valid, second.valid)
        assert not np.array_equal(first.ranges_m, other.ranges_m)
        np.testing.assert_array_equal(first.true_ranges_m, other.true_ranges_m)
        with pytest.raises(ValueError):
            a.scan(-1)
        with pytest.raises(ValueError):
            Simulator(warehouse, default_trajectory(), SENSORS["ld06"], seed=-1)


class TestPeopleAndConversion:
    def test_people_move_between_scans(self) -> None:
        """A person crossing in front of a resting robot shows in some scans and not in others;
        with people=False the scans never change."""
        person = Mover((3.0, -3.0), (3.0, 3.0), period_s=4.0, radius_m=0.25)
        world = World(WALL_X5, movers=(person,))
        with_people = Simulator(world, ConstantTwist(), EXACT)
        without = Simulator(world, ConstantTwist(), EXACT, people=False)
        fronts = [with_people.scan(i).ranges_m[540] for i in range(0, 160, 4)]
        assert min(fronts) == pytest.approx(2.75, abs=0.01) and max(fronts) == pytest.approx(5.0)
        assert {without.scan(i).ranges_m[540] for i in range(0, 160, 8)} == {5.0}

    def test_to_scan(self, warehouse: World) -> None:
        """A SimScan converts to the estimator's Scan with the same beams and a stamp in ns."""
        simscan = Simulator(warehouse, default_trajectory(), SENSORS["rplidar"]).scan(25)
        scan = simscan.to_scan(epoch_ns=1_000_000_000)
        assert scan.stamp_ns == 1_000_000_000 + 2_500_000_000
        assert scan.seq == 25 and len(scan) == 360 and scan.max_range_m == 12.0
        np.testing.assert_array_equal(scan.ranges_m, simscan.ranges_m)
        np.testing.assert_array_equal(scan.valid, simscan.valid)
        assert scan.time_offsets_s is simscan.time_offsets_s


def test_sensor_model_is_frozen() -> None:
    """Sensor models are immutable values; variants are made with dataclasses.replace."""
    with pytest.raises(dataclasses.FrozenInstanceError):
        SENSORS["rplidar"].rate_hz = 5.0  # type: ignore[misc]
    assert isinstance(dataclasses.replace(SENSORS["rplidar"], rate_hz=5.5), SensorModel)
