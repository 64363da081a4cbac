"""Structured logs: configured once by `lidarloc run`, used everywhere through `get_logger()`.

Under systemd (stdout not a terminal) each event is one JSON line on stdout, prefixed with its
syslog priority (`<3>` error, `<4>` warning, `<6>` info, `<7>` debug) which journald strips and
files as the entry's priority (`SyslogLevelPrefix=yes`, the default). On a terminal the events are
rendered for people. Events are nouns with fields: `log.warning("device_lost", error=...)`.
"""

from __future__ import annotations

import logging as std_logging
import sys
from typing import Any, Literal, TextIO

import structlog

# syslog(3) priorities of structlog's level names.
PRIORITY = {"critical": 2, "exception": 3, "error": 3, "warning": 4, "info": 6, "debug": 7}
LEVELS = {"debug": 10, "info": 20, "warning": 30, "error": 40, "critical": 50}

Format = Literal["auto", "json", "console"]


def get_logger(name: str | None = None) -> Any:
    """A structlog logger; safe to call at module scope (it binds lazily)."""
    return structlog.get_logger(name)


class JournaldJSONRenderer:
    """Render an event as `<priority>` + one JSON object, for journald's SyslogLevelPrefix."""

    def __init__(self) -> None:
        self._json = structlog.processors.JSONRenderer()

    def __call__(self, logger: Any, method_name: str, event_dict: Any) -> str:
        priority = PRIORITY.get(str(event_dict.get("level", method_name)), 6)
        rendered = self._json(logger, method_name, event_dict)
        text = rendered.decode() if isinstance(rendered, bytes) else rendered
        return f"<{priority}>{text}"


def configure_logging(
    level: str = "info", fmt: Format = "auto", stream: TextIO | None = None, *, cache: bool = True
) -> None:
    """Configure structlog for the whole process; call once, from the entry point.

    Args:
        level: the least severe level that is written (debug, info, warning, error).
        fmt: json, console, or auto (console on a terminal, else JSON with priority prefixes).
        stream: where the lines go; stdout by default.
        cache: cache loggers on first use (fast; tests that reconfigure pass False).
    """
    out = stream if stream is not None else sys.stdout
    console = fmt == "console" or (fmt == "auto" and out.isatty())
    renderer: Any = (
        structlog.dev.ConsoleRenderer(colors=out.isatty()) if console else JournaldJSONRenderer()
    )
    structlog.configure(
        processors=[
            structlog.contextvars.merge_contextvars,
            structlog.processors.add_log_level,
            structlog.processors.TimeStamper(fmt="iso", utc=True),
            structlog.processors.format_exc_info,
            renderer,
        ],
        wrapper_class=structlog.make_filtering_bound_logger(LEVELS.get(level, std_logging.INFO)),
        logger_factory=structlog.PrintLoggerFactory(file=out),
        cache_logger_on_first_use=cache,
    )
