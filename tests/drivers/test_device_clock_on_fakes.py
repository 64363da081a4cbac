"""Scan stamps and periods from the device's clock, on fakes over real ptys, under bursts and load.

The fakes now and then deliver their output 100–300 ms late for a while and then release the
backlog at once (as a USB hub, a host controller or a busy host can), or run while another
process keeps a core busy. Each scan's stamp
is compared with the true host time of its first beam (the fake's simulated sweep, from the
monotonic clock to Unix time), and with what the arrival-based stamping would have given for
the same reads (a `SweepAssembler` without the device times, fed the same samples).
"""

from __future__ import annotations

import gc
import subprocess
import sys
import threading
import time
from typing import Any

import numpy as np
import pytest
from fake_support import match_truth

from drivers.assembly import SweepAssembler
from drivers.driver import LidarDriver, make_driver
from drivers.fake import SimDevice, make_fake
from estimator.scan import Scan

WARMUP_S = 1.0  # the clock's first second: its envelope is still young


@pytest.fixture(autouse=True)
def _device_apart() -> Any:
    """Let the fake behave as hardware apart from the host. It runs as a thread of this
    process, so each of its writes waits for the GIL, which the driver's thread holds for up
    to Python's switch interval (5 ms) while it decodes a reply: the fake sends 5-20 ms after
    its own schedule, which a real sensor, with its own processor, never does. A shorter
    interval lets it send on time. And a full collection of the suite's heap (pytest, numba,
    every module a test imported) stalls every thread for ~0.1 s, which a daemon's heap,
    frozen once it is up (`gc.freeze` in daemon/service.py), does not: freeze it here too."""
    interval_s = sys.getswitchinterval()
    sys.setswitchinterval(1e-4)
    gc.collect()
    gc.freeze()
    yield
    gc.unfreeze()
    sys.setswitchinterval(interval_s)


def unix_minus_monotonic_ns() -> int:
    """Unix time − monotonic time, the smallest of a few samples' brackets."""
    best: tuple[int, int] | None = None
    for _ in range(20):
        a = time.monotonic_ns()
        u = time.time_ns()
        b = time.monotonic_ns()
        if best is None or b - a < best[0]:
            best = (b - a, u - (a + b) // 2)
    assert best is not None
    return best[1]


def with_arrival_twin(drv: LidarDriver, monkeypatch: pytest.MonkeyPatch) -> list[Scan]:
    """Feed a twin assembler, arrival-stamped as before, the same pushes; its scans."""
    asm: SweepAssembler = drv._assembler  # type: ignore[attr-defined]
    twin = SweepAssembler(
        boundary=asm.boundary,
        min_range_m=asm.min_range_m,
        max_range_m=asm.max_range_m,
        nominal_period_s=0.1,
        sample_period_s=asm.sample_period_s,
    )
    naive: list[Scan] = []
    push = asm.push

    def both(*args: Any, device_time_s: Any = None, **kwargs: Any) -> list[Scan]:
        twin.sample_period_s = asm.sample_period_s
        naive.extend(twin.push(*args, **kwargs))
        return push(*args, device_time_s=device_time_s, **kwargs)

    monkeypatch.setattr(asm, "push", both)
    return naive


def lag_now_and_then(
    dev: SimDevice, stop: threading.Event, seed: int, gap_s: float = 0.4
) -> threading.Thread:
    """A thread that makes the fake's output 100–300 ms late for 0.2–0.5 s, then on time for
    `gap_s` after the backlog went out, and again."""
    rng = np.random.default_rng(seed)

    def run() -> None:
        stop.wait(WARMUP_S / 2)
        while not stop.is_set():
            lag_s, for_s = float(rng.uniform(0.1, 0.3)), float(rng.uniform(0.2, 0.5))
            dev.lag(lag_s, for_s)
            stop.wait(for_s + lag_s + gap_s)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def stamp_errors_s(
    scans: list[Scan], dev: SimDevice, unix_ns: int, t_open_ns: int, warmup_s: float = WARMUP_S
) -> tuple[np.ndarray, np.ndarray]:
    """(stamp − the first beam's true host time, period − the true period) per settled scan.

    The truth includes the fake's own smallest delivery delay: a thread in a loaded process
    sends late too, and a constant delay of the data is not observable (as a real device's
    USB latency is not); what a busy host must not do is move the stamps beyond it."""
    history = dev.streamed()
    floor_s = min(dev.lateness_s, default=0.0)
    rows = []
    for scan in scans:
        if scan.stamp_ns - t_open_ns < warmup_s * 1e9:
            continue
        sim = match_truth(scan, history)
        truth_ns = unix_ns + round((dev.wall_time(sim.start_s) + floor_s) * 1e9)
        rows.append((scan.stamp_ns, truth_ns))
    arr = np.array(rows, np.int64)
    assert arr.shape[0] >= 5, "too few settled scans"
    err = (arr[:, 0] - arr[:, 1]) / 1e9
    period_err = (np.diff(arr[:, 0]) - np.diff(arr[:, 1])) / 1e9
    return err, period_err


def read_for(drv: LidarDriver, seconds: float) -> list[Scan]:
    deadline = time.monotonic() + seconds
    scans: list[Scan] = []
    while time.monotonic() < deadline:
        scans += drv.read_scans()
    return scans


@pytest.mark.parametrize(
    ("model", "options"),
    [("ld06", {}), ("rplidar", {"scan_mode": "standard"}), ("rplidar", {"scan_mode": "express"})],
    ids=["ld06", "rplidar-standard", "rplidar-express"],
)
def test_bursty_delivery_does_not_move_the_stamps(
    model: str, options: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Output delivered 100–300 ms late for a while, then the backlog at once: stamps and
    periods stay within 1 ms of the truth, where arrival stamping is off by the lag."""
    unix_ns = unix_minus_monotonic_ns()
    stop = threading.Event()
    with make_fake(model, history=256) as dev, make_driver(model, dev.path, **options) as drv:
        t_open_ns = time.time_ns()
        naive = with_arrival_twin(drv, monkeypatch)
        holder = lag_now_and_then(dev, stop, seed=5)
        try:
            scans = read_for(drv, 4.0)
        finally:
            stop.set()
            holder.join(timeout=2.0)
        err, period_err = stamp_errors_s(scans, dev, unix_ns, t_open_ns)
        naive_err, naive_period_err = stamp_errors_s(naive, dev, unix_ns, t_open_ns)
    assert np.abs(err).max() < 1e-3, f"stamp errors up to {np.abs(err).max() * 1e3:.2f} ms"
    assert np.abs(period_err).max() < 1e-3, np.abs(period_err).max()
    # the same reads stamped by arrival: off by about the lag
    assert np.abs(naive_err).max() > 0.05
    assert np.abs(naive_period_err).max() > 0.05


def test_hokuyo_stamps_follow_a_skewed_wrapping_clock() -> None:
    """A Hokuyo whose 24-bit ms timer wraps during the test and runs 300 ppm fast: stamps of
    the first beam keep to the truth within 3 ms of a constant delay, periods within 3 ms.

    The constant is the pty's own delivery delay for a 3 KB reply, which cannot be seen from
    the host (like a USB latency), so it is only bounded. The 3 ms are what the clock's
    envelope can reach from these replies in the run's first 4.5 s: the fastest reply of each
    half second arrives 0-5 ms after its floor through this in-process pty, and the skew,
    fitted under those minima over 2-4 s, is off by that over the span (its slope fit is the
    optimal one for minimum delays, LP over the lower hull). On 16 quiet runs the spread was
    0.8-2.4 ms, the periods' 1.0-2.1 ms (ms timestamps, not smoothed: up to 1 ms is the tick).
    A mishandled wrap (16777 s) or a unit error is far outside; the skew itself is checked
    on exact data in test_clock.py."""
    unix_ns = unix_minus_monotonic_ns()
    start_ms = (1 << 24) - 2500.0  # wraps 2.5 s in
    with (
        make_fake("hokuyo", history=512, clock_ppm=300.0, clock_start_ms=start_ms) as dev,
        make_driver("hokuyo", dev.path) as drv,
    ):
        t_open_ns = time.time_ns()
        scans = read_for(drv, 4.5)
        err, period_err = stamp_errors_s(scans, dev, unix_ns, t_open_ns, warmup_s=2.0)
        stamps = [int(s.meta["device_timestamp_ms"]) for s in scans]  # type: ignore[call-overload]
    assert min(stamps) < 1000 < (1 << 24) - 1000 < max(stamps)  # it did wrap
    assert np.abs(err - np.median(err)).max() < 3e-3, np.round(err * 1e3, 2)
    assert abs(np.median(err)) < 0.01
    assert np.abs(period_err).max() < 3e-3, np.abs(period_err).max()


def test_ld06_timestamps_that_wrap_and_a_beam_layout_from_device_time() -> None:
    """An LD06 whose ms clock wraps at 30000 during the test: the scan period stays the
    device's, and each beam's offset is its true time after the first beam (to 0.3 ms,
    against the clock's 1 ms steps)."""
    unix_ns = unix_minus_monotonic_ns()
    with (
        make_fake("ld06", history=256, clock_start_ms=29_000.0, clock_ppm=-250.0) as dev,
        make_driver("ld06", dev.path) as drv,
    ):
        t_open_ns = time.time_ns()
        scans = read_for(drv, 3.0)
        err, period_err = stamp_errors_s(scans, dev, unix_ns, t_open_ns)
        history = dev.streamed()
        for scan in scans[-5:]:
            sim = match_truth(scan, history)
            assert scan.time_offsets_s is not None
            truth_s = (sim.time_offsets_s - sim.time_offsets_s[0]) / dev.time_scale
            assert np.abs(scan.time_offsets_s - truth_s).max() < 3e-4
    assert np.abs(err).max() < 1e-3 and np.abs(period_err).max() < 1e-3


def test_ld06_periods_hold_with_a_core_kept_busy() -> None:
    """Another process spins on a core for the whole read (3 s): the LD06's scan periods stay
    within 2 ms of 0.1 s (they come from its clock, not from when the reads ran)."""
    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        with make_fake("ld06") as dev, make_driver("ld06", dev.path) as drv:
            time.sleep(0.2)  # the spinner is up
            scans = read_for(drv, 3.0)
    finally:
        busy.kill()
        busy.wait(timeout=5.0)
    settled = scans[5:]  # past the clock's first half second
    assert len(settled) >= 15
    periods_s = np.diff([s.stamp_ns for s in settled]) / 1e9
    assert np.abs(periods_s - 0.1).max() < 2e-3, periods_s
