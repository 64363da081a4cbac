"""`lidarloc run [--config FILE] [--print-config]`: the localisation daemon.

With no configuration it runs the embedded default: a simulated RPLIDAR on a pty in the simulated
warehouse, read through the same serial driver as hardware, and a Zenoh peer listening on
tcp/127.0.0.1:7447 only. Exit codes: 0 after SIGTERM/SIGINT, 78 for a bad configuration (one line
on stderr), 1 if a thread died or the Zenoh session could not be opened.
"""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from daemon.config import Config
    from daemon.service import Daemon

EX_CONFIG = 78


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
        return _serve(config)
    except ConfigError as exc:
        print(f"lidarloc: {exc}", file=sys.stderr)
        return EX_CONFIG


def _serve(config: Config) -> int:
    import os
    import signal
    import threading

    import zenoh

    from daemon.cli import _version
    from daemon.config import ConfigError
    from daemon.device import open_device_source
    from daemon.logging import configure_logging, get_logger
    from daemon.service import Daemon
    from daemon.zenoh_session import SessionError, session_config

    configure_logging(config.log.level, config.log.format)
    zenoh.init_log_from_env_or("error")
    log = get_logger("daemon.run")
    session_config(config.zenoh)  # refuse a bad Zenoh config before touching any device

    stop = threading.Event()

    def on_signal(signum: int, _frame: object) -> None:
        # Only set a flag: the main thread waits on `stop` and does the shutdown itself.
        log.info("signal", signal=signal.Signals(signum).name)
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    try:
        with open_device_source(config) as device:
            daemon = Daemon(config, device, stop, _version())
            if os.environ.get("LIDARLOC_TEST_HOOKS") == "1":
                _install_test_hooks(daemon)
            return daemon.serve()
    except ConfigError:
        raise
    except SessionError as exc:
        print(f"lidarloc: {exc}", file=sys.stderr)
        log.error("session_failed", error=str(exc))
        return 1


def _install_test_hooks(daemon: Daemon) -> None:
    """Fault injection for tests, only with LIDARLOC_TEST_HOOKS=1: SIGUSR1 hangs the worker
    (it stops making progress, as if the estimator were stuck), SIGUSR2 releases it."""
    import signal

    signal.signal(signal.SIGUSR1, lambda *_: daemon.worker.hang.set())
    signal.signal(signal.SIGUSR2, lambda *_: daemon.worker.hang.clear())
