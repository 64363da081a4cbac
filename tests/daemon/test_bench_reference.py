"""`lidarloc bench reference`: the share of a log's relations error that is the reference's own,
found from the lidar's and the wheels' errors, which share only the reference."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from daemon.benchmarks.reference_bench import decompose, main


def test_the_shared_error_is_found_as_the_references() -> None:
    """Synthetic errors of known size: a reference off by σ_g, a lidar and wheels each off by
    their own σ, independently; the wheels with a few slips (1 %)."""
    rng = np.random.default_rng(1)
    n = 4000
    sigma_g, sigma_l, sigma_w = np.array([0.02, 0.01]), np.array([0.01, 0.02]), 0.015
    g = rng.normal(0.0, sigma_g, (n, 2))
    lidar = rng.normal(0.0, sigma_l, (n, 2)) - g
    wheels = rng.normal(0.0, sigma_w, (n, 2)) - g
    slips = rng.choice(n, 40, replace=False)
    wheels[slips] += rng.choice([-0.3, 0.3], (40, 2))  # a few slips: they widen, not bias
    axes = decompose(lidar, wheels)
    for k, axis in enumerate(axes):
        assert math.sqrt(axis["reference"]) == pytest.approx(sigma_g[k], rel=0.1)
        assert math.sqrt(axis["own_lidar"]) == pytest.approx(sigma_l[k], rel=0.15)
        lo, hi = axis["share_ci"]
        assert lo < sigma_g[k] ** 2 / (sigma_g[k] ** 2 + sigma_l[k] ** 2) < hi
        # (The wheels' own variance includes their slips, as a fusion weighing them by it.)
        own_w = sigma_w**2 + 0.01 * 0.3**2
        assert axis["own_wheels"] == pytest.approx(own_w, rel=0.2)
        ideal = sigma_g[k] ** 2 + 1.0 / (1.0 / sigma_l[k] ** 2 + 1.0 / own_w)
        assert axis["ideal"] == pytest.approx(ideal, rel=0.15)
        assert axis["reference"] < axis["ideal"] < axis["lidar"]


def test_independent_sources_share_nothing() -> None:
    rng = np.random.default_rng(2)
    axes = decompose(rng.normal(0.0, 0.01, (3000, 1)), rng.normal(0.0, 0.01, (3000, 1)))
    assert axes[0]["reference"] < 0.05 * axes[0]["lidar"]
    assert axes[0]["share_ci"][0] < 0.0 < axes[0]["share_ci"][1]


@pytest.mark.data
def test_on_a_shared_log_the_floors_lie_below_what_is_measured(
    carmen_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["--data", str(carmen_dir.parent), "--logs", "fr079"]) == 0
    out = capsys.readouterr().out
    lidar = re.search(r"lidar +measured mean ([\d.]+) m +([\d.]+)°", out)
    floors = re.findall(r"floor: .*≈ ([\d.]+) m +([\d.]+)°", out)
    assert lidar is not None and len(floors) == 2, out
    for t, r in floors:
        assert 0.0 < float(t) <= float(lidar[1]) + 1e-4
        assert 0.0 < float(r) <= float(lidar[2]) + 1e-3


def test_without_the_logs_it_says_so(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--data", str(tmp_path)]) == 1
    assert "no carmen/ folder" in capsys.readouterr().out
