"""LDROBOT LD06 / LD19 serial protocol: a pure codec (the device only streams; no commands).

Each 47-byte packet: `54 2C`, u16 speed (deg/s), u16 start angle (0.01°), 12 × {u16 distance
mm, u8 intensity}, u16 end angle (0.01°), u16 timestamp (ms, wraps at 30000), CRC-8 (poly
0x4D) over bytes 0..45. Angles are the device's own: degrees, clockwise seen from above.
Byte facts: /work/shared/notes/protocols.md §2 (ldlidar_stl_ros2 `lipkg.cpp`).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from drivers.framing import FixedFramer
from drivers.stats import FrameStats

HEADER = 0x54
VER_LEN = 0x2C
PACKET_SIZE = 47
POINTS_PER_PACKET = 12
BAUD = 230400
POINT_RATE_HZ = 4500.0  # LD06/LD19 sample rate; the driver's plausibility check uses it
TIMESTAMP_WRAP_MS = 30000

U8Array = npt.NDArray[np.uint8]
FloatArray = npt.NDArray[np.float64]

_HEAD = struct.Struct("<BBHH")
_TAIL = struct.Struct("<HH")


def crc8_table(poly: int = 0x4D) -> U8Array:
    """CRC-8, MSB first, no reflection, no final XOR (equals the LDROBOT driver's table)."""
    table = np.zeros(256, np.uint8)
    for i in range(256):
        c = i
        for _ in range(8):
            c = ((c << 1) ^ poly) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        table[i] = c
    return table


CRC_TABLE = crc8_table()
_CRC_LIST = [int(v) for v in CRC_TABLE]


def crc8(data: bytes) -> int:
    crc = 0
    for byte in data:
        crc = _CRC_LIST[crc ^ byte]
    return crc


def _crc8_rows(rows: U8Array) -> U8Array:
    """CRC-8 of bytes 0..45 of each packet row, vectorised across packets."""
    if rows.shape[0] <= 8:  # 46 small numpy ops cost more than a plain loop per packet
        return np.array([crc8(row[:-1].tobytes()) for row in rows], np.uint8)
    crc = np.zeros(rows.shape[0], np.uint8)
    for col in range(PACKET_SIZE - 1):
        crc = CRC_TABLE[crc ^ rows[:, col]]
    return crc


def _headers_ok(rows: U8Array) -> npt.NDArray[np.bool_]:
    ok: npt.NDArray[np.bool_] = (rows[:, 0] == HEADER) & (rows[:, 1] == VER_LEN)
    return ok


def _packets_ok(rows: U8Array) -> npt.NDArray[np.bool_]:
    ok: npt.NDArray[np.bool_] = _headers_ok(rows) & (_crc8_rows(rows) == rows[:, PACKET_SIZE - 1])
    return ok


def encode_packet(
    speed_deg_s: int,
    start_deg: float,
    end_deg: float,
    distance_mm: npt.ArrayLike,
    intensity: npt.ArrayLike,
    timestamp_ms: int,
) -> bytes:
    """One 47-byte packet of 12 points (device side)."""
    return encode_packets(
        np.array([speed_deg_s]),
        np.array([start_deg]),
        np.array([end_deg]),
        np.asarray(distance_mm).reshape(1, POINTS_PER_PACKET),
        np.asarray(intensity).reshape(1, POINTS_PER_PACKET),
        np.array([timestamp_ms]),
    )


def encode_packets(
    speed_deg_s: npt.ArrayLike,
    start_deg: npt.ArrayLike,
    end_deg: npt.ArrayLike,
    distance_mm: npt.ArrayLike,
    intensity: npt.ArrayLike,
    timestamp_ms: npt.ArrayLike,
) -> bytes:
    """k packets at once: (k,) speeds, start/end angles and stamps, (k, 12) points."""
    start = np.atleast_1d(np.asarray(start_deg, np.float64))
    k = start.shape[0]
    rows = np.zeros((k, PACKET_SIZE), np.uint8)

    def put_u16(col: int, values: npt.ArrayLike) -> None:
        v = np.asarray(values, np.int64).reshape(k) & 0xFFFF
        rows[:, col] = v & 0xFF
        rows[:, col + 1] = v >> 8

    rows[:, 0] = HEADER
    rows[:, 1] = VER_LEN
    put_u16(2, np.asarray(speed_deg_s))
    put_u16(4, np.round(start * 100.0).astype(np.int64) % 36000)
    end = np.atleast_1d(np.asarray(end_deg, np.float64))
    put_u16(42, np.round(end * 100.0).astype(np.int64) % 36000)
    put_u16(44, np.asarray(timestamp_ms, np.int64) % TIMESTAMP_WRAP_MS)
    dist = np.clip(np.round(np.asarray(distance_mm, np.float64)), 0, 0xFFFF).astype(np.int64)
    dist = dist.reshape(k, POINTS_PER_PACKET)
    inten = np.clip(np.asarray(intensity, np.int64), 0, 255).reshape(k, POINTS_PER_PACKET)
    points = rows[:, 6:42].reshape(k, POINTS_PER_PACKET, 3)
    points[:, :, 0] = dist & 0xFF
    points[:, :, 1] = dist >> 8
    points[:, :, 2] = inten
    rows[:, 6:42] = points.reshape(k, 36)
    rows[:, 46] = _crc8_rows(rows)
    return rows.tobytes()


@dataclass(frozen=True, slots=True, eq=False)
class Points:
    """Points of consecutive valid packets, in arrival order (12 per packet).

    Attributes:
        angle_deg: device angle, clockwise, [0, 360).
        distance_mm: 0 means no return.
        intensity: 0–255.
        speed_deg_s: the packet's rotation speed, per point.
        timestamp_ms: the packet's device timestamp, per point.
    """

    angle_deg: FloatArray
    distance_mm: FloatArray
    intensity: FloatArray
    speed_deg_s: FloatArray
    timestamp_ms: FloatArray

    def __len__(self) -> int:
        return int(self.angle_deg.shape[0])


class Ld06Decoder:
    """Device bytes → `Points`. Never raises on bad bytes.

    Framing as the vendor driver: a packet starts at `54 2C` and must pass its CRC. After a bad
    packet the decoder restarts at the next `54 2C` whose packet passes the CRC. A packet whose
    angular span exceeds 1.5× what its speed allows (the vendor's check) is rejected.

    Args:
        point_rate_hz: samples per second of the model (4500 for LD06/LD19).
    """

    def __init__(self, point_rate_hz: float = POINT_RATE_HZ) -> None:
        self.stats = FrameStats()
        self.point_rate_hz = point_rate_hz
        self._framer = FixedFramer(
            PACKET_SIZE, _packets_ok, self._hunt, self.stats, has_header=_headers_ok
        )

    def reset(self) -> None:
        """Drop partial data (after a reconnect); the counters are kept."""
        self._framer.reset()

    def feed(self, data: bytes) -> list[Points]:
        runs = [run for run in self._framer.feed(data) if run.shape[0]]
        if not runs:
            return []
        rows = runs[0] if len(runs) == 1 else np.concatenate(runs)
        self.stats.frames += rows.shape[0]
        points = self._decode(rows)
        return [points] if points is not None else []

    @staticmethod
    def _hunt(arr: U8Array, pos: int) -> int:
        last = arr.shape[0] - PACKET_SIZE
        if last < pos:
            return -1
        w = arr[pos : last + 2]
        heads = np.flatnonzero((w[:-1] == HEADER) & (w[1:] == VER_LEN)) + pos
        for head in heads:
            if head > last:
                break
            if crc8(arr[head : head + PACKET_SIZE - 1].tobytes()) == arr[head + PACKET_SIZE - 1]:
                return int(head)
        return -1

    def _decode(self, rows: U8Array) -> Points | None:
        r = rows.astype(np.int64)
        speed = r[:, 2] | (r[:, 3] << 8)
        start = r[:, 4] | (r[:, 5] << 8)
        end = r[:, 42] | (r[:, 43] << 8)
        stamp = r[:, 44] | (r[:, 45] << 8)
        # vendor plausibility check, in whole degrees as the driver computes it
        span_deg = ((end // 100 - start // 100) + 360) % 360
        plausible = span_deg <= speed * POINTS_PER_PACKET / self.point_rate_hz * 1.5
        plausible &= (start < 36000) & (end < 36000)
        if not bool(plausible.all()):
            self.stats.rejected += int((~plausible).sum())
            r = r[plausible]
            if r.shape[0] == 0:
                return None
            speed, start, end, stamp = (
                speed[plausible],
                start[plausible],
                end[plausible],
                stamp[plausible],
            )
        step = ((end + 36000 - start) % 36000) / (POINTS_PER_PACKET - 1) / 100.0
        angle = np.mod(start[:, None] / 100.0 + step[:, None] * np.arange(POINTS_PER_PACKET), 360.0)
        pts = r[:, 6:42].reshape(-1, POINTS_PER_PACKET, 3)
        dist = (pts[:, :, 0] | (pts[:, :, 1] << 8)).astype(np.float64)
        n = POINTS_PER_PACKET
        return Points(
            angle_deg=angle.ravel(),
            distance_mm=dist.ravel(),
            intensity=pts[:, :, 2].astype(np.float64).ravel(),
            speed_deg_s=np.repeat(speed.astype(np.float64), n),
            timestamp_ms=np.repeat(stamp.astype(np.float64), n),
        )
