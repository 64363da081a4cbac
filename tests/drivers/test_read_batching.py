"""`BaseDriver.read_scans`: batching reads while far from a scan boundary, never past one."""

from __future__ import annotations

import numpy as np

from drivers.base import BaseDriver
from drivers.stats import FrameStats
from estimator.scan import Scan

BOUNDARY = b"\xff"  # ends a scan in the toy protocol below


class ChunkTransport:
    """A byte stream delivered as fixed chunks, one per `read` (as a UART's bursts arrive)."""

    def __init__(self, chunks: list[bytes]) -> None:
        self.chunks = chunks
        self.taken = 0  # chunks handed out so far
        self.is_open = False

    def open(self) -> None:
        self.is_open = True

    def close(self) -> None:
        self.is_open = False

    def read(self, max_bytes: int) -> bytes:
        if self.taken >= len(self.chunks):
            return b""
        self.taken += 1
        return self.chunks[self.taken - 1][:max_bytes]

    def read_available(self, max_bytes: int) -> bytes:
        return b""

    def write(self, data: bytes) -> None:
        pass

    def reset_input(self) -> None:
        pass

    def set_dtr(self, level: bool) -> bool:
        return False


class ToyDriver(BaseDriver):
    """One scan per BOUNDARY byte; records how many chunks had been read when each completed."""

    model = "toy"

    def __init__(self, transport: ChunkTransport) -> None:
        super().__init__("toy", 1, transport=transport)
        self.chunks = transport
        self.handled = 0  # decode calls
        self.completed_at: list[int] = []  # chunks taken when each scan was decoded

    def _start(self) -> None:
        pass

    def _stop(self) -> None:
        pass

    def _handle(self, data: bytes, recv_ns: int) -> list[Scan]:
        self.handled += 1
        n = data.count(BOUNDARY)
        self.completed_at += [self.chunks.taken] * n
        beams = np.zeros(4)
        valid = np.ones(4, bool)
        return [Scan(stamp_ns=recv_ns, angles_rad=beams, ranges_m=beams, valid=valid)] * n

    def _decoder_stats(self) -> FrameStats:
        return FrameStats()


def stream(sizes: list[int], chunk: int) -> tuple[list[bytes], list[int]]:
    """Scans of `sizes` bytes cut into `chunk`-byte reads; the chunk index holding each end."""
    data = b"".join(b"\x00" * (size - 1) + BOUNDARY for size in sizes)
    chunks = [data[i : i + chunk] for i in range(0, len(data), chunk)]
    ends = np.cumsum(sizes) - 1
    return chunks, [int(end) // chunk + 1 for end in ends]  # as a count of chunks taken


def read_all(driver: ToyDriver, scans: int) -> int:
    got = 0
    with driver:
        for _ in range(10 * len(driver.chunks.chunks)):
            got += len(driver.read_scans())
            if got >= scans:
                break
    return got


class TestReadBatching:
    def test_each_scan_is_returned_by_the_read_that_completes_it(self) -> None:
        """Whatever the batching, no chunk after a scan's last byte is read before that scan is
        decoded (a boundary is never waited past), with scan sizes varying by ±4 % and some
        scans 10 % short (a motor speeding up)."""
        rng = np.random.default_rng(1)
        sizes = [int(s) for s in rng.integers(1728, 1872, size=40)]  # 1800 bytes ± 4 %
        sizes[10] = sizes[25] = sizes[26] = 1620
        chunks, end_chunks = stream(sizes, 80)
        driver = ToyDriver(ChunkTransport(chunks))
        assert read_all(driver, len(sizes)) == len(sizes)
        assert driver.completed_at == end_chunks

    def test_far_from_a_boundary_reads_are_decoded_in_batches(self) -> None:
        """Once the scan size is known, most chunks are gathered before one decode: far fewer
        decodes than chunks, but still every scan at its own chunk."""
        sizes = [1800] * 30
        chunks, end_chunks = stream(sizes, 80)
        driver = ToyDriver(ChunkTransport(chunks))
        assert read_all(driver, len(sizes)) == len(sizes)
        assert driver.completed_at == end_chunks
        assert driver.handled < len(chunks) / 3

    def test_scans_arriving_whole_are_each_decoded_at_once(self) -> None:
        """A device that sends each scan in one burst (Hokuyo MD replies) gets one decode per
        scan: nothing is held back waiting for bytes of the next one."""
        sizes = [3300] * 20
        chunks, end_chunks = stream(sizes, 3300)
        driver = ToyDriver(ChunkTransport(chunks))
        assert read_all(driver, len(sizes)) == len(sizes)
        assert driver.completed_at == end_chunks
        assert driver.handled == len(chunks)
