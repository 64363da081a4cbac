"""The fuzzer's regression corpus, and a short run of the fuzzer itself.

`lidarloc bench fuzz` (daemon/benchmarks/fuzz_bench.py) runs atheris for ≥ 10⁵ inputs per byte
surface. Every input that ever made a surface crash (an exception other than its documented
error, or a broken invariant) is kept in `tests/fuzz/corpus/<surface>/`, named after what it
found, and replayed here through the same target the fuzzer drives, uninstrumented, after the
fix: each must now pass. The short run checks the harness end to end on the cheapest surface.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from daemon.benchmarks.fuzz_bench import (
    CORPUS_DIR,
    SURFACES,
    FuzzFinding,
    check_scan,
    run_surface,
)
from estimator.scan import Scan

CASES = sorted(
    (surface.name, path)
    for surface in SURFACES.values()
    if (CORPUS_DIR / surface.name).is_dir()
    for path in (CORPUS_DIR / surface.name).iterdir()
    if path.is_file()
)
_TARGETS: dict[str, object] = {}
# Found, kept, and not fixed yet: each case is a strict xfail naming the bug, so that the fix
# turns it into a failure saying to remove it here. (The map loader's four are fixed.)
OPEN_BUGS: dict[str, str] = {}


def target_of(name: str):  # type: ignore[no-untyped-def]
    if name not in _TARGETS:
        _TARGETS[name] = SURFACES[name].make()
    return _TARGETS[name]


def test_the_corpus_folders_name_known_surfaces() -> None:
    if CORPUS_DIR.is_dir():
        assert {p.name for p in CORPUS_DIR.iterdir() if p.is_dir()} <= set(SURFACES)


PARAMS = [
    pytest.param(
        surface,
        path,
        id=f"{surface}/{path.name}",
        marks=[pytest.mark.xfail(strict=True, reason=OPEN_BUGS[path.name])]
        if path.name in OPEN_BUGS
        else [],
    )
    for surface, path in CASES
]


@pytest.mark.parametrize(("surface", "path"), PARAMS)
def test_input_that_once_crashed_now_passes(surface: str, path: Path) -> None:
    """Replayed through the fuzz target: no exception but the documented one (caught there)."""
    if not SURFACES[surface].available():
        pytest.skip(f"surface {surface} is not available")
    target_of(surface)(path.read_bytes())


def test_a_malformed_scan_is_a_finding() -> None:
    """The harness's invariants catch what they claim to (or the fuzzer would be blind)."""
    angles = np.linspace(0.0, 1.0, 4)
    good = Scan(
        stamp_ns=1, angles_rad=angles, ranges_m=np.ones(4), valid=np.ones(4, bool), max_range_m=5.0
    )
    check_scan(good)
    bad_range = Scan(
        stamp_ns=1,
        angles_rad=angles,
        ranges_m=np.array([1.0, np.nan, 1.0, 1.0]),
        valid=np.ones(4, bool),
        max_range_m=5.0,
    )
    with pytest.raises(FuzzFinding):
        check_scan(bad_range)
    bad_angle = Scan(
        stamp_ns=1,
        angles_rad=np.array([0.0, np.inf, 0.2, 0.3]),
        ranges_m=np.ones(4),
        valid=np.ones(4, bool),
        max_range_m=5.0,
    )
    with pytest.raises(FuzzFinding):
        check_scan(bad_angle)


def test_a_short_fuzz_run_finds_nothing_and_reports_coverage(tmp_path: Path) -> None:
    """3 000 atheris inputs on the configuration: 0 crashes, 0 hangs, coverage measured."""
    pytest.importorskip("atheris")
    result = run_surface("config", 3000, artifacts=tmp_path / "artifacts", timeout_s=30)
    assert result.crashes == [] and result.hangs == [], result.crashes + result.hangs
    assert result.inputs == 3000
    assert result.corpus > 0  # the fuzzer found inputs reaching new code
    coverage = result.as_dict()
    assert coverage["line_coverage_pct"] is not None and coverage["line_coverage_pct"] > 50.0
    assert "daemon/config.py" in coverage["modules"]
