"""`lidarloc echo [KEYEXPR] [--connect ENDPOINT] [--count N]`: print decoded messages.

A Zenoh client on loopback (no scouting) subscribes to KEYEXPR (default: every robot's lidarloc
keys) and prints one JSON object per line: {"key": ..., "encoding": ..., "message": {...}},
decoding JSON and MessagePack alike. With `--liveliness` it prints token changes instead,
{"key": ..., "alive": true} when a daemon appears (or is already there) and "alive": false when
it goes. Started before the daemon, it waits for it: the client retries the endpoint until it
answers, for ever unless `--timeout` says how long. A `scan` message's packed float32 arrays
(base64 on the JSON wire) are printed as lists of numbers.
"""

from __future__ import annotations

import argparse
import sys

DEFAULT_KEYEXPR = "robots/*/lidarloc/**"
DEFAULT_CONNECT = "tcp/127.0.0.1:7447"
RETRY_S = 0.5  # between attempts to reach a daemon that is not up yet
RING_SAMPLES = 1024  # samples held for a terminal that is behind; beyond, the oldest go
POLL_S = 0.01  # the ring is polled this often when empty


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "keyexpr",
        nargs="?",
        default=DEFAULT_KEYEXPR,
        help=f"key expression to subscribe to (default {DEFAULT_KEYEXPR})",
    )
    parser.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help=f"endpoint of a daemon or router (default {DEFAULT_CONNECT})",
    )
    parser.add_argument(
        "--count",
        type=int,
        default=0,
        metavar="N",
        help="exit after N messages (default: until interrupted)",
    )
    parser.add_argument(
        "--liveliness",
        action="store_true",
        help='print liveliness changes instead of samples: {"key": ..., "alive": true|false}',
    )
    parser.add_argument(
        "--timeout",
        type=float,
        default=0.0,
        metavar="S",
        help="exit with status 1 if nothing arrived within S seconds, waiting for the daemon "
        "included (default 0: wait for ever)",
    )


def run(args: argparse.Namespace) -> int:
    import json
    import signal
    import threading
    import time

    import msgspec
    import zenoh

    from daemon.zenoh_session import error_text, loopback_defaults
    from protocol.codec import Codec, CodecError, mime_of, to_builtins
    from protocol.messages import Scan

    endpoints = args.connect or [DEFAULT_CONNECT]
    config = zenoh.Config.from_json5(json.dumps(loopback_defaults("client", connect=endpoints)))
    codec = Codec()
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())

    def describe(payload: bytes, encoding: str) -> object:
        try:
            message = codec.decode(payload, encoding)
        except CodecError:
            pass  # not one of ours (or a newer kind): show it as generic data
        else:
            shown = to_builtins(message)
            if isinstance(message, Scan):  # the beams as numbers, not base64
                import numpy as np

                for name in ("angles_rad", "ranges_m", "intensities"):
                    # float32's shortest decimal (1.25, 0.0175), not float64's of it
                    values = np.frombuffer(getattr(message, name), dtype="<f4")
                    shown[name] = [float(str(v)) for v in values]
            return shown
        try:
            if mime_of(encoding) == "application/msgpack":
                return msgspec.msgpack.decode(payload)
            return msgspec.json.decode(payload)
        except msgspec.DecodeError:
            return {"raw": payload.decode(errors="replace")}

    def line_of(sample: zenoh.Sample) -> str:
        key = str(sample.key_expr)
        if args.liveliness:
            line = {"key": key, "alive": sample.kind == zenoh.SampleKind.PUT}
        else:
            encoding = str(sample.encoding)
            line = {
                "key": key,
                "encoding": encoding,
                "message": describe(sample.payload.to_bytes(), encoding),
            }
        return json.dumps(line, separators=(",", ":"))

    deadline_s = time.monotonic() + args.timeout if args.timeout > 0 else None
    where = ", ".join(endpoints)
    session: zenoh.Session | None = None
    waiting_said = False
    while session is None:
        try:
            session = zenoh.open(config)
        except zenoh.ZError as exc:
            # A client cannot start before its daemon or router listens: retry until it does.
            if deadline_s is not None and time.monotonic() + RETRY_S > deadline_s:
                print(
                    f"lidarloc echo: nothing at {where} within {args.timeout:g} s: "
                    f"{error_text(exc)}",
                    file=sys.stderr,
                )
                return 1
            if deadline_s is None and not waiting_said:
                print(f"lidarloc echo: waiting for a daemon at {where}", file=sys.stderr)
                waiting_said = True
            if stop.wait(RETRY_S):
                return 0
    printed = 0
    try:
        # A ring, not a Python callback on Zenoh's own thread: the terminal that cannot keep up
        # loses the oldest lines, never stalls the session, and no callback is left running
        # while the process exits (which can abort it).
        ring: zenoh.handlers.RingChannel[zenoh.Sample] = zenoh.handlers.RingChannel(RING_SAMPLES)
        if args.liveliness:
            sub = session.liveliness().declare_subscriber(args.keyexpr, ring, history=True)
        else:
            sub = session.declare_subscriber(args.keyexpr, ring)
        while not stop.is_set() and (args.count <= 0 or printed < args.count):
            sample = sub.try_recv()
            if sample is None:
                if deadline_s is not None and printed == 0 and time.monotonic() > deadline_s:
                    print(f"lidarloc echo: nothing on {args.keyexpr}", file=sys.stderr)
                    return 1
                stop.wait(POLL_S)
                continue
            print(line_of(sample), flush=True)
            printed += 1
        sub.undeclare()  # type: ignore[no-untyped-call]
    except BrokenPipeError:
        pass  # `lidarloc echo | head` closed the pipe: that is a normal end
    finally:
        session.close()  # type: ignore[no-untyped-call]
    return 0
