"""`lidarloc bench localise`: localisation in a map on the simulator, truth-scored.

The map is the simulated warehouse's exact geometry (`estimator.mapping.segments_map`: its
segments as lines, rasterised into a grid; no people), and each run drives a route of
`drivers.sim.scenarios` through it with its people walking, the odometry (`RobustEstimator`,
fused with the simulated wheels) as the prediction. Figures:

* accuracy against truth with an initial pose and with none (global localisation, judged
  after its first `JUDGE_AFTER_S`), on the vector map and on the grid alone;
* cost: the localiser's time per scan against the odometry's, in the same run (ratio), and
  the time to localise globally on a 60 × 40 m map;
* kidnaps: the robot carried 10 m to a random free place while running; the time to be
  localized again, and any wrong lock (a `localized` pose more than `WRONG_LOCK_M` off).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from drivers.sim.odometry import WheelOdometry
from drivers.sim.scenarios import Scenario, make_scenario
from drivers.sim.sensor import SENSORS
from drivers.sim.simulator import Simulator
from drivers.sim.trajectory import ConstantTwist, Motion
from drivers.sim.world import (
    FLUE_M,
    RACK_DEPTH_M,
    RACK_ROWS,
    World,
    default_warehouse,
    rack_aisle_world,
)
from estimator.mapping.localiser import LOCALIZED, Localiser, MapReference
from estimator.mapping.model import Map
from estimator.mapping.segments_map import from_segments, grid_only
from estimator.odometry import OdometryTrack
from estimator.robust import RobustEstimator
from estimator.scan import FloatArray
from estimator.types import Pose2, PoseEstimate

JUDGE_AFTER_S = 3.0  # global localisation is judged after this
WRONG_LOCK_M = 0.5
RECOVER_WITHIN_S = 2.0
KIDNAP_M = 10.0


def warehouse_map(seed: int = 0) -> Map:
    """The default warehouse's static geometry as a perfect map."""
    return from_segments(default_warehouse(seed).segments)


def big_world() -> World:
    """A 60 × 40 m warehouse: the default one in its south-west, three long rack aisles of
    random pallets north of it, outer walls round all."""
    base = default_warehouse(0)
    segs = [s for s in base.segments.tolist() if max(s[1], s[3]) < 24.9 or min(s[0], s[2]) < 0.1]
    # The default hall's north wall becomes an inner wall with two openings.
    segs = [s for s in segs if not (s[1] == s[3] == 25.0)]
    segs += [[0.0, 25.0, 10.0, 25.0], [13.0, 25.0, 30.0, 25.0], [33.0, 25.0, 40.0, 25.0]]
    for k, y in enumerate((29.0, 34.0)):
        aisle = rack_aisle_world(n_bays=19, aisle_width_m=2.6, pallets=True, seed=10 + k)
        segs += (aisle.segments + np.array([3.0, y, 3.0, y])).tolist()
    segs += [[0.0, 0.0, 0.0, 40.0], [0.0, 40.0, 60.0, 40.0], [60.0, 40.0, 60.0, 0.0]]
    segs += [[40.0, 0.0, 60.0, 0.0], [40.0, 0.0, 40.0, 18.0], [40.0, 21.0, 40.0, 25.0]]
    for x, y in ((46.0, 6.0), (52.0, 12.0), (47.0, 18.0), (55.0, 5.0)):
        segs += _box(x, y, 1.2, 1.0)
    return World(np.array(segs))


def _box(cx: float, cy: float, w: float, h: float) -> list[list[float]]:
    c = [(cx - w / 2, cy - h / 2), (cx + w / 2, cy - h / 2), (cx + w / 2, cy + h / 2)]
    c.append((cx - w / 2, cy + h / 2))
    return [[*c[i], *c[(i + 1) % 4]] for i in range(4)]


@dataclass(frozen=True, slots=True, eq=False)
class LocaliseRun:
    """One run: per scan the stamp (s), true and estimated laser poses in the map (n, 3), the
    state, and the odometry's and the localiser's own times (s of this thread's CPU: one
    core's time, whatever else the machine runs)."""

    stamps_s: FloatArray
    truth: FloatArray
    poses: FloatArray
    states: tuple[str, ...]
    odometry_s: FloatArray
    localiser_s: FloatArray
    hints: tuple[str, ...] = ()


def localise(
    world: World,
    motion: Motion,
    reference: MapReference,
    duration_s: float,
    *,
    initial: Pose2 | None = None,
    wheels: Motion | None = None,
    model: str = "rplidar",
    seed: int = 0,
    hint_at: tuple[float, Pose2] | None = None,
) -> LocaliseRun:
    """Drive `motion` through `world` for `duration_s` and localise every scan in the map.

    `wheels`: the motion the wheel odometry measures (a carried robot's wheels do not see the
    carry); None: lidar odometry alone. `hint_at`: a `set_pose` hint at that time.
    """
    sensor = SENSORS[model]
    sim = Simulator(world, motion, sensor, seed=seed)
    n = int(duration_s * sensor.rate_hz)
    track: OdometryTrack | None = None
    odo_ns = odo_xyt = None
    if wheels is not None:
        odo = WheelOdometry(wheels, seed=seed, duration_s=duration_s + 1.0)
        odo_t, odo_xyt = odo.samples()
        odo_ns = np.round(odo_t * 1e9).astype(np.int64)
        track = OdometryTrack()
    est = RobustEstimator()
    loc = Localiser(reference, initial=initial)
    fed = 0
    stamps, truth, poses, states, hints = [], [], [], [], []
    t_odo, t_loc = [], []
    for i in range(n):
        s = sim.scan(i)
        scan = s.to_scan()
        if track is not None and odo_ns is not None and odo_xyt is not None:
            until_ns = scan.stamp_ns + round(sensor.n_beams * sensor.beam_period_s * 1e9)
            while fed < odo_ns.shape[0] and odo_ns[fed] <= until_ns:
                x, y, th = odo_xyt[fed].tolist()
                track.add(int(odo_ns[fed]), Pose2(x, y, th))
                fed += 1
        if hint_at is not None and abs(s.start_s - hint_at[0]) < 0.5 / sensor.rate_hz:
            loc.set_pose(hint_at[1])
        t0 = time.thread_time()
        e: PoseEstimate = est.update(scan, track)
        est.finish()
        t1 = time.thread_time()
        out = loc.update(scan, e)
        t2 = time.thread_time()
        t_odo.append(t1 - t0)
        t_loc.append(t2 - t1)
        stamps.append(s.start_s)
        truth.append((s.truth.x_m, s.truth.y_m, s.truth.theta_rad))
        poses.append((out.pose.x_m, out.pose.y_m, out.pose.theta_rad))
        states.append(out.state)
        hints.append(out.hint)
    return LocaliseRun(
        np.array(stamps),
        np.array(truth),
        np.array(poses),
        tuple(states),
        np.array(t_odo),
        np.array(t_loc),
        tuple(hints),
    )


def errors(run: LocaliseRun) -> tuple[FloatArray, FloatArray]:
    """Per scan: translation (m) and rotation (deg) error of the pose against truth."""
    d = run.poses - run.truth
    rot = np.degrees(np.abs(np.remainder(d[:, 2] + math.pi, math.tau) - math.pi))
    return np.hypot(d[:, 0], d[:, 1]), rot


def accuracy(run: LocaliseRun, after_s: float = 0.0) -> dict[str, float]:
    """Accuracy over the scans after `after_s`: all of them count (a scan not localized
    counts with its unconfirmed pose), plus the share localized and any wrong lock."""
    trans, rot = errors(run)
    m = run.stamps_s >= after_s
    localized = np.array([s == LOCALIZED for s in run.states])
    wrong = localized & (trans > WRONG_LOCK_M)
    return {
        "scans": int(m.sum()),
        "localized_share": round(float(localized[m].mean()), 4) if m.any() else 0.0,
        "trans_mean_m": round(float(trans[m].mean()), 4),
        "trans_p99_m": round(float(np.percentile(trans[m], 99)), 4),
        "trans_max_m": round(float(trans[m].max()), 4),
        "rot_mean_deg": round(float(rot[m].mean()), 4),
        "wrong_locks": int(wrong.sum()),
    }


def cost(run: LocaliseRun) -> dict[str, object]:
    """The localiser's time per scan against the odometry's in the same run: over the scans
    tracked (localized before and after: tracking against the map) and over all of them."""
    loc = np.array([s == LOCALIZED for s in run.states])
    tracked = loc[1:] & loc[:-1]
    odo_all, loc_all = float(np.mean(run.odometry_s)), float(np.mean(run.localiser_s))
    odo_t = float(np.mean(run.odometry_s[1:][tracked])) if tracked.any() else math.nan
    loc_t = float(np.mean(run.localiser_s[1:][tracked])) if tracked.any() else math.nan
    return {
        "odometry_ms": round(odo_t * 1e3, 3),
        "tracking_ms": round(loc_t * 1e3, 3),
        "tracking_ratio": round(loc_t / odo_t, 3),
        "all_scans_ratio": round(loc_all / odo_all, 3),
    }


def scenario_run(
    scenario: Scenario, reference: MapReference, *, initial: bool, duration_s: float | None = None
) -> LocaliseRun:
    """A named scenario's route localised in the map (fused wheels), with or without its
    true first pose as the hint."""
    end_s = scenario.duration_s if duration_s is None else min(duration_s, scenario.duration_s)
    first = Simulator(scenario.world, scenario.motion, SENSORS["rplidar"]).scan(0).truth
    return localise(
        scenario.world,
        scenario.motion,
        reference,
        end_s,
        initial=first if initial else None,
        wheels=scenario.motion,
    )


class Kidnap:
    """A robot driving at a constant twist, carried to another pose at `at_s` (the wheels do
    not see it: they go on measuring the twist)."""

    def __init__(self, before: ConstantTwist, after: Pose2, at_s: float) -> None:
        self.before = before
        self.at_s = at_s
        here = before.pose_at(at_s)
        self._jump = after.compose(here.inverse())

    def poses_at(self, t_s: npt.ArrayLike) -> FloatArray:
        t = np.asarray(t_s, dtype=np.float64).reshape(-1)
        p = self.before.poses_at(t)
        late = t >= self.at_s
        if late.any():
            j = self._jump
            c, s = math.cos(j.theta_rad), math.sin(j.theta_rad)
            q = p[late]
            p[late] = np.column_stack(
                (
                    j.x_m + c * q[:, 0] - s * q[:, 1],
                    j.y_m + s * q[:, 0] + c * q[:, 1],
                    q[:, 2] + j.theta_rad,
                )
            )
        return p

    def pose_at(self, t_s: float) -> Pose2:
        x, y, th = self.poses_at([t_s])[0]
        return Pose2(float(x), float(y), float(th))

    def velocity_at(self, t_s: float) -> tuple[float, float, float]:
        return self.before.velocity_at(t_s)


def free_poses(world: World, rng: np.random.Generator, n: int, clearance_m: float) -> FloatArray:
    """`n` random poses inside the default warehouse, clear of everything by `clearance_m`
    and outside the rack rows."""
    out: list[tuple[float, float, float]] = []
    while len(out) < n:
        xy = rng.uniform((0.5, 0.5), (39.5, 24.5), size=(64, 2))
        ok = world.clearance(xy) >= clearance_m
        for y_south, double in RACK_ROWS:
            depth = (2 * RACK_DEPTH_M + FLUE_M) if double else RACK_DEPTH_M
            ok &= ~(
                (xy[:, 1] > y_south - 0.3)
                & (xy[:, 1] < y_south + depth + 0.3)
                & (xy[:, 0] > 6.0)
                & (xy[:, 0] < 31.5)
            )
        for x, y in xy[ok]:
            out.append((float(x), float(y), float(rng.uniform(-math.pi, math.pi))))
    return np.array(out[:n])


@dataclass(frozen=True, slots=True)
class KidnapResult:
    recovered_s: float | None  # time from the carry to the first correct `localized` scan
    wrong_locks: int  # `localized` scans more than WRONG_LOCK_M off
    relocalise_compute_s: float  # the localiser's own time from the carry to recovery


def kidnap_trial(
    reference: MapReference, world: World, rng: np.random.Generator, *, seed: int = 0
) -> KidnapResult:
    """Localized at a random place (from its true pose as the hint), then carried 10 m in a
    random direction to a random heading; scored for `RECOVER_WITHIN_S` + 1 s after."""
    while True:
        a = free_poses(world, rng, 1, 1.2)[0]
        bearing = rng.uniform(-math.pi, math.pi)
        b = (a[0] + KIDNAP_M * math.cos(bearing), a[1] + KIDNAP_M * math.sin(bearing))
        cands = free_poses(world, rng, 400, 1.2)
        d = np.hypot(cands[:, 0] - b[0], cands[:, 1] - b[1])
        if d.min() < 0.6:
            after = cands[int(np.argmin(d))]
            break
    v, w = float(rng.uniform(0.1, 0.4)), float(rng.uniform(-0.3, 0.3))
    before = ConstantTwist(Pose2(*a), vx_mps=v, omega_radps=w)
    at_s = 2.0
    motion = Kidnap(before, Pose2(*after), at_s)
    first = Simulator(world, motion, SENSORS["rplidar"]).scan(0).truth
    run = localise(
        world,
        motion,
        reference,
        at_s + RECOVER_WITHIN_S + 1.0,
        initial=first,
        wheels=before,
        seed=seed,
    )
    trans, _ = errors(run)
    localized = np.array([s == LOCALIZED for s in run.states])
    wrong = int((localized & (trans > WRONG_LOCK_M)).sum())
    late = run.stamps_s >= at_s
    good = np.flatnonzero(late & localized & (trans <= WRONG_LOCK_M))
    recovered = float(run.stamps_s[good[0]] - at_s) if good.size else None
    until = good[0] + 1 if good.size else len(run.stamps_s)
    compute = float(run.localiser_s[np.flatnonzero(late)[0] : until].sum())
    return KidnapResult(recovered, wrong, compute)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="lidarloc bench localise", description=__doc__)
    parser.add_argument("--kidnaps", type=int, default=100)
    parser.add_argument("--seconds", type=float, default=0.0, help="stop each route early")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true", help="one JSON object per line")
    args = parser.parse_args(argv)

    def emit(name: str, figures: dict[str, object]) -> None:
        if args.json:
            print(json.dumps({"figure": name, **figures}), flush=True)
        else:
            text = "  ".join(f"{k}={v}" for k, v in figures.items())
            print(f"{name:<34}{text}", flush=True)

    vector = warehouse_map(0)
    t0 = time.perf_counter()
    ref = MapReference(vector)
    emit("map index build (40x25 m)", {"build_s": round(time.perf_counter() - t0, 3)})
    grid_ref = MapReference(grid_only(vector))
    for name in ("warehouse-turns", "people"):
        scenario = make_scenario(name)
        for label, reference in (("vector", ref), ("grid", grid_ref)):
            for initial in (True, False):
                run = scenario_run(
                    scenario, reference, initial=initial, duration_s=args.seconds or None
                )
                figures: dict[str, object] = dict(accuracy(run, 0.0 if initial else JUDGE_AFTER_S))
                if label == "vector" and initial:
                    figures |= cost(run)
                if not initial:
                    first = next(
                        (k for k, s in enumerate(run.states) if s == LOCALIZED), len(run.states)
                    )
                    figures["first_localized_s"] = (
                        round(float(run.stamps_s[first]), 2) if first < len(run.states) else None
                    )
                    figures["global_compute_s"] = round(
                        float(run.localiser_s[: first + 1].sum()), 3
                    )
                emit(f"{name} {label} {'initial' if initial else 'global'}", figures)
    # Global localisation on a 60 x 40 m map: the localiser's own time until localized.
    world = big_world()
    t0 = time.perf_counter()
    big = MapReference(from_segments(world.segments))
    build_s = time.perf_counter() - t0
    rng = np.random.default_rng(args.seed)
    times, found, wrong = [], 0, 0
    for p in free_poses(world, rng, 10, 1.2):
        motion = ConstantTwist(Pose2(*p), vx_mps=0.3, omega_radps=0.1)
        run = localise(world, motion, big, 3.0)
        trans, _ = errors(run)
        loc = np.array([s == LOCALIZED for s in run.states])
        wrong += int((loc & (trans > WRONG_LOCK_M)).sum())
        k = np.flatnonzero(loc)
        if k.size:
            found += 1
            times.append(float(run.localiser_s[: k[0] + 1].sum()))
    emit(
        "global localisation 60x40 m",
        {
            "build_s": round(build_s, 3),
            "localized": f"{found}/10",
            "compute_s_mean": round(float(np.mean(times)), 3) if times else None,
            "compute_s_max": round(float(np.max(times)), 3) if times else None,
            "wrong_locks": wrong,
        },
    )
    # Kidnaps.
    rng = np.random.default_rng(args.seed + 1)
    world0 = default_warehouse(0)
    results = [kidnap_trial(ref, world0, rng, seed=k) for k in range(args.kidnaps)]
    rec = [r.recovered_s for r in results if r.recovered_s is not None]
    within = sum(1 for r in rec if r <= RECOVER_WITHIN_S)
    emit(
        "kidnaps (10 m)",
        {
            "n": len(results),
            "recovered_within_2s": f"{within}/{len(results)}",
            "recovered_s_median": round(float(np.median(rec)), 2) if rec else None,
            "recovered_s_max": round(float(np.max(rec)), 2) if rec else None,
            "wrong_lock_trials": sum(1 for r in results if r.wrong_locks),
            "relocalise_compute_s_mean": round(
                float(np.mean([r.relocalise_compute_s for r in results])), 3
            ),
        },
    )
    return 0
