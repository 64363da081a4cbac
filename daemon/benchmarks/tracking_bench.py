"""`lidarloc bench tracking`: the warehouse's hard cases, truth-scored, lidar alone and fused.

Each named scenario of `drivers.sim.scenarios` is rendered with a simulated lidar (the real
sweep timing) and a simulated wheel odometry (50 Hz on its own clock, 2 % / 1.5 % scale errors,
random walk). The estimator runs lidar-only and fused; the wheel odometry alone is scored the
same way. Figures: motion errors over 1 s and 5 s windows (whole run, turns and spins, the
corridor), the largest estimated speed in the corridor against the true top speed, and the
share of poses whose true error lies inside the published covariance's 95 % ellipse.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass

import numpy as np

from drivers.sim.odometry import WheelOdometry
from drivers.sim.scenarios import SCENARIOS, Scenario, make_scenario
from drivers.sim.sensor import SENSORS
from drivers.sim.simulator import Simulator
from estimator.odometry import OdometryNoise, OdometryTrack
from estimator.params import RobustParams
from estimator.robust import RobustEstimator
from estimator.scan import FloatArray
from estimator.types import Pose2

CHI2_3DOF_95 = 7.815  # the 95 % quantile of χ² with 3 degrees of freedom
# "fused": the default noise model (wide enough for any base); "fused-matched": the noise the
# simulated base has, as its `[odometry]` configuration would state it (about 1.5× its 2 % and
# 1.5 % scale errors, its random walk in the floors).
MODES = ("lidar", "fused", "fused-matched", "wheels")
SIM_BASE_NOISE = OdometryNoise(
    sigma_m_per_m=0.03,
    sigma_rad_per_rad=0.025,
    sigma_rad_per_m=0.005,
    sigma_m_per_rad=0.01,
    sigma_across_m_per_m=0.005,
    floor_m=0.002,
    floor_rad=math.radians(0.1),
)


@dataclass(frozen=True, slots=True, eq=False)
class Run:
    """One run over a scenario: stamps (s), true and estimated poses (n, 3), covariances
    (n, 3, 3) of the estimate (None for the wheels), and how many scans were fused or had
    their lidar rejected."""

    stamps_s: FloatArray
    truth: FloatArray
    poses: FloatArray
    covariances: FloatArray | None
    fused: int = 0
    rejected: int = 0
    degenerate: int = 0


def track_scenario(
    scenario: Scenario,
    mode: str,
    *,
    model: str = "rplidar",
    seed: int = 0,
    duration_s: float | None = None,
    params: RobustParams | None = None,
) -> Run:
    """Run `mode` (one of `MODES`) over `scenario` with the sensor `model`."""
    sensor = SENSORS[model]
    sim = Simulator(scenario.world, scenario.motion, sensor, seed=seed)
    end_s = scenario.duration_s if duration_s is None else min(duration_s, scenario.duration_s)
    n = int(end_s * sensor.rate_hz)
    odo = WheelOdometry(scenario.motion, seed=seed, duration_s=end_s + 1.0)
    odo_t, odo_xyt = odo.samples()
    odo_ns = np.round(odo_t * 1e9).astype(np.int64)
    track = OdometryTrack(noise=SIM_BASE_NOISE if mode == "fused-matched" else None)
    est = RobustEstimator(params)
    est.reset(sim.scan(0).truth)
    fed = 0
    stamps, truth, poses, covs = [], [], [], []
    fused = rejected = degenerate = 0
    for i in range(n):
        s = sim.scan(i)
        scan = s.to_scan()
        # The base's samples that have arrived by the end of this sweep.
        until_ns = scan.stamp_ns + round(sensor.n_beams * sensor.beam_period_s * 1e9)
        while fed < odo_ns.shape[0] and odo_ns[fed] <= until_ns:
            x, y, th = odo_xyt[fed].tolist()
            track.add(int(odo_ns[fed]), Pose2(x, y, th))
            fed += 1
        stamps.append(s.start_s)
        truth.append((s.truth.x_m, s.truth.y_m, s.truth.theta_rad))
        if mode == "wheels":
            poses.append(tuple(odo_xyt[max(fed - 1, 0)]))  # placeholder, replaced below
            continue
        e = est.update(scan, track if mode.startswith("fused") else None)
        est.finish()
        poses.append((e.pose.x_m, e.pose.y_m, e.pose.theta_rad))
        covs.append(e.covariance)
        fused += e.odometry_fused
        rejected += e.lidar_rejected
        degenerate += e.degenerate
    stamps_a = np.array(stamps)
    truth_a = np.array(truth)
    if mode == "wheels":
        # The wheels' pose at each scan's stamp, started at the true first pose.
        base = np.column_stack(
            [np.interp(stamps_a, odo_t, odo_xyt[:, j]) for j in range(2)]
            + [np.interp(stamps_a, odo_t, np.unwrap(odo_xyt[:, 2]))]
        )
        rel = _between(np.repeat(base[:1], len(base), axis=0), base)
        start = Pose2(*truth_a[0])
        out = [start.compose(Pose2(*r)) for r in rel.tolist()]
        return Run(stamps_a, truth_a, np.array([(p.x_m, p.y_m, p.theta_rad) for p in out]), None)
    return Run(stamps_a, truth_a, np.array(poses), np.array(covs), fused, rejected, degenerate)


def _between(a: FloatArray, b: FloatArray) -> FloatArray:
    """Row-wise a⁻¹ ∘ b of (n, 3) poses."""
    c, s = np.cos(a[:, 2]), np.sin(a[:, 2])
    dx, dy = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    dth = np.remainder(b[:, 2] - a[:, 2] + math.pi, math.tau) - math.pi
    return np.column_stack((c * dx + s * dy, -s * dx + c * dy, dth))


def window_errors(run: Run, window_s: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Per window start: the translation (m) and rotation (deg) error of the motion over
    `window_s`, and the window's start time."""
    period = float(np.median(np.diff(run.stamps_s)))
    k = max(round(window_s / period), 1)
    if run.stamps_s.shape[0] <= k:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    true_rel = _between(run.truth[:-k], run.truth[k:])
    est_rel = _between(run.poses[:-k], run.poses[k:])
    err = _between(true_rel, est_rel)
    return np.hypot(err[:, 0], err[:, 1]), np.degrees(np.abs(err[:, 2])), run.stamps_s[:-k]


def consistency(run: Run) -> float:
    """Share of poses whose true error falls inside the published covariance's 95 % ellipse
    (the poses relative to the first, as the estimator's odom frame is)."""
    if run.covariances is None:
        return math.nan
    err = run.truth - run.poses
    err[:, 2] = np.remainder(err[:, 2] + math.pi, math.tau) - math.pi
    inside = []
    for e, cov in zip(err[1:], run.covariances[1:], strict=True):
        try:
            nees = float(e @ np.linalg.solve(cov + 1e-12 * np.eye(3), e))
        except np.linalg.LinAlgError:
            nees = math.inf
        inside.append(nees <= CHI2_3DOF_95)
    return float(np.mean(inside)) if inside else math.nan


def score(run: Run, scenario: Scenario) -> dict[str, object]:
    """The figures of one run."""
    out: dict[str, object] = {}
    for window_s in (1.0, 5.0):
        trans, rot, t = window_errors(run, window_s)
        block: dict[str, object] = {
            "trans_m": _stat(trans),
            "rot_deg": _stat(rot),
        }
        for seg in ("turns", "spins", "corridor"):
            if scenario.segments.get(seg):
                m = scenario.mask(seg, t) & scenario.mask(seg, t + window_s)
                if m.any():
                    block[seg] = {"trans_m": _stat(trans[m]), "rot_deg": _stat(rot[m])}
        out[f"{window_s:g}s"] = block
    if scenario.segments.get("corridor"):
        dt = np.diff(run.stamps_s)
        speed = np.hypot(*np.diff(run.poses[:, :2], axis=0).T) / dt
        true_speed = np.hypot(*np.diff(run.truth[:, :2], axis=0).T) / dt
        m = scenario.mask("corridor", run.stamps_s[1:])
        out["corridor_speed_mps"] = {
            "estimated_max": round(float(speed[m].max()), 3) if m.any() else None,
            "true_max": round(float(true_speed[m].max()), 3) if m.any() else None,
        }
    end = _between(run.truth[:1], run.truth[-1:])[0], _between(run.poses[:1], run.poses[-1:])[0]
    end_err = _between(end[0][None], end[1][None])[0]
    out["end_error"] = {
        "trans_m": round(float(math.hypot(end_err[0], end_err[1])), 4),
        "rot_deg": round(math.degrees(abs(float(end_err[2]))), 3),
    }
    if run.covariances is not None:
        out["inside_95"] = round(consistency(run), 4)
        out["fused"], out["lidar_rejected"] = run.fused, run.rejected
        out["degenerate"] = run.degenerate
    return out


def _stat(x: FloatArray) -> dict[str, float]:
    if x.size == 0:
        return {"mean": math.nan, "max": math.nan}
    return {"mean": round(float(x.mean()), 4), "max": round(float(x.max()), 4)}


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="lidarloc bench tracking", description=__doc__)
    parser.add_argument("--scenario", choices=SCENARIOS, action="append")
    parser.add_argument("--model", choices=sorted(SENSORS), default="rplidar")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--seconds", type=float, default=0.0, help="stop each run early")
    parser.add_argument("--json", action="store_true", help="one JSON object per line")
    args = parser.parse_args(argv)
    for name in args.scenario or SCENARIOS:
        scenario = make_scenario(name, seed=args.seed)
        for mode in MODES:
            run = track_scenario(
                scenario, mode, model=args.model, seed=args.seed, duration_s=args.seconds or None
            )
            figures = score(run, scenario)
            if args.json:
                print(json.dumps({"scenario": name, "model": args.model, "mode": mode, **figures}))
            else:
                print(_line(name, args.model, mode, figures))
    return 0


def _line(name: str, model: str, mode: str, f: dict[str, object]) -> str:
    def w(key: str, sub: str | None = None) -> str:
        block = f.get(key)
        if not isinstance(block, dict):
            return ""
        if sub is not None:
            block = block.get(sub)
            if not isinstance(block, dict):
                return ""
        t, r = block["trans_m"], block["rot_deg"]
        return f"{t['mean']:.4f}/{t['max']:.3f} m {r['mean']:.3f}/{r['max']:.2f}°"

    parts = [f"{name:<16}{model:<8}{mode:<14}", f"1s {w('1s')}", f"5s {w('5s')}"]
    for seg in ("turns", "spins", "corridor"):
        text = w("1s", seg)
        if text:
            parts.append(f"{seg} 1s {text}")
    speed = f.get("corridor_speed_mps")
    if isinstance(speed, dict):
        parts.append(f"corridor v max {speed['estimated_max']} (true {speed['true_max']}) m/s")
    if "inside_95" in f:
        parts.append(f"in 95% {f['inside_95']:.1%} rej {f['lidar_rejected']}")
    return " | ".join(parts)
