"""A test's side of Zenoh: a loopback client session (no scouting) and queries decoded."""

from __future__ import annotations

import json
from typing import Any

import zenoh

from daemon.zenoh_session import loopback_defaults
from protocol import Codec
from support.polling import poll

CODEC = Codec()


def client_session(*endpoints: str, mode: str = "client", timeout_s: float = 20.0) -> zenoh.Session:
    """A loopback Zenoh session (no scouting) connected to `endpoints`, retried until it
    connects (the daemon may not listen yet)."""
    config = json.dumps(loopback_defaults(mode, connect=list(endpoints)))

    def try_open() -> zenoh.Session | None:
        try:
            return zenoh.open(zenoh.Config.from_json5(config))
        except zenoh.ZError:
            return None  # nobody listening yet

    return poll(try_open, timeout_s=timeout_s, interval_s=0.1)


def query(
    session: zenoh.Session, key: str, payload: bytes | None = None, timeout_s: float = 5.0
) -> list[tuple[bool, Any]]:
    """A get: each reply as (ok, decoded message)."""
    replies = []
    for reply in session.get(key, payload=payload, timeout=timeout_s):
        sample = reply.ok if reply.ok is not None else reply.err
        assert sample is not None
        replies.append(
            (reply.ok is not None, CODEC.decode(sample.payload.to_bytes(), str(sample.encoding)))
        )
    return replies
