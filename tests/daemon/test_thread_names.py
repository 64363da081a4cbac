"""The daemon's threads carry their names for the OS (what `bench daemon` reads per thread)."""

from __future__ import annotations

import os
import threading
from pathlib import Path

from daemon.benchmarks.daemon_bench import thread_cpu_s, thread_shares
from daemon.thread_names import name_os_thread


def _comm(tid: int) -> str:
    return Path(f"/proc/self/task/{tid}/comm").read_text().strip()


def test_a_thread_gets_its_python_name_cut_to_the_kernels_limit() -> None:
    seen: list[str] = []

    def run() -> None:
        name_os_thread()
        seen.append(_comm(threading.get_native_id()))

    thread = threading.Thread(target=run, name="lidarloc-reader-and-more")
    thread.start()
    thread.join(5.0)
    assert seen == ["lidarloc-reader"]


def test_per_thread_cpu_is_read_by_name() -> None:
    """This process's threads from /proc: the first is `main`, a busy named one is found, and
    the shares between two readings add up to what it spent."""
    stop = threading.Event()

    def spin() -> None:
        name_os_thread("p13-spinner")
        while not stop.is_set():
            sum(range(1000))

    thread = threading.Thread(target=spin)
    before = thread_cpu_s(os.getpid())
    thread.start()
    threading.Event().wait(0.5)
    after = thread_cpu_s(os.getpid())
    stop.set()
    thread.join(5.0)
    assert before[os.getpid()][0] == "main"
    shares = thread_shares(before, after, 0.5)
    assert "p13-spinner" in shares
    assert 0.0 <= shares["p13-spinner"] <= 1.5  # clock ticks: coarse, never negative
    assert list(shares.values()) == sorted(shares.values(), reverse=True)


def test_the_idle_cost_times_the_same_scans_back_to_back_and_paced() -> None:
    """`bench daemon`'s line on this machine's cost of idling: two CPU medians per scan of the
    case's own scans (the 40 Hz case: 15 scans take under half a second paced)."""
    import math
    import time

    from daemon.benchmarks.daemon_bench import idle_cost

    started = time.monotonic()
    back_to_back_ms, paced_ms = idle_cost("hokuyo-40hz", n_scans=15)
    assert time.monotonic() - started >= 14 / 40  # paced: it waited for each scan's turn
    for ms in (back_to_back_ms, paced_ms):
        assert math.isfinite(ms) and 0.0 < ms < 1000.0
