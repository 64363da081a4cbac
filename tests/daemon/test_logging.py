"""Logging: JSON lines with journald priority prefixes off a terminal."""

from __future__ import annotations

import io
import json

import structlog

from daemon.logging import configure_logging, get_logger


class TestJournald:
    def test_json_lines_carry_the_syslog_priority(self) -> None:
        """Each level gets its <N> prefix and the rest of the line is one JSON object."""
        out = io.StringIO()
        configure_logging("debug", "auto", out, cache=False)
        try:
            log = get_logger("t")
            log.debug("probe", n=1)
            log.info("device_opened", port="/dev/lidar")
            log.warning("device_lost")
            log.error("thread_died")
        finally:
            structlog.reset_defaults()
        lines = out.getvalue().splitlines()
        assert [line[:3] for line in lines] == ["<7>", "<6>", "<4>", "<3>"]
        event = json.loads(lines[1][3:])
        assert event["event"] == "device_opened"
        assert event["port"] == "/dev/lidar"
        assert event["level"] == "info"
        assert "timestamp" in event

    def test_level_filters(self) -> None:
        """Events below the configured level are not written."""
        out = io.StringIO()
        configure_logging("warning", "json", out, cache=False)
        try:
            get_logger("t").info("quiet")
            get_logger("t").warning("loud")
        finally:
            structlog.reset_defaults()
        assert [json.loads(line[3:])["event"] for line in out.getvalue().splitlines()] == ["loud"]
