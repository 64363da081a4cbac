"""The latest-only hand-over between the reader and the worker thread.

A lidar produces scans at its own pace; a late estimator must not build a backlog (latency would
grow without bound), so the slot holds one scan: a newer scan replaces an unprocessed one and the
drop is counted. A `discontinuity` mark survives replacement, so a device gap is never lost.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Generic, TypeVar

T = TypeVar("T")


@dataclass(frozen=True, slots=True)
class Item(Generic[T]):
    """What the worker takes: the newest value and whether a gap preceded it."""

    value: T
    discontinuity: bool
    put_s: float = field(default_factory=time.monotonic)  # when the reader handed it over


class LatestSlot(Generic[T]):
    """A one-place mailbox that keeps the newest value; thread-safe.

    The taker waits on a bare lock used as a signal (released while a value is there or the
    slot is closed): one futex per hand-over. A `threading.Condition` allocates a lock per wait
    and passes through a reentrant lock and a waiter list on both sides, and its Python, cold
    after every idle wait, was most of what the hand-over cost.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()  # guards the fields below
        self._ready = threading.Lock()  # held while there is nothing to take and not closed
        self._ready.acquire()
        self._item: Item[T] | None = None
        self._closed = False
        self.dropped = 0  # values replaced before anyone took them

    def put(self, value: T, discontinuity: bool = False) -> bool:
        """Offer `value`; returns True if it replaced an unprocessed one (a drop)."""
        with self._lock:
            previous = self._item
            if previous is not None:
                self.dropped += 1
                discontinuity = discontinuity or previous.discontinuity
            self._item = Item(value, discontinuity)
            if previous is None and not self._closed:
                self._ready.release()  # the taker may go
            return previous is not None

    def take(self, timeout_s: float) -> Item[T] | None:
        """The newest value, waiting at most `timeout_s`; None on timeout or once closed."""
        if not self._ready.acquire(timeout=max(timeout_s, 0.0)):
            return None
        with self._lock:
            item, self._item = self._item, None
            if self._closed:
                self._ready.release()  # closed: no later take waits
            return item

    def close(self) -> None:
        """Wake any waiting taker; later `take`s return what is left, then None."""
        with self._lock:
            if not self._closed and self._item is None:
                self._ready.release()
            self._closed = True
