"""Adversarial scans into both estimator modes: no crash, and every estimate finite.

Named cases (empty, NaN/inf, all equal, one wall, max range everywhere, a single point, duplicate
and unsorted angles, garbage flagged valid, bad beam times) and hypothesis-made scans, each after a
good scan (so the estimator has a reference to match against) and followed by a good scan (so it
must recover). Stamps are also attacked: repeated, going backwards, microseconds apart as a fast
replay produces, and a jump of a day.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from estimator import make_estimator
from estimator.scan import Scan
from estimator.types import PoseEstimate

MODES = ("robust", "paper")
N = 360
ANGLES = np.linspace(-math.pi, math.pi, N, endpoint=False)
T0_NS = 1_700_000_000_000_000_000
PERIOD_NS = 100_000_000


def room(x_m: float = 0.0, half_w: float = 4.0, half_h: float = 3.0) -> np.ndarray:
    """Ranges from (x_m, 0) to the walls of a rectangular room: lines and four corners."""
    c, s = np.cos(ANGLES), np.sin(ANGLES)
    with np.errstate(divide="ignore"):
        tx = np.where(c > 0, (half_w - x_m) / c, np.where(c < 0, (-half_w - x_m) / c, np.inf))
        ty = np.where(s > 0, half_h / s, np.where(s < 0, -half_h / s, np.inf))
    return np.minimum(tx, ty)


def good(i: int) -> Scan:
    return Scan.from_ranges(
        T0_NS + i * PERIOD_NS,
        ANGLES,
        room(0.01 * i),
        max_range_m=12.0,
        time_offsets_s=np.linspace(0.0, 0.099, N),
    )


def raw(
    ranges: np.ndarray,
    *,
    angles: np.ndarray = ANGLES,
    valid: np.ndarray | None = None,
    offsets: np.ndarray | None = None,
    stamp_ns: int = T0_NS + 2 * PERIOD_NS,
    max_range_m: float = 12.0,
) -> Scan:
    """A scan built directly, bypassing from_ranges' checks (as a buggy driver might)."""
    ranges = np.asarray(ranges, np.float64)
    return Scan(
        stamp_ns,
        np.asarray(angles, np.float64),
        ranges,
        np.ones(ranges.shape, bool) if valid is None else valid,
        offsets,
        None,
        max_range_m,
    )


def one_wall() -> np.ndarray:
    r = np.full(N, np.inf)
    front = np.abs(ANGLES) < 1.2
    r[front] = 2.0 / np.cos(ANGLES[front])
    return r


CASES: dict[str, Callable[[], Scan]] = {
    "empty": lambda: raw(np.zeros(0), angles=np.zeros(0)),
    "all-nan": lambda: Scan.from_ranges(T0_NS + 2 * PERIOD_NS, ANGLES, np.full(N, np.nan)),
    "all-inf": lambda: Scan.from_ranges(T0_NS + 2 * PERIOD_NS, ANGLES, np.full(N, np.inf)),
    "nan-flagged-valid": lambda: raw(np.full(N, np.nan)),
    "inf-and-huge-flagged-valid": lambda: raw(
        np.where(np.arange(N) % 2, np.inf, 1e300), max_range_m=math.inf
    ),
    "all-equal": lambda: Scan.from_ranges(T0_NS + 2 * PERIOD_NS, ANGLES, np.full(N, 3.0)),
    "all-zero": lambda: raw(np.zeros(N)),
    "negative": lambda: raw(-room()),
    "one-wall": lambda: Scan.from_ranges(
        T0_NS + 2 * PERIOD_NS, ANGLES, one_wall(), max_range_m=12.0
    ),
    "max-range-everywhere": lambda: Scan.from_ranges(
        T0_NS + 2 * PERIOD_NS, ANGLES, np.full(N, 12.0), max_range_m=12.0
    ),
    "single-point": lambda: raw(np.array([2.0]), angles=np.array([0.3])),
    "two-points": lambda: raw(np.array([2.0, 2.0]), angles=np.array([0.3, 0.3])),
    "duplicate-angles": lambda: raw(room(), angles=np.zeros(N)),
    "unsorted-angles": lambda: raw(
        room()[::-1], angles=np.random.default_rng(1).permutation(ANGLES)
    ),
    "nan-angles": lambda: raw(room(), angles=np.full(N, np.nan)),
    "huge-angles": lambda: raw(room(), angles=ANGLES + 1e12),
    "nan-beam-times": lambda: raw(room(), offsets=np.full(N, np.nan)),
    "negative-beam-times": lambda: raw(room(), offsets=-np.linspace(0, 5.0, N)),
    "huge-beam-times": lambda: raw(room(), offsets=np.linspace(0, 1e9, N)),
    "wrong-length-valid": lambda: raw(room(), valid=np.ones(N // 2, bool)),
    "dense": lambda: Scan.from_ranges(
        T0_NS + 2 * PERIOD_NS,
        np.linspace(-math.pi, math.pi, 20_000, endpoint=False),
        np.full(20_000, 2.5),
    ),
}


def assert_finite(est: PoseEstimate) -> None:
    values = [
        est.pose.x_m,
        est.pose.y_m,
        est.pose.theta_rad,
        *est.velocity,
        est.residual_m,
        est.compute_s,
    ]
    assert all(math.isfinite(v) for v in values), est
    assert np.all(np.isfinite(np.asarray(est.covariance))), est.covariance


# A Scan whose arrays disagree in length breaks the Scan contract itself; refusing it with a
# ValueError is acceptable (the daemon's worker counts it and goes on). Anything else must pass.
MAY_REFUSE = {"wrong-length-valid"}


def feed(mode: str, bad: Scan, may_refuse: bool = False) -> None:
    """good, good, bad, good, good: finite estimates throughout, and recovery after the bad one."""
    estimator = make_estimator(mode)  # type: ignore[arg-type]
    for i in range(2):
        assert_finite(estimator.update(good(i)))
    try:
        assert_finite(estimator.update(bad))
    except ValueError:
        if not may_refuse:
            raise
    for i in range(3, 5):
        assert_finite(estimator.update(good(i)))


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("case", sorted(CASES))
def test_named_adversarial_scan(mode: str, case: str) -> None:
    """Each named bad scan between good ones: finite estimates, never an exception."""
    feed(mode, CASES[case](), may_refuse=case in MAY_REFUSE)


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize(
    "gap_ns",
    [0, -PERIOD_NS, -(10**18), 1_000, 86_400 * 10**9],
    ids=["same", "backwards", "far-backwards", "1us", "a-day"],
)
def test_adversarial_stamps(mode: str, gap_ns: int) -> None:
    """Stamps repeated, going backwards, microseconds apart, or a day apart: finite estimates."""
    estimator = make_estimator(mode)  # type: ignore[arg-type]
    stamp = T0_NS
    for i in range(8):
        scan = good(i)
        scan = Scan(
            stamp,
            scan.angles_rad,
            scan.ranges_m,
            scan.valid,
            scan.time_offsets_s,
            None,
            scan.max_range_m,
        )
        assert_finite(estimator.update(scan))
        stamp += gap_ns


def test_fast_replay_stamps_one_nanosecond_apart() -> None:
    """The simulated warehouse played forwards and back with stamps 1 ns apart: no crash.

    What the RPLIDAR assembler stamps when several revolutions arrive in one read (a fast replay,
    a reader that fell behind). Found by the soak: an earlier robust estimator ended such runs in
    an IndexError in line_index.LineIndex.build (the worker survived it, the scan was lost).
    """
    from drivers.fake.stream import default_simulator

    sim = default_simulator("rplidar")
    revolutions = [sim.scan(i) for i in range(200)]
    order = list(range(200)) + list(range(198, 0, -1))
    estimator = make_estimator("robust")
    for n in range(400):
        rev = revolutions[order[n % len(order)]]
        scan = Scan.from_ranges(
            T0_NS + n,
            rev.angles_rad,
            np.where(rev.valid, rev.ranges_m, np.nan),
            max_range_m=12.0,
            time_offsets_s=rev.time_offsets_s,
        )
        assert_finite(estimator.update(scan))


ranges_arrays = hnp.arrays(
    np.float64,
    st.integers(0, 400),
    elements=st.one_of(
        st.floats(allow_nan=True, allow_infinity=True, width=64), st.floats(0.0, 15.0)
    ),
)


@pytest.mark.parametrize("mode", MODES)
@settings(max_examples=150, deadline=None)
@given(ranges=ranges_arrays, flagged=st.booleans(), seed=st.integers(0, 2**32 - 1))
def test_random_scans(mode: str, ranges: np.ndarray, flagged: bool, seed: int) -> None:
    """Random ranges (NaN, inf, huge, any length), angles sorted or random: finite estimates."""
    n = ranges.shape[0]
    rng = np.random.default_rng(seed)
    angles = np.asarray(
        np.sort(rng.uniform(-math.pi, math.pi, n)) if seed % 2 else rng.uniform(-10, 10, n)
    )
    if flagged:
        bad = raw(ranges, angles=angles)
    else:
        bad = Scan.from_ranges(T0_NS + 2 * PERIOD_NS, angles, ranges, max_range_m=12.0)
    feed(mode, bad)
