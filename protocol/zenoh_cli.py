"""MessagePack codec plugin for the `zenoh` command-line tool (PyPI `zenoh-cli`).

Registered through the entry points `zenoh_cli.codecs.decoders` / `.encoders` in pyproject.toml,
so that `zenoh ... subscribe --decoder msgpack` reads lidarloc's MessagePack wire as JSON lines.
"""

from __future__ import annotations

import msgspec


def decode(key: str, value: bytes) -> str:
    """A MessagePack payload as one line of JSON."""
    return msgspec.json.encode(msgspec.msgpack.decode(value)).decode()


def encode(key: str, value: str) -> bytes:
    """One JSON text as a MessagePack payload."""
    return msgspec.msgpack.encode(msgspec.json.decode(value))
