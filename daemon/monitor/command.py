"""`lidarloc monitor [--listen 127.0.0.1:8080] [--connect tcp/127.0.0.1:7447]`: the fleet page.

Serves the page on loopback (a non-loopback `--listen` is refused unless `--allow-remote` says
so: the page has no authentication) and feeds it from a Zenoh client session connected to
`--connect` (a daemon's listener or a router), retried until something answers. Prints the
page's address on stderr once it listens. Exit codes: 0 on SIGTERM/SIGINT, 78 for a bad option
value (one line), 1 if the listen address cannot be bound (busy port).
"""

from __future__ import annotations

import argparse
import ipaddress
import sys

from daemon.cli import EX_CONFIG

DEFAULT_LISTEN = "127.0.0.1:8080"
DEFAULT_CONNECT = "tcp/127.0.0.1:7447"
# Zenoh's link protocols whose address is host:port; unixsock-stream takes a path.
_HOST_PORT_PROTOCOLS = {"tcp", "udp", "tls", "quic", "ws"}
_PATH_PROTOCOLS = {"unixsock-stream"}


class OptionError(ValueError):
    """A bad `--listen` or `--connect` value; the message is one line for the operator."""


def _host_port(text: str, what: str, port_zero_ok: bool) -> tuple[str, int]:
    """`host:port` or `[v6]:port` as (host, port).

    Raises:
        OptionError: not of that form, or the port is not in 1..65535 (0 too when allowed).
    """
    if text.startswith("["):
        host, sep, rest = text[1:].partition("]")
        if not sep or not rest.startswith(":"):
            raise OptionError(f"{what} {text!r}: expected [IPv6]:PORT")
        port_text = rest[1:]
    else:
        host, sep, port_text = text.rpartition(":")
        if not sep or ":" in host:
            raise OptionError(f"{what} {text!r}: expected HOST:PORT")
    if not host:
        raise OptionError(f"{what} {text!r}: no host")
    if not port_text.isdigit() or not (0 if port_zero_ok else 1) <= int(port_text) <= 65535:
        raise OptionError(f"{what} {text!r}: port must be a number from 1 to 65535")
    return host, int(port_text)


def is_loopback(host: str) -> bool:
    """`host` names this machine only: localhost, 127.0.0.0/8 or ::1."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # another host name: it may resolve to anything


def parse_listen(text: str, allow_remote: bool) -> tuple[str, int]:
    """The `--listen` value as (host, port); port 0 picks a free port.

    Raises:
        OptionError: malformed, or not loopback without `allow_remote`.
    """
    host, port = _host_port(text, "--listen", port_zero_ok=True)
    if not allow_remote:
        if not is_loopback(host):
            raise OptionError(
                f"--listen {text}: not a loopback address; the page has no authentication, "
                "add --allow-remote to serve it to other machines"
            )
    elif host != "localhost":
        try:
            ipaddress.ip_address(host)
        except ValueError:
            raise OptionError(f"--listen {text}: {host!r} is not an IP address") from None
    return host, port


def parse_connect(text: str) -> str:
    """A Zenoh endpoint `<protocol>/<address>[?metadata][#config]`, checked more strictly than
    Zenoh does (it accepts `tcp/127.0.0.1:notaport` and fails only when connecting).

    Raises:
        OptionError: an unknown protocol or a malformed address.
    """
    protocol, sep, rest = text.partition("/")
    address = rest.split("#", 1)[0].split("?", 1)[0]
    if not sep or not address:
        raise OptionError(f"--connect {text!r}: expected an endpoint such as {DEFAULT_CONNECT}")
    if protocol in _HOST_PORT_PROTOCOLS:
        _host_port(address, "--connect", port_zero_ok=False)
    elif protocol not in _PATH_PROTOCOLS:
        known = ", ".join(sorted(_HOST_PORT_PROTOCOLS | _PATH_PROTOCOLS))
        raise OptionError(f"--connect {text!r}: unknown protocol {protocol!r} (one of {known})")
    return text


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--listen",
        default=DEFAULT_LISTEN,
        metavar="HOST:PORT",
        help=f"where the page is served (default {DEFAULT_LISTEN}; port 0 picks a free one)",
    )
    parser.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help=f"Zenoh endpoint of a daemon or router (default {DEFAULT_CONNECT}); repeatable",
    )
    parser.add_argument(
        "--allow-remote",
        action="store_true",
        help="allow a --listen address other machines can reach (the page has no login)",
    )


def run(args: argparse.Namespace) -> int:
    try:
        host, port = parse_listen(args.listen, args.allow_remote)
        endpoints = [parse_connect(e) for e in (args.connect or [DEFAULT_CONNECT])]
    except OptionError as exc:
        print(f"lidarloc monitor: {exc}", file=sys.stderr)
        return EX_CONFIG
    try:
        import aiohttp  # noqa: F401  (the optional extra: say so rather than a traceback)
    except ImportError:
        print(
            "lidarloc monitor: needs the 'monitor' extra: pip install 'lidarloc[monitor]'",
            file=sys.stderr,
        )
        return EX_CONFIG
    import asyncio

    return asyncio.run(_serve(host, port, endpoints))


async def _serve(host: str, port: int, endpoints: list[str]) -> int:
    import asyncio
    import signal

    from aiohttp import web

    from daemon.monitor.feed import ZenohFeed
    from daemon.monitor.fleet import FleetState
    from daemon.monitor.server import make_app

    # First, so that a SIGTERM while starting is a clean stop too.
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for signum in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(signum, stop.set)
    fleet = FleetState()
    feed = ZenohFeed(fleet, endpoints)
    runner = web.AppRunner(make_app(fleet, feed), handle_signals=False, access_log=None)
    await runner.setup()
    site = web.TCPSite(runner, host, port, shutdown_timeout=1.0)
    try:
        await site.start()
    except OSError as exc:
        print(f"lidarloc monitor: cannot listen on {host}:{port}: {exc.strerror}", file=sys.stderr)
        await runner.cleanup()
        return 1
    bound = runner.addresses[0] if runner.addresses else (host, port)
    shown = f"[{bound[0]}]" if ":" in str(bound[0]) else str(bound[0])
    feed.start()
    print(
        f"lidarloc monitor: http://{shown}:{bound[1]}/ (Zenoh {', '.join(endpoints)})",
        file=sys.stderr,
        flush=True,
    )
    try:
        await stop.wait()
    finally:
        await runner.cleanup()
        await asyncio.to_thread(feed.stop)
    return 0


__all__ = ["add_arguments", "is_loopback", "parse_connect", "parse_listen", "run"]
