"""What every test folder shares: free loopback ports, polling with a deadline, the daemon as a
subprocess, a loopback Zenoh client session and its queries, percentiles.

Import it by name (`from support import poll, DaemonProcess`): `tests/` is on sys.path through its
conftest. One concept per module:

    ports.py        free_port
    polling.py      poll
    daemon.py       DaemonProcess (`python -m daemon run --config FILE`), ROOT, SHIPPED_KERNELS
    zenoh_client.py client_session, query, CODEC
    stats.py        percentile
    cli.py          cli_in_process (`lidarloc ARGS` in this process)
"""

from __future__ import annotations

from support.cli import cli_in_process
from support.daemon import ROOT, SHIPPED_KERNELS, DaemonProcess
from support.polling import poll
from support.ports import free_port
from support.stats import percentile
from support.zenoh_client import CODEC, client_session, query

__all__ = [
    "CODEC",
    "ROOT",
    "SHIPPED_KERNELS",
    "DaemonProcess",
    "cli_in_process",
    "client_session",
    "free_port",
    "percentile",
    "poll",
    "query",
]
