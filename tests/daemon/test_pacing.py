"""`daemon.pacing.Pacer`: at most hz picks a second, even, from the first, whatever the jitter."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from daemon.pacing import MIN_GAP, Pacer


def stamps(
    n: int, rate_hz: float, jitter_s: float, seed: int = 0, t0_s: float = 100.0
) -> list[float]:
    rng = np.random.default_rng(seed)
    return list(t0_s + np.arange(n) / rate_hz + rng.uniform(-jitter_s, jitter_s, n))


def picked(hz: float, times: list[float]) -> list[int]:
    pacer = Pacer(hz)
    return [k for k, t in enumerate(times) if pacer.take(t)]


@pytest.mark.parametrize(
    ("rate_hz", "hz", "every"), [(10, 10, 1), (10, 5, 2), (10, 2, 5), (40, 10, 4)]
)
def test_an_even_share_from_the_first_event(rate_hz: float, hz: float, every: int) -> None:
    """A lidar whose stamps jitter by ±20 % of its period: exactly every `every`-th scan."""
    times = stamps(200, rate_hz, 0.2 / rate_hz, seed=every)
    assert picked(hz, times) == list(range(0, 200, every))


def test_faster_than_the_stream_takes_every_event() -> None:
    assert picked(25.0, stamps(50, 10.0, 0.01)) == list(range(50))


def test_off_picks_nothing() -> None:
    assert picked(0.0, stamps(20, 10.0, 0.0)) == []


def test_after_a_gap_and_after_the_clock_goes_back_it_starts_again() -> None:
    """A stall of 3 s, then a device reopened at an earlier clock: the first event after each
    is picked, and the grid goes on from there."""
    times = (
        stamps(10, 10.0, 0.0) + stamps(10, 10.0, 0.0, t0_s=104.0) + stamps(10, 10.0, 0.0, t0_s=7.0)
    )
    assert picked(5.0, times) == [0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28]


@given(
    rate_hz=st.floats(1.0, 100.0),
    hz=st.floats(0.1, 100.0),
    jitter=st.floats(0.0, 0.3),
    seed=st.integers(0, 1000),
)
# Found by hypothesis: a late pick let the next ones catch up (12 picks in ten periods).
@example(rate_hz=10.0, hz=9.0, jitter=0.25, seed=0)
def test_never_more_than_hz(rate_hz: float, hz: float, jitter: float, seed: int) -> None:
    """Over any stream, in any window of ten periods, at most ten picks and a jitter's one
    more, and never two picks within `MIN_GAP` of a period."""
    times = np.array(stamps(300, rate_hz, jitter / rate_hz, seed=seed))
    k = np.array(picked(hz, list(times)))
    t = times[k]
    assert len(t) >= 1
    window_s = 10.0 / hz
    for start in t:
        assert np.count_nonzero((t >= start) & (t < start + window_s)) <= 11
    assert np.all(np.diff(t) >= MIN_GAP / hz - 1e-9)


def test_a_stream_with_drops_never_gets_two_picks_in_half_a_period() -> None:
    """The worker sees only the scans its slot kept: a stream with holes (here every scan of
    a 10 Hz lidar, a third of them missing at random) at 5 Hz still picks no two closer
    than half a period, and about 5 a second."""
    rng = np.random.default_rng(4)
    times = [t for t in stamps(600, 10.0, 0.002) if rng.random() > 0.33]
    t = np.array([times[k] for k in picked(5.0, times)])
    assert np.diff(t).min() >= 0.1 - 1e-9
    assert 4.0 <= len(t) / (times[-1] - times[0]) <= 5.0 + 1e-9
