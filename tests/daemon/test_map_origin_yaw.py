"""A map_server map whose origin has a yaw: loaded, and the daemon says the yaw is ignored."""

from __future__ import annotations

from pathlib import Path

import structlog

from daemon.config import parse_config
from daemon.localisation import load_daemon_map


def write_map(folder: Path, yaw_rad: float) -> Path:
    folder.mkdir()
    (folder / "m.pgm").write_bytes(b"P5\n2 1\n255\n\x00\xfe")
    (folder / "map.yaml").write_text(
        f"image: m.pgm\nresolution: 0.05\norigin: [1.0, 2.0, {yaw_rad}]\n"
    )
    return folder / "map.yaml"


def test_an_origin_yaw_is_said_to_be_ignored(tmp_path: Path) -> None:
    for yaw, warned in ((0.0, False), (0.3, True)):
        yaml = write_map(tmp_path / f"yaw-{yaw}", yaw)
        config = parse_config(f'[map]\nfile = "{yaml}"\n')
        with structlog.testing.capture_logs() as logs:
            the_map = load_daemon_map(config)
        assert the_map.grid.origin == (1.0, 2.0, yaw)
        events = [e for e in logs if e["event"] == "map_origin_yaw_ignored"]
        assert bool(events) == warned
        if warned:
            assert events[0]["yaw_rad"] == 0.3 and events[0]["log_level"] == "warning"
