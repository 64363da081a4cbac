"""Slamtec RPLIDAR serial protocol: a pure codec (bytes in, frames out) for both sides.

Host side: request encoders and `RplidarDecoder`, which turns the device's bytes into frames
(response descriptors, GET_INFO/GET_HEALTH/GET_SAMPLERATE payloads and batches of measurements
from the standard 5-byte node, express "legacy" capsule and dense capsule streams).
Device side (used by the fake device and the tests): `RequestDecoder` and the `encode_*`
functions for every reply and stream frame.

Angles here are the device's own: degrees, clockwise seen from above, from the 0° mark.
Byte facts: /work/shared/notes/protocols.md §1 (Slamtec SDK `sl_lidar_driver.cpp`).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
import numpy.typing as npt

from drivers.framing import FixedFramer
from drivers.stats import FrameStats

SYNC = 0xA5
SYNC2 = 0x5A
CMDFLAG_HAS_PAYLOAD = 0x80
NODE_SIZE = 5
CAPSULE_SIZE = 84
EXPRESS_SAMPLES = 32  # 16 cabins × 2
DENSE_SAMPLES = 40
EXPRESS_QUALITY = 0x2F  # the SDK's fixed quality for capsule samples (6-bit scale)
LEGACY_SAMPLE_US = 476  # standard-mode sample duration when GET_SAMPLERATE is unsupported
MAX_SINGLE_RESPONSE = 1024  # larger "single" sizes mean we locked onto garbage

_ANGLE_LIMIT_Q6 = 360 * 64
_DESCRIPTOR = struct.Struct("<BBIB")  # A5 5A, size(30) | mode(2), type
_INFO = struct.Struct("<BBBB16s")  # model, fw minor, fw major, hardware, serial
_HEALTH = struct.Struct("<BH")
_SAMPLERATE = struct.Struct("<HH")

U8Array = npt.NDArray[np.uint8]
FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


class Command(IntEnum):
    """Request codes (byte after A5)."""

    STOP = 0x25
    RESET = 0x40
    SCAN = 0x20
    FORCE_SCAN = 0x21
    GET_INFO = 0x50
    GET_HEALTH = 0x52
    GET_SAMPLERATE = 0x59
    EXPRESS_SCAN = 0x82
    GET_LIDAR_CONF = 0x84
    SET_MOTOR_PWM = 0xF0
    GET_ACC_BOARD_FLAG = 0xFF


class AnsType(IntEnum):
    """Response descriptor data types."""

    DEVINFO = 0x04
    DEVHEALTH = 0x06
    SAMPLE_RATE = 0x15
    MEASUREMENT = 0x81
    MEASUREMENT_CAPSULED = 0x82
    MEASUREMENT_DENSE_CAPSULED = 0x85


class SendMode(IntEnum):
    SINGLE = 0
    MULTIPLE = 1


# ---------------------------------------------------------------- frames


@dataclass(frozen=True, slots=True)
class Descriptor:
    """A response descriptor: what follows, how big, and whether it repeats."""

    size: int
    send_mode: int
    ans_type: int


@dataclass(frozen=True, slots=True)
class DeviceInfo:
    """GET_INFO: model byte (major id in the high nibble), firmware, hardware, 16-byte serial."""

    model: int
    firmware_major: int
    firmware_minor: int
    hardware: int
    serial: bytes  # 16 bytes

    @property
    def serial_hex(self) -> str:
        return self.serial.hex().upper()


@dataclass(frozen=True, slots=True)
class DeviceHealth:
    """GET_HEALTH: status 0 ok, 1 warning, 2 error (protection stop), and its error code."""

    status: int  # 0 ok, 1 warning, 2 error
    error_code: int


@dataclass(frozen=True, slots=True)
class SampleRate:
    """GET_SAMPLERATE: time per sample in µs, standard and express modes."""

    standard_us: int
    express_us: int


@dataclass(frozen=True, slots=True)
class Response:
    """A single response of a type this codec does not interpret."""

    ans_type: int
    payload: bytes


@dataclass(frozen=True, slots=True, eq=False)
class Measurements:
    """A batch of consecutive samples from a measurement stream, in arrival order.

    Attributes:
        start: True on the first sample of a new 360° revolution.
        quality: 0–63 (capsule streams: 47 where a distance was measured, else 0).
        angle_deg: device angle, clockwise, [0, 360).
        distance_mm: 0 means no measurement.
        ans_type: the stream's descriptor type (0x81 standard, 0x82 express, 0x85 dense).
    """

    start: BoolArray
    quality: U8Array
    angle_deg: FloatArray
    distance_mm: FloatArray
    ans_type: int

    def __len__(self) -> int:
        return int(self.angle_deg.shape[0])


Frame = Descriptor | DeviceInfo | DeviceHealth | SampleRate | Response | Measurements


@dataclass(frozen=True, slots=True)
class Request:
    """A host → device request as the device parses it."""

    cmd: int
    payload: bytes = b""


# ---------------------------------------------------------------- host-side requests


def encode_request(cmd: int, payload: bytes | None = None) -> bytes:
    """`A5 cmd` or `A5 cmd len payload checksum` (XOR of every byte before it)."""
    if payload is None:
        return bytes((SYNC, cmd))
    if len(payload) > 255:
        raise ValueError("payload longer than 255 bytes")
    body = bytes((SYNC, cmd | CMDFLAG_HAS_PAYLOAD, len(payload))) + payload
    checksum = 0
    for byte in body:
        checksum ^= byte
    return body + bytes((checksum,))


def encode_set_motor_pwm(pwm: int) -> bytes:
    """SET_MOTOR_PWM (A2/A3 accessory board), 0–1023; 0 stops the motor."""
    if not 0 <= pwm <= 1023:
        raise ValueError(f"pwm must be 0..1023, got {pwm}")
    return encode_request(Command.SET_MOTOR_PWM, struct.pack("<H", pwm))


def encode_express_scan(working_mode: int = 0, flags: int = 0, param: int = 0) -> bytes:
    """EXPRESS_SCAN: mode 0 is the legacy express capsule stream."""
    return encode_request(Command.EXPRESS_SCAN, struct.pack("<BHH", working_mode, flags, param))


class RequestDecoder:
    """Device side: parses host requests, resyncing on garbage and bad checksums."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.stats = FrameStats()

    def feed(self, data: bytes) -> list[Request]:
        self._buf += data
        buf = self._buf
        out: list[Request] = []
        pos = 0
        while True:
            start = buf.find(SYNC, pos)
            if start < 0:
                self.stats.bytes_skipped += len(buf) - pos
                pos = len(buf)
                break
            self.stats.bytes_skipped += start - pos
            if start + 2 > len(buf):
                pos = start
                break
            cmd = buf[start + 1]
            if not cmd & CMDFLAG_HAS_PAYLOAD:
                out.append(Request(cmd))
                self.stats.frames += 1
                pos = start + 2
                continue
            if start + 3 > len(buf):
                pos = start
                break
            size = buf[start + 2]
            end = start + 3 + size + 1
            if end > len(buf):
                pos = start
                break
            checksum = 0
            for byte in buf[start : end - 1]:
                checksum ^= byte
            if checksum != buf[end - 1]:
                self.stats.bad_checksum += 1
                self.stats.resyncs += 1
                self.stats.bytes_skipped += 1
                pos = start + 1
                continue
            out.append(Request(cmd, bytes(buf[start + 3 : end - 1])))
            self.stats.frames += 1
            pos = end
        del buf[:pos]
        return out


# ---------------------------------------------------------------- device-side encoders


def encode_descriptor(size: int, send_mode: int, ans_type: int) -> bytes:
    """`A5 5A`, u32 size (bits 0–29) | send mode (bits 30–31), u8 type."""
    return _DESCRIPTOR.pack(SYNC, SYNC2, (size & 0x3FFFFFFF) | (send_mode << 30), ans_type)


def encode_info(
    model: int, firmware: tuple[int, int], hardware: int, serial: bytes, *, descriptor: bool = True
) -> bytes:
    """GET_INFO reply (descriptor + 20 bytes); `firmware` (major, minor) goes as [minor, major]."""
    if len(serial) != 16:
        raise ValueError("serial must be 16 bytes")
    body = _INFO.pack(model, firmware[1], firmware[0], hardware, serial)
    head = encode_descriptor(len(body), SendMode.SINGLE, AnsType.DEVINFO) if descriptor else b""
    return head + body


def encode_health(status: int, error_code: int = 0, *, descriptor: bool = True) -> bytes:
    """GET_HEALTH reply: status (0 ok, 1 warning, 2 error), u16 error code (little-endian)."""
    body = _HEALTH.pack(status, error_code)
    head = encode_descriptor(len(body), SendMode.SINGLE, AnsType.DEVHEALTH) if descriptor else b""
    return head + body


def encode_samplerate(standard_us: int, express_us: int, *, descriptor: bool = True) -> bytes:
    """GET_SAMPLERATE reply: the sample durations (µs) of standard and express scans."""
    body = _SAMPLERATE.pack(standard_us, express_us)
    head = encode_descriptor(len(body), SendMode.SINGLE, AnsType.SAMPLE_RATE) if descriptor else b""
    return head + body


def encode_nodes(
    angle_deg: npt.ArrayLike,
    distance_mm: npt.ArrayLike,
    quality: npt.ArrayLike,
    start: npt.ArrayLike,
) -> bytes:
    """Standard 5-byte nodes: quality<<2 | !S<<1 | S, angle_q6<<1 | 1, distance_q2."""
    angle = np.asarray(angle_deg, np.float64)
    s = np.asarray(start, bool).astype(np.uint8)
    q = np.clip(np.asarray(quality, np.int64), 0, 63).astype(np.uint8)
    angle_q6 = np.round(angle * 64.0).astype(np.int64) % _ANGLE_LIMIT_Q6
    dist_q2 = np.clip(np.round(np.asarray(distance_mm, np.float64) * 4.0), 0, 0xFFFF)
    out = np.empty((angle.shape[0], NODE_SIZE), np.uint8)
    out[:, 0] = (q << 2) | ((1 - s) << 1) | s
    word = (angle_q6 << 1) | 1
    out[:, 1] = word & 0xFF
    out[:, 2] = word >> 8
    d = dist_q2.astype(np.int64)
    out[:, 3] = d & 0xFF
    out[:, 4] = d >> 8
    return out.tobytes()


def _capsule_headers(start_deg: FloatArray, new_scan: BoolArray, body: U8Array) -> bytes:
    """Prefix 80-byte capsule bodies with the sync nibbles, checksum and start angle."""
    k = body.shape[0]
    caps = np.empty((k, CAPSULE_SIZE), np.uint8)
    word = (np.round(start_deg * 64.0).astype(np.int64) % _ANGLE_LIMIT_Q6) | (
        new_scan.astype(np.int64) << 15
    )
    caps[:, 2] = word & 0xFF
    caps[:, 3] = word >> 8
    caps[:, 4:] = body
    checksum = np.bitwise_xor.reduce(caps[:, 2:], axis=1)
    caps[:, 0] = 0xA0 | (checksum & 0x0F)
    caps[:, 1] = 0x50 | (checksum >> 4)
    return caps.tobytes()


def encode_express_capsules(
    start_deg: npt.ArrayLike,
    distance_mm: npt.ArrayLike,
    offset_q3: npt.ArrayLike | None = None,
    new_scan: npt.ArrayLike | None = None,
) -> bytes:
    """Express (legacy) capsules, type 0x82: one row of 32 samples per capsule.

    Args:
        start_deg: (k,) start angle of each capsule (device degrees).
        distance_mm: (k, 32) distances, 0..16383 mm (14 bits).
        offset_q3: (k, 32) angle offsets in 1/8°, 0..63, subtracted from the interpolated angle.
        new_scan: (k,) the sync bit (the device sets it on the first capsule after a start).
    """
    start = np.atleast_1d(np.asarray(start_deg, np.float64))
    dist = np.clip(np.round(np.asarray(distance_mm, np.float64)), 0, 0x3FFF).astype(np.int64)
    dist = dist.reshape(start.shape[0], EXPRESS_SAMPLES)
    off = (
        np.zeros_like(dist)
        if offset_q3 is None
        else np.clip(np.asarray(offset_q3, np.int64), 0, 63).reshape(dist.shape)
    )
    sync = (
        np.zeros(start.shape, bool)
        if new_scan is None
        else np.atleast_1d(np.asarray(new_scan, bool))
    )
    words = (dist << 2) | (off >> 4)  # low 2 bits of each distance word: offset bits 4..5
    body = np.empty((start.shape[0], 16, 5), np.uint8)
    d1, d2 = words[:, 0::2], words[:, 1::2]
    body[:, :, 0] = d1 & 0xFF
    body[:, :, 1] = d1 >> 8
    body[:, :, 2] = d2 & 0xFF
    body[:, :, 3] = d2 >> 8
    body[:, :, 4] = (off[:, 0::2] & 0x0F) | ((off[:, 1::2] & 0x0F) << 4)
    return _capsule_headers(start, sync, body.reshape(start.shape[0], 80))


def encode_dense_capsules(
    start_deg: npt.ArrayLike, distance_mm: npt.ArrayLike, new_scan: npt.ArrayLike | None = None
) -> bytes:
    """Dense capsules, type 0x85: (k,) start angles, (k, 40) distances in mm (u16)."""
    start = np.atleast_1d(np.asarray(start_deg, np.float64))
    dist = np.clip(np.round(np.asarray(distance_mm, np.float64)), 0, 0xFFFF).astype("<u2")
    dist = dist.reshape(start.shape[0], DENSE_SAMPLES)
    sync = (
        np.zeros(start.shape, bool)
        if new_scan is None
        else np.atleast_1d(np.asarray(new_scan, bool))
    )
    body = np.ascontiguousarray(dist).view(np.uint8).reshape(start.shape[0], 80)
    return _capsule_headers(start, sync, body)


# ---------------------------------------------------------------- host-side decoder


def _nodes_ok(b0: U8Array, b1: U8Array, b2: U8Array) -> BoolArray:
    """The SDK's node checks (S ≠ !S, check bit C = 1) plus angle < 360°."""
    angle_q6 = (b1 >> 1).astype(np.int32) | (b2.astype(np.int32) << 7)
    ok: BoolArray = (
        (((b0 >> 1) ^ b0) & 1).astype(bool) & (b1 & 1).astype(bool) & (angle_q6 < _ANGLE_LIMIT_Q6)
    )
    return ok


def _node_rows_ok(nodes: U8Array) -> BoolArray:
    return _nodes_ok(nodes[:, 0], nodes[:, 1], nodes[:, 2])


def _hunt_nodes(arr: U8Array, pos: int) -> int:
    """Offset of the next three consecutive plausible nodes, or -1."""
    span = arr.shape[0] - pos - 3 * NODE_SIZE + 1  # offsets with three nodes of lookahead
    if span <= 0:
        return -1
    w = arr[pos:]
    ok = _nodes_ok(w[:-2], w[1:-1], w[2:])
    cand = ok[:span] & ok[NODE_SIZE : NODE_SIZE + span] & ok[2 * NODE_SIZE : 2 * NODE_SIZE + span]
    hits = np.flatnonzero(cand)
    return pos + int(hits[0]) if hits.shape[0] else -1


def _capsule_sync_ok(caps: U8Array) -> BoolArray:
    ok: BoolArray = ((caps[:, 0] >> 4) == 0xA) & ((caps[:, 1] >> 4) == 0x5)
    return ok


def _hunt_capsule(arr: U8Array, pos: int) -> int:
    """Offset of the next capsule with good sync nibbles and checksum, or -1."""
    last = arr.shape[0] - CAPSULE_SIZE
    if last < pos:
        return -1
    w = arr[pos : last + 2]
    heads = np.flatnonzero(((w[:-1] >> 4) == 0xA) & ((w[1:] >> 4) == 0x5)) + pos
    for head in heads:
        if head > last:
            break
        if bool(_capsules_ok(arr[None, head : head + CAPSULE_SIZE])[0]):
            return int(head)
    return -1


def _capsules_ok(caps: U8Array) -> BoolArray:
    checksum = np.bitwise_xor.reduce(caps[:, 2:], axis=1)
    expected = (caps[:, 0] & 0x0F) | ((caps[:, 1] & 0x0F) << 4)
    ok: BoolArray = ((caps[:, 0] >> 4) == 0xA) & ((caps[:, 1] >> 4) == 0x5) & (checksum == expected)
    return ok


class RplidarDecoder:
    """Host side: device bytes → frames. Never raises on bad bytes.

    After `reset()` (do it whenever a new request is sent) the decoder hunts for a response
    descriptor. A single response yields its payload frame; a stream descriptor switches the
    decoder into that stream for good (until the next `reset()`).

    Resync: standard nodes have no checksum, so while hunting the decoder requires three
    consecutive nodes that pass the SDK's checks (and angle < 360°) before it trusts an
    alignment. Capsules carry a checksum; the decoder restarts at the next byte that begins a
    capsule with a valid checksum, and resets the angle-interpolation chain.
    """

    def __init__(self) -> None:
        self.stats = FrameStats()
        self._buf = bytearray()
        # Nodes have no checksum: trust an alignment only after three good nodes in a row.
        self._nodes = FixedFramer(
            NODE_SIZE, _node_rows_ok, _hunt_nodes, self.stats, lookahead=3 * NODE_SIZE
        )
        self._capsules = FixedFramer(
            CAPSULE_SIZE, _capsules_ok, _hunt_capsule, self.stats, has_header=_capsule_sync_ok
        )
        self.reset()

    def reset(self) -> None:
        """Forget any stream and partial data: expect a response descriptor next (counters stay)."""
        self._buf.clear()
        self._nodes.reset()
        self._capsules.reset()
        self._stream: int | None = None
        self._pending: Descriptor | None = None  # single response waiting for its payload
        self._prev_capsule: U8Array | None = None
        self._last_base_deg: float | None = None

    @property
    def held_samples(self) -> int:
        """Samples received but not yet returned: a capsule's angles need its successor's, so
        the last capsule read waits for the next one."""
        if self._prev_capsule is None:
            return 0
        if self._stream == AnsType.MEASUREMENT_DENSE_CAPSULED:
            return DENSE_SAMPLES
        return EXPRESS_SAMPLES

    @property
    def stream_type(self) -> int | None:
        """The descriptor type of the stream being decoded, or None."""
        return self._stream

    def feed(self, data: bytes) -> list[Frame]:
        """Decode `data` (appended to any partial frame) into complete frames."""
        self._buf += data
        out: list[Frame] = []
        while self._stream is None:
            if not self._feed_response(out):
                return out
        if self._stream == AnsType.MEASUREMENT:
            self._feed_nodes(out)
        elif self._stream in (AnsType.MEASUREMENT_CAPSULED, AnsType.MEASUREMENT_DENSE_CAPSULED):
            self._feed_capsules(out)
        else:  # a stream we do not decode (HQ, ultra): account for it, keep nothing
            self.stats.bytes_skipped += len(self._buf)
            self._buf.clear()
        return out

    # -- descriptors and single responses

    def _feed_response(self, out: list[Frame]) -> bool:
        """Consume one descriptor or payload; False when more bytes are needed."""
        buf = self._buf
        if self._pending is not None:
            size = self._pending.size
            if len(buf) < size:
                return False
            out.append(_single_frame(self._pending.ans_type, bytes(buf[:size])))
            self.stats.frames += 1
            del buf[:size]
            self._pending = None
            return True
        start = buf.find(bytes((SYNC, SYNC2)))
        if start < 0:
            # keep a trailing A5: it may begin the next descriptor
            keep = 1 if buf[-1:] == bytes((SYNC,)) else 0
            self._skip(len(buf) - keep)
            return False
        if start:
            self._skip(start)
        if len(buf) < _DESCRIPTOR.size:
            return False
        _, _, word, ans_type = _DESCRIPTOR.unpack_from(buf)
        desc = Descriptor(word & 0x3FFFFFFF, word >> 30, ans_type)
        if not _plausible(desc):
            self.stats.rejected += 1
            self._skip(1)
            return True
        del buf[: _DESCRIPTOR.size]
        out.append(desc)
        if desc.send_mode == SendMode.SINGLE:
            self._pending = desc
        else:
            self._stream = desc.ans_type
            self._nodes.reset()
            self._capsules.reset()
        return True

    def _skip(self, n: int) -> None:
        if n > 0:
            self.stats.bytes_skipped += n
            self.stats.resyncs += 1
            del self._buf[:n]

    # -- standard nodes

    def _feed_nodes(self, out: list[Frame]) -> None:
        runs = [run for run in self._nodes.feed(self._take()) if run.shape[0]]
        if runs:
            nodes = runs[0] if len(runs) == 1 else np.concatenate(runs)
            out.append(_decode_nodes(nodes))
            self.stats.frames += nodes.shape[0]

    # -- capsules

    def _feed_capsules(self, out: list[Frame]) -> None:
        for run in self._capsules.feed(self._take()):
            if run.shape[0] == 0:
                # a resync: the interpolation chain must not bridge a lost capsule
                self._prev_capsule = None
                continue
            self.stats.frames += run.shape[0]
            batch = self._capsule_run(run)
            if batch is not None:
                out.append(batch)

    def _take(self) -> bytes:
        """The bytes after the descriptor, handed to the stream's framer."""
        data = bytes(self._buf)
        self._buf.clear()
        return data

    def _capsule_run(self, run: U8Array) -> Measurements | None:
        """Samples of every capsule in `run` whose successor is known (SDK `_capsuleToNormal`)."""
        new_scan = (run[:, 3] & 0x80).astype(bool)
        seq = run if self._prev_capsule is None else np.concatenate([self._prev_capsule[None], run])
        seq_new = new_scan if self._prev_capsule is None else np.concatenate([[False], new_scan])
        self._prev_capsule = run[-1].copy()
        if seq.shape[0] < 2:
            return None
        start_deg = (seq[:, 2].astype(np.int64) | ((seq[:, 3].astype(np.int64) & 0x7F) << 8)) / 64.0
        # a capsule flagged new_scan starts a fresh chain: its predecessor has no successor
        pair = ~seq_new[1:]
        s0, s1 = start_deg[:-1][pair], start_deg[1:][pair]
        caps = seq[:-1][pair]
        if caps.shape[0] == 0:
            return None
        dtheta = np.mod(s1 - s0, 360.0)
        if self._stream == AnsType.MEASUREMENT_CAPSULED:
            n = EXPRESS_SAMPLES
            cab = caps[:, 4:].reshape(-1, 16, 5).astype(np.int64)
            d1 = cab[:, :, 0] | (cab[:, :, 1] << 8)
            d2 = cab[:, :, 2] | (cab[:, :, 3] << 8)
            off1 = (cab[:, :, 4] & 0x0F) | ((d1 & 3) << 4)
            off2 = (cab[:, :, 4] >> 4) | ((d2 & 3) << 4)
            dist = np.stack([d1 >> 2, d2 >> 2], axis=2).reshape(-1, n).astype(np.float64)
            offset_deg = np.stack([off1, off2], axis=2).reshape(-1, n) / 8.0
        else:
            n = DENSE_SAMPLES
            dist = np.ascontiguousarray(caps[:, 4:]).view("<u2").astype(np.float64)
            offset_deg = np.zeros_like(dist)
        base = s0[:, None] + dtheta[:, None] * (np.arange(n) / n)
        base_wrapped = np.mod(base, 360.0).ravel()
        angle = np.mod(base.ravel() - offset_deg.ravel(), 360.0)
        # a revolution starts where the interpolated (un-offset) angle passes 360°
        prev = np.empty_like(base_wrapped)
        prev[1:] = base_wrapped[:-1]
        prev[0] = base_wrapped[0] if self._last_base_deg is None else self._last_base_deg
        start = base_wrapped < prev
        self._last_base_deg = float(base_wrapped[-1])
        distance = dist.ravel()
        quality = np.where(distance > 0, EXPRESS_QUALITY, 0).astype(np.uint8)
        return Measurements(start, quality, angle, distance, int(self._stream or 0))


# what the SDK checks of a descriptor: the size fits the type (A5 5A inside garbage is not one)
_MIN_SINGLE_SIZE: dict[int, int] = {
    AnsType.DEVINFO: _INFO.size,
    AnsType.DEVHEALTH: _HEALTH.size,
    AnsType.SAMPLE_RATE: 4,
}
_STREAM_SIZE: dict[int, int] = {
    AnsType.MEASUREMENT: NODE_SIZE,
    AnsType.MEASUREMENT_CAPSULED: CAPSULE_SIZE,
    0x83: 781,  # HQ capsule (not decoded)
    0x84: 132,  # ultra capsule (not decoded)
    AnsType.MEASUREMENT_DENSE_CAPSULED: CAPSULE_SIZE,
    0x86: 170,  # ultra-dense capsule (not decoded)
}


def _plausible(desc: Descriptor) -> bool:
    if desc.send_mode == SendMode.SINGLE:
        return _MIN_SINGLE_SIZE.get(desc.ans_type, 0) <= desc.size <= MAX_SINGLE_RESPONSE
    if desc.send_mode == SendMode.MULTIPLE:
        return _STREAM_SIZE.get(desc.ans_type) == desc.size
    return False


def _decode_nodes(nodes: U8Array) -> Measurements:
    b = nodes.astype(np.int64)
    angle_q6 = (b[:, 1] >> 1) | (b[:, 2] << 7)
    return Measurements(
        start=(b[:, 0] & 1).astype(bool),
        quality=(nodes[:, 0] >> 2).astype(np.uint8),
        angle_deg=angle_q6 / 64.0,
        distance_mm=(b[:, 3] | (b[:, 4] << 8)) / 4.0,
        ans_type=AnsType.MEASUREMENT,
    )


def _single_frame(ans_type: int, payload: bytes) -> Frame:
    if ans_type == AnsType.DEVINFO and len(payload) >= _INFO.size:
        model, minor, major, hardware, serial = _INFO.unpack_from(payload)
        return DeviceInfo(model, major, minor, hardware, serial)
    if ans_type == AnsType.DEVHEALTH and len(payload) >= _HEALTH.size:
        return DeviceHealth(*_HEALTH.unpack_from(payload))
    if ans_type == AnsType.SAMPLE_RATE and len(payload) >= _SAMPLERATE.size:
        return SampleRate(*_SAMPLERATE.unpack_from(payload))
    return Response(ans_type, payload)
