"""The estimator's hot loops as plain functions on arrays: compiled where numba is installed.

Two implementations of one set of functions (same names, signatures and results to 1e-9):
`numpy_kernels`, the reference (whole-array numpy, the arithmetic the estimator always ran), and
`numba_kernels`, the same arithmetic as loops compiled by numba. The estimator's modules call
`kernels.active()`, chosen once at import by the environment variable `LIDARLOC_KERNELS`:

    numba   the compiled kernels (an error if numba does not import)
    numpy   the reference
    auto    (default, also when unset or empty) numba when it imports, else numpy

`select(name)` switches at run time (the tests run both on the same scenes). The first call of a
compiled kernel compiles it, or loads it from numba's cache (`NUMBA_CACHE_DIR`) when an earlier
run compiled it; `warm_up()` does that for every kernel at once, on a small scene, and
`prepare()`, which `RobustEstimator()` calls, once per process.
"""

from __future__ import annotations

import importlib
import os
from types import ModuleType

from estimator.kernels import numpy_kernels
from estimator.kernels.numpy_kernels import FloatArray

ENV = "LIDARLOC_KERNELS"
CHOICES = ("auto", "numba", "numpy")


class KernelsError(RuntimeError):
    """The kernels asked for (by `LIDARLOC_KERNELS` or `select`) cannot be had."""


def load(name: str) -> ModuleType:
    """The kernel module `name` ("numpy", "numba" or "auto": the best available)."""
    if name not in CHOICES:
        raise KernelsError(f"{ENV}={name!r}: expected one of {', '.join(CHOICES)}")
    if name == "numpy":
        return numpy_kernels
    try:
        return importlib.import_module("estimator.kernels.numba_kernels")
    except ImportError as exc:
        if name == "numba":
            raise KernelsError(f"{ENV}=numba but numba does not import: {exc}") from exc
        return numpy_kernels


def available() -> tuple[str, ...]:
    """The implementations that load here: "numpy", and "numba" when it imports."""
    return ("numpy", "numba") if load("auto") is not numpy_kernels else ("numpy",)


_active: ModuleType = load(os.environ.get(ENV, "").strip().lower() or "auto")


def active() -> ModuleType:
    """The kernel module in use."""
    return _active


def name() -> str:
    """The name of the kernels in use: "numba" or "numpy"."""
    return str(_active.NAME)


def select(choice: str) -> ModuleType:
    """Use the kernels `choice` from now on; returns the module (raises `KernelsError`)."""
    global _active
    _active = load(choice)
    return _active


_prepared: set[str] = set()


def prepare() -> None:
    """`warm_up()` once per process and implementation (the estimator calls it when it is
    made): compiling, or loading from the cache, at the first scan instead would stall that
    scan by up to a second warm, and by the whole compile cold."""
    if _active.NAME in _prepared:
        return
    _prepared.add(_active.NAME)
    if _active is not numpy_kernels:
        warm_up()


def warm_up() -> float:
    """Compile (or load from the cache) every kernel of the active implementation by running
    the estimator on a small synthetic scene; returns the seconds it took."""
    import time

    import numpy as np

    from estimator.robust import RobustEstimator
    from estimator.scan import Scan

    _prepared.add(_active.NAME)  # the estimator made here must not warm up again
    started = time.perf_counter()
    angles = np.linspace(-np.pi, np.pi, 360, endpoint=False)
    est = RobustEstimator()
    for k in range(4):
        # A 6 m × 4 m room with a box, seen from a point moving 5 cm per scan, the last two
        # with beam times (the deskew and the refit of a keyframe).
        ranges = _room_ranges(angles, 0.05 * k)
        tau = np.linspace(0.0, 0.1, angles.shape[0]) if k >= 2 else None
        est.update(Scan.from_ranges(k * 100_000_000, angles, ranges, time_offsets_s=tau))
        est.finish()
    # Every kernel the estimator's modules call from Python, once, with the types they give it.
    from estimator.corners import find_corners
    from estimator.features import extract
    from estimator.line_index import local_normals
    from estimator.lines import fit_lines
    from estimator.segments import break_before, is_ring, split

    ranges = _room_ranges(angles, 0.0)
    ok = np.isfinite(ranges)
    xy = np.column_stack((ranges * np.cos(angles), ranges * np.sin(angles)))[ok]
    spacing = float(angles[1] - angles[0])
    prm = est.params
    feats = extract(xy, angles[ok], spacing, prm.segments, prm.corners, prm.range_sigma_m)
    lines = feats.lines
    seg, cor = prm.segments, prm.corners
    fit_lines(feats.xy, lines.start, lines.stop, prm.range_sigma_m)
    find_corners(lines, *feats.neighbours, cor.min_angle_rad, cor.max_gap_m, cor.sigma_floor_m)
    local_normals(
        feats.xy, spacing, seg.clutter_normal_radius_m, seg.clutter_planarity, seg.normal_window_rad
    )
    index = feats.index(seg)
    z = feats.xy[:, 0] + 1j * feats.xy[:, 1]
    index.lookup(z, nearest_of_three=True)
    index.lookup(z, nearest_of_three=False)
    ring = is_ring(angles[ok])
    breaks = break_before(
        feats.xy, angles[ok], seg.breakpoint_lambda_rad, prm.range_sigma_m, ring=ring
    )
    starts = np.flatnonzero(breaks)
    stops = np.append(starts[1:], len(feats.xy))
    split(feats.xy, starts, stops, seg.split_tol_m, seg.split_tol_per_m, seg.min_points)
    return time.perf_counter() - started


def _room_ranges(angles_rad: FloatArray, x_m: float) -> FloatArray:
    """Ranges from (x_m, 0) to the walls of a 6 × 4 m room centred there, with a box."""
    import numpy as np

    a = angles_rad
    c, s = np.cos(a), np.sin(a)
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(c > 0, (3.0 - x_m) / c, (-3.0 - x_m) / c)
        ty = np.where(s > 0, 2.0 / s, -2.0 / s)
        r = np.minimum(np.abs(tx), np.abs(ty))
        # A box 0.4 m wide at (1.5, 1.0) - x_m: its near face x = 1.3 - x_m, 0.8 ≤ y ≤ 1.2.
        tb = (1.3 - x_m) / c
        yb = tb * s
        box = (c > 0) & (yb >= 0.8) & (yb <= 1.2)
        r = np.where(box & (tb < r), tb, r)
    return np.asarray(r)
