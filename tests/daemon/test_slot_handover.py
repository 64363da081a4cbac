"""The latest-only slot's hand-over signal: a taker waits only while nothing is there and the
slot is open, never misses a value, and a closed slot never blocks again."""

from __future__ import annotations

import threading
import time

from daemon.slot import LatestSlot


def test_take_times_out_on_an_empty_slot_and_wakes_on_a_put() -> None:
    slot: LatestSlot[int] = LatestSlot()
    t0 = time.monotonic()
    assert slot.take(0.05) is None
    assert time.monotonic() - t0 >= 0.04
    got: list[object] = []
    taker = threading.Thread(target=lambda: got.append(slot.take(30.0)))
    taker.start()
    time.sleep(0.05)
    slot.put(7)
    taker.join(5.0)
    assert not taker.is_alive()
    assert [item.value for item in got if item is not None] == [7]
    assert slot.take(0.0) is None  # taken: the signal went with it


def test_close_with_a_value_waiting_gives_it_then_never_blocks() -> None:
    slot: LatestSlot[int] = LatestSlot()
    slot.put(1)
    slot.close()
    item = slot.take(30.0)
    assert item is not None and item.value == 1
    t0 = time.monotonic()
    assert slot.take(30.0) is None
    assert slot.take(30.0) is None
    slot.put(2)  # a late reader's put after close is still taken, at once
    item = slot.take(30.0)
    assert item is not None and item.value == 2
    assert slot.take(30.0) is None
    assert time.monotonic() - t0 < 5.0


def test_no_value_is_lost_or_taken_twice_under_a_fast_producer() -> None:
    """Every value is either taken once or counted as dropped; the last one is never lost."""
    slot: LatestSlot[int] = LatestSlot()
    n = 20000
    taken: list[int] = []
    done = threading.Event()

    def consume() -> None:
        while True:
            item = slot.take(0.2)
            if item is None:
                if done.is_set():
                    return
                continue
            taken.append(item.value)

    consumer = threading.Thread(target=consume)
    consumer.start()
    for i in range(n):
        slot.put(i)
    done.set()
    consumer.join(10.0)
    assert not consumer.is_alive()
    assert taken == sorted(set(taken))  # in order, none twice
    assert taken[-1] == n - 1
    assert len(taken) + slot.dropped == n
