"""The old name of the tests' shared support, kept as a thin re-export: use `support` (the
`tests/support/` package) in new code."""

from __future__ import annotations

from support import ROOT, DaemonProcess, free_port, poll

__all__ = ["ROOT", "DaemonProcess", "free_port", "poll"]
