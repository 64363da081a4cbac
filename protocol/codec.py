"""Encode and decode lidarloc messages: JSON by default, MessagePack by configuration.

Build one `Codec` per process and reuse it (msgspec's encoders and decoders are built once).
The receiving side decodes by the sample's Zenoh encoding string, so a subscriber reads both wires.
No NaN or infinity leaves `Codec.encode`: msgspec's JSON would turn them into `null` (and
MessagePack would carry them), either of which breaks a subscriber, so they are refused here.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any, Literal, TypeVar

import msgspec

from protocol.messages import AnyMessage, Message, Odometry, SetPoseRequest

JSON = "application/json"
MSGPACK = "application/msgpack"
Wire = Literal["json", "msgpack"]
WIRES: dict[str, str] = {"json": JSON, "msgpack": MSGPACK}

# A decoded payload larger than this is refused unread (a status with device info is ~1 KiB).
MAX_PAYLOAD_BYTES = 256 * 1024
# An odometry sample is ~100 bytes (~400 with a ROS-style 6×6 covariance and extra fields).
MAX_ODOMETRY_BYTES = 16 * 1024

T = TypeVar("T")


class CodecError(ValueError):
    """A message could not be encoded or a payload could not be decoded."""


class NonFiniteError(CodecError):
    """A message holds NaN or infinity; it is never put on the wire."""


def mime_of(encoding: object) -> str:
    """The MIME part of a Zenoh encoding: "application/msgpack;x.v1" → "application/msgpack"."""
    return str(encoding).split(";", 1)[0].strip().lower()


def non_finite_path(obj: object, path: str = "$") -> str | None:
    """Where the first NaN or infinity is inside `obj` (Struct, list, dict, scalar), or None."""
    found = _non_finite_steps(obj)
    if found is None:
        return None
    # The path is spelt only once something is found: building it for every field and item
    # cost more than the walk itself.
    return path + "".join(f"[{step}]" if isinstance(step, int) else f".{step}" for step in found)


def _non_finite_steps(obj: object) -> list[str | int] | None:
    """The field names, list indices and dict keys that lead from `obj` to its first NaN or
    infinity, outermost first (None: every number is finite)."""
    if isinstance(obj, float):
        return None if math.isfinite(obj) else []
    children: Iterable[tuple[str | int, object]]
    if isinstance(obj, msgspec.Struct):
        children = ((name, getattr(obj, name)) for name in obj.__struct_fields__)
    elif isinstance(obj, list | tuple):
        children = enumerate(obj)
    elif isinstance(obj, dict):
        children = ((str(key), item) for key, item in obj.items())
    else:
        return None
    for step, child in children:
        steps = _non_finite_steps(child)
        if steps is not None:
            return [step, *steps]
    return None


# What a non-finite float looks like once encoded, on each wire. msgspec's JSON writes NaN and
# ±infinity as `null`; its MessagePack writes every float as a float64 (0xCB and 8 big-endian
# bytes), whose exponent is all ones for NaN and ±infinity, so its first byte is 0x7F or 0xFF.
# Bytes without any of these hold no non-finite float: the check is exact when it passes. When
# it does not (a `None` field, a string that says "null", a large finite float, binary data),
# the walk decides and names the path.
_NON_FINITE_MARKS: dict[str, tuple[bytes, ...]] = {
    "json": (b"null",),
    "msgpack": (b"\xcb\x7f", b"\xcb\xff"),
}


class Codec:
    """Encodes messages on one wire and decodes payloads of either wire.

    Args:
        wire: "json" (the default, readable by any client) or "msgpack" (smaller, faster).
    """

    def __init__(self, wire: Wire = "json") -> None:
        if wire not in WIRES:
            raise CodecError(f"unknown wire {wire!r}; expected json or msgpack")
        self.wire: Wire = wire
        self.encoding: str = WIRES[wire]
        self._json_encoder = msgspec.json.Encoder()
        self._msgpack_encoder = msgspec.msgpack.Encoder()
        self._encode = (self._json_encoder if wire == "json" else self._msgpack_encoder).encode
        self._non_finite_marks = _NON_FINITE_MARKS[wire]
        self._decoders: dict[tuple[str, Any], Any] = {}
        for wire_type in (AnyMessage, SetPoseRequest, Odometry):
            self._decoders[(JSON, wire_type)] = msgspec.json.Decoder(wire_type)
            self._decoders[(MSGPACK, wire_type)] = msgspec.msgpack.Decoder(wire_type)

    def encode(self, message: Message | Odometry) -> bytes:
        """The message's (or a base's wheel-odometry sample's) bytes on this codec's wire.

        Raises:
            NonFiniteError: some float in the message is NaN or infinite.
        """
        try:
            data = self._encode(message)
        except Exception:
            self._refuse_non_finite(message)  # as before: a NaN is named before anything else
            raise
        # A search of the bytes (C speed) instead of a walk of every field in Python.
        if any(mark in data for mark in self._non_finite_marks):
            self._refuse_non_finite(message)
        return data

    @staticmethod
    def _refuse_non_finite(message: object) -> None:
        bad = non_finite_path(message)
        if bad is not None:
            raise NonFiniteError(f"{type(message).__name__} has a non-finite number at {bad}")

    def encode_json(self, obj: object) -> bytes:
        """Any builtin or Struct as JSON (for replies that must be readable whatever the wire)."""
        return self._json_encoder.encode(obj)

    def decode(self, data: bytes, encoding: object = JSON) -> AnyMessage:
        """Decode a payload by its Zenoh encoding (JSON or MessagePack) into a message.

        Raises:
            CodecError: unknown encoding, oversized, malformed, or not a valid message.
        """
        return self._decode(data, encoding, AnyMessage)  # type: ignore[no-any-return]

    def decode_set_pose(self, data: bytes, encoding: object = JSON) -> SetPoseRequest:
        """Decode a set_pose request; `kind` and `schema` may be omitted.

        Raises:
            CodecError: unknown encoding, oversized, malformed, wrong types or out of bounds.
        """
        return self._decode(data, encoding, SetPoseRequest)  # type: ignore[no-any-return]

    def decode_odometry(self, data: bytes, encoding: object = "") -> Odometry:
        """Decode a wheel-odometry sample of a base controller (a plain object, no tag needed).

        JSON or MessagePack by the sample's encoding; with an untyped or unknown encoding,
        JSON is tried first, then MessagePack.

        Raises:
            CodecError: oversized, malformed, a missing field, a wrong type or a bad number.
        """
        if len(data) > MAX_ODOMETRY_BYTES:
            raise CodecError(f"payload of {len(data)} bytes exceeds {MAX_ODOMETRY_BYTES}")
        mime = mime_of(encoding)
        if mime in (JSON, MSGPACK):
            return self._decode(data, mime, Odometry)  # type: ignore[no-any-return]
        try:
            return self._decode(data, JSON, Odometry)  # type: ignore[no-any-return]
        except CodecError as as_json:
            try:
                return self._decode(data, MSGPACK, Odometry)  # type: ignore[no-any-return]
            except CodecError as as_msgpack:
                # Name the error of the wire the bytes look like, or both when they look like none.
                head = data.lstrip()[:1]
                if head in (b"{", b"["):
                    raise as_json from None
                if head and (0x80 <= head[0] <= 0x9F or head[0] in (0xDC, 0xDD, 0xDE, 0xDF)):
                    raise as_msgpack from None
                raise CodecError(
                    f"neither JSON ({as_json}) nor MessagePack ({as_msgpack})"
                ) from None

    def _decode(self, data: bytes, encoding: object, wire_type: Any) -> Any:
        mime = mime_of(encoding)
        if mime in ("", "zenoh/bytes", "text/plain", "zenoh/string"):
            # The zenoh CLI and many tools send untyped bytes; our text wire is JSON.
            mime = JSON
        decoder = self._decoders.get((mime, wire_type))
        if decoder is None:
            raise CodecError(f"unsupported encoding {mime!r}; use {JSON} or {MSGPACK}")
        if len(data) > MAX_PAYLOAD_BYTES:
            raise CodecError(f"payload of {len(data)} bytes exceeds {MAX_PAYLOAD_BYTES}")
        try:
            return decoder.decode(data)
        except (msgspec.DecodeError, msgspec.ValidationError) as exc:
            raise CodecError(str(exc)) from None


def to_builtins(message: Message) -> dict[str, Any]:
    """A message as plain dicts, lists and numbers (for printing and JSON tools)."""
    result: dict[str, Any] = msgspec.to_builtins(message)
    return result


__all__ = [
    "JSON",
    "MAX_ODOMETRY_BYTES",
    "MAX_PAYLOAD_BYTES",
    "MSGPACK",
    "WIRES",
    "Codec",
    "CodecError",
    "NonFiniteError",
    "Wire",
    "mime_of",
    "non_finite_path",
    "to_builtins",
]
