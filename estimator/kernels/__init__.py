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
import threading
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


_prepared: dict[str, threading.Event] = {}  # per implementation: set once its warm-up is done
_prepared_lock = threading.Lock()
_warming = threading.local()  # set on the thread running `warm_up`: its own estimator must not wait


def _claim() -> tuple[threading.Event, bool]:
    """The active implementation's warm-up event, and whether this caller is the one to run it."""
    with _prepared_lock:
        done = _prepared.get(_active.NAME)
        if done is not None:
            return done, False
        done = _prepared[_active.NAME] = threading.Event()
    if _active is numpy_kernels:
        done.set()  # nothing to compile
        return done, False
    return done, True


def _warm_then_set(done: threading.Event) -> None:
    try:
        warm_up()
    finally:
        done.set()  # a failed warm-up leaves each kernel to compile at its first call


def prepare() -> None:
    """`warm_up()` once per process and implementation (the estimator calls it when it is
    made): compiling, or loading from the cache, at the first scan instead would stall that
    scan by up to a second warm, and by the whole compile cold. While a warm-up runs on another
    thread (`prepare_in_background`) it returns at once: a kernel called before its load is
    done waits for it (numba's dispatchers serialise compiling and loading under one lock)."""
    if getattr(_warming, "active", False):
        return
    done, first = _claim()
    if first:
        _warm_then_set(done)


def prepare_in_background() -> None:
    """Start `prepare()` on a thread of its own, for a caller with other things to do meanwhile
    (the daemon opens its device and its session: loading the kernels from a warm cache is ~1 s
    that needs neither); `wait_prepared()` then waits for it."""
    done, first = _claim()
    if first:
        threading.Thread(
            target=_warm_then_set, args=(done,), name="lidarloc-kernels", daemon=True
        ).start()


def wait_prepared(timeout_s: float | None = None) -> bool:
    """Wait for the active implementation's warm-up to end (at once if none was started);
    False if `timeout_s` passed first."""
    with _prepared_lock:
        done = _prepared.get(_active.NAME)
    return True if done is None else done.wait(timeout_s)


def warm_up() -> float:
    """Compile (or load from the cache) every kernel of the active implementation by running
    the estimator on a small synthetic scene; returns the seconds it took."""
    import time

    started = time.perf_counter()
    _warming.active = True  # the estimator made here must not warm up again, nor wait for it
    try:
        _run_every_kernel()
    finally:
        _warming.active = False
    with _prepared_lock:
        _prepared.setdefault(_active.NAME, threading.Event()).set()
    return time.perf_counter() - started


def _run_every_kernel() -> None:
    """The estimator on a small scene, then each kernel its modules call from Python."""
    import numpy as np

    from estimator.robust import RobustEstimator
    from estimator.scan import Scan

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
