"""`lidarloc bench estimator --kernels … --peers --cpu`: the robust mode timed per kernel
implementation and the two peer scan matchers timed on the same scans."""

from __future__ import annotations

import re

import numpy as np
import pytest

from daemon.benchmarks.estimator_bench import _numpy_point_to_line_icp, main
from estimator import kernels


def test_prints_each_kernels_time_and_the_peers(capsys: pytest.CaptureFixture[str]) -> None:
    """One robust line per kernel implementation and one per peer with its ratio to them, for
    every input (the simulated one at least)."""
    chosen = ",".join(kernels.available())
    argv = ["--modes", "robust", "--scans", "4", "--sim-scans", "5", "--kernels", chosen]
    assert main([*argv, "--peers", "--cpu"]) == 0
    out = capsys.readouterr().out
    assert "timed by the thread CPU time" in out
    sim = [line for line in out.splitlines() if line.startswith("sim hokuyo")]
    rows = {line[35:].split()[0]: line for line in sim}
    for impl in kernels.available():
        _row, n, median, p99 = rows[f"robust/{impl}"][35:].split()
        assert int(n) == 5 and 0.0 < float(median) <= float(p99)
    icp = rows["numpy-p2l-icp"]
    assert re.search(r"its time / robust's: robust/numpy [\d.]+×", icp)
    gicp = rows["small_gicp-icp"]
    assert "skipped: small_gicp is not installed" in gicp or "robust/numpy" in gicp


def test_an_unavailable_kernel_choice_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--kernels", "fortran", "--scans", "2", "--sim-scans", "2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--kernels fortran: not available here" in err[0]


def test_the_numpy_point_to_line_peer_recovers_a_known_motion() -> None:
    """The peer is a real registration: a room's points moved by a known motion come back."""
    t = np.linspace(0.0, 1.0, 60)
    walls = [
        np.column_stack((-3.0 + 7.0 * t, np.full(60, -2.0))),
        np.column_stack((np.full(60, 4.0), -2.0 + 5.0 * t)),
        np.column_stack((4.0 - 7.0 * t, np.full(60, 3.0))),
        np.column_stack((np.full(60, -3.0), 3.0 - 5.0 * t)),
    ]
    target = np.vstack(walls)
    theta, tx, ty = 0.03, 0.05, -0.04
    c, s = np.cos(theta), np.sin(theta)
    # source = R⁻¹ (target − t): the transform source → target is (R, t).
    source = (target - [tx, ty]) @ np.array([[c, -s], [s, c]])
    got = _numpy_point_to_line_icp(target, source, np.eye(3))
    assert abs(np.arctan2(got[1, 0], got[0, 0]) - theta) < 1e-4
    assert abs(got[0, 2] - tx) < 2e-3 and abs(got[1, 2] - ty) < 2e-3
