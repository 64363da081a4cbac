"""Loading the kernels on a thread of their own: who waits, and for what."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from estimator import kernels

ROOT = Path(__file__).resolve().parents[2]

# In a fresh process (this one has its kernels loaded): a warm-up started in the background;
# an estimator made meanwhile does not wait for it, `wait_prepared` does, and afterwards the
# estimator runs on the loaded kernels.
SCRIPT = """
import time
from estimator import kernels
from estimator.robust import RobustEstimator
kernels.prepare_in_background()
started = time.perf_counter()
RobustEstimator()                    # calls prepare(): must not wait for the background load
made_s = time.perf_counter() - started
loading = not kernels.wait_prepared(0.0)
assert kernels.wait_prepared(300.0)  # the load ends
waited_s = time.perf_counter() - started
print(f"{made_s:.3f} {waited_s:.3f} {loading}")
"""


@pytest.mark.skipif("numba" not in kernels.available(), reason="numba is not installed")
def test_an_estimator_made_during_a_background_load_does_not_wait_for_it() -> None:
    done = subprocess.run(
        [sys.executable, "-c", SCRIPT],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "LIDARLOC_KERNELS": "numba"},
    )
    assert done.returncode == 0, done.stderr
    made_s, waited_s, loading = done.stdout.split()
    assert loading == "True"  # the estimator was made while the kernels were still loading
    assert float(made_s) < float(waited_s)


def test_wait_prepared_is_immediate_once_loaded() -> None:
    kernels.prepare()  # this process: done at the session's start (conftest)
    assert kernels.wait_prepared(0.0)
