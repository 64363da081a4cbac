"""Scans completed by one read are stamped from their own place in the stream, not 1 ns apart.

A late read (the reader was busy) or the first read after the scan command can hold several
revolutions. Each must be stamped with the receive time minus the time of what came after it,
so consecutive stamps are one real revolution apart. The device side here is scripted: it
answers the start-up dialogue with the shared encoders and then hands out chosen stream chunks,
one per read, so exactly which revolutions share a read is under the test's control.
"""

from __future__ import annotations

import itertools
import time
from collections import deque
from collections.abc import Callable

import numpy as np
import pytest

from drivers import hokuyo as h
from drivers import ld06 as ld
from drivers import rplidar as rp
from drivers.assembly import SweepAssembler
from drivers.driver import LidarDriver, make_driver
from estimator.scan import Scan

# (reply to what the driver wrote, whether the scan stream starts after that reply)
Responder = Callable[[bytes], tuple[bytes, bool]]


class ScriptedDevice:
    """A transport whose device answers commands via `respond`, then streams `chunks`.

    With `stream_with_reply`, the first chunk arrives in the same read as the reply that starts
    the stream (a device that starts streaming at once, as they do). `unasked` streams from the
    start (an LD06), its first chunk already waiting at open.
    """

    def __init__(
        self,
        respond: Responder,
        chunks: list[bytes],
        *,
        stream_with_reply: bool = False,
        unasked: bool = False,
    ) -> None:
        self._respond = respond
        self._chunks = deque(chunks)
        self._with_reply = stream_with_reply
        self._streaming = unasked
        self._ready = bytearray(self._chunks.popleft() if unasked and self._chunks else b"")
        self.is_open = False

    def open(self) -> None:
        self.is_open = True

    def close(self) -> None:
        self.is_open = False

    def write(self, data: bytes) -> None:
        reply, starts = self._respond(data)
        self._ready += reply
        if starts and not self._streaming:
            self._streaming = True
            if self._with_reply and self._chunks:
                self._ready += self._chunks.popleft()

    def read(self, max_bytes: int) -> bytes:
        if self._ready:
            data, self._ready = bytes(self._ready), bytearray()
            return data
        if self._streaming and self._chunks:
            return self._chunks.popleft()
        return b""

    def read_available(self, max_bytes: int) -> bytes:
        return b""  # each chunk is one read

    def reset_input(self) -> None:
        self._ready.clear()

    def set_dtr(self, level: bool) -> bool:
        return True

    @property
    def exhausted(self) -> bool:
        return not self._chunks and not self._ready


def read_all(drv: LidarDriver, dev: ScriptedDevice) -> list[tuple[list[Scan], int, int]]:
    """Every read's scans with the host time just before and after it."""
    out = []
    while not dev.exhausted:
        before = time.time_ns()
        scans = drv.read_scans()
        out.append((scans, before, time.time_ns()))
    return out


# ---------------------------------------------------------------- RPLIDAR

SAMPLE_US = 250  # GET_SAMPLERATE: 4 kHz


def rplidar_responder() -> Responder:
    requests = rp.RequestDecoder()

    def respond(data: bytes) -> tuple[bytes, bool]:
        reply, starts = b"", False
        for req in requests.feed(data):
            if req.cmd == rp.Command.GET_INFO:
                reply += rp.encode_info(0x18, (1, 29), 7, bytes(16))
            elif req.cmd == rp.Command.GET_HEALTH:
                reply += rp.encode_health(0)
            elif req.cmd == rp.Command.GET_SAMPLERATE:
                reply += rp.encode_samplerate(SAMPLE_US, SAMPLE_US)
            elif req.cmd == rp.Command.SCAN:
                reply += rp.encode_descriptor(
                    rp.NODE_SIZE, rp.SendMode.MULTIPLE, rp.AnsType.MEASUREMENT
                )
                starts = True
        return reply, starts

    return respond


def revolutions(sizes: list[int], tail: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Angles and start flags of whole revolutions of `sizes` samples, then `tail` samples of
    the next (its start flag closes the last one)."""
    angles = [np.arange(n) * (360.0 / n) for n in sizes] + [np.arange(tail) * 0.5]
    flags = [np.arange(len(a)) == 0 for a in angles]
    return np.concatenate(angles), np.concatenate(flags)


def rplidar_nodes(sizes: list[int], tail: int = 1, lead: int = 0) -> bytes:
    """Standard nodes: `lead` samples of a revolution in progress, then `revolutions`."""
    angle, start = revolutions(sizes, tail)
    if lead:
        angle = np.concatenate([np.linspace(200.0, 359.0, lead), angle])
        start = np.concatenate([np.zeros(lead, bool), start])
    return rp.encode_nodes(angle, np.full(angle.shape, 2000.0), np.full(angle.shape, 47), start)


def test_rplidar_revolutions_in_one_read_are_a_revolution_apart() -> None:
    """Three revolutions in the read that carried the scan descriptor, two in the next: the
    stamps are 400 samples × 250 µs = 100 ms apart, and the last is the read time minus the
    last node's time on the wire (5 bytes at 115200 baud), the sample after it and its own
    sweep (the reads come at once: the later, less delayed one sets the clock)."""
    dev = ScriptedDevice(
        rplidar_responder(),
        [rplidar_nodes([400] * 3, tail=0, lead=100), rplidar_nodes([400] * 2, tail=1)],
        stream_with_reply=True,
    )
    with make_driver("rplidar", "scripted", transport=dev) as drv:
        reads = read_all(drv, dev)
    scans = [s for r in reads for s in r[0]]
    assert len(scans) == 5  # the partial first revolution is dropped
    gaps_s = np.diff([s.stamp_ns for s in scans]) / 1e9
    np.testing.assert_allclose(gaps_s, 400 * SAMPLE_US * 1e-6, atol=1e-6)
    _, before_ns, after_ns = reads[-1]
    wire_ns = round(rp.NODE_SIZE * 10 / 115200 * 1e9)
    back_ns = round((1 + 399) * SAMPLE_US * 1e3) + wire_ns  # + the sample after it, its sweep
    assert before_ns - back_ns <= scans[-1].stamp_ns <= after_ns - back_ns


def test_revolutions_of_different_sizes_use_the_device_sample_period() -> None:
    """Revolutions of 400, 440 and 360 samples in one read (the motor speeds up and slows
    down): each is stamped back by the samples read after it, not by its own period."""
    sample_s = 1e-4
    asm = SweepAssembler(
        boundary="flag",
        min_range_m=0.0,
        max_range_m=30.0,
        nominal_period_s=0.1,
        sample_period_s=sample_s,
    )
    angle, start = revolutions([400, 440, 360], tail=7)
    dist = np.full(angle.shape, 2000.0)
    assert asm.push(angle[:1], dist[:1], dist[:1], 0, start=start[:1]) == []
    recv_ns = 10**12
    scans = asm.push(angle[1:], dist[1:], dist[1:], recv_ns, start=start[1:])
    assert [len(s) for s in scans] == [400, 440, 360]
    ends = np.cumsum([400, 440, 360])  # each revolution's last sample is at index end − 1
    n = angle.shape[0]
    for scan, end, size in zip(scans, ends, [400, 440, 360], strict=True):
        expected = recv_ns - round((n - end) * sample_s * 1e9) - round((size - 1) * sample_s * 1e9)
        assert abs(scan.stamp_ns - expected) <= 1


def test_stamps_never_go_backwards() -> None:
    """A read whose host time is earlier than the last stamp (clock step, jitter) still gives
    increasing stamps."""
    asm = SweepAssembler(
        boundary="flag",
        min_range_m=0.0,
        max_range_m=30.0,
        nominal_period_s=0.1,
        sample_period_s=1e-4,
    )
    angle, start = revolutions([400, 400], tail=1)
    dist = np.full(angle.shape, 2000.0)
    asm.push(angle[:1], dist[:1], dist[:1], 0, start=start[:1])
    first = asm.push(angle[1:], dist[1:], dist[1:], 10**12, start=start[1:])
    later = asm.push(angle[1:], dist[1:], dist[1:], 10**9, start=start[1:])
    stamps = [s.stamp_ns for s in first + later]
    assert all(b > a for a, b in itertools.pairwise(stamps))


# ---------------------------------------------------------------- LD06


def ld06_packets(
    revs: int, per_rev: int = 36, speed_deg_s: int = 3600, t0_ms: float = 0.0
) -> bytes:
    """`revs` revolutions of 12-point packets from 0°, then one packet of the next; each
    packet stamped, as the device does, with the ms of its first point from `t0_ms`."""
    k = revs * per_rev + 1
    start = (np.arange(k) % per_rev) * (360.0 / per_rev)
    end = start + (360.0 / per_rev) * (11 / 12)
    packet_ms = 360.0 / per_rev / speed_deg_s * 1000.0
    return ld.encode_packets(
        np.full(k, speed_deg_s),
        start,
        end,
        np.full((k, 12), 2000),
        np.full((k, 12), 200),
        np.round(t0_ms + np.arange(k) * packet_ms).astype(np.int64) % 30000,
    )


def test_ld06_revolutions_in_the_first_read_are_a_revolution_apart() -> None:
    """The LD06 streams unasked: the read `open()` waits on carries three revolutions and the
    next read two more; stamps are 360° / 3600 °/s = 100 ms apart, by the packets' own
    clock (1 ms steps, smoothed)."""
    stream = ld06_packets(6, t0_ms=60.0 / 3600.0 * 1000.0)  # 60° after the first packet
    size = ld.PACKET_SIZE * 36
    # the revolution in progress when reading began is dropped
    first = ld.encode_packets(
        np.array([3600]),
        np.array([300.0]),
        np.array([309.0]),
        np.full((1, 12), 2000),
        np.full((1, 12), 200),
        np.array([0]),
    )
    chunks = [first + stream[: 3 * size], stream[3 * size :]]
    dev = ScriptedDevice(lambda data: (b"", False), chunks, unasked=True)
    with make_driver("ld06", "scripted", transport=dev) as drv:
        reads = read_all(drv, dev)
    scans = [s for r in reads for s in r[0]]
    assert len(scans) >= 5
    gaps_s = np.diff([s.stamp_ns for s in scans]) / 1e9
    np.testing.assert_allclose(gaps_s, 0.1, atol=2e-4)


# ---------------------------------------------------------------- Hokuyo

PP = {
    "MODL": "UTM-30LX",
    "DMIN": "23",
    "DMAX": "60000",
    "ARES": "1440",
    "AMIN": "0",
    "AMAX": "1080",
    "AFRT": "540",
    "SCAN": "2400",  # 40 Hz: 25 ms per scan
}


def hokuyo_responder() -> Responder:
    lines = h.CommandDecoder()

    def respond(data: bytes) -> tuple[bytes, bool]:
        reply, starts = b"", False
        for cmd in lines.feed(data):
            info = PP if cmd.name == "PP" else {"FIRM": "1.18"} if cmd.name == "VV" else None
            reply += h.encode_reply(cmd.text, "00", info)
            starts = starts or cmd.name == "MD"
        return reply, starts

    return respond


def md_scan(stamp_ms: int) -> bytes:
    return h.encode_scan_reply("MD0000108001000", "99", stamp_ms, np.full(1081, 2000))


@pytest.mark.parametrize("lost", [False, True])
def test_hokuyo_replies_in_one_read_follow_the_device_clock(lost: bool) -> None:
    """Replies read together are placed by their device timestamps: 25 ms apart, 50 ms where a
    reply was lost between them (its header damaged)."""
    stamps_ms = [1000, 1025, 1050, 1075]
    replies = [md_scan(t) for t in stamps_ms]
    if lost:
        damaged = bytearray(replies[2])
        damaged[0] = ord("X")  # no command echo: the whole reply is dropped
        replies[2] = bytes(damaged)
    dev = ScriptedDevice(hokuyo_responder(), [b"".join(replies)])
    with make_driver("hokuyo", "scripted", transport=dev) as drv:
        reads = read_all(drv, dev)
    scans = [s for r in reads for s in r[0]]
    assert [s.meta["device_timestamp_ms"] for s in scans] == [
        t for i, t in enumerate(stamps_ms) if not (lost and i == 2)
    ]
    gaps_s = np.diff([s.stamp_ns for s in scans]) / 1e9
    np.testing.assert_allclose(gaps_s, [0.025, 0.05] if lost else [0.025] * 3, atol=1e-6)
