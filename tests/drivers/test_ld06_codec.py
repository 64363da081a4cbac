"""LD06/LD19 codec: CRC table, the verified packet, interpolation, framing and rejection."""

from __future__ import annotations

import numpy as np

from drivers import ld06

# VERIFIED (protocols.md §2): speed 3600, 350.00° → 10.00°, 1000..1011 mm, intensity 200,
# timestamp 12345 ms, CRC 0x51.
VERIFIED = bytes.fromhex(
    "54 2c"  # header, ver_len (type 1, 12 points)
    "10 0e"  # speed 3600 deg/s = 10 Hz
    "b8 88"  # start angle 35000 = 350.00°
    + "".join(f"{d & 0xFF:02x} {d >> 8:02x} c8 " for d in range(1000, 1012))  # points
    + "e8 03"  # end angle 1000 = 10.00°
    "39 30"  # timestamp 12345 ms
    "51"  # CRC-8
)


class TestLd06Codec:
    def test_crc_table_matches_vendor(self) -> None:
        """The poly-0x4D table equals the LDROBOT driver's (first and last entries)."""
        t = ld06.CRC_TABLE.tolist()
        assert t[:12] == [0x00, 0x4D, 0x9A, 0xD7, 0x79, 0x34, 0xE3, 0xAE, 0xF2, 0xBF, 0x68, 0x25]
        assert t[-4:] == [0x7F, 0x32, 0xE5, 0xA8]

    def test_verified_packet_encodes_exactly(self) -> None:
        """The encoder reproduces the verified packet byte for byte."""
        wire = ld06.encode_packet(3600, 350.0, 10.0, np.arange(1000, 1012), np.full(12, 200), 12345)
        assert wire == VERIFIED
        assert ld06.crc8(VERIFIED[:46]) == 0x51

    def test_verified_packet_decodes_with_wrap_interpolation(self) -> None:
        """Angles run from 350° to 10° through 0°, in 20/11° steps."""
        # the verified packet spans 20°, more than the vendor's 1.5× check allows at 4500 Hz;
        # a slower point rate (longer packets) accepts it
        (pts,) = ld06.Ld06Decoder(point_rate_hz=2000.0).feed(VERIFIED)
        expected = np.mod(350.0 + np.arange(12) * 20.0 / 11.0, 360.0)
        np.testing.assert_allclose(pts.angle_deg, expected, atol=1e-9)
        np.testing.assert_array_equal(pts.distance_mm, np.arange(1000, 1012))
        assert set(pts.intensity.tolist()) == {200.0} and pts.timestamp_ms[0] == 12345

    def test_implausible_span_is_rejected(self) -> None:
        """At LD06 speed, a packet spanning 20° fails the vendor's plausibility check."""
        dec = ld06.Ld06Decoder()
        assert dec.feed(VERIFIED) == []
        assert dec.stats.rejected == 1 and dec.stats.bad_checksum == 0

    def test_resync_after_garbage_and_bad_crc(self) -> None:
        """Garbage and a corrupted packet cost only themselves."""
        packets = [
            ld06.encode_packet(3600, a, a + 8.8, np.full(12, 500 + i), np.full(12, 9), i)
            for i, a in enumerate(range(0, 90, 9))
        ]
        bad = bytearray(packets[4])
        bad[20] ^= 0x01
        stream = b"\x54\x54\x2c\x00" + b"".join(packets[:4]) + bytes(bad) + b"".join(packets[5:])
        dec = ld06.Ld06Decoder()
        out = []
        for i in range(0, len(stream), 7):
            out += dec.feed(stream[i : i + 7])
        dist = np.concatenate([p.distance_mm for p in out]).reshape(-1, 12)[:, 0]
        assert dist.tolist() == [500, 501, 502, 503, 505, 506, 507, 508, 509]
        assert dec.stats.bad_checksum == 1
