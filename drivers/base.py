"""The shared skeleton of the lidar drivers: transport ownership, reads, stall detection, stats."""

from __future__ import annotations

import os
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import TypeVar

from drivers.capture import CaptureWriter, RecordingTransport
from drivers.errors import DeviceError, DeviceTimeout, DriverConfigError
from drivers.resource import OpenClose
from drivers.stats import DriverStats, FrameStats
from drivers.transport import SerialTransport, Transport
from estimator.scan import Scan

F = TypeVar("F")
READ_CHUNK = 65536
# Batching: while far from the next scan boundary, reads gather bytes before decoding; the last
# `1 / BOUNDARY_GUARD` of a scan's bytes are decoded as they come, so a finished scan is returned
# by the read that completes it. The guard absorbs scan-to-scan size changes (motor speed).
BOUNDARY_GUARD = 10
MIN_BATCH_BYTES = 64
# Far from a boundary the gathering waits for whole batches instead of waking for every USB or
# UART burst: it sleeps for the time the missing bytes take at the fastest recent byte rate
# (so it wakes at or before the batch is in), then takes what came; never longer than a read
# timeout. Waits shorter than this are left to blocking reads. Only for a stream that flows
# through the whole scan: a device that sends each scan in one burst after a pause (Hokuyo MD)
# has an average byte rate far below the burst's, so its reads always block instead.
MIN_SLEEP_S = 0.002
MAX_PAUSE_FRACTION = 0.25  # a pause after a scan longer than this part of the period: a burst


class BaseDriver(OpenClose):
    """Owns the transport; subclasses start/stop the device and decode what it sends.

    Args:
        port: device path or pyserial URL.
        baud: line speed.
        timeout_s: the longest one transport read blocks; a `read_scans` call that is
            gathering a batch (see there) may take up to twice this.
        stall_timeout_s: `read_scans` raises `DeviceTimeout` after this long without a byte
            while the device should be streaming, so the daemon reconnects.
        coalesce_s: after the first bytes of a read, sleep this long and take what else came;
            adds up to this much latency to every scan. 0 (the default) disables it: reads
            batch small frames by themselves while no scan boundary is near (see `read_scans`).
        reply_timeout_s: how long to wait for the answer to a command.
        capture_path: record every byte read and written to this capture file.
        capture_notes: provenance items for the capture header (site, firmware, …).
        transport: use this transport instead of a `SerialTransport` (tests, TCP…).
        clock_ns: the host clock reads are stamped with, Unix-epoch ns. The daemon passes one
            that never steps (the monotonic clock plus a fixed epoch offset: a wall-clock step
            back would hold every scan stamp for as long as the step).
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
        coalesce_s: float = 0.0,
        capture_path: str | os.PathLike[str] | None = None,
        capture_notes: dict[str, str] | None = None,
        transport: Transport | None = None,
        clock_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        if stall_timeout_s <= 0 or reply_timeout_s <= 0:
            raise DriverConfigError("stall_timeout_s and reply_timeout_s must be positive")
        if not 0.0 <= coalesce_s <= 0.05:
            raise DriverConfigError(f"coalesce_s must be in [0, 0.05], got {coalesce_s}")
        self.coalesce_s = coalesce_s
        self._clock_ns = clock_ns
        self._read_timeout_s = timeout_s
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
        self._scan_bytes: deque[int] = deque(maxlen=4)  # bytes per scan, recent scans
        self._bytes_since_scan: int | None = None  # None until the first scan after open
        self._carry_bytes = 0  # the size of the read that completed the last scan
        self._byte_rates: deque[float] = deque(maxlen=4)  # bytes/s between recent scans
        self._scan_done_s: float | None = None  # when the last scan was completed
        self._scan_interval_s = 0.0  # between the last two completions
        self._flowing = False  # bytes kept coming right after the last scan (not bursts)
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
        self._scan_bytes.clear()  # the stream may differ after a reopen
        self._byte_rates.clear()
        self._bytes_since_scan = None
        self._scan_done_s = None
        self._flowing = False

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
        """Read what arrived (waiting ≤ about the transport timeout) and return completed scans.

        Returns as soon as a read completes a scan. To keep CPU low without adding latency,
        bytes are decoded in batches while the next scan boundary is still far: the driver
        learns how many bytes a scan takes (and how fast they come) and gathers, without
        decoding, all but the last `1 / BOUNDARY_GUARD` of them; from there every read blocks
        in the transport and is decoded at once, so the byte that completes a scan is seen
        when it lands.
        """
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
        if self._bytes_since_scan == 0 and self._scan_done_s is not None:
            pause_s = now_s - self._scan_done_s  # first bytes after the last scan
            self._flowing = pause_s < MAX_PAUSE_FRACTION * self._scan_interval_s
        batch = self._batch_bytes()
        if len(data) < batch:
            data = self._gather(data, batch)
            now_s = time.monotonic()
        self._last_byte_s = now_s
        self._stats.bytes_read += len(data)
        scans = self._handle(data, self._clock_ns())
        if self._bytes_since_scan is not None:
            self._bytes_since_scan += len(data)
        if scans:
            if self._bytes_since_scan is not None and self._scan_done_s is not None:
                self._scan_bytes.append(self._bytes_since_scan // len(scans))
                if now_s > self._scan_done_s:
                    self._scan_interval_s = now_s - self._scan_done_s
                    self._byte_rates.append(self._bytes_since_scan / self._scan_interval_s)
            self._scan_done_s = now_s
            self._bytes_since_scan = 0
            # Where in this read the boundary lay is unknown: count all of it as the next
            # scan's, which can only make the next batch end earlier, never past the boundary.
            self._carry_bytes = len(data)
        return scans

    def _batch_bytes(self) -> int:
        """How many bytes may be gathered before decoding without passing a scan boundary."""
        if len(self._scan_bytes) < 2 or self._bytes_since_scan is None:
            return 0  # the stream's scan size is not known yet: decode every read
        per_scan = min(self._scan_bytes)  # the smallest: a boundary is never passed unseen
        progress = self._bytes_since_scan + self._carry_bytes
        batch = per_scan - per_scan // BOUNDARY_GUARD - progress
        return batch if batch >= MIN_BATCH_BYTES else 0

    def _gather(self, data: bytes, batch: int) -> bytes:
        """Keep reading until `batch` bytes are in hand, the line goes quiet or ~1 timeout."""
        parts = [data]
        have = len(data)
        deadline_s = time.monotonic() + self._read_timeout_s
        # the fastest recent rate: a sleep never outlasts the batch
        rate = max(self._byte_rates, default=0.0) if self._flowing else 0.0
        while have < batch and (now_s := time.monotonic()) < deadline_s:
            wait_s = (batch - have) / rate if rate > 0.0 else 0.0
            if wait_s >= MIN_SLEEP_S:
                time.sleep(min(wait_s, deadline_s - now_s))
                more = self._transport.read_available(READ_CHUNK)
                if more:
                    parts.append(more)
                    have += len(more)
                    continue
            more = self._transport.read(READ_CHUNK)
            if not more:
                break  # a pause in the stream: decode what came
            parts.append(more)
            have += len(more)
        return b"".join(parts)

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
