"""The Zenoh session configuration: safe loopback defaults, the operator's JSON5 merged over.

Zenoh's own default configuration listens on every interface and scouts by multicast, so it is
never used: every session starts from `loopback_defaults()` (no multicast, no gossip, no shared
memory, the `[zenoh]` endpoints), and an optional operator JSON5 file (`zenoh.config_file`, e.g.
the fleet TLS client of deploy/) is deep-merged over it: whatever the file sets wins, whatever it
leaves out stays safe.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any

from daemon.config import ConfigError, ZenohConfig

if TYPE_CHECKING:
    import zenoh


def loopback_defaults(
    mode: str = "peer", listen: list[str] | None = None, connect: list[str] | None = None
) -> dict[str, Any]:
    """A Zenoh configuration (as a dict) that talks only through the given endpoints."""
    return {
        "mode": mode,
        "listen": {"endpoints": list(listen or [])},
        # Zenoh retries a lost connection after 1 s, doubling to 4 s: a router back after a short
        # restart would leave seconds of silence. Retry from 0.1 s, at most every second.
        "connect": {
            "endpoints": list(connect or []),
            "retry": {"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2},
        },
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        # Shared memory would leave a /dev/shm file per session and cannot cross users anyway.
        "transport": {"shared_memory": {"enabled": False}},
    }


def deep_merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """`over` merged into a copy of `base`: nested objects merge, anything else is replaced."""
    merged = dict(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = deep_merge(merged[key], value)
        else:
            merged[key] = value
    return merged


def session_dict(zc: ZenohConfig) -> dict[str, Any]:
    """The effective Zenoh configuration of `[zenoh]` as a dict.

    Raises:
        ConfigError: the operator's JSON5 file is unreadable or not a JSON5 object.
    """
    base = loopback_defaults(zc.mode, zc.listen, zc.connect)
    if not zc.config_file:
        return base
    path = Path(zc.config_file)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"zenoh.config_file {path}: cannot read: {exc.strerror or exc}") from None
    try:
        operator = read_json5(text)
    except ValueError as exc:
        raise ConfigError(f"zenoh.config_file {path}: not JSON5: {exc}") from None
    if not isinstance(operator, dict):
        raise ConfigError(f"zenoh.config_file {path}: must hold a JSON5 object")
    return deep_merge(base, operator)


# Keys of a Zenoh configuration whose value is a file Zenoh reads, by section. Zenoh reads them
# only when a link or handshake needs them, so a missing certificate would otherwise show only as
# a router that never answers. (The *_base64 variants hold the data itself.)
FILE_KEYS: dict[tuple[str, ...], tuple[str, ...]] = {
    ("transport", "link", "tls"): (
        "root_ca_certificate",
        "listen_private_key",
        "listen_certificate",
        "connect_private_key",
        "connect_certificate",
    ),
    ("transport", "auth", "usrpwd"): ("dictionary_file",),
    ("transport", "auth", "pubkey"): ("public_key_file", "private_key_file", "known_keys_file"),
}


def named_files(merged: dict[str, Any]) -> list[tuple[str, str]]:
    """(where, path) of every file a merged Zenoh configuration names: the FILE_KEYS, and the
    `*_file` options of an endpoint (`tls/host:port#root_ca_certificate_file=/path`)."""
    found: list[tuple[str, str]] = []
    for section, keys in FILE_KEYS.items():
        node: Any = merged
        for part in section:
            node = node.get(part) if isinstance(node, dict) else None
        if not isinstance(node, dict):
            continue
        for key in keys:
            value = node.get(key)
            if isinstance(value, str) and value:
                found.append(("/".join((*section, key)), value))
    for side in ("listen", "connect"):
        endpoints = merged.get(side, {}).get("endpoints", [])
        # A router's endpoints may be a map by mode ({router: [...], peer: [...]}).
        lists = endpoints.values() if isinstance(endpoints, dict) else [endpoints]
        for endpoint in (e for one in lists if isinstance(one, list) for e in one):
            if not isinstance(endpoint, str) or "#" not in endpoint:
                continue
            for option in endpoint.split("#", 1)[1].split(";"):
                key, _, value = option.partition("=")
                if key.endswith("_file") and value:
                    found.append((f"{side} endpoint {endpoint.split('#')[0]} {key}", value))
    return found


def check_named_files(merged: dict[str, Any], source: str) -> None:
    """Every file the configuration names exists and is readable by this process.

    Raises:
        ConfigError: one line naming the first missing or unreadable file.
    """
    for where, name in named_files(merged):
        path = Path(name)
        if not path.is_file():
            problem = "is not a file" if path.exists() else "does not exist"
            raise ConfigError(f"{source}: {where} {path} {problem}")
        if not os.access(path, os.R_OK):
            raise ConfigError(f"{source}: {where} {path} is not readable by this user")


def session_config(zc: ZenohConfig) -> zenoh.Config:
    """The `zenoh.Config` for `[zenoh]`; Zenoh itself validates the merged result.

    Raises:
        ConfigError: unreadable operator file, a file it names (a TLS certificate or key) that
            does not exist, or a configuration Zenoh refuses.
    """
    import zenoh

    merged = session_dict(zc)
    check_named_files(merged, f"zenoh.config_file {zc.config_file}" if zc.config_file else "zenoh")
    try:
        return zenoh.Config.from_json5(json.dumps(merged))
    except Exception as exc:  # zenoh raises its own ZError; any refusal is a config problem
        raise ConfigError(f"zenoh configuration refused: {error_text(exc)}") from None


# " at /root/.cargo/git/checkouts/zenoh-…/io/zenoh-link-commons/src/tcp.rs:61." in Zenoh's
# messages: where in Zenoh's Rust source the error was raised, noise to an operator.
_RUST_LOCATION = re.compile(r"\s*\bat\s+\S+\.rs:\d+(?::\d+)?\.?")


def error_text(exc: BaseException | str) -> str:
    """A Zenoh error as one line for the operator: whitespace folded, Rust source paths gone."""
    text = _RUST_LOCATION.sub("", str(exc))
    return " ".join(text.split())


class SessionError(RuntimeError):
    """The session could not be opened (e.g. the listen port is busy); a restart may help."""


def open_session(zc: ZenohConfig) -> zenoh.Session:
    """Open the one session of this process.

    Raises:
        ConfigError: the configuration is refused.
        SessionError: Zenoh could not open it (a busy listen port, an unreachable router).
    """
    import zenoh

    config = session_config(zc)
    try:
        return zenoh.open(config)
    except Exception as exc:  # zenoh raises ZError with a multi-line message
        raise SessionError(f"cannot open the Zenoh session: {error_text(exc)}") from None


def read_json5(text: str) -> Any:
    """The value of a JSON5 document, the format of Zenoh's configuration files (comments,
    unquoted keys, single quotes, trailing commas, hex and signed numbers), by the `json5`
    package.

    Raises:
        ValueError: the text is not JSON5 (with the line and column).
    """
    import json5

    return json5.loads(text)


__all__ = [
    "FILE_KEYS",
    "SessionError",
    "check_named_files",
    "deep_merge",
    "error_text",
    "loopback_defaults",
    "named_files",
    "open_session",
    "read_json5",
    "session_config",
    "session_dict",
]
