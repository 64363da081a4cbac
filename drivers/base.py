"""The shared skeleton of the lidar drivers: transport ownership, reads, stall detection, stats."""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from types import TracebackType
from typing import Self, TypeVar

from drivers.capture import CaptureWriter, RecordingTransport
from drivers.errors import DeviceError, DeviceTimeout, DriverConfigError
from drivers.stats import DriverStats, FrameStats
from drivers.transport import SerialTransport, Transport
from estimator.scan import Scan

F = TypeVar("F")
READ_CHUNK = 65536


class BaseDriver:
    """Owns the transport; subclasses start/stop the device and decode what it sends.

    Args:
        port: device path or pyserial URL.
        baud: line speed.
        timeout_s: the longest one `read_scans` call blocks.
        stall_timeout_s: `read_scans` raises `DeviceTimeout` after this long without a byte
            while the device should be streaming, so the daemon reconnects.
        coalesce_s: after the first bytes of a read, wait this long and take what else came,
            so that one decode handles several small frames (an LD06 packet is 47 bytes every
            2.7 ms); adds at most this much latency. 0 disables.
        reply_timeout_s: how long to wait for the answer to a command.
        capture_path: record every byte read and written to this capture file.
        capture_notes: provenance items for the capture header (site, firmware, …).
        transport: use this transport instead of a `SerialTransport` (tests, TCP…).
    """

    model = "?"

    def __init__(
        self,
        port: str,
        baud: int,
        *,
        timeout_s: float = 0.1,
        stall_timeout_s: float = 2.0,
        reply_timeout_s: float = 1.0,
        coalesce_s: float = 0.01,
        capture_path: str | os.PathLike[str] | None = None,
        capture_notes: dict[str, str] | None = None,
        transport: Transport | None = None,
    ) -> None:
        if stall_timeout_s <= 0 or reply_timeout_s <= 0:
            raise DriverConfigError("stall_timeout_s and reply_timeout_s must be positive")
        if not 0.0 <= coalesce_s <= 0.05:
            raise DriverConfigError(f"coalesce_s must be in [0, 0.05], got {coalesce_s}")
        self.coalesce_s = coalesce_s
        self.port = port
        self.baud = baud
        self.stall_timeout_s = stall_timeout_s
        self.reply_timeout_s = reply_timeout_s
        inner = transport if transport is not None else self._make_transport(port, baud, timeout_s)
        if capture_path is not None:
            writer = CaptureWriter(capture_path, self.model, baud, capture_notes)
            inner = RecordingTransport(inner, writer)
        self._transport: Transport = inner
        self._open = False
        self._last_byte_s = 0.0
        self._stats = DriverStats()
        self._info: dict[str, str] = {"model": self.model, "port": port}

    def _make_transport(self, port: str, baud: int, timeout_s: float) -> Transport:
        return SerialTransport(port, baud, timeout_s)

    # -- the LidarDriver interface

    def open(self) -> None:
        """Open the transport and start the device; raises `DeviceError` on failure."""
        if self._open:
            return
        self._transport.open()
        self._stats.opens += 1
        try:
            self._start()
        except BaseException:
            self._transport.close()
            raise
        self._open = True
        self._last_byte_s = time.monotonic()

    def close(self) -> None:
        """Stop the device (best effort) and close the transport; idempotent."""
        if not self._transport.is_open:
            self._open = False
            return
        try:
            if self._open:
                self._stop()
        except DeviceError:
            pass  # unplugged: nothing to stop
        finally:
            self._open = False
            self._transport.close()

    def read_scans(self) -> list[Scan]:
        """Read what arrived (waiting ≤ the transport timeout) and return completed scans."""
        if not self._open:
            raise DeviceError(f"{self.model} driver on {self.port} is not open")
        data = self._transport.read(READ_CHUNK)
        now_s = time.monotonic()
        if not data:
            if now_s - self._last_byte_s > self.stall_timeout_s:
                raise DeviceTimeout(
                    f"{self.model} on {self.port}: no data for {self.stall_timeout_s:.1f} s"
                )
            return []
        if self.coalesce_s:
            time.sleep(self.coalesce_s)
            data += self._transport.read_available(READ_CHUNK)
        self._last_byte_s = now_s
        self._stats.bytes_read += len(data)
        return self._handle(data, time.time_ns())

    @property
    def stats(self) -> DriverStats:
        s = self._stats
        d = self._decoder_stats()
        s.frames, s.bad_checksum, s.resyncs = d.frames, d.bad_checksum, d.resyncs
        s.bytes_skipped, s.rejected = d.bytes_skipped, d.rejected
        return DriverStats(**s.as_dict())

    @property
    def info(self) -> dict[str, str]:
        return dict(self._info)

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # -- for subclasses

    def _start(self) -> None:
        raise NotImplementedError

    def _stop(self) -> None:
        raise NotImplementedError

    def _handle(self, data: bytes, recv_ns: int) -> list[Scan]:
        raise NotImplementedError

    def _decoder_stats(self) -> FrameStats:
        raise NotImplementedError

    def _await(
        self,
        feed: Callable[[bytes], Sequence[object]],
        match: Callable[[object], F | None],
        what: str,
        timeout_s: float | None = None,
    ) -> tuple[F, list[object]]:
        """Read and decode until `match` accepts a frame; return it and the frames after it.

        Raises `DeviceTimeout` naming `what` when nothing matches in time.
        """
        deadline = time.monotonic() + (self.reply_timeout_s if timeout_s is None else timeout_s)
        while time.monotonic() < deadline:
            data = self._transport.read(READ_CHUNK)
            if not data:
                continue
            self._stats.bytes_read += len(data)
            frames = feed(data)
            for i, frame in enumerate(frames):
                found = match(frame)
                if found is not None:
                    return found, list(frames[i + 1 :])
        raise DeviceTimeout(
            f"{self.model} on {self.port}: no {what} within "
            f"{timeout_s or self.reply_timeout_s:.1f} s"
        )

    def _drain(self, duration_s: float) -> None:
        """Read and discard for `duration_s` (lets a device finish what it was sending)."""
        deadline = time.monotonic() + duration_s
        while time.monotonic() < deadline:
            self._transport.read(READ_CHUNK)
