"""Helpers for the driver-on-fake-device tests: reading with a deadline, matching truth."""

from __future__ import annotations

import time

import numpy as np

from drivers.driver import LidarDriver
from drivers.sim import SimScan
from estimator.scan import Scan


def read_scans(drv: LidarDriver, n: int, timeout_s: float = 5.0) -> list[Scan]:
    """Read until `n` scans arrived; fails the test at the deadline."""
    deadline = time.monotonic() + timeout_s
    scans: list[Scan] = []
    while len(scans) < n:
        assert time.monotonic() < deadline, f"only {len(scans)} of {n} scans in {timeout_s} s"
        scans += drv.read_scans()
    return scans


def wrap(a: np.ndarray) -> np.ndarray:
    return np.asarray(np.pi - np.mod(np.pi - a, 2 * np.pi))


def match_truth(scan: Scan, history: list[SimScan]) -> SimScan:
    """The streamed revolution this scan decodes: same beams, same angles, closest ranges."""
    best: tuple[float, SimScan] | None = None
    for sim in history:
        if sim.angles_rad.shape != scan.angles_rad.shape:
            continue
        if np.abs(wrap(scan.angles_rad - sim.angles_rad)).max() > 1e-3:
            continue
        both = scan.valid & sim.valid
        err = (
            float(np.abs(scan.ranges_m[both] - sim.ranges_m[both]).mean()) if both.any() else np.inf
        )
        if best is None or err < best[0]:
            best = (err, sim)
    assert best is not None, "no streamed revolution has this scan's beam layout"
    # beyond the wire's rounding, the revolution is no longer in the fake's history
    assert best[0] < 0.002, f"no streamed revolution matches (best mean error {best[0]:.4f} m)"
    return best[1]
