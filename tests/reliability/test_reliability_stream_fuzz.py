"""Every lidar family's byte stream, damaged by hypothesis, through the whole driver.

A real session with each fake device (RPLIDAR, LD06, Hokuyo SCIP 2.0) is recorded once with the
drivers' capture option. Each example then replays it to a fresh driver through an in-memory
transport: the start-up dialogue verbatim (each device reply released only after the driver sent
the command that preceded it in the recording, like drivers.fake.replay), then the scan stream
with bit flips, inserted, deleted and overwritten bytes and truncation, cut into reads of random
sizes and handed to the driver's receive path (`_handle`: decoder and scan assembly, what
`read_scans` runs on the bytes it read; its read batching is wall-clock policy, and an
instantaneous replay would only exercise that policy's sleeps). The driver must never raise
(frame faults are counted, not raised) and every Scan it makes must be well formed: equal
lengths, finite angles, valid ranges finite and inside the range limits, finite beam times.
The scans then go through the estimator, which must stay finite.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.capture import RX, Capture, read_capture
from drivers.driver import make_driver
from drivers.fake import make_fake
from estimator import make_estimator
from estimator.scan import Scan

MODELS = ("rplidar", "ld06", "hokuyo")


class ScriptedTransport:
    """Serves a recorded session: RX records gated on the bytes the driver wrote (TX)."""

    def __init__(self, capture: Capture, stream: bytes, chunks: list[int]) -> None:
        self._gated: deque[tuple[int, bytes]] = deque()  # (TX bytes needed first, RX data)
        tx_total = 0
        for record in capture.records[: stream_start(capture)]:
            if record.direction == RX:
                self._gated.append((tx_total, record.data))
            else:
                tx_total += len(record.data)
        self._handshake_tx = tx_total
        self._stream = stream
        self._chunks = deque(chunks or [4096])
        self._ready = bytearray()
        self._written = 0
        self._open = False

    @property
    def is_open(self) -> bool:
        return self._open

    @property
    def exhausted(self) -> bool:
        return not self._gated and not self._stream and not self._ready

    def open(self) -> None:
        self._open = True

    def close(self) -> None:
        self._open = False

    def _release(self) -> None:
        while self._gated and self._written >= self._gated[0][0]:
            self._ready += self._gated.popleft()[1]
        if not self._gated and self._written >= self._handshake_tx and self._stream:
            n = self._chunks[0]
            self._chunks.rotate(-1)
            self._ready += self._stream[:n]
            self._stream = self._stream[n:]

    def read(self, max_bytes: int) -> bytes:
        self._release()
        data, self._ready = bytes(self._ready[:max_bytes]), self._ready[max_bytes:]
        return data

    def read_available(self, max_bytes: int) -> bytes:
        return self.read(max_bytes)  # everything released is already "in the buffer"

    def write(self, data: bytes) -> None:
        self._written += len(data)

    def reset_input(self) -> None:
        self._ready.clear()

    def set_dtr(self, level: bool) -> bool:
        return True


def stream_start(capture: Capture) -> int:
    """Index of the second record after the driver's last start-up command: the scan stream.

    The first read after that command (its acknowledgement or scan descriptor, or an LD06's
    first packet, which `open()` waits for) stays part of the undamaged dialogue. The commands
    `close()` sent at the end do not count.
    """
    records = list(capture.records)
    while records and records[-1].direction != RX:
        records.pop()  # STOP / QT written by close()
    return max((i + 1 for i, r in enumerate(records) if r.direction != RX), default=0) + 1


@dataclass(frozen=True)
class Recording:
    model: str
    capture: Capture
    stream: bytes

    def __repr__(self) -> str:  # hypothesis prints the arguments of a failing example
        return f"Recording({self.model}, {len(self.stream)} stream bytes)"


def record(model: str, tmp: Path) -> Recording:
    path = tmp / f"{model}.cap"
    fake = make_fake(model)
    fake.start()
    try:
        driver = make_driver(model, fake.path, capture_path=path)
        driver.open()
        scans: list[Scan] = []
        deadline = time.monotonic() + 10.0
        while len(scans) < 6 and time.monotonic() < deadline:
            scans += driver.read_scans()
        driver.close()
    finally:
        fake.stop()
    assert len(scans) >= 6, f"{model}: only {len(scans)} scans recorded"
    capture = read_capture(path)
    stream = b"".join(r.data for r in capture.records[stream_start(capture) :] if r.direction == RX)
    return Recording(model, capture, stream)


@pytest.fixture(scope="module")
def recordings(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Recording]]:
    tmp = tmp_path_factory.mktemp("captures")
    yield {model: record(model, tmp) for model in MODELS}


@st.composite
def damage(
    draw: st.DrawFn, stream_len: int
) -> tuple[int, int, list[tuple[int, int, int]], list[int]]:
    """(start, end, edits, read sizes): a slice of the stream and what to do to it."""
    start = draw(st.integers(0, stream_len // 2))
    end = draw(st.integers(start, stream_len))
    edits = draw(
        st.lists(
            st.tuples(
                st.integers(0, max(end - start - 1, 0)), st.integers(0, 3), st.integers(0, 255)
            ),
            max_size=40,
        )
    )
    chunks = draw(st.lists(st.integers(1, 3000), min_size=1, max_size=8))
    return start, end, edits, chunks


def apply(stream: bytes, start: int, end: int, edits: list[tuple[int, int, int]]) -> bytes:
    data = bytearray(stream[start:end])
    for pos, op, value in sorted(edits, reverse=True):  # from the end, so positions hold
        if pos >= len(data):
            continue
        if op == 0:
            data[pos] ^= 1 << (value % 8)  # bit flip
        elif op == 1:
            data.insert(pos, value)
        elif op == 2:
            del data[pos]
        else:
            data[pos : pos + value % 64] = bytes([value]) * (value % 64)  # a run overwritten
    return bytes(data)


def check_scan(scan: Scan) -> None:
    n = len(scan)
    assert scan.angles_rad.shape == scan.ranges_m.shape == scan.valid.shape == (n,)
    assert np.all(np.isfinite(scan.angles_rad))
    ranges = scan.ranges_m[scan.valid]
    assert np.all(np.isfinite(ranges)) and np.all(ranges > 0.0)
    assert np.all(ranges < scan.max_range_m)
    if scan.time_offsets_s is not None:
        assert scan.time_offsets_s.shape == (n,) and np.all(np.isfinite(scan.time_offsets_s))
    assert isinstance(scan.stamp_ns, int)


@pytest.mark.slow
@pytest.mark.parametrize("model", MODELS)
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.data_too_large])
@given(data=st.data())
def test_damaged_stream_through_the_driver(
    recordings: dict[str, Recording], model: str, data: st.DataObject
) -> None:
    """Damaged streams: the driver never raises, its Scans are well formed, estimates finite."""
    rec = recordings[model]
    start, end, edits, chunks = data.draw(damage(len(rec.stream)))
    stream = apply(rec.stream, start, end, edits)
    transport = ScriptedTransport(rec.capture, stream, chunks)
    driver = make_driver(model, "scripted", transport=transport, coalesce_s=0.0)
    driver.open()  # the recorded dialogue, undamaged
    scans: list[Scan] = []
    recv_ns = time.time_ns()
    for i in range(100_000):
        chunk = transport.read(chunks[i % len(chunks)])
        if not chunk:
            break
        recv_ns += 1_000_000
        scans += driver._handle(chunk, recv_ns)  # type: ignore[attr-defined]  # see above
    assert transport.exhausted
    if not edits and end - start == len(rec.stream):
        assert len(scans) >= 4  # undamaged: the recorded revolutions come through
    for scan in scans:
        check_scan(scan)
    stats = driver.stats
    assert min(stats.as_dict().values()) >= 0
    estimator = make_estimator("robust")
    for scan in scans[:3]:
        est = estimator.update(scan)
        assert est.pose.is_finite() and math.isfinite(est.residual_m)
    driver.close()


def test_undamaged_replay_gives_the_recorded_scans(recordings: dict[str, Recording]) -> None:
    """The harness itself: the undamaged stream replays into several good scans per model."""
    for model, rec in recordings.items():
        transport = ScriptedTransport(rec.capture, rec.stream, [1024])
        driver = make_driver(model, "scripted", transport=transport, coalesce_s=0.0)
        driver.open()
        scans: list[Scan] = []
        while data := transport.read(1024):
            scans += driver._handle(data, time.time_ns())  # type: ignore[attr-defined]
        assert len(scans) >= 4, model
        assert driver.stats.bad_checksum == 0 and driver.stats.resyncs == 0, model
        assert all(int(s.valid.sum()) > 50 for s in scans), model
