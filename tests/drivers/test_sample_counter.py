"""The RPLIDAR's sample numbering (device time = number × sample period) under lost and garbled
samples: a loss moves the numbers on, a garbled angle or a misaligned run does not.

The patterns are those a fake with 1 % of its bytes corrupted produced; before the way back of
a misaligned run was recognised, runs like them put the device time a revolution ahead.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.rplidar_driver import RUN_MAX_SAMPLES, SampleCounter

GAP_STEPS = 1.75  # the standard scan mode's


def numbered(reads: list[list[float]]) -> tuple[np.ndarray, int]:
    """The numbers of all samples of these reads, and the samples counted lost."""
    counter = SampleCounter(GAP_STEPS)
    numbers = [counter.number(np.asarray(r, np.float64)) for r in reads]
    return np.concatenate(numbers), counter.lost


def track(first_deg: float, n: int) -> list[float]:
    return [float(a % 360.0) for a in np.arange(first_deg, first_deg + n)]


def test_a_clean_stream_over_several_reads_is_numbered_one_by_one() -> None:
    numbers, lost = numbered([track(0.0, 90), track(90.0, 90), track(180.0, 200)])
    assert lost == 0
    np.testing.assert_array_equal(numbers, np.arange(380))


@pytest.mark.parametrize("lost_n", [1, 5, 40])
def test_samples_lost_in_the_middle_of_a_read_move_the_numbers_on(lost_n: int) -> None:
    angles = track(0.0, 100) + track(100.0 + lost_n, 100)
    numbers, lost = numbered([angles])
    assert lost == lost_n
    np.testing.assert_array_equal(np.diff(numbers), [1] * 99 + [1 + lost_n] + [1] * 99)


@pytest.mark.parametrize(
    ("garbled", "lost_n"),
    [
        ([48.0], 0),  # one garbled angle
        ([238.0, 239.0], 0),  # out by 9°, one normal step, back by 353°
        ([60.031, 60.547, 61.594, 62.25], 0),  # a misaligned run, normal inside
        ([48.875, 49.859, 49.547, 50.312], 3),  # … whose resync skipped 3 samples' bytes
    ],
)
def test_a_garbled_run_counts_only_what_its_way_back_skips(
    garbled: list[float], lost_n: int
) -> None:
    """The run replaces as many samples as it has; where the decoder skipped bytes to find its
    frames again, the track comes back `lost_n` samples on, and those are lost."""
    before = track(200.0, 30)
    after = track(230.0 + len(garbled) + lost_n, 60)
    numbers, lost = numbered([before + garbled + after])
    assert lost == lost_n
    assert numbers[-1] == len(before) + len(garbled) + lost_n + len(after) - 1


@settings(max_examples=300, deadline=None)
@given(
    runs=st.lists(
        st.tuples(
            st.integers(40, 300),  # where the run starts
            st.lists(st.floats(0.0, 359.99), min_size=1, max_size=6),  # its garbage angles
        ),
        max_size=3,
    ),
    split=st.integers(1, 359),
)
def test_garbage_never_moves_the_device_time_by_a_revolution(
    runs: list[tuple[int, list[float]]], split: int
) -> None:
    """Whatever the garbled runs' angles, the numbering stays within a few samples of the true
    count: never the revolution a counted way back used to add."""
    angles = track(0.0, 720)
    for start, garbage in runs:
        angles[start : start + len(garbage)] = garbage
    numbers, _ = numbered([angles[:split], angles[split:]])
    assert np.all(np.diff(numbers) >= 1)
    assert abs(numbers[-1] - 719) <= RUN_MAX_SAMPLES * max(1, len(runs))
