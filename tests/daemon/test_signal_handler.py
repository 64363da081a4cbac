"""A SIGTERM that lands while the main thread writes a log line does not hang the daemon."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

# A log stream whose write sends SIGTERM to its own process: the Python handler then runs in
# the main thread inside structlog's PrintLogger.msg, with the file's lock held. A handler that
# logged would wait for that lock forever.
SCRIPT = """
import os, signal, sys, threading
from daemon.logging import configure_logging, get_logger
from daemon.run import stop_on_signal

class SignallingStream:
    def write(self, text):
        if "trigger" in text:
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(100):  # bytecodes, so the pending handler runs here, lock held
                pass
        return sys.__stdout__.write(text)

    def flush(self):
        sys.__stdout__.flush()

configure_logging("info", "json", stream=SignallingStream())
stop, received = threading.Event(), []
signal.signal(signal.SIGTERM, stop_on_signal(stop, received))
get_logger("test").info("trigger")
get_logger("test").info("after", stop=stop.is_set(), received=received)
"""


def test_a_signal_during_a_log_write_sets_stop_and_returns() -> None:
    done = subprocess.run(
        [sys.executable, "-c", SCRIPT], cwd=ROOT, capture_output=True, text=True, timeout=20
    )
    assert done.returncode == 0, done.stderr
    assert '"stop": true' in done.stdout and '"received": ["SIGTERM"]' in done.stdout, done.stdout
