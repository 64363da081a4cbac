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
    """A one-place mailbox that keeps the newest value; thread-safe."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._item: Item[T] | None = None
        self._closed = False
        self.dropped = 0  # values replaced before anyone took them

    def put(self, value: T, discontinuity: bool = False) -> bool:
        """Offer `value`; returns True if it replaced an unprocessed one (a drop)."""
        with self._cond:
            replaced = self._item is not None
            if self._item is not None:
                self.dropped += 1
                discontinuity = discontinuity or self._item.discontinuity
            self._item = Item(value, discontinuity)
            self._cond.notify()
            return replaced

    def take(self, timeout_s: float) -> Item[T] | None:
        """The newest value, waiting at most `timeout_s`; None on timeout or once closed."""
        with self._cond:
            if self._item is None and not self._closed:
                self._cond.wait(timeout_s)
            item, self._item = self._item, None
            return item

    def close(self) -> None:
        """Wake any waiting taker; later `take`s return what is left, then None."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()
