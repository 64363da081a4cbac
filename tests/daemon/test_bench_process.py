"""A benchmark killed outright takes the processes it started with it."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

BENCHMARK = """
import subprocess, sys, time
from daemon.benchmarks.process import dies_with_us
child = subprocess.Popen(dies_with_us([sys.executable, "-c", "import time; time.sleep(120)"]))
open(sys.argv[1], "w").write(str(child.pid))
time.sleep(120)
"""


def _running(pid: int) -> bool:
    """Alive and not a zombie (an orphan's reaper may be slow, or absent in a container)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


@pytest.mark.skipif(shutil.which("setpriv") is None, reason="setpriv (util-linux) not installed")
def test_a_sigkilled_benchmark_leaves_no_orphan(tmp_path: Path) -> None:
    pid_file = tmp_path / "child.pid"
    bench = subprocess.Popen([sys.executable, "-c", BENCHMARK, str(pid_file)], cwd=ROOT)
    try:
        deadline = time.monotonic() + 30.0
        while not (pid_file.exists() and pid_file.read_text()):
            assert time.monotonic() < deadline and bench.poll() is None
            time.sleep(0.05)
        child = int(pid_file.read_text())
        # the pid is the command's own (setpriv execs it), as memory_mb and cpu_s expect
        deadline = time.monotonic() + 10.0
        while b"time.sleep(120)" not in Path(f"/proc/{child}/cmdline").read_bytes():
            assert time.monotonic() < deadline
            time.sleep(0.05)
        assert _running(child)
    finally:
        bench.kill()  # no finally of its own runs: only the kernel can stop the child
        bench.wait()
    deadline = time.monotonic() + 10.0
    while _running(child):
        if time.monotonic() > deadline:
            os.kill(child, 9)
            pytest.fail("the benchmark's child outlived it")
        time.sleep(0.05)
