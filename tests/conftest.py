"""Shared test fixtures: benchmark-log location and free loopback ports."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from support import free_port

ROOT = Path(__file__).resolve().parent.parent


def pytest_sessionstart(session: pytest.Session) -> None:
    """Compile the estimator's kernels once, before any test: on a fresh clone the first process
    to use them compiles for ~40 s of CPU, which would land in whichever daemon test starts first
    and blow its deadlines. Later processes (every daemon a test starts) load the cache.

    The cache lives outside the checkout, as the unit keeps it in its CacheDirectory: the
    sandbox test checks that the daemon writes nowhere else, and a test run leaves no files in
    the source tree. It outlives the run (numba recompiles a kernel whose source changed).
    """
    os.environ.setdefault("NUMBA_CACHE_DIR", f"/tmp/lidarloc-numba-cache-{os.getuid()}")
    from estimator import kernels

    kernels.warm_up()


@pytest.fixture(scope="session", autouse=True)
def _processes_started_by_tests_run_numpy_kernels() -> None:
    """The processes the tests start (daemons, `lidarloc eval`, …) run the numpy kernels, unless
    a test asks for the shipped ones (support.SHIPPED_KERNELS: the unit in its sandbox, the
    start-up benchmark, the end-to-end stream) or the caller chose. Importing numba and loading
    the compiled kernels costs a process about 1.1 s of CPU, and the suite starts over a
    hundred: the daemon tests take a third less CPU. The two implementations agree to 1e-9
    (tests/estimator/test_kernels.py), and the processes that run the tests, where the
    estimator and tracking tests are, keep the compiled ones: each made its choice when it
    imported the kernels (`pytest_sessionstart`), before this runs. (A fixture, not a hook:
    xdist's workers start from the controller's environment, and must not inherit it.)"""
    from estimator import kernels

    os.environ.setdefault(kernels.ENV, "numpy")


def shared_data_dir() -> Path | None:
    """The shared benchmark logs: $LIDARLOC_DATA, else ../shared/data beside the checkout."""
    env = os.environ.get("LIDARLOC_DATA")
    candidates = [Path(env)] if env else []
    candidates.append(ROOT.parent / "shared" / "data")
    for path in candidates:
        if (path / "carmen").is_dir():
            return path
    return None


@pytest.fixture
def carmen_dir() -> Path:
    """The CARMEN logs folder; skips the test when the shared data is absent."""
    data = shared_data_dir()
    if data is None:
        pytest.skip("benchmark logs not found: set LIDARLOC_DATA or provide ../shared/data/carmen")
    return data / "carmen"


@pytest.fixture
def port() -> int:
    return free_port()
