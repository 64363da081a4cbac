"""The device side of a pty pair, served from a thread, with fault injection.

A fake device owns the pty's master; the driver (or any client) opens the slave path. The fake
keeps its own slave descriptor open so the master never reports EIO while no client is there.

Open detection: pyserial (like any serial client) switches the tty to raw mode when it opens
it, so the fake polls the slave's termios and calls `on_open` a short settle delay after ICANON
goes off; the delay lets `Serial.open()` finish its input flush, which would otherwise eat the
first bytes. Command-driven devices also just answer commands, which can only come after open.

Faults: per-byte corruption (one flipped bit) and drops, `stall(s)` (the device sends nothing
for s seconds; what it would have sent is lost, as from a stuck motor), `unplug()` (closes the
master: the client's next read fails and the /dev/pts path disappears) and `replug()` (a new
pty; with `link` set, a stable symlink like udev's /dev/lidar follows it).
"""

from __future__ import annotations

import contextlib
import errno
import os
import select
import termios
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Self

import numpy as np

OPEN_SETTLE_S = 0.02


@dataclass(frozen=True, slots=True)
class Faults:
    """Byte-level faults applied to everything the device sends.

    Attributes:
        corrupt_prob: probability that a byte gets one random bit flipped.
        drop_prob: probability that a byte is not sent.
        seed: seeds the fault RNG.
    """

    corrupt_prob: float = 0.0
    drop_prob: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        if not (0.0 <= self.corrupt_prob <= 1.0 and 0.0 <= self.drop_prob <= 1.0):
            raise ValueError("fault probabilities must be in [0, 1]")


@dataclass(slots=True)
class DeviceCounters:
    bytes_sent: int = 0
    bytes_lost: int = 0  # not sent: the client did not read and the pty buffer was full
    bytes_corrupted: int = 0
    bytes_dropped: int = 0
    bytes_stalled: int = 0
    bytes_received: int = 0
    opens: int = 0


class PtyDevice:
    """Serves a fake device on a pty from a thread. Subclasses implement the device.

    Args:
        link: a stable path to keep pointing at the current pty (like udev's /dev/lidar).
        faults: byte faults on the output.

    Subclass hooks (all run on the device thread, under the device lock):
        `on_open()`: a client opened the port (or the device was replugged and reopened).
        `on_data(data)`: bytes the client wrote.
        `poll(now_s)`: send what is due at monotonic time `now_s`; return the next time
            something will be due (or None).
        `on_unplug()`: power went away: forget all device state.
    """

    def __init__(
        self, *, link: str | os.PathLike[str] | None = None, faults: Faults | None = None
    ) -> None:
        self.link = Path(link) if link is not None else None
        self.faults = faults or Faults()
        self.counters = DeviceCounters()
        self._rng = np.random.default_rng(self.faults.seed)
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._master: int | None = None
        self._slave: int | None = None
        self._slave_path = ""
        self._opened_at: float | None = None  # raw mode seen at this time
        self._open_signalled = False
        self._stall_until = 0.0

    # -- lifecycle

    @property
    def path(self) -> str:
        """The path a client should open: the stable link if any, else the current pty."""
        if self.link is not None:
            return str(self.link)
        if not self._slave_path:
            raise RuntimeError("fake device is not started")
        return self._slave_path

    @property
    def slave_path(self) -> str:
        return self._slave_path

    def start(self) -> None:
        """Plug the device in and serve it; raises OSError if the pty or link cannot be made."""
        if self._thread is not None:
            return
        self._stop.clear()
        self._plug()
        self._thread = threading.Thread(target=self._run, name=type(self).__name__, daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop serving and close the pty (the client sees an unplug)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        with self._lock:
            self._unplug_locked()

    def __enter__(self) -> Self:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()

    # -- faults

    def unplug(self) -> None:
        """Close the master: the client's reads fail, the pty path (and the link) disappear."""
        with self._lock:
            self._unplug_locked()

    def replug(self) -> None:
        """A new pty, as after plugging the USB cable back; the link points at it."""
        with self._lock:
            self._unplug_locked()
            self._plug()

    def stall(self, seconds: float) -> None:
        """Send nothing for `seconds` (the data of that interval is lost)."""
        with self._lock:
            self._stall_until = time.monotonic() + seconds

    @property
    def plugged(self) -> bool:
        return self._master is not None

    # -- for subclasses

    def on_open(self) -> None:
        """A client opened the port."""

    def on_data(self, data: bytes) -> None:
        """Bytes the client wrote."""

    def poll(self, now_s: float) -> float | None:
        """Send what is due; return the next due time (monotonic s) or None."""
        return None

    def on_unplug(self) -> None:
        """Forget the device's state (power is gone)."""

    def send(self, data: bytes, *, lossless: bool = False, wait_s: float | None = None) -> None:
        """Send `data` to the client, with faults applied.

        Like a UART, the device does not wait for a slow reader: bytes that do not fit in the pty
        buffer are lost (counted). `lossless` waits for room instead (fast replay), for at most
        `wait_s` if given (a reader that stopped reading must not hang the device thread, which
        holds the device lock meanwhile); what is left then is lost.
        """
        deadline = None if wait_s is None else time.monotonic() + wait_s
        if not data or self._master is None:
            return
        if time.monotonic() < self._stall_until:
            self.counters.bytes_stalled += len(data)
            return
        data = self._apply_faults(data)
        view = memoryview(data)
        while view:
            fd = self._master
            if fd is None:
                return
            try:
                n = os.write(fd, view)
            except BlockingIOError:
                if not lossless or (deadline is not None and time.monotonic() > deadline):
                    self.counters.bytes_lost += len(view)
                    return
                with contextlib.suppress(OSError, ValueError):
                    select.select([], [fd], [], 0.05)
                if self._stop.is_set():
                    return
                continue
            except OSError as exc:
                if exc.errno in (errno.EIO, errno.EBADF):
                    return
                raise
            self.counters.bytes_sent += n
            view = view[n:]

    # -- internals

    def _apply_faults(self, data: bytes) -> bytes:
        f = self.faults
        if f.corrupt_prob <= 0.0 and f.drop_prob <= 0.0:
            return data
        arr = np.frombuffer(data, np.uint8).copy()
        if f.corrupt_prob > 0.0:
            hit = np.asarray(self._rng.random(arr.shape[0]) < f.corrupt_prob, bool)
            bits = self._rng.integers(0, 8, int(hit.sum()))
            arr[hit] ^= (1 << bits).astype(np.uint8)
            self.counters.bytes_corrupted += int(hit.sum())
        if f.drop_prob > 0.0:
            keep = np.asarray(self._rng.random(arr.shape[0]) >= f.drop_prob, bool)
            self.counters.bytes_dropped += int((~keep).sum())
            arr = arr[keep]
        return arr.tobytes()

    def _plug(self) -> None:
        """Open a new pty (and point the link at it); raises OSError if the link cannot be made."""
        if self.link is not None and self.link.exists() and not self.link.is_symlink():
            raise FileExistsError(f"{self.link} exists and is not a symlink; not replacing it")
        master, slave = os.openpty()
        try:
            os.set_blocking(master, False)
            slave_path = os.ttyname(slave)
            if self.link is not None:
                tmp = self.link.with_name(f".{self.link.name}.{os.getpid()}.tmp")
                with contextlib.suppress(FileNotFoundError):
                    tmp.unlink()
                tmp.symlink_to(slave_path)
                tmp.replace(self.link)  # atomic: a client never sees a missing link while plugged
        except OSError:
            os.close(master)
            os.close(slave)
            raise
        self._master, self._slave = master, slave
        self._slave_path = slave_path
        self._opened_at = None
        self._open_signalled = False

    def _unplug_locked(self) -> None:
        if self._master is None:
            return
        for fd in (self._master, self._slave):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master = self._slave = None
        self._slave_path = ""
        if self.link is not None and self.link.is_symlink():
            with contextlib.suppress(FileNotFoundError):
                self.link.unlink()
        self.on_unplug()

    def _client_configured(self) -> bool:
        if self._slave is None:
            return False
        try:
            lflag = termios.tcgetattr(self._slave)[3]
        except termios.error:
            return False
        return not lflag & termios.ICANON

    def _run(self) -> None:
        next_due: float | None = None
        while not self._stop.is_set():
            fd = self._master
            if fd is None:
                self._stop.wait(0.02)
                continue
            wait_s = 0.02 if next_due is None else min(0.02, max(0.0, next_due - time.monotonic()))
            try:
                readable = select.select([fd], [], [], wait_s)[0]
            except (OSError, ValueError):
                readable = []  # the fd was closed by unplug() meanwhile
            with self._lock:
                if self._master != fd:
                    next_due = None
                    continue
                if readable:
                    try:
                        data = os.read(fd, 4096)
                    except (BlockingIOError, InterruptedError):
                        data = b""
                    except OSError:
                        data = b""
                    if data:
                        self.counters.bytes_received += len(data)
                        self._signal_open()
                        self.on_data(data)
                now = time.monotonic()
                if not self._open_signalled:
                    if self._opened_at is None and self._client_configured():
                        self._opened_at = now
                    if self._opened_at is not None and now - self._opened_at >= OPEN_SETTLE_S:
                        self._signal_open()
                next_due = self.poll(now)

    def _signal_open(self) -> None:
        if not self._open_signalled:
            self._open_signalled = True
            self.counters.opens += 1
            self.on_open()
