"""`lidarloc run [--config FILE] [--print-config]`: the localisation daemon.

With no configuration it runs the embedded default: a simulated RPLIDAR on a pty in the simulated
warehouse, read through the same serial driver as hardware, and a Zenoh peer listening on
tcp/127.0.0.1:7447 only. Exit codes: 0 after SIGTERM/SIGINT, 78 for a bad configuration (one line
on stderr), 1 if a thread died or the Zenoh session could not be opened.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Callable
from typing import TYPE_CHECKING, NoReturn

from daemon.cli import EX_CONFIG, version

if TYPE_CHECKING:
    from daemon.config import Config


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", metavar="FILE", help="TOML configuration (default: embedded)")
    parser.add_argument(
        "--print-config",
        action="store_true",
        help="print the effective configuration as TOML and exit",
    )


def run(args: argparse.Namespace) -> int:
    # Heavy imports here, not at module level: the CLI imports every subcommand module.
    from daemon.config import ConfigError, check_paths, load_config, to_toml

    try:
        config = load_config(args.config)
    except ConfigError as exc:
        print(f"lidarloc: {exc}", file=sys.stderr)
        return EX_CONFIG
    if args.print_config:
        sys.stdout.write(to_toml(config))
        return 0
    try:
        check_paths(config)
        code = _serve(config)
    except ConfigError as exc:
        print(f"lidarloc: {exc}", file=sys.stderr)
        return EX_CONFIG
    _exit_at_once(code)


def _exit_at_once(code: int) -> NoReturn:
    """Leave without the interpreter's teardown: the daemon has shut down and closed everything.

    Tearing down what a daemon has loaded (Zenoh's runtime, numpy, numba's LLVM) is CPU work in
    the main thread (no system call for seconds under strace) that took 1 to 2.7 s on a loaded
    2-core machine after a shutdown of 0.1 s, and broke the promise of an exit within 2 s of
    SIGTERM (systemd's stop; tests/daemon/test_lifecycle.py).
    """
    import logging
    import os

    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def watch_hint(config: Config) -> str:
    """One line telling a person at a terminal how to watch this daemon."""
    endpoints = list(config.zenoh.listen) or list(config.zenoh.connect) or ["tcp/127.0.0.1:7447"]
    at = endpoints[0]
    return (
        f"lidarloc: watch it: lidarloc monitor --connect {at} (then open http://127.0.0.1:8080/),"
        f" or lidarloc echo --connect {at}"
    )


def stop_on_signal(stop: threading.Event, received: list[str]) -> Callable[[int, object], None]:
    """A SIGTERM/SIGINT handler that sets `stop` and notes the signal's name in `received`.

    Only that: the main thread waits on `stop` and does the shutdown itself. It must not log:
    a handler runs in the main thread between two bytecodes, possibly inside a log write that
    holds structlog's file lock, which is not reentrant (a SIGTERM there hung the daemon).
    """

    def on_signal(signum: int, _frame: object) -> None:
        received.append(signal.Signals(signum).name)
        stop.set()

    return on_signal


def _serve(config: Config) -> int:
    import os

    import zenoh

    from daemon.config import ConfigError
    from daemon.device import open_device_source
    from daemon.logging import configure_logging, get_logger
    from daemon.service import Daemon, build_estimator
    from daemon.zenoh_session import SessionError, session_config

    configure_logging(config.log.level, config.log.format)
    zenoh.init_log_from_env_or("error")
    log = get_logger("daemon.run")
    session_config(config.zenoh)  # refuse a bad Zenoh config before touching any device
    from estimator import kernels

    kernels.prepare_in_background()  # loads while the device opens and the session comes up

    stop = threading.Event()
    received: list[str] = []  # the signals, logged once the daemon has stopped
    on_signal = stop_on_signal(stop, received)
    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    try:
        with open_device_source(config) as device:
            estimator = build_estimator(config.estimator)
            clock = None
            if os.environ.get("LIDARLOC_TEST_HOOKS") == "1":
                from daemon.hooks import install_test_hooks, stepped_wall_clock
                from daemon.wallclock import EpochClock

                estimator = install_test_hooks(estimator, stop)
                if offset_file := os.environ.get("LIDARLOC_TEST_WALL_OFFSET_FILE"):
                    clock = EpochClock(wall_ns=stepped_wall_clock(offset_file))
            daemon = Daemon(config, device, stop, version(), estimator=estimator, clock=clock)
            if sys.stderr.isatty():  # a person at a terminal, not systemd's journal
                print(watch_hint(config), file=sys.stderr)
            code = daemon.serve()
            log.info("exit", code=code, signals=received)
            return code
    except ConfigError:
        raise
    except SessionError as exc:
        print(f"lidarloc: {exc}", file=sys.stderr)
        log.error("session_failed", error=str(exc))
        return 1
