"""The estimator's kernels: the compiled ones (numba) against the numpy reference, kernel by
kernel on synthetic scenes and whole estimator runs on simulated and real scans, to 1e-9; the
choice by `LIDARLOC_KERNELS`, and the fallback to numpy without numba."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest
from synthetic_scenes import corridor, make_scan, polygon, room

from estimator import kernels
from estimator.features import Features, extract
from estimator.kernels import numpy_kernels
from estimator.params import RobustParams
from estimator.robust import RobustEstimator
from estimator.scan import Scan
from estimator.types import Pose2

ROOT = Path(__file__).resolve().parents[2]
PRM = RobustParams()
TOL = 1e-9
HAVE_NUMBA = "numba" in kernels.available()
needs_numba = pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed here")


@pytest.fixture(params=["numpy", "numba"])
def impl(request: pytest.FixtureRequest) -> Iterator[ModuleType]:
    """Each kernel implementation in turn (the numba one skipped where it does not import),
    made the active one for the test."""
    if request.param not in kernels.available():
        pytest.skip("numba is not installed here")
    before = kernels.name()
    try:
        yield kernels.select(request.param)
    finally:
        kernels.select(before)


def _warehouse_like() -> list[tuple[float, float, float, float]]:
    """Racks, a corridor mouth, a pillar, boxes: short lines, clutter, many corners."""
    walls = polygon((-8.0, -4.0), (9.0, -4.0), (9.0, 5.0), (-8.0, 5.0))
    for k in range(5):  # uprights every 1.5 m
        x = -5.0 + 1.5 * k
        walls += polygon((x, 1.0), (x + 0.1, 1.0), (x + 0.1, 1.1), (x, 1.1))
    walls += polygon((2.0, -2.0), (3.1, -1.7), (2.8, -0.9), (1.8, -1.2))  # a turned box
    walls += [(5.0, -4.0, 5.0, -1.0), (6.5, 5.0, 6.5, 2.0)]  # a half-open corridor
    return walls


def _scenes() -> list[tuple[str, Scan]]:
    """Scans of several worlds, fields of view, densities and noise levels."""
    rng = np.random.default_rng(13)
    out = []
    for name, walls, pose, beams, fov, noise in (
        ("room 360°", room(), Pose2(0.3, -0.4, 0.2), 360, 2 * math.pi, 0.005),
        ("room 180° sick", room(), Pose2(-1.0, 0.5, 1.0), 181, math.pi, 0.01),
        ("corridor 270°", corridor(), Pose2(0.0, 0.2, 0.05), 1081, 1.5 * math.pi, 0.01),
        ("warehouse 360°", _warehouse_like(), Pose2(0.5, -0.3, -0.7), 720, 2 * math.pi, 0.01),
        ("warehouse 270° clean", _warehouse_like(), Pose2(-2.0, 2.0, 2.5), 1081, 4.7, 0.0),
        ("square 360° clean", polygon((-3, -2), (4, -2), (4, 3), (-3, 3)), Pose2(), 360, 6.2832, 0),
    ):
        full = 2 * math.pi if abs(fov - 2 * math.pi) < 1e-3 else fov
        out.append(
            (name, make_scan(walls, pose, n_beams=beams, fov_rad=full, noise_m=noise, rng=rng))
        )
    return out


SCENES = _scenes()


def _features(scan: Scan) -> tuple[Features, np.ndarray, np.ndarray]:
    xy = np.ascontiguousarray(scan.points_xy())
    angles = np.ascontiguousarray(scan.angles_rad[scan.valid])
    spacing = float(np.mean(np.abs(np.diff(scan.angles_rad))))
    feats = extract(xy, angles, spacing, PRM.segments, PRM.corners, PRM.range_sigma_m)
    return feats, xy, angles


def _same(got: Any, want: Any, where: str) -> None:
    """Equal structure; integers and booleans equal, floats within TOL (relative above 1)."""
    if isinstance(want, tuple):
        assert isinstance(got, tuple) and len(got) == len(want), where
        for k, (g, w) in enumerate(zip(got, want, strict=True)):
            _same(g, w, f"{where}[{k}]")
        return
    g, w = np.asarray(got), np.asarray(want)
    assert g.shape == w.shape, f"{where}: shape {g.shape} != {w.shape}"
    if w.dtype.kind in "biu":
        np.testing.assert_array_equal(g, w, err_msg=where)
    else:
        np.testing.assert_allclose(g, w, rtol=TOL, atol=TOL, err_msg=where)


def _kernel_calls(scan: Scan) -> list[tuple[str, tuple[Any, ...]]]:
    """Every kernel with the arguments the estimator gives it on this scene."""
    feats, xy, angles = _features(scan)
    lines, corners = feats.lines, feats.corners
    index = feats.index(PRM.segments)
    moved = Pose2(0.05, -0.03, 0.02)
    c, s = math.cos(moved.theta_rad), math.sin(moved.theta_rad)
    query = np.ascontiguousarray((xy - [moved.x_m, moved.y_m]) @ np.array([[c, -s], [s, c]]))
    query_z = np.ascontiguousarray(query[:, 0] + 1j * query[:, 1])
    n = len(corners)
    src, dst = corners.xy, corners.xy + np.array([0.01, -0.02])
    info = np.linalg.inv(corners.cov) if n else np.zeros((0, 2, 2))
    sums = numpy_kernels.corner_sums(src, dst, np.ascontiguousarray(info))
    x0, x_prior = np.array([0.04, -0.02, 0.01]), np.array([0.05, -0.03, 0.02])
    prior = np.diag([100.0, 100.0, 1000.0])
    gate2 = np.array([0.25, 0.1, 0.05, 0.03, 0.02, 0.01])
    kscale = 1e-4 / np.array([0.01, 0.006, 0.004, 0.002, 0.001, 0.0004])
    ci = np.arange(0, 2 * n, 2)[:n] % max(n, 1)
    return [
        ("valid_points", (scan.ranges_m, scan.angles_rad, scan.valid, 30.0)),
        ("is_ring", (angles,)),
        ("break_before", (xy, angles, PRM.segments.breakpoint_lambda_rad, PRM.range_sigma_m, True)),
        (
            "break_before",
            (xy, angles, PRM.segments.breakpoint_lambda_rad, PRM.range_sigma_m, False),
        ),
        (
            "split",
            (xy, np.array([0, 40], np.intp), np.array([40, len(xy)], np.intp), 0.03, 0.01, 5),
        ),
        ("fit_lines", (feats.xy, lines.start, lines.stop, PRM.range_sigma_m)),
        (
            "find_corners",
            (
                lines.alpha_rad,
                lines.rho_m,
                lines.cov,
                lines.first_xy,
                lines.last_xy,
                np.arange(max(len(lines) - 1, 0)),
                np.arange(1, max(len(lines), 1)),
                math.radians(40),
                0.25,
                0.02,
            ),
        ),
        (
            "extract",
            (
                xy,
                angles,
                PRM.segments.breakpoint_lambda_rad,
                PRM.range_sigma_m,
                PRM.segments.split_tol_m,
                PRM.segments.split_tol_per_m,
                PRM.segments.min_points,
                PRM.segments.min_length_m,
                2,
                PRM.corners.min_angle_rad,
                PRM.corners.max_gap_m,
                PRM.corners.sigma_floor_m,
            ),
        ),
        ("seam_shift", (xy, np.zeros(len(xy), bool))),
        (
            "local_normals",
            (
                feats.xy,
                feats.spacing_rad,
                0.2,
                0.1,
                math.radians(1.5),
                np.arange(len(feats.xy), dtype=np.intp),
            ),
        ),
        (
            "build_index",
            (
                feats.xy,
                lines.start,
                lines.stop,
                lines.alpha_rad,
                lines.rho_m,
                feats.spacing_rad,
                0.03,
                2.5,
                0.2,
                0.1,
                math.radians(1.5),
            ),
        ),
        (
            "lookup",
            (
                index.xy,
                index.table,
                index.candidates,
                index.nearest,
                index.bin_width_rad,
                query_z,
                True,
            ),
        ),
        (
            "lookup",
            (
                index.xy,
                index.table,
                index.candidates,
                index.nearest,
                index.bin_width_rad,
                query_z,
                False,
            ),
        ),
        ("corner_sums", (src, dst, np.ascontiguousarray(info))),
        (
            "register",
            (
                query,
                index.xy,
                index.table,
                index.candidates,
                index.nearest,
                index.bin_width_rad,
                x0,
                x_prior,
                prior,
                sums,
                gate2,
                kscale,
                np.arange(6, dtype=np.intp),
                0,
                1e-4,
                1e-3,
                1e-4,
            ),
        ),
        (
            "match_corners",
            (
                corners.xy,
                corners.alpha_rad,
                corners.angle_rad,
                np.ascontiguousarray(corners.xy[ci] + 0.02),
                np.ascontiguousarray(corners.alpha_rad[ci] + 0.01),
                np.ascontiguousarray(corners.angle_rad[ci]),
                np.array([0.01, 0.0, 0.005]),
                0.5,
                math.radians(10),
            ),
        ),
        (
            "consistent_pairs",
            (src, np.ascontiguousarray(dst + [[0.3, 0.0]] * (np.arange(n) % 3 == 0)[:, None]), 0.1),
        ),
        ("eigh3", (_information(feats),)),
        (
            "covariance_from_eigen",
            (
                *numpy_kernels.eigh3(_information(feats)),
                np.outer([1.0, 1.0, 2.0], [1.0, 1.0, 2.0]),
                1.3,
                1e-3,
                1.0,
            ),
        ),
        (
            "rotation_vote",
            (
                lines.alpha_rad,
                lines.length_m,
                lines.alpha_rad + 0.03,
                lines.length_m,
                0.0,
                0.35,
                0.0175,
                3.0,
            ),
        ),
    ]


def _information(feats: Features) -> np.ndarray:
    """A point-to-line information matrix (x, y, θ) of the scene's points against its own
    lines' normals, scaled to a largest eigenvalue near 1 (a corridor's is nearly singular)."""
    lines = feats.lines
    nx, ny, px, py = [], [], [], []
    for k in range(len(lines)):
        sl = slice(int(lines.start[k]), int(lines.stop[k]))
        pts = feats.xy[sl]
        nx += [math.cos(lines.alpha_rad[k])] * len(pts)
        ny += [math.sin(lines.alpha_rad[k])] * len(pts)
        px += pts[:, 0].tolist()
        py += pts[:, 1].tolist()
    n_x, n_y, p_x, p_y = map(np.array, (nx, ny, px, py))
    jac = np.column_stack([n_x, n_y, p_x * n_y - p_y * n_x])
    h = jac.T @ jac
    return np.ascontiguousarray(h / np.trace(h))


CALLS = [(name, k, call) for name, scan in SCENES for k, call in enumerate(_kernel_calls(scan))]


@needs_numba
@pytest.mark.parametrize(
    ("scene", "call"),
    [(name, call) for name, _k, call in CALLS],
    ids=[f"{n}-{c[0]}-{k}" for n, k, c in CALLS],
)
def test_compiled_kernels_equal_the_numpy_reference(
    scene: str, call: tuple[str, tuple[Any, ...]]
) -> None:
    """Every compiled kernel gives the reference's result on every scene: counts, indices and
    flags exactly, numbers to 1e-9."""
    compiled = kernels.load("numba")
    name, args = call
    want = getattr(numpy_kernels, name)(*args)
    got = getattr(compiled, name)(*args)
    _same(got, want, f"{scene}: {name}")


@needs_numba
def test_the_eigen_decompositions_agree_on_hard_matrices() -> None:
    """Jacobi (compiled) and LAPACK (numpy) on what a registration can hand them: eigenvalues
    spread over 16 decades, a singular direction (a corridor's axis), repeated eigenvalues, an
    asymmetric rounding, zero, and a non-finite matrix. Eigenvalues agree to 1e-12 of the largest
    and every decomposition rebuilds its matrix; where the eigenvalues are distinct, the (signed)
    vectors agree too."""
    compiled = kernels.load("numba")
    rng = np.random.default_rng(7)
    for k in range(500):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        lam = np.sort(10.0 ** rng.uniform(-6.0, 10.0, 3))
        if k % 5 == 0:
            lam[0] = 0.0  # singular
        if k % 7 == 0:
            lam[1] = lam[2]  # a repeated pair: any basis of its plane is right
        m = (q * lam) @ q.T
        m[0, 1] += 1e-12 * lam[-1]  # not quite symmetric: both take the symmetric part
        want_lam, want_vec = numpy_kernels.eigh3(m)
        got_lam, got_vec = compiled.eigh3(m)
        scale = float(lam[-1])
        np.testing.assert_allclose(got_lam, want_lam, rtol=0.0, atol=1e-12 * scale)
        sym = 0.5 * (m + m.T)
        np.testing.assert_allclose((got_vec * got_lam) @ got_vec.T, sym, atol=1e-12 * scale)
        np.testing.assert_allclose(got_vec.T @ got_vec, np.eye(3), atol=1e-12)
        gaps = np.diff(want_lam) > 1e-6 * scale
        if gaps.all():
            np.testing.assert_allclose(got_vec, want_vec, atol=1e-6)
    for impl in (numpy_kernels, compiled):
        lam, vec = impl.eigh3(np.zeros((3, 3)))
        assert np.array_equal(lam, np.zeros(3)) and np.array_equal(vec, np.eye(3))
        lam, vec = impl.eigh3(np.array([[1.0, 0.0, 0.0], [0.0, np.nan, 0.0], [0.0, 0.0, 1.0]]))
        assert np.isnan(lam).all() and np.array_equal(vec, np.eye(3))


def test_the_scenes_exercise_every_kernel() -> None:
    """The scenes above give every kernel real work: lines, corners, clutter normals, matches."""
    assert {name for _s, _k, (name, _a) in CALLS} >= {
        n for n in dir(numpy_kernels) if callable(getattr(numpy_kernels, n)) and n in _KERNELS
    }
    for name, scan in SCENES:
        feats, _xy, _angles = _features(scan)
        assert len(feats.lines) >= 2, name
    assert sum(len(_features(scan)[0].corners) for _n, scan in SCENES) >= 10


_KERNELS = {
    "valid_points",
    "is_ring",
    "break_before",
    "split",
    "fit_lines",
    "find_corners",
    "extract",
    "seam_shift",
    "local_normals",
    "build_index",
    "lookup",
    "corner_sums",
    "register",
    "match_corners",
    "consistent_pairs",
    "rotation_vote",
    "eigh3",
    "covariance_from_eigen",
}


_CALLED_BY_THE_ESTIMATOR = {
    "valid_points",
    "extract",
    "build_index",
    "corner_sums",
    "register",
    "match_corners",
    "consistent_pairs",
    "rotation_vote",
    "eigh3",
    "covariance_from_eigen",
}


def test_both_implementations_have_the_same_kernels() -> None:
    """The compiled module has every kernel of the reference, by name."""
    if not HAVE_NUMBA:
        pytest.skip("numba is not installed here")
    compiled = kernels.load("numba")
    assert all(callable(getattr(compiled, name, None)) for name in _KERNELS)
    assert all(callable(getattr(numpy_kernels, name, None)) for name in _KERNELS)


def _run(scans: list[Scan]) -> np.ndarray:
    """Poses, covariances, residuals and counts of the robust estimator over `scans`."""
    est = RobustEstimator()
    rows = []
    for scan in scans:
        e = est.update(scan)
        est.finish()
        rows.append(
            [
                e.pose.x_m,
                e.pose.y_m,
                e.pose.theta_rad,
                *np.asarray(e.covariance).ravel(),
                e.residual_m,
                e.corners_seen,
                e.corners_matched,
                e.updated,
                e.degenerate,
            ]
        )
    return np.array(rows)


def _agree(scans: list[Scan]) -> np.ndarray:
    """Runs the estimator with each implementation; asserts they agree to 1e-9 (covariance
    relative to its largest entry) and returns the reference's rows."""
    before = kernels.name()
    try:
        kernels.select("numpy")
        want = _run(scans)
        kernels.select("numba")
        got = _run(scans)
    finally:
        kernels.select(before)
    np.testing.assert_allclose(got[:, :3], want[:, :3], rtol=0, atol=TOL)
    scale = np.maximum(np.abs(want[:, 3:12]).max(axis=1, keepdims=True), 1e-300)
    np.testing.assert_allclose(got[:, 3:12] / scale, want[:, 3:12] / scale, rtol=0, atol=TOL)
    np.testing.assert_allclose(got[:, 12], want[:, 12], rtol=0, atol=TOL)
    np.testing.assert_array_equal(got[:, 13:], want[:, 13:])
    return want


def _simulated(sensor: str, n: int) -> list[Scan]:
    from drivers.sim.sensor import SENSORS
    from drivers.sim.simulator import Simulator
    from drivers.sim.trajectory import default_trajectory
    from drivers.sim.world import default_warehouse

    sim = Simulator(default_warehouse(), default_trajectory(), SENSORS[sensor])
    return [sim.scan(i).to_scan() for i in range(n)]


@needs_numba
@pytest.mark.parametrize("sensor", ["rplidar", "hokuyo"])
def test_whole_runs_agree_on_the_simulated_warehouse(sensor: str) -> None:
    """The estimator over a simulated drive (beam times, so deskewed and refitted too) gives
    the same poses and covariances with either implementation."""
    rows = _agree(_simulated(sensor, 80))
    assert rows[:, 15].sum() >= 70  # updated: real tracking, not coasting


@needs_numba
def test_whole_runs_agree_on_the_synthetic_scenes_in_motion() -> None:
    """A robot driving and turning through each synthetic world."""
    scans = []
    for walls in (room(), corridor(), _warehouse_like()):
        for k in range(25):
            pose = Pose2(0.04 * k, 0.01 * k, 0.02 * k)
            scans.append(
                make_scan(
                    walls,
                    pose,
                    n_beams=360,
                    fov_rad=2 * math.pi,
                    noise_m=0.005,
                    stamp_ns=(len(scans)) * 100_000_000,
                    rng=np.random.default_rng(k),
                )
            )
    _agree(scans)


@pytest.mark.data
@needs_numba
@pytest.mark.parametrize("log", ["intel", "aces", "fr079"])
def test_whole_runs_agree_on_the_real_logs(log: str, carmen_dir: Path) -> None:
    """The first 400 scans of each CARMEN log: the same trajectory with either implementation."""
    from drivers.carmen import iter_log

    scans = []
    for item in iter_log(carmen_dir / log / f"{log}.clf.gz"):
        scans.append(item.scan)
        if len(scans) >= 400:
            break
    _agree(scans)


def test_each_implementation_tracks_the_synthetic_room(impl: ModuleType) -> None:
    """Either implementation, active, follows a robot in the room to the millimetre."""
    est = RobustEstimator()
    truth = [Pose2(0.02 * k, -0.01 * k, 0.01 * k) for k in range(20)]
    for k, pose in enumerate(truth):
        scan = make_scan(room(), pose, n_beams=360, fov_rad=2 * math.pi, stamp_ns=k * 100_000_000)
        e = est.update(scan)
    assert kernels.name() == impl.NAME
    moved = truth[0].between(truth[-1])
    assert math.hypot(e.pose.x_m - moved.x_m, e.pose.y_m - moved.y_m) < 2e-3
    assert abs(e.pose.theta_rad - moved.theta_rad) < 1e-3


@needs_numba
def test_a_non_finite_point_gets_no_constraint_rather_than_a_crash() -> None:
    """The compiled lookup of a point with no bearing (NaN) returns the sentinel (weight 0): a
    bin computed from NaN must never index memory outside the table."""
    feats, _xy, _angles = _features(SCENES[0][1])
    index = feats.index(PRM.segments)
    compiled = kernels.load("numba")
    pts = np.array([complex(np.nan, 0.0), complex(1.0, np.nan), complex(np.nan, np.nan)])
    for fine in (True, False):
        got = compiled.lookup(
            index.xy, index.table, index.candidates, index.nearest, index.bin_width_rad, pts, fine
        )
        assert np.all(got[numpy_kernels.COL_W] == 0.0)


def _python(code: str, **env: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
        env={**os.environ, **env},
        check=False,
    )


@pytest.mark.parametrize("choice", ["numpy", "numba", "auto", ""])
def test_the_environment_variable_chooses_at_import(choice: str) -> None:
    """LIDARLOC_KERNELS=numpy|numba|auto picks the implementation when the estimator is
    imported; unset or empty is auto (numba where it imports)."""
    if choice == "numba" and not HAVE_NUMBA:
        pytest.skip("numba is not installed here")
    out = _python("from estimator import kernels; print(kernels.name())", LIDARLOC_KERNELS=choice)
    assert out.returncode == 0, out.stderr
    want = "numpy" if choice == "numpy" else ("numba" if HAVE_NUMBA else "numpy")
    assert out.stdout.strip() == want


def test_a_bad_choice_is_a_clear_error() -> None:
    out = _python("import estimator.kernels", LIDARLOC_KERNELS="fortran")
    assert out.returncode != 0
    assert "LIDARLOC_KERNELS='fortran': expected one of auto, numba, numpy" in out.stderr


def test_without_numba_the_numpy_kernels_run() -> None:
    """Where numba cannot be imported (no wheel for the machine), auto falls back to numpy and
    the estimator runs; asking for numba then is an error that says why."""
    block = "import sys; sys.modules['numba'] = None\n"
    run = (
        block + "from estimator import kernels\n"
        "from estimator.robust import RobustEstimator\n"
        "import numpy as np\n"
        "from estimator.scan import Scan\n"
        "a = np.linspace(-np.pi, np.pi, 360, endpoint=False)\n"
        "c, s = np.abs(np.cos(a)), np.abs(np.sin(a))\n"
        "r = np.where(c > s, 3 / c, 2 / s)\n"
        "e = RobustEstimator().update(Scan.from_ranges(0, a, r))\n"
        "print(kernels.name(), kernels.available(), e.updated)\n"
    )
    out = _python(run)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["numpy", "('numpy',)", "True"]
    out = _python(block + "import estimator.kernels", LIDARLOC_KERNELS="numba")
    assert out.returncode != 0
    assert "LIDARLOC_KERNELS=numba but numba does not import" in out.stderr


def test_warm_up_compiles_every_kernel_once_per_process(impl: ModuleType) -> None:
    """After `prepare()` (the estimator's constructor calls it) no kernel compiles again at the
    first scans, read-only or deskewed ones included: each compiled dispatcher already holds
    the specialisation the estimator needs."""
    kernels.warm_up()
    if impl.NAME == "numba":
        for name in _CALLED_BY_THE_ESTIMATOR:
            assert getattr(impl, name).signatures, name
    est = RobustEstimator()
    scan = SCENES[0][1]
    est.update(scan)
    if impl.NAME == "numba":
        counts = {name: len(getattr(impl, name).signatures) for name in _KERNELS}
        # A scan from read-only buffers (as a driver may hand over), with beam times.
        frozen = SCENES[3][1]
        arrays = [frozen.angles_rad.copy(), frozen.ranges_m.copy(), frozen.valid.copy()]
        for a in arrays:
            a.flags.writeable = False
        tau = np.linspace(0.0, 0.1, len(frozen))
        est.update(Scan(10**8, *arrays, time_offsets_s=tau))
        est.update(Scan(2 * 10**8, *arrays, time_offsets_s=tau))
        assert counts == {name: len(getattr(impl, name).signatures) for name in _KERNELS}
