"""`lidarloc bench reference`: how much of a log's relations error is the reference's own.

The relations metric compares an estimate's relative motions with a reference's (the CARMEN
logs' relations, from a corrected trajectory). The reference has errors of its own, and no
estimator can score below them. They are measurable: the lidar alone and the log's wheel
odometry are independent measurements of the same motion, so their errors against the
reference are correlated only through the reference's. Per axis of a relation's frame (x along
the laser, y across, θ), for relations of at most 5 s (the local ones):

    cov(lidar error, wheels error) = the reference's own variance,

if the lidar's and the wheels' own errors are independent of each other and of the reference's.
What is left of each variance is that source's own. From these the benchmark prints, per log:

  * the measured local means (lidar alone, wheels alone, fused, as `lidarloc eval`),
  * per axis the standard deviations: each source's own and the reference's,
  * two estimates of the mean a perfect fusion could reach, scaled from the lidar's measured
    mean by the ratio of root-mean-square errors: the reference's own error alone (the floor
    of any estimator), and an ideal fusion of the two independent sources, each weighted by
    its true variance (the floor of any fusion of these two sources that does not adapt to
    the scene scan by scan).

The wheels' errors are heavy-tailed (slips, a reversed encoder): they make the covariance less
certain, not biased, so no relation is left out; the bootstrap's 95 % interval of the
reference's share says how certain it is. Deterministic; about 30 s for the three logs.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

LOGS = ("intel", "aces", "fr079")
AXES = ("x", "y", "θ")


def main(argv: list[str]) -> int:
    from daemon.benchmarks.estimator_bench import DataError, carmen_data_dir

    parser = argparse.ArgumentParser(prog="lidarloc bench reference", description=__doc__)
    parser.add_argument(
        "--data", help="shared data folder (default $LIDARLOC_DATA or ../shared/data)"
    )
    parser.add_argument("--logs", default=",".join(LOGS), help="comma-separated CARMEN logs")
    args = parser.parse_args(argv)
    try:
        carmen = carmen_data_dir(args.data)
    except DataError as exc:
        print(f"lidarloc bench reference: {exc}")
        return 1
    if carmen is None:
        print("lidarloc bench reference: no shared data (../shared/data or $LIDARLOC_DATA)")
        return 1
    for name in args.logs.split(","):
        log, relations = carmen / name / f"{name}.clf.gz", carmen / name / f"{name}.relations"
        if not (log.is_file() and relations.is_file()):
            print(f"lidarloc bench reference: {name}: no {log} or {relations}")
            return 1
        _report(name, _decompose(log, relations))
    return 0


def _trajectories(log: Path) -> dict[str, Any]:
    """Stamps, and the laser's poses by the lidar alone, fused, and by the wheels alone."""
    import numpy as np

    from daemon.replay import LogReplay
    from estimator.robust import RobustEstimator

    out: dict[str, Any] = {}
    for mode in ("lidar", "fused"):
        est = RobustEstimator()
        stamps, poses, wheels = [], [], []
        for item in LogReplay(log, odometry=mode == "fused"):
            p = est.update(item.scan, item.track).pose
            est.finish()
            stamps.append(item.log_stamp_s)
            poses.append((p.x_m, p.y_m, p.theta_rad))
            o = item.odom_laser
            wheels.append((o.x_m, o.y_m, o.theta_rad))
        out["stamps"], out[mode], out["wheels"] = (
            np.array(stamps),
            np.array(poses),
            np.array(wheels),
        )
    return out


def _decompose(log: Path, relations_path: Path) -> dict[str, Any]:
    import numpy as np

    from drivers.carmen import read_relations
    from estimator.metrics import LOCAL_MAX_DT_S, signed_relation_errors

    runs = _trajectories(log)
    rel = read_relations(relations_path)
    err = {}
    for k in ("lidar", "fused", "wheels"):
        e, dt_s = signed_relation_errors(runs["stamps"], runs[k], rel)
        e = e[dt_s <= LOCAL_MAX_DT_S]
        e[:, 2] = np.degrees(e[:, 2])
        err[k] = e
    means = {
        k: (float(np.hypot(e[:, 0], e[:, 1]).mean()), float(np.abs(e[:, 2]).mean()))
        for k, e in err.items()
    }
    return {
        "n": err["lidar"].shape[0],
        "axes": decompose(err["lidar"], err["wheels"]),
        "means": means,
    }


def decompose(lidar_err: Any, wheels_err: Any, *, seed: int = 0) -> list[dict[str, Any]]:
    """Per column (axis) of two (n, k) arrays of signed errors against one reference: the
    lidar's variance, the reference's own (their covariance), each source's own, an ideal
    fusion's (the reference's plus the two own variances combined), and the bootstrap's 95 %
    interval of the reference's share of the lidar's variance (the wheels' errors are
    heavy-tailed: slips, a reversed encoder; they widen it, and no row is left out)."""
    import numpy as np

    rng = np.random.default_rng(seed)
    axes = []
    for k in range(lidar_err.shape[1]):
        lidar, wheels = lidar_err[:, k], wheels_err[:, k]
        cov = np.cov(lidar, wheels)
        picks = rng.integers(0, lidar.size, (300, lidar.size))
        boot = np.array([np.cov(lidar[j], wheels[j])[0, 1] for j in picks]) / cov[0, 0]
        ref = max(float(cov[0, 1]), 0.0)
        own_l, own_w = max(float(cov[0, 0]) - ref, 1e-30), max(float(cov[1, 1]) - ref, 1e-30)
        axes.append(
            {
                "lidar": float(cov[0, 0]),
                "reference": ref,
                "share_ci": (float(np.percentile(boot, 2.5)), float(np.percentile(boot, 97.5))),
                "own_lidar": own_l,
                "own_wheels": own_w,
                "ideal": ref + 1.0 / (1.0 / own_l + 1.0 / own_w),
            }
        )
    return axes


def _report(name: str, d: dict[str, Any]) -> None:
    axes, means = d["axes"], d["means"]
    print(f"== {name}: {d['n']} local relations")
    for k in ("lidar", "wheels", "fused"):
        print(f"  {k:7s} measured mean {means[k][0]:.4f} m  {means[k][1]:.3f}°")
    for ax, a in zip(AXES, axes, strict=True):
        unit = "°" if ax == "θ" else " m"
        lo, hi = a["share_ci"]
        print(
            f"  {ax}: σ lidar {math.sqrt(a['lidar']):.4f}{unit} = reference's own "
            f"{math.sqrt(a['reference']):.4f} ({a['reference'] / a['lidar']:.0%} of the variance, "
            f"95 % {lo:.0%}–{hi:.0%}) + lidar's own {math.sqrt(a['own_lidar']):.4f}; wheels' own "
            f"{math.sqrt(a['own_wheels']):.4f}"
        )
    lidar_t, lidar_r = means["lidar"]
    rms_t = math.sqrt(axes[0]["lidar"] + axes[1]["lidar"])
    rms_r = math.sqrt(axes[2]["lidar"])
    for label, key in (
        ("the reference's own error (any estimator)", "reference"),
        ("an ideal fusion of lidar and wheels", "ideal"),
    ):
        t = lidar_t * math.sqrt(axes[0][key] + axes[1][key]) / rms_t
        r = lidar_r * math.sqrt(axes[2][key]) / rms_r
        print(f"  floor: {label:42s} ≈ {t:.4f} m  {r:.3f}°")
