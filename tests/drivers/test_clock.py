"""`drivers.clock`: the minimum-delay device → host clock filter and the counter unwrapper."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.clock import DeviceClock, WrapCounter

OFFSET_NS = 1_700_000_000 * 10**9  # the host's Unix time at device time 0


def bursty_delays_s(rng: np.random.Generator, n: int, *, max_s: float = 0.2) -> np.ndarray:
    """USB and scheduling delays: mostly a fraction of a ms, some up to `max_s`, and bursts
    where 20 reads come together late (each later one less delayed: they arrive at once)."""
    d = rng.exponential(0.0003, n)
    late = rng.random(n) < 0.05
    d[late] += rng.uniform(0.0, max_s, int(late.sum()))
    for start in rng.choice(n - 20, size=max(1, n // 200), replace=False):
        burst_s = rng.uniform(0.05, max_s)
        d[start : start + 20] += burst_s - np.arange(20) * 0.005 + 0.1
    return d


def feed(
    clock: DeviceClock, device_s: np.ndarray, skew: float, delays_s: np.ndarray
) -> list[float]:
    """Feed the pairs; the error (s) of the estimate of each sample's true host time after."""
    errors = []
    for t, d in zip(device_s, delays_s, strict=True):
        truth_ns = OFFSET_NS + round(t * (1.0 + skew) * 1e9)
        clock.update(float(t), truth_ns + round(d * 1e9))
        errors.append((clock.host_ns(float(t)) - truth_ns) / 1e9)
    return errors


class TestDeviceClock:
    @settings(max_examples=25, deadline=None)
    @given(seed=st.integers(0, 2**32 - 1), period_ms=st.sampled_from([2.7, 10.0, 25.0]))
    def test_recovers_the_offset_through_bursty_delays(self, seed: int, period_ms: float) -> None:
        """Delays up to 200 ms and bursts of 20 late reads: after a second the estimate of
        every sample's host time is within 1 ms (only the honest, small delays count)."""
        rng = np.random.default_rng(seed)
        n = int(20.0 / (period_ms / 1000.0))
        t = np.arange(n) * period_ms / 1000.0
        errors = np.array(feed(DeviceClock(), t, 0.0, bursty_delays_s(rng, n)))
        settled = errors[t > 1.0]
        assert np.abs(settled).max() < 1e-3, np.abs(settled).max()

    @pytest.mark.parametrize("skew_ppm", [200.0, -200.0, 500.0])
    def test_tracks_a_crystal_skew(self, skew_ppm: float) -> None:
        """A device clock 200 ppm (or 500) off over 60 s, with bursty delays: within 1 ms
        throughout (the drift alone would be 12 ms), and the skew is found."""
        rng = np.random.default_rng(7)
        t = np.arange(0.0, 60.0, 0.01)
        clock = DeviceClock()
        errors = np.array(feed(clock, t, skew_ppm * 1e-6, bursty_delays_s(rng, t.shape[0])))
        assert np.abs(errors[t > 1.0]).max() < 1e-3
        assert clock.skew == pytest.approx(skew_ppm * 1e-6, abs=20e-6)
        assert clock.rate == pytest.approx(1.0 + skew_ppm * 1e-6, abs=20e-6)

    def test_a_second_of_late_reads_does_not_move_it(self) -> None:
        """1.5 s in which every read is 0.3–1.2 s late (a USB stall, a frozen host): the
        estimates stay where the prompt reads put them."""
        rng = np.random.default_rng(3)
        t = np.arange(0.0, 10.0, 0.005)
        d = rng.exponential(0.0003, t.shape[0])
        stall = (t > 4.0) & (t < 5.5)
        d[stall] += rng.uniform(0.3, 1.2, int(stall.sum()))
        errors = np.array(feed(DeviceClock(), t, 100e-6, d))
        assert np.abs(errors[t > 1.0]).max() < 1e-3

    @settings(max_examples=50, deadline=None)
    @given(
        steps=st.lists(
            st.tuples(
                st.floats(0.0, 0.2),  # device time step (s)
                st.floats(0.0, 0.5),  # delay (s)
                st.booleans(),  # a host clock step of −2 s from here on
            ),
            min_size=2,
            max_size=200,
        )
    )
    def test_never_goes_backwards(self, steps: list[tuple[float, float, bool]]) -> None:
        """Whatever the delays and host clock steps, answers for increasing device times
        never go backwards."""
        clock = DeviceClock()
        t, shift_ns, last = 0.0, 0, -1
        for dt, delay, step_back in steps:
            t += dt + 1e-6
            shift_ns -= 2 * 10**9 if step_back else 0
            clock.update(t, OFFSET_NS + shift_ns + round((t + delay) * 1e9))
            out = clock.host_ns(t)
            assert out >= last
            last = out

    @pytest.mark.parametrize(
        ("what", "device_jump_s", "host_jump_s"),
        [
            ("host clock stepped forward", 0.0, 5.0),
            ("host clock stepped back", 0.0, -5.0),
            ("device restarted", -40.0, 0.0),
            ("a wrap missed", 30.0, 0.0),
        ],
    )
    def test_restarts_after_a_jump(
        self, what: str, device_jump_s: float, host_jump_s: float
    ) -> None:
        """A jump of the implied offset by seconds is a discontinuity: the filter restarts
        and is within 1 ms of the new relation a few samples later (after `hold_s` for a jump
        that could be a long delay); the answers never go backwards meanwhile."""
        clock = DeviceClock()
        rng = np.random.default_rng(1)
        t = np.arange(0.0, 20.0, 0.01)
        d = rng.exponential(0.0003, t.shape[0])
        jump = t >= 10.0
        dev = np.where(jump, t + device_jump_s, t)
        host = OFFSET_NS + np.round((t + d) * 1e9).astype(np.int64)
        host[jump] += round(host_jump_s * 1e9)
        outs = []
        for i in range(t.shape[0]):
            clock.update(float(dev[i]), int(host[i]))
            truth_ns = OFFSET_NS + round(t[i] * 1e9) + (round(host_jump_s * 1e9) if jump[i] else 0)
            outs.append((clock.host_ns(float(dev[i])), truth_ns))
        assert clock.resets == 1, what
        settle_s = clock.hold_s + 0.1 if host_jump_s > 0 or device_jump_s < 0 else 0.1
        late = [abs(o - tr) for (o, tr), ti in zip(outs, t, strict=True) if ti > 10.0 + settle_s]
        if host_jump_s >= 0:  # after a step back, answers hold until time catches up
            assert max(late) < 1e6
        else:
            assert outs[-1][0] > outs[0][0]

    def test_a_single_garbled_stamp_is_held_back(self) -> None:
        """One sample 300 ms early (a garbled timestamp that passed its check) is a suspect:
        not used, and the estimates do not move."""
        clock = DeviceClock()
        t = np.arange(0.0, 5.0, 0.01)
        for ti in t:
            assert clock.update(float(ti), OFFSET_NS + round(ti * 1e9))
        assert not clock.update(5.0, OFFSET_NS + round(4.7 * 1e9))
        assert clock.update(5.01, OFFSET_NS + round(5.01 * 1e9))
        assert clock.host_ns(5.02) == pytest.approx(OFFSET_NS + 5.02e9, abs=1e4)
        assert clock.resets == 0 and clock.suspects == 1

    def test_host_ns_needs_a_sample(self) -> None:
        with pytest.raises(RuntimeError):
            DeviceClock().host_ns(0.0)


class TestWrapCounter:
    @settings(max_examples=100, deadline=None)
    @given(
        modulus=st.sampled_from([30000, 1 << 24, 7]),
        start=st.integers(0, 1 << 24),
        steps=st.lists(st.integers(0, 10**9), min_size=1, max_size=300),
        chunk=st.integers(1, 50),
    )
    def test_unwraps_across_many_wraps(
        self, modulus: int, start: int, steps: list[int], chunk: int
    ) -> None:
        """A counter read with steps below half its modulus unwraps to the true count, read
        one value at a time or in arrays of any size."""
        half = (modulus + 1) // 2
        true = start + np.cumsum([s % half for s in steps])
        w = WrapCounter(modulus)
        got = np.concatenate(
            [w.unwrap_array(true[i : i + chunk] % modulus) for i in range(0, len(true), chunk)]
        )
        np.testing.assert_array_equal(got - got[0], true - true[0])
        w1 = WrapCounter(modulus)
        one = [w1.unwrap(int(v)) for v in true % modulus]
        np.testing.assert_array_equal(np.array(one) - one[0], true - true[0])

    def test_ld06_wrap_and_a_step_back(self) -> None:
        """LD06 ms: 29990 → 5 is 15 ms on; a step back of a few ms stays a step back."""
        w = WrapCounter(30000)
        assert list(w.unwrap_array([29990, 29999, 5, 2, 100])) == [
            29990,
            29999,
            30005,
            30002,
            30100,
        ]
        w.reset()
        assert w.unwrap(17) == 17
        assert all(b >= a for a, b in itertools.pairwise(w.unwrap_array(np.arange(0, 10**6, 997))))
