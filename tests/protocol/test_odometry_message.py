"""The wheel-odometry input message and the status `odometry` block: what a base may send, what is
refused and why, and schema compatibility both ways."""

from __future__ import annotations

import math

import msgspec
import pytest

from protocol import Codec, CodecError, Odometry, OdometryStatus, Pose, Status, base_odom_key
from protocol.codec import MAX_ODOMETRY_BYTES

CODEC = Codec()
GOOD = {"stamp_ns": 1_700_000_000_000_000_000, "x": 1.5, "y": -2.0, "theta": 0.25}


class TestAccepted:
    @pytest.mark.parametrize("encoding", ["application/json", "", "zenoh/bytes", "text/plain"])
    def test_a_plain_json_object_is_a_sample(self, encoding: str) -> None:
        """No `kind` tag needed; untyped encodings are tried as JSON first."""
        sample = CODEC.decode_odometry(msgspec.json.encode(GOOD), encoding)
        assert (sample.stamp_ns, sample.x, sample.y, sample.theta) == (
            GOOD["stamp_ns"],
            1.5,
            -2.0,
            0.25,
        )
        assert sample.vx is None and sample.covariance is None

    @pytest.mark.parametrize(
        "encoding", ["application/msgpack", "application/msgpack;base.Odom.v2", "", "weird/type"]
    )
    def test_a_msgpack_map_is_a_sample(self, encoding: str) -> None:
        """By its encoding, or by trying MessagePack after JSON when the encoding says nothing."""
        sample = CODEC.decode_odometry(msgspec.msgpack.encode(GOOD), encoding)
        assert sample.x == 1.5

    def test_extra_fields_of_another_base_are_ignored(self) -> None:
        """A base may add kind, schema, frame, child_frame and a ROS 6×6 covariance."""
        extra = GOOD | {
            "kind": "odometry",
            "schema": 7,
            "frame": "odom",
            "child_frame": "base_link",
            "vx": 0.5,
            "wz": -0.1,
            "covariance": [0.0] * 36,
        }
        sample = CODEC.decode_odometry(msgspec.json.encode(extra), "application/json")
        assert (sample.vx, sample.wz, len(sample.covariance or [])) == (0.5, -0.1, 36)

    def test_integers_are_numbers(self) -> None:
        """`"x": 1` is a position like 1.0."""
        sample = CODEC.decode_odometry(b'{"stamp_ns": 5, "x": 1, "y": 0, "theta": 0}', "")
        assert sample.x == 1.0

    def test_our_own_encoding_round_trips_on_both_wires(self) -> None:
        """What `lidarloc sim --odometry` publishes decodes back equal, and omits unset fields."""
        sample = Odometry(stamp_ns=5, x=1.0, y=2.0, theta=0.5, vx=0.1)
        for wire in ("json", "msgpack"):
            codec = Codec(wire)
            data = codec.encode(sample)
            assert codec.decode_odometry(data, codec.encoding) == sample
        assert b"covariance" not in Codec().encode(sample)


class TestRefused:
    @pytest.mark.parametrize(
        ("payload", "reason"),
        [
            (b"", "malformed"),
            (b"\xff\x00garbage", "neither JSON"),
            (b"[1, 2, 3]", "Expected `object`"),
            (b'{"x": 1, "y": 2, "theta": 0}', "stamp_ns"),
            (b'{"stamp_ns": 5, "y": 2, "theta": 0}', "`x`"),
            (b'{"stamp_ns": "5", "x": 1, "y": 2, "theta": 0}', "Expected `int`"),
            (b'{"stamp_ns": 5.5, "x": 1, "y": 2, "theta": 0}', "Expected `int`"),
            (b'{"stamp_ns": -1, "x": 1, "y": 2, "theta": 0}', ">= 0"),
            (b'{"stamp_ns": 5, "x": true, "y": 2, "theta": 0}', "got `bool`"),
            (b'{"stamp_ns": 5, "x": null, "y": 2, "theta": 0}', "got `null`"),
            (b'{"stamp_ns": 5, "x": 1e300, "y": 2, "theta": 0}', "beyond"),
            (b'{"stamp_ns": 5, "x": 1, "y": 2, "theta": 1e9}', "beyond"),
            (b'{"stamp_ns": 5, "x": 1, "y": 2, "theta": 0, "vx": 1e6}', "beyond"),
            (b'{"stamp_ns": 5, "x": 1, "y": 2, "theta": 0, "covariance": [1, 2]}', "9 or 36"),
            (b'{"stamp_ns": 99999999999999999999, "x": 1, "y": 2, "theta": 0}', "stamp_ns"),
        ],
    )
    def test_bad_json_gets_a_clear_reason(self, payload: bytes, reason: str) -> None:
        """Each wrong kind of payload raises CodecError naming what is wrong."""
        with pytest.raises(CodecError) as info:
            untyped = reason in ("malformed", "neither JSON")  # tried as JSON, then MessagePack
            CODEC.decode_odometry(payload, "" if untyped else "application/json")
        assert reason in str(info.value) or reason == "malformed"

    @pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
    def test_msgpack_non_finite_numbers_are_refused(self, value: float) -> None:
        """MessagePack can carry NaN and infinity; the decoder refuses them by name."""
        for field in ("x", "y", "theta", "vx", "wz"):
            data = msgspec.msgpack.encode(GOOD | {field: value})
            with pytest.raises(CodecError, match=f"{field} is not a finite number"):
                CODEC.decode_odometry(data, "application/msgpack")
        data = msgspec.msgpack.encode(GOOD | {"covariance": [value] * 9})
        with pytest.raises(CodecError, match="non-finite"):
            CODEC.decode_odometry(data, "application/msgpack")

    def test_oversized_is_refused_unread(self) -> None:
        data = msgspec.json.encode(GOOD | {"pad": "a" * MAX_ODOMETRY_BYTES})
        with pytest.raises(CodecError, match="exceeds"):
            CODEC.decode_odometry(data, "application/json")

    def test_a_nan_sample_cannot_even_be_made(self) -> None:
        """The checks run on construction too, so no NaN sample can reach the encoder."""
        with pytest.raises(ValueError, match="x is not a finite number"):
            Odometry(stamp_ns=1, x=math.nan, y=0.0, theta=0.0)


class TestStatusAndPose:
    def test_status_odometry_round_trips(self) -> None:
        """The new block survives both wires, with its per-reason counts."""
        block = OdometryStatus(
            state="stale",
            key="robots/r1/base/odom",
            received=10,
            accepted=7,
            dropped=3,
            dropped_by_reason={"malformed": 2, "absurd": 1},
            fused=5,
            lidar_rejected=1,
            age_s=0.8,
            latency_s=0.002,
            restarts=1,
        )
        status = Status(robot="r1", stamp_ns=1, state="ok", odometry=block)
        for wire in ("json", "msgpack"):
            codec = Codec(wire)
            assert codec.decode(codec.encode(status), codec.encoding) == status

    def test_an_old_status_decodes_with_no_odometry(self) -> None:
        """A status from a daemon before the odometry block decodes with state none."""
        old = b'{"kind": "status", "schema": 1, "robot": "r1", "stamp_ns": 1, "state": "ok"}'
        status = CODEC.decode(old)
        assert isinstance(status, Status) and status.odometry == OdometryStatus()
        assert status.odometry.state == "none" and status.odometry.age_s == -1.0

    def test_a_new_status_decodes_in_an_old_reader(self) -> None:
        """An old reader ignores the new block (unknown fields are ignored)."""

        class OldStatus(msgspec.Struct, tag_field="kind", tag="status"):
            robot: str
            stamp_ns: int
            state: str

        data = CODEC.encode(Status(robot="r1", stamp_ns=1, state="ok"))
        assert msgspec.json.decode(data, type=OldStatus).robot == "r1"

    def test_pose_source_defaults_to_lidar(self) -> None:
        old = (
            b'{"kind": "pose", "robot": "r1", "seq": 0, "stamp_ns": 1, "x": 0, "y": 0, "theta": 0}'
        )
        pose = CODEC.decode(old)
        assert isinstance(pose, Pose) and pose.source == "lidar"

    def test_base_odom_key(self) -> None:
        assert base_odom_key("z250-01") == "robots/z250-01/base/odom"
