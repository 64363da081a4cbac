"""The `scan` message: packed float32 beams that round-trip on both wires, decode without our
code, and never hold NaN or infinity, however they are built or whatever a sender puts in them."""

from __future__ import annotations

import base64
import math
import struct

import msgspec
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import Codec, CodecError
from protocol.messages import MAX_SCAN_BEAMS, Scan, pack_f32, unpack_f32

F32 = st.floats(width=32, allow_nan=False, allow_infinity=False)
angles = st.floats(-12.5, 12.5, width=32)  # within ±4π, exactly float32
ranges = st.one_of(st.just(0.0), st.floats(0.0, 1000.0, width=32))


def scan_of(a: list[float], r: list[float], i: list[float] | None = None, **kw: object) -> Scan:
    fields: dict[str, object] = {"robot": "r1", "seq": 3, "stamp_ns": 1_700_000_000_000_000_000}
    fields.update(kw)
    return Scan(
        angles_rad=pack_f32(a),
        ranges_m=pack_f32(r),
        intensities=b"" if i is None else pack_f32(i),
        **fields,  # type: ignore[arg-type]
    )


@st.composite
def scans(draw: st.DrawFn) -> Scan:
    n = draw(st.integers(0, 64))
    a = draw(st.lists(angles, min_size=n, max_size=n))
    r = draw(st.lists(ranges, min_size=n, max_size=n))
    i = draw(st.none() | st.lists(st.floats(0.0, 1e6, width=32), min_size=n, max_size=n))
    return scan_of(
        a,
        r,
        i if n else None,
        seq=draw(st.integers(0, 2**40)),
        stamp_ns=draw(st.integers(0, 2**63 - 1)),
        scan_seq=draw(st.integers(0, 2**31)),
        range_max_m=draw(st.floats(0.0, 1000.0)),
        sweep_s=draw(st.floats(0.0, 10.0)),
    )


@settings(max_examples=200, deadline=None)
@given(scans(), st.sampled_from(["json", "msgpack"]))
def test_every_scan_round_trips_on_both_wires(scan: Scan, wire: str) -> None:
    """encode → decode gives the same scan back, every float32 bit for bit."""
    codec = Codec(wire)  # type: ignore[arg-type]
    back = codec.decode(codec.encode(scan), codec.encoding)
    assert back == scan
    assert isinstance(back, Scan) and back.beams == scan.beams


@settings(max_examples=100, deadline=None)
@given(st.lists(F32, max_size=50))
def test_pack_and_unpack_are_inverse(values: list[float]) -> None:
    """float32 values survive packing exactly; the layout is struct's '<f' (little-endian)."""
    data = pack_f32(values)
    assert list(unpack_f32(data)) == values
    assert data == struct.pack(f"<{len(values)}f", *values)


def test_a_json_subscriber_decodes_it_without_our_code() -> None:
    """The JSON wire: base64 strings of float32 little-endian, as docs/reference.md says."""
    scan = scan_of([0.0, 1.5, -3.0], [2.0, 0.0, 7.25], range_max_m=12.0)
    raw = msgspec.json.decode(Codec().encode(scan))
    assert raw["kind"] == "scan" and raw["frame"] == "laser"
    got = base64.b64decode(raw["ranges_m"])
    assert struct.unpack(f"<{len(got) // 4}f", got) == (2.0, 0.0, 7.25)
    got = base64.b64decode(raw["angles_rad"])
    assert struct.unpack("<3f", got) == (0.0, 1.5, -3.0)
    # MessagePack carries them as bin, the same bytes.
    mp = msgspec.msgpack.decode(Codec("msgpack").encode(scan))
    assert mp["ranges_m"] == pack_f32([2.0, 0.0, 7.25])


BAD_F32 = [math.nan, math.inf, -math.inf]


@pytest.mark.parametrize("bad", [*BAD_F32, -1.0, 1000.5])
def test_a_bad_range_refuses_the_scan(bad: float) -> None:
    """NaN, infinity, a negative or a kilometre-plus range cannot even be built."""
    with pytest.raises(ValueError, match="ranges_m"):
        scan_of([0.0, 0.1, 0.2], [1.0, bad, 2.0])


@pytest.mark.parametrize("bad", [*BAD_F32, 13.0])
def test_a_bad_angle_or_intensity_refuses_the_scan(bad: float) -> None:
    with pytest.raises(ValueError, match="angles_rad"):
        scan_of([0.0, bad], [1.0, 2.0])
    if bad != 13.0:
        with pytest.raises(ValueError, match="intensities"):
            scan_of([0.0, 0.1], [1.0, 2.0], [5.0, bad])


@pytest.mark.parametrize("wire", ["json", "msgpack"])
@pytest.mark.parametrize("bad", BAD_F32)
def test_a_sender_cannot_slip_nan_through(wire: str, bad: float) -> None:
    """A payload written by hand (not by our encoder) with a NaN inside the bytes is refused on
    decode with a clear error, not handed to the subscriber."""
    scan = scan_of([0.0, 0.1], [1.0, 2.0])
    codec = Codec(wire)  # type: ignore[arg-type]
    raw = struct.pack("<2f", 1.0, bad)
    if wire == "json":
        good = msgspec.to_builtins(scan)  # bytes as base64, as on the JSON wire
        good["ranges_m"] = base64.b64encode(raw).decode()
        data = msgspec.json.encode(good)
    else:
        good = msgspec.to_builtins(scan, builtin_types=(bytes,))
        good["ranges_m"] = raw
        data = msgspec.msgpack.encode(good)
    with pytest.raises(CodecError, match="non-finite"):
        codec.decode(data, codec.encoding)


@pytest.mark.parametrize(
    ("fields", "why"),
    [
        ({"angles_rad": b"\x00" * 6}, "whole number of float32"),
        ({"ranges_m": pack_f32([1.0])}, "different numbers of beams"),
        ({"intensities": pack_f32([1.0])}, "different numbers of beams"),
        ({"angles_rad": pack_f32([0.0] * (MAX_SCAN_BEAMS + 1))}, "at most"),
    ],
)
def test_inconsistent_arrays_are_refused(fields: dict[str, bytes], why: str) -> None:
    base: dict[str, object] = {
        "robot": "r1",
        "seq": 0,
        "stamp_ns": 0,
        "angles_rad": pack_f32([0.0, 0.1]),
        "ranges_m": pack_f32([1.0, 2.0]),
    }
    base.update(fields)
    with pytest.raises(ValueError, match=why):
        Scan(**base)  # type: ignore[arg-type]


def test_negative_zero_is_not_a_range() -> None:
    """No return is +0.0 exactly (the sign bit would be a negative number to a C reader)."""
    with pytest.raises(ValueError, match="ranges_m"):
        scan_of([0.0], [-0.0])
    assert scan_of([0.0], [0.0]).beams == 1


def test_the_scan_key_is_under_the_robots_service() -> None:
    from protocol import robot_keys, robot_of

    keys = robot_keys("z250-01")
    assert keys.scan == "robots/z250-01/lidarloc/scan"
    assert robot_of(keys.scan) == "z250-01"


@settings(max_examples=300, deadline=None)
@given(
    st.binary(max_size=64),
    st.binary(max_size=64),
    st.binary(max_size=64),
    st.sampled_from(["json", "msgpack"]),
)
def test_any_bytes_decode_to_a_checked_scan_or_a_codec_error(
    angles_b: bytes, ranges_b: bytes, inten_b: bytes, wire: str
) -> None:
    """Whatever a sender packs into the arrays, a subscriber gets a Scan whose every number is
    finite and in bounds, or a CodecError; never another exception, never a NaN."""
    fields = {"kind": "scan", "robot": "r", "seq": 0, "stamp_ns": 0}
    fields |= {"angles_rad": angles_b, "ranges_m": ranges_b, "intensities": inten_b}
    encode = msgspec.json.encode if wire == "json" else msgspec.msgpack.encode  # (base64 in JSON)
    data = encode(fields)
    codec = Codec(wire)  # type: ignore[arg-type]
    try:
        scan = codec.decode(data, codec.encoding)
    except CodecError:
        return
    assert isinstance(scan, Scan)
    values = [*unpack_f32(scan.angles_rad), *unpack_f32(scan.ranges_m)]
    values += list(unpack_f32(scan.intensities))
    assert all(math.isfinite(v) for v in values)
    assert all(0.0 <= r <= 1000.0 and math.copysign(1.0, r) > 0 for r in unpack_f32(scan.ranges_m))
    assert len(scan.ranges_m) == len(scan.angles_rad)
