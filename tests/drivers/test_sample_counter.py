"""The RPLIDAR's sample numbering (device time = number × sample period) under lost and garbled
samples: a loss moves the numbers on, a garbled angle or a misaligned run does not.

The patterns are those a fake with 1 % of its bytes corrupted produced; before the way back of
a misaligned run was recognised, runs like them put the device time a revolution ahead.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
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


@pytest.mark.parametrize("split", range(1, 7))
@pytest.mark.parametrize(
    "garbled",
    [
        [349.2, 350.3, 351.6, 353.1],  # out by more than half a turn (not a loss), back by less
        [329.8, 330.5, 332.8, 332.7, 334.3, 334.8],  # out by less, a wobble inside
    ],
)
def test_a_garbled_run_split_between_two_reads_counts_nothing(
    garbled: list[float], split: int
) -> None:
    """The run's way out in one read and its way back in the next: the way out, counted in
    its own read, numbered every later sample ahead for good (by 177 and 90 samples here)."""
    before, after = track(200.0, 40), track(240.0 + len(garbled), 60)
    stream = before + garbled + after
    cut = len(before) + min(split, len(garbled))
    numbers, lost = numbered([stream[:cut], stream[cut:]])
    assert lost == 0
    np.testing.assert_array_equal(numbers, np.arange(len(stream)))


@settings(max_examples=300, deadline=None)
@example(runs=[(40, [0.0, 0.0, 10.0, 11.0, 0.0])], split=1)  # a garbled sample as a "track"
@example(runs=[(166, [349.2, 350.3, 351.6, 353.1])], split=169)  # a run across two reads
@example(  # a run's garbage, 32 samples back, taken for the track another run left
    runs=[(194, [87.4, 88.2, 88.8]), (228, [143.6, 144.7, 145.2, 146.3])], split=230
)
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
