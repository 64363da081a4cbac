"""Wire messages: round trips on both wires, schema evolution, validation, finite guarantee."""

from __future__ import annotations

import math

import msgspec
import pytest

from protocol import (
    JSON,
    MSGPACK,
    SCHEMA_VERSION,
    Codec,
    CodecError,
    Corner,
    Corners,
    Counters,
    ErrorReply,
    Message,
    NonFiniteError,
    Pose,
    SetPoseReply,
    SetPoseRequest,
    Status,
)
from protocol.messages import MESSAGE_TYPES, Scan, pack_f32

EXAMPLES: list[Message] = [
    Pose(
        robot="r1",
        seq=7,
        stamp_ns=1_700_000_000_123_456_789,
        x=1.5,
        y=-2.25,
        theta=math.pi,
        vx=0.5,
        vy=-0.01,
        omega=0.2,
        covariance=[1e-4, 0, 0, 0, 1e-4, 0, 0, 0, 1e-5],
        corners_seen=9,
        corners_matched=7,
        residual_m=0.01,
        degenerate=True,
        updated=False,
        discontinuity=True,
    ),
    Corners(
        robot="r1",
        seq=7,
        stamp_ns=3,
        corners=[Corner(x=1.0, y=2.0, angle=1.57, matched=True), Corner(x=-3, y=0.5, angle=0.7)],
    ),
    Status(
        robot="r1",
        stamp_ns=5,
        state="no_device",
        device="rplidar:/dev/lidar",
        scan_rate_hz=9.9,
        estimator_ms_median=0.4,
        estimator_ms_p99=1.2,
        uptime_s=12.5,
        version="0.1.0",
        last_error="device vanished",
        counters=Counters(frames_good=10, bad_checksum=1, dropped=2),
        device_info={"model": "A1", "firmware": "1.29"},
    ),
    SetPoseRequest(x=1.0, y=2.0, theta=-0.5),
    SetPoseReply(robot="r1", x=1.0, y=2.0, theta=-0.5),
    ErrorReply(error="bad payload", robot="r1"),
    Scan(
        robot="r1",
        seq=7,
        stamp_ns=3,
        scan_seq=41,
        angles_rad=pack_f32([0.0, -0.0175, -0.035]),
        ranges_m=pack_f32([1.25, 0.0, 29.5]),
        intensities=pack_f32([47.0, 0.0, 12.0]),
        range_max_m=30.0,
        sweep_s=0.099,
    ),
]


class TestRoundTrip:
    @pytest.mark.parametrize("wire", ["json", "msgpack"])
    @pytest.mark.parametrize("message", EXAMPLES, ids=lambda m: type(m).__name__)
    def test_every_message_round_trips(self, wire: str, message: Message) -> None:
        """encode → decode by the codec's own encoding string gives an equal message back."""
        codec = Codec(wire)  # type: ignore[arg-type]
        data = codec.encode(message)
        assert codec.decode(data, codec.encoding) == message

    def test_examples_cover_every_type(self) -> None:
        """The round-trip table names every message type (a new type must be added to it)."""
        assert {type(m) for m in EXAMPLES} == set(MESSAGE_TYPES)

    def test_a_json_reader_decodes_a_msgpack_sender(self) -> None:
        """One decoder reads both wires, chosen by the sample's encoding (with a schema suffix)."""
        sender, reader = Codec("msgpack"), Codec("json")
        data = sender.encode(EXAMPLES[0])
        assert reader.decode(data, MSGPACK + ";lidarloc.Pose.v1") == EXAMPLES[0]

    def test_json_is_plain_tagged_json(self) -> None:
        """The JSON wire is readable without our code: a `kind` tag and a `schema` version."""
        raw = msgspec.json.decode(Codec().encode(EXAMPLES[0]))
        assert raw["kind"] == "pose"
        assert raw["schema"] == SCHEMA_VERSION
        assert raw["frame"] == "odom"
        assert len(raw["covariance"]) == 9


class TestSchemaEvolution:
    def test_an_old_sender_missing_new_fields_decodes_with_defaults(self) -> None:
        """A pose from a sender that predates `discontinuity` and the velocities still decodes."""

        class OldPose(msgspec.Struct, tag_field="kind", tag="pose"):
            robot: str
            seq: int
            stamp_ns: int
            x: float
            y: float
            theta: float
            schema: int = 1

        old = msgspec.json.encode(OldPose("r1", 1, 2, 3.0, 4.0, 0.5))
        new = Codec().decode(old, JSON)
        assert isinstance(new, Pose)
        assert (new.x, new.y, new.theta) == (3.0, 4.0, 0.5)
        assert new.discontinuity is False
        assert new.covariance == [0.0] * 9

    @pytest.mark.parametrize("dec", [msgspec.json.decode, msgspec.msgpack.decode])
    def test_an_old_reader_ignores_new_fields(self, dec: object) -> None:
        """A reader with an older, smaller Pose decodes a new message and ignores the rest."""

        class OldPose(msgspec.Struct, tag_field="kind", tag="pose"):
            robot: str
            x: float
            y: float
            theta: float

        wire = "json" if dec is msgspec.json.decode else "msgpack"
        data = Codec(wire).encode(EXAMPLES[0])  # type: ignore[arg-type]
        old = (
            msgspec.json.decode(data, type=OldPose)
            if wire == "json"
            else msgspec.msgpack.decode(data, type=OldPose)
        )
        assert (old.robot, old.x, old.y, old.theta) == ("r1", 1.5, -2.25, math.pi)

    def test_a_new_message_kind_is_a_clear_error(self) -> None:
        """A message of a kind this version does not know is refused with a CodecError."""
        with pytest.raises(CodecError, match="kind"):
            Codec().decode(b'{"kind":"teleport","schema":2}', JSON)


class TestFinite:
    @pytest.mark.parametrize("wire", ["json", "msgpack"])
    @pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
    def test_non_finite_numbers_are_refused_at_encode(self, wire: str, bad: float) -> None:
        """NaN or infinity anywhere (a field, the covariance, a nested corner) is never encoded."""
        codec = Codec(wire)  # type: ignore[arg-type]
        cov = [0.0] * 9
        cov[4] = bad
        cases: list[Message] = [
            Pose(robot="r", seq=0, stamp_ns=0, x=bad, y=0.0, theta=0.0),
            Pose(robot="r", seq=0, stamp_ns=0, x=0.0, y=0.0, theta=0.0, covariance=cov),
            Corners(robot="r", seq=0, stamp_ns=0, corners=[Corner(x=0, y=bad, angle=1)]),
            Status(robot="r", stamp_ns=0, state="ok", scan_rate_hz=bad),
        ]
        for message in cases:
            with pytest.raises(NonFiniteError):
                codec.encode(message)


class TestSetPoseRequest:
    def test_a_bare_xy_theta_object_is_a_request(self) -> None:
        """The documented payload {"x":…,"y":…,"theta":…} decodes without kind or schema."""
        req = Codec().decode_set_pose(b'{"x": 3, "y": 4.5, "theta": 1.57}')
        assert (req.x, req.y, req.theta) == (3.0, 4.5, 1.57)

    def test_untyped_bytes_are_read_as_json(self) -> None:
        """The zenoh CLI sends zenoh/bytes; such a payload is read as JSON."""
        req = Codec().decode_set_pose(b'{"x":1,"y":2,"theta":0}', "zenoh/bytes")
        assert req.x == 1.0

    @pytest.mark.parametrize(
        ("payload", "why"),
        [
            (b'{"x": 1, "y": 2}', "theta"),
            (b'{"x": "1", "y": 2, "theta": 0}', "float"),
            (b'{"x": 1e9, "y": 2, "theta": 0}', "<="),
            (b'{"x": 1, "y": 2, "theta": -1e300}', ">="),
            (b'{"x": 1, "y": 2, "theta": NaN}', "JSON"),
            (b"[1, 2, 3]", "object"),
            (b"", "truncated"),
            (b'{"x":1,"y":2,"theta":0,"kind":"status"}', "kind"),
        ],
    )
    def test_bad_requests_are_clear_errors(self, payload: bytes, why: str) -> None:
        """Wrong types, missing fields, out-of-range or malformed payloads raise CodecError."""
        with pytest.raises(CodecError, match=why):
            Codec().decode_set_pose(payload)

    @pytest.mark.parametrize("bad", [math.nan, math.inf])
    def test_msgpack_nan_is_refused(self, bad: float) -> None:
        """MessagePack can carry NaN and infinity; the bounds refuse both."""
        payload = msgspec.msgpack.encode({"x": bad, "y": 0.0, "theta": 0.0})
        with pytest.raises(CodecError):
            Codec().decode_set_pose(payload, MSGPACK)

    def test_oversized_and_unknown_encodings_are_refused(self) -> None:
        """A payload beyond the size limit or in an unknown encoding is refused unread."""
        with pytest.raises(CodecError, match="exceeds"):
            Codec().decode_set_pose(b" " * (1 << 20) + b'{"x":1,"y":2,"theta":0}')
        with pytest.raises(CodecError, match="unsupported encoding"):
            Codec().decode_set_pose(b"{}", "application/cbor")
