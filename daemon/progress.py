"""Progress bars for long runs (eval over a log, map build, soak): drawn on a terminal, silent
otherwise.

`progress(total, desc=...)` gives a bar on stderr when stderr is a terminal and the caller did
not ask for quiet (`--quiet`, `--json`); anywhere else (a pipe, a file, CI, systemd) it is a
no-op, so that logs and machine-read output stay clean. tqdm draws it: a small, dependency-free,
long-maintained library whose bar redraws in place, shows rate and time left, and degrades to a
plain counter when the total is unknown (rich would do too, but brings a whole console layer
for one bar).

    with progress(n_scans, desc="eval intel", unit="scan", enabled=not args.quiet) as bar:
        for scan in scans:
            ...
            bar.update()
"""

from __future__ import annotations

import gzip
import os
import sys
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import IO, Any

# Redraw at most this often: a bar must not cost the run it reports on.
MIN_INTERVAL_S = 0.2
DEFAULT_COLUMNS = 80
DEFAULT_ROWS = 24


class Progress:
    """A bar (tqdm) or nothing; `update` and `close` are safe either way.

    Attributes:
        shown: whether a bar is drawn (False off a terminal or when quiet).
    """

    def __init__(
        self,
        total: int | Callable[[], int] | None,
        *,
        desc: str = "",
        unit: str = "it",
        enabled: bool = True,
        stream: IO[str] | None = None,
    ) -> None:
        out = sys.stderr if stream is None else stream
        self.shown = bool(enabled) and _is_terminal(out)
        self._bar: Any = None
        if self.shown:
            from tqdm import tqdm  # type: ignore[import-untyped]

            if callable(total):
                total = total()  # counted only when a bar is drawn
            self._bar = tqdm(
                total=total if total else None,
                desc=desc,
                unit=unit,
                file=out,
                mininterval=MIN_INTERVAL_S,
                # Follow the terminal's width; one that reports none (a fresh pty, a serial
                # console) gets 80 columns rather than an empty bar.
                dynamic_ncols=_columns(out) > 0,
                ncols=None if _columns(out) > 0 else DEFAULT_COLUMNS,
                # tqdm hides bars below the screen's height: a size-less terminal has none.
                nrows=_size(out).lines or DEFAULT_ROWS,
                leave=False,  # the command's own result follows; the bar leaves no line behind
            )

    def update(self, n: int = 1) -> None:
        """Count `n` more items done."""
        if self._bar is not None:
            self._bar.update(n)

    def set_postfix(self, text: str) -> None:
        """A short status after the bar (e.g. the current error), shown at the next redraw."""
        if self._bar is not None:
            self._bar.set_postfix_str(text, refresh=False)

    def close(self) -> None:
        """Erase the bar (idempotent)."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __enter__(self) -> Progress:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def progress(
    total: int | Callable[[], int] | None,
    *,
    desc: str = "",
    unit: str = "it",
    enabled: bool = True,
    stream: IO[str] | None = None,
) -> Progress:
    """A progress bar on `stream` (stderr) if it is a terminal and `enabled`, else a no-op.

    Args:
        total: items expected; None or 0 when unknown (a counter with a rate, no bar); a
            function is called for it only when the bar is drawn (a count that costs a pass).
        desc: what is running, shown before the bar.
        unit: what one item is ("scan").
        enabled: False for `--quiet` or `--json`.
        stream: where to draw (default stderr).
    """
    return Progress(total, desc=desc, unit=unit, enabled=enabled, stream=stream)


def log_scan_count(path: Path, *, limit: int = 0) -> int:
    """The laser lines (FLASER, ROBOTLASER1) of a CARMEN log, `.gz` or not, for a bar's total:
    one pass over the text, a small share of what the estimator then spends on it. 0 when the
    file cannot be read (the command's own reading reports why). Stops counting at `limit`."""
    opener: Any = gzip.open if path.suffix == ".gz" else open
    n = 0
    try:
        with opener(path, "rb") as f:
            for line in f:
                if line.startswith((b"FLASER", b"ROBOTLASER1")):
                    n += 1
                    if limit and n >= limit:
                        break
    except (OSError, EOFError):
        return 0
    return n


def _size(stream: IO[str]) -> os.terminal_size:
    """The terminal's size, 0 × 0 when it does not say."""
    try:
        return os.get_terminal_size(stream.fileno())
    except (AttributeError, ValueError, OSError):
        return os.terminal_size((0, 0))


def _columns(stream: IO[str]) -> int:
    return _size(stream).columns


def _is_terminal(stream: IO[str]) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # closed, or not a real file
        return False


__all__ = ["Progress", "log_scan_count", "progress"]
