"""The daemon's epoch clock across wall-clock steps (daemon/wallclock.py), with injected clocks.

The system clock is never touched: `EpochClock` takes its wall and monotonic clocks as
arguments, and so does the driver (`clock_ns`), so a step is a number added to a fake clock.
"""

from __future__ import annotations

import numpy as np
import pytest

from daemon.benchmarks.fuzz_bench import Recording, opened_driver, record
from daemon.wallclock import EpochClock

EPOCH_NS = 1_766_000_000 * 10**9
HOUR_NS = 3600 * 10**9


class FakeClocks:
    """A wall clock and a monotonic clock that advance together; `step` moves the wall only."""

    def __init__(self) -> None:
        self.mono_ns = 5 * 10**9
        self.wall_offset_ns = EPOCH_NS

    def monotonic_ns(self) -> int:
        return self.mono_ns

    def wall_ns(self) -> int:
        return self.mono_ns + self.wall_offset_ns

    def advance(self, seconds: float) -> None:
        self.mono_ns += int(seconds * 1e9)

    def step(self, step_ns: int) -> None:
        self.wall_offset_ns += step_ns


def make_clock(clocks: FakeClocks) -> EpochClock:
    return EpochClock(wall_ns=clocks.wall_ns, monotonic_ns=clocks.monotonic_ns)


def test_the_pipeline_clock_follows_the_monotonic_clock_only() -> None:
    clocks = FakeClocks()
    clock = make_clock(clocks)
    start_ns = clock.now_ns()
    assert start_ns == clocks.wall_ns()  # reads as the Unix epoch at start
    clocks.advance(2.0)
    clocks.step(-HOUR_NS)
    assert clock.now_ns() - start_ns == 2 * 10**9  # the step is not in it
    clocks.step(+2 * HOUR_NS)
    clocks.advance(0.5)
    assert clock.now_ns() - start_ns == int(2.5e9)


def test_a_step_is_reported_once_and_moves_the_published_epoch() -> None:
    clocks = FakeClocks()
    clock = make_clock(clocks)
    assert clock.check() is None and clock.steps == 0
    clocks.advance(1.0)
    clocks.step(-HOUR_NS)
    step = clock.check()
    assert step is not None and step.steps == 1
    assert step.step_s == pytest.approx(-3600.0)
    assert clock.check() is None  # once: the next check sees no new step
    assert clock.steps == 1 and clock.last_step_s == pytest.approx(-3600.0)
    stamp_ns = clock.now_ns()
    assert clock.to_wall_ns(stamp_ns) == clocks.wall_ns()  # published: the wall clock's epoch
    assert clock.to_steady_ns(clock.to_wall_ns(stamp_ns)) == stamp_ns
    clocks.advance(1.0)
    clocks.step(+90 * 10**9)
    second = clock.check()
    assert second is not None and second.steps == 2 and second.step_s == pytest.approx(90.0)
    assert clock.correction_s == pytest.approx(-3600.0 + 90.0)


def test_slewing_is_followed_silently() -> None:
    """NTP slewing (500 ppm for 100 s: 50 ms) is no step, but the epoch follows it."""
    clocks = FakeClocks()
    clock = make_clock(clocks)
    for _ in range(2000):  # the daemon checks every 50 ms
        clocks.advance(0.05)
        clocks.step(25_000)  # 25 µs per 50 ms
        assert clock.check() is None
    assert clock.steps == 0
    assert clock.correction_s == pytest.approx(0.05, abs=1e-6)


def test_a_threshold_must_be_positive() -> None:
    with pytest.raises(ValueError):
        EpochClock(step_threshold_s=0.0)


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Recording:
    """A real session with the fake RPLIDAR (pty, production driver), replayed from memory."""
    return record("rplidar", tmp_path_factory.mktemp("capture"))


def scan_stamps_s(
    recording: Recording, clocks: FakeClocks, recv_ns: object, step_at: int
) -> list[float]:
    """Scan stamps (s) of the recorded stream played 5 times, in reads of 100 nodes arriving at
    the device's own pace; the wall clock steps back an hour before read `step_at`."""
    driver = opened_driver(recording)
    sample_s = float(driver.info["sample_us"]) * 1e-6
    stream = recording.stream * 5
    read_bytes = 500  # 100 nodes
    stamps: list[float] = []
    for i, start in enumerate(range(0, len(stream), read_bytes)):
        if i == step_at:
            clocks.step(-HOUR_NS)
        clocks.advance(100 * sample_s)
        for scan in driver._handle(stream[start : start + read_bytes], recv_ns()):  # type: ignore[attr-defined,operator]
            stamps.append(scan.stamp_ns * 1e-9)
    return stamps


def test_scan_stamps_keep_their_intervals_across_a_step_back(recording: Recording) -> None:
    """On the wall clock, a step back holds every scan stamp (the bug the epoch clock fixes);
    on the epoch clock the intervals stay one revolution long, and published on the wall clock
    they move back by the step once."""
    wall = FakeClocks()
    on_wall = scan_stamps_s(recording, wall, wall.wall_ns, step_at=30)
    steady_clocks = FakeClocks()
    clock = make_clock(steady_clocks)
    on_epoch = scan_stamps_s(recording, steady_clocks, clock.now_ns, step_at=30)
    assert len(on_epoch) >= 12 and len(on_wall) == len(on_epoch)

    period_s = float(np.median(np.diff(on_epoch)))
    assert 0.05 < period_s < 0.2  # one revolution of the fake (10 Hz)
    # the wall-clock driver: after the step its stamps barely advance (held for the hour)
    late_wall = np.diff(on_wall[-5:])
    assert np.all(late_wall < 0.01 * period_s), late_wall
    # the epoch clock: the stamps keep advancing at the device's pace, before and after the
    # step (the replayed recording's splices give a short revolution every 4: > 1 ms still)
    intervals = np.diff(on_epoch)
    assert np.all(intervals > 0.001), intervals
    before, after = intervals[:5], intervals[-5:]
    assert np.median(after) == pytest.approx(np.median(before), rel=0.01)

    clock.check()  # the daemon's main loop sees the step
    assert clock.steps == 1
    published = [clock.to_wall_ns(int(s * 1e9)) * 1e-9 for s in on_epoch[-3:]]
    assert np.allclose(np.diff(published), np.diff(on_epoch[-3:]))
    assert published[-1] == pytest.approx(on_epoch[-1] - 3600.0)


def test_the_service_stamps_drivers_with_it_and_reports_a_step_in_status() -> None:
    """The wiring: the driver factory gets the epoch clock, status counts the step, published
    stamps move to the wall clock, and the odometry input brings base stamps onto the scans'."""
    import threading

    from daemon.config import Config
    from daemon.device import Device
    from daemon.service import Daemon
    from protocol.messages import Corners, Pose

    made: list[dict[str, object]] = []

    def factory(**options: object) -> object:
        made.append(options)
        return object()

    clocks = FakeClocks()
    clock = make_clock(clocks)
    service = Daemon(
        Config(),
        Device(factory, "/dev/null", "test", OSError),  # type: ignore[arg-type]
        threading.Event(),
        "test",
        clock=clock,
    )
    service._make_driver()
    assert made == [{"clock_ns": clock.now_ns}]
    assert service.status().clock_steps == 0

    clocks.advance(1.0)
    clocks.step(-HOUR_NS)
    clock.check()
    status = service.status()
    assert status.clock_steps == 1 and status.clock_step_s == pytest.approx(-3600.0)
    stamp_ns = clock.now_ns()
    pose = Pose(robot="r", seq=1, stamp_ns=stamp_ns, x=1.0, y=2.0, theta=0.5)
    published = service._on_wall_clock(pose)
    assert published.stamp_ns == stamp_ns - HOUR_NS
    assert (published.x, published.y, published.theta) == (1.0, 2.0, 0.5)  # no pose jump
    corners = service._on_wall_clock(Corners(robot="r", seq=1, stamp_ns=stamp_ns))
    assert corners.stamp_ns == stamp_ns - HOUR_NS
    assert service.odometry is not None  # the embedded sim's base (the default config)
    base_stamp_ns = clocks.wall_ns()  # a base synchronised to the (stepped) wall clock
    assert clock.to_steady_ns(base_stamp_ns) == clock.now_ns()
