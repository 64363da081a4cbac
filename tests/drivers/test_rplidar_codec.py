"""RPLIDAR codec: verified byte literals, round-trips of every frame kind, resync."""

from __future__ import annotations

import numpy as np
import pytest

from drivers import rplidar as rp


class TestRequests:
    def test_plain_requests_are_two_bytes(self) -> None:
        """Requests without payload are A5 + the command code."""
        assert rp.encode_request(rp.Command.SCAN) == bytes.fromhex("a5 20")
        assert rp.encode_request(rp.Command.STOP) == bytes.fromhex("a5 25")
        assert rp.encode_request(rp.Command.GET_INFO) == bytes.fromhex("a5 50")

    @pytest.mark.parametrize(
        ("pwm", "expected"),
        [
            (660, "a5 f0 02 94 02 c1"),  # python rplidar's default PWM; identical to its output
            (0, "a5 f0 02 00 00 57"),  # motor stop
        ],
    )
    def test_set_motor_pwm_checksum(self, pwm: int, expected: str) -> None:
        """SET_MOTOR_PWM carries a u16 and the XOR checksum of all previous bytes."""
        assert rp.encode_set_motor_pwm(pwm) == bytes.fromhex(expected)

    def test_express_scan_request(self) -> None:
        """EXPRESS_SCAN mode 0: A5 82 05, five zero payload bytes, checksum 22."""
        assert rp.encode_express_scan(0) == bytes.fromhex("a5 82 05 00 00 00 00 00 22")

    def test_pwm_out_of_range_is_rejected(self) -> None:
        """A PWM above 1023 is a programming error, not a frame."""
        with pytest.raises(ValueError, match="pwm"):
            rp.encode_set_motor_pwm(1024)

    def test_request_decoder_round_trip_and_bad_checksum(self) -> None:
        """The device side parses every request; a bad checksum is counted and skipped."""
        dec = rp.RequestDecoder()
        bad = bytearray(rp.encode_set_motor_pwm(660))
        bad[-1] ^= 0xFF
        stream = b"\x41\x41" + rp.encode_request(rp.Command.GET_INFO) + bytes(bad)
        stream += rp.encode_express_scan(2) + rp.encode_request(rp.Command.STOP)
        reqs = []
        for i in range(len(stream)):  # byte by byte: no request depends on chunking
            reqs += dec.feed(stream[i : i + 1])
        assert [r.cmd for r in reqs] == [0x50, 0x82, 0x25]
        assert reqs[1].payload == bytes([2, 0, 0, 0, 0])
        assert dec.stats.bad_checksum == 1


class TestResponses:
    def test_scan_descriptor_literal(self) -> None:
        """SCAN answers with a stream descriptor: size 5, send mode 1 (the 40), type 81."""
        assert rp.encode_descriptor(
            5, rp.SendMode.MULTIPLE, rp.AnsType.MEASUREMENT
        ) == bytes.fromhex("a5 5a 05 00 00 40 81")

    def test_get_info_literal_and_decode(self) -> None:
        """GET_INFO: model 0x18, firmware 1.29 sent as [minor, major], hardware 7, serial 00..0f."""
        wire = rp.encode_info(0x18, (1, 29), 7, bytes(range(16)))
        assert wire == bytes.fromhex("a5 5a 14 00 00 00 04 18 1d 01 07") + bytes(range(16))
        frames = rp.RplidarDecoder().feed(wire)
        assert frames == [rp.Descriptor(20, 0, 4), rp.DeviceInfo(0x18, 1, 29, 7, bytes(range(16)))]

    def test_get_health_literal_and_decode(self) -> None:
        """GET_HEALTH: status then a little-endian u16 error code."""
        assert rp.encode_health(0, 0) == bytes.fromhex("a5 5a 03 00 00 00 06 00 00 00")
        frames = rp.RplidarDecoder().feed(rp.encode_health(1, 0x1234))
        assert frames[-1] == rp.DeviceHealth(1, 0x1234)

    def test_samplerate_round_trip(self) -> None:
        """GET_SAMPLERATE: two u16 sample durations in µs."""
        frames = rp.RplidarDecoder().feed(rp.encode_samplerate(476, 238))
        assert frames[-1] == rp.SampleRate(476, 238)

    def test_single_response_split_anywhere(self) -> None:
        """A reply split at any byte still decodes once."""
        wire = b"\x00\xa5" + rp.encode_health(2, 7)
        for cut in range(len(wire)):
            dec = rp.RplidarDecoder()
            assert dec.feed(wire[:cut]) + dec.feed(wire[cut:]) == [
                rp.Descriptor(3, 0, 6),
                rp.DeviceHealth(2, 7),
            ]


class TestStandardNodes:
    @pytest.mark.parametrize(
        ("wire", "start", "quality", "angle_deg", "distance_mm"),
        [
            ("bd bb 3d 4a 13", True, 47, 123.453125, 1234.5),  # VERIFIED example
            ("3d 01 00 a0 0f", True, 15, 0.0, 1000.0),  # 0° exactly, S=1
            ("3e 81 b3 3c 15", False, 15, 359.0, 1359.0),  # S=0, the last degree
        ],
    )
    def test_verified_nodes(
        self, wire: str, start: bool, quality: int, angle_deg: float, distance_mm: float
    ) -> None:
        """Encoding gives the verified bytes; decoding gives the fields back."""
        raw = rp.encode_nodes([angle_deg], [distance_mm], [quality], [start])
        assert raw == bytes.fromhex(wire)
        dec = rp.RplidarDecoder()
        dec.feed(rp.encode_descriptor(5, 1, rp.AnsType.MEASUREMENT))
        # three nodes of lookahead are needed before the first alignment is trusted
        (m,) = dec.feed(raw * 3)
        assert (bool(m.start[0]), int(m.quality[0]), m.angle_deg[0], m.distance_mm[0]) == (
            start,
            quality,
            angle_deg,
            distance_mm,
        )

    def test_garbage_between_nodes_is_skipped(self) -> None:
        """A burst of garbage costs the nodes it hit, and the stream resyncs after it."""
        angles = np.arange(0.0, 360.0, 1.0)
        nodes = rp.encode_nodes(angles, 500 + angles, np.full(360, 30), angles == 0)
        dec = rp.RplidarDecoder()
        dec.feed(rp.encode_descriptor(5, 1, rp.AnsType.MEASUREMENT))
        out = dec.feed(nodes[:500] + b"\x00\x00\x02" + nodes[500:])
        got = np.concatenate([m.angle_deg for m in out])
        assert dec.stats.resyncs >= 1
        np.testing.assert_array_equal(got[-250:], angles[-250:])


class TestCapsules:
    def test_express_round_trip_with_interpolation(self) -> None:
        """Samples of capsule k come out when k+1 arrives, at start + j·dθ/32 − offset."""
        starts = np.array([350.0, 355.0, 0.0, 5.0])  # crosses 360°: dθ wraps
        dist = np.arange(4 * 32, dtype=float).reshape(4, 32) * 10 + 100
        offsets = np.tile(np.arange(32) % 8, (4, 1))  # 0..7/8 degree
        wire = rp.encode_express_capsules(starts, dist, offsets, [True, False, False, False])
        dec = rp.RplidarDecoder()
        dec.feed(rp.encode_descriptor(84, 1, rp.AnsType.MEASUREMENT_CAPSULED))
        (m,) = dec.feed(wire)
        assert len(m) == 3 * 32  # the last capsule waits for its successor
        np.testing.assert_array_equal(m.distance_mm, dist[:3].ravel())
        base = np.concatenate([s + np.arange(32) * 5.0 / 32 for s in starts[:3]])
        expected = np.mod(base - offsets[:3].ravel() / 8.0, 360.0)
        np.testing.assert_allclose(m.angle_deg, expected, atol=1e-9)
        # the revolution starts where the interpolated angle passes 360°
        assert np.flatnonzero(m.start).tolist() == [64]

    def test_dense_round_trip(self) -> None:
        """Dense capsules: 40 u16 distances, step dθ/40."""
        starts = np.array([10.0, 20.0, 30.0])
        dist = np.arange(120, dtype=float).reshape(3, 40) + 20000  # beyond the 14-bit express limit
        dec = rp.RplidarDecoder()
        dec.feed(rp.encode_descriptor(84, 1, rp.AnsType.MEASUREMENT_DENSE_CAPSULED))
        (m,) = dec.feed(rp.encode_dense_capsules(starts, dist))
        np.testing.assert_array_equal(m.distance_mm, dist[:2].ravel())
        np.testing.assert_allclose(m.angle_deg, 10.0 + np.arange(80) * 0.25)

    def test_bad_checksum_drops_capsule_and_resets_chain(self) -> None:
        """A corrupted capsule is counted; the chain restarts with the next good pair."""
        starts = np.arange(6) * 10.0
        dist = np.full((6, 40), 1000.0)
        wire = bytearray(rp.encode_dense_capsules(starts, dist))
        wire[2 * 84 + 30] ^= 0x10  # capsule 2's payload
        dec = rp.RplidarDecoder()
        dec.feed(rp.encode_descriptor(84, 1, rp.AnsType.MEASUREMENT_DENSE_CAPSULED))
        out = dec.feed(bytes(wire))
        assert dec.stats.bad_checksum == 1
        got = np.concatenate([m.angle_deg for m in out])
        # capsules 0 (→1) and 3 (→4), 4 (→5): capsule 1's samples need 2, which was lost
        expected = np.concatenate([s + np.arange(40) * 0.25 for s in (0.0, 30.0, 40.0)])
        np.testing.assert_allclose(got, expected)
