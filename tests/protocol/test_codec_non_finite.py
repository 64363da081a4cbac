"""The codec's non-finite check: a search of the encoded bytes, exact, with the walk naming the
path only when the search finds something (and the walk itself, against the plain recursion)."""

from __future__ import annotations

import math
import random
from typing import Any

import msgspec
import pytest

from protocol import Codec, Corner, Corners, NonFiniteError, Pose, Status
from protocol.codec import non_finite_path
from protocol.messages import Message, Segment
from tests.protocol.test_messages import EXAMPLES

WIRES = ("json", "msgpack")
BAD = (math.nan, math.inf, -math.inf)


def reference_path(obj: object, path: str = "$") -> str | None:
    """The walk as it was: every path spelt on the way down."""
    if isinstance(obj, float):
        return None if math.isfinite(obj) else path
    if isinstance(obj, msgspec.Struct):
        for name in obj.__struct_fields__:
            found = reference_path(getattr(obj, name), f"{path}.{name}")
            if found:
                return found
    elif isinstance(obj, list | tuple):
        for i, item in enumerate(obj):
            found = reference_path(item, f"{path}[{i}]")
            if found:
                return found
    elif isinstance(obj, dict):
        for key, item in obj.items():
            found = reference_path(item, f"{path}.{key}")
            if found:
                return found
    return None


def float_paths(obj: object) -> list[tuple[str | int, ...]]:
    """The field names and list indices that lead to each float of a message."""
    paths: list[tuple[str | int, ...]] = []
    if isinstance(obj, float):
        return [()]
    if isinstance(obj, msgspec.Struct):
        for name in obj.__struct_fields__:
            paths.extend((name, *rest) for rest in float_paths(getattr(obj, name)))
    elif isinstance(obj, list | tuple):
        for i, item in enumerate(obj):
            paths.extend((i, *rest) for rest in float_paths(item))
    return paths


def replaced(obj: Any, path: tuple[str | int, ...], value: float) -> Any:
    """`obj` with the float at `path` replaced (frozen structs and tuples rebuilt on the way)."""
    if not path:
        return value
    key, rest = path[0], path[1:]
    if isinstance(obj, msgspec.Struct):
        assert isinstance(key, str)
        return msgspec.structs.replace(obj, **{key: replaced(getattr(obj, key), rest, value)})
    assert isinstance(key, int)
    items = list(obj)
    items[key] = replaced(items[key], rest, value)
    return type(obj)(items)


def spoiled(message: Message, rng: random.Random) -> tuple[Message, int]:
    """`message` with one of its floats made NaN or infinite (and how many floats it has)."""
    paths = float_paths(message)
    if not paths:
        return message, 0
    return replaced(message, rng.choice(paths), rng.choice(BAD)), len(paths)


@pytest.mark.parametrize("wire", WIRES)
def test_every_float_of_every_message_is_caught_with_its_path(wire: str) -> None:
    """NaN or ±inf in any float of any example message is refused, naming the walk's path."""
    codec = Codec(wire)  # type: ignore[arg-type]
    rng = random.Random(13)
    checked = 0
    for message in EXAMPLES:
        for _ in range(20):
            bad, n_floats = spoiled(message, rng)
            if n_floats == 0:
                continue
            path = reference_path(bad)
            assert path is not None
            assert non_finite_path(bad) == path
            with pytest.raises(NonFiniteError) as caught:
                codec.encode(bad)
            assert str(caught.value).endswith(f"non-finite number at {path}")
            checked += 1
    assert checked > 50


@pytest.mark.parametrize("wire", WIRES)
def test_finite_messages_encode_as_before(wire: str) -> None:
    """Finite messages come out as the plain encoder writes them, also those whose bytes look
    like a non-finite number (a string saying null, floats near the largest finite one)."""
    codec = Codec(wire)  # type: ignore[arg-type]
    plain = msgspec.json.encode if wire == "json" else msgspec.msgpack.encode
    tricky: list[Message] = [
        Pose(robot="null", seq=0, stamp_ns=0, x=1.7e308, y=-1.7e308, theta=0.0, frame="nullnull"),
        Corners(robot="r", seq=1, stamp_ns=2, corners=[Corner(x=1e308, y=-1e308, angle=1.0)]),
        Status(robot="\u00cb\u007f", stamp_ns=0, state="ok", scan_rate_hz=2.0**1023),
    ]
    for message in [*EXAMPLES, *tricky]:
        assert codec.encode(message) == plain(message)


def test_a_message_that_does_not_encode_names_its_nan_first() -> None:
    """A message that is both unencodable and non-finite is refused for the NaN, as before."""
    codec = Codec()
    bad = Corners(
        robot="r",
        seq=0,
        stamp_ns=0,
        lines=[Segment(x1=math.nan, y1=0, x2=0, y2=0)],
        points=[object()],  # type: ignore[list-item]
    )
    with pytest.raises(NonFiniteError, match=r"\$\.lines\[0\]\.x1"):
        codec.encode(bad)


def test_the_walk_names_the_same_path_as_the_plain_recursion() -> None:
    """Random nests of dicts, lists, tuples and structs: the same first path, or None."""
    rng = random.Random(7)

    def nest(depth: int) -> object:
        kind = rng.randrange(6 if depth < 4 else 2)
        if kind == 0:
            return rng.choice([0.5, 1, "x", None, *BAD, 2.0])
        if kind == 1:
            return rng.random()
        if kind == 2:
            return [nest(depth + 1) for _ in range(rng.randrange(4))]
        if kind == 3:
            return tuple(nest(depth + 1) for _ in range(rng.randrange(4)))
        if kind == 4:
            return {f"k{i}": nest(depth + 1) for i in range(rng.randrange(4))}
        return Segment(x1=rng.choice([0.0, *BAD]), y1=1.0, x2=2.0, y2=rng.choice([0.0, *BAD]))

    found = 0
    for _ in range(3000):
        obj = nest(0)
        assert non_finite_path(obj) == reference_path(obj)
        found += non_finite_path(obj) is not None
    assert 300 < found < 2700  # both outcomes well exercised
