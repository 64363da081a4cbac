"""The daemon with a map (`[map] file`): a fake RPLIDAR on a pty in the simulated warehouse, the
map of that warehouse saved as a real map folder, the daemon as a subprocess.

`pose` is in the `map` frame (the simulator's world: checked against the truth of the very
revolution each pose came from), `odom` carries the continuous odometry pose, `status` says
localized, the map is a queryable, a wrong set_pose is refused, and a bad map is exit 78.
"""

from __future__ import annotations

import itertools
import math
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
import zenoh
from _support import (
    Collector,
    DaemonProcess,
    daemon_config,
    live_daemon,
    poll,
    query,
    scan_of,
)
from support import ROOT, free_port

from daemon.benchmarks.localise_bench import warehouse_map
from drivers.fake.rplidar import FakeRplidar
from drivers.sim import SENSORS, Simulator, default_trajectory, default_warehouse
from maps import save_map
from protocol import Pose, Status, robot_keys
from protocol.messages import MapInfo

ROBOT = "map1"
KEYS = robot_keys(ROBOT)


@dataclass
class Rig:
    fake: FakeRplidar
    daemon: DaemonProcess
    client: zenoh.Session
    collector: Collector
    map_dir: Path


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    tmp = tmp_path_factory.mktemp("map-daemon")
    map_dir = tmp / "map"
    save_map(map_dir, warehouse_map(0))
    link = tmp / "lidar"
    sim = Simulator(default_warehouse(0), default_trajectory(), SENSORS["rplidar"], seed=0)
    fake = FakeRplidar(sim, link=link, history=600)
    fake.start()
    try:
        with live_daemon(
            tmp,
            ROBOT,
            lidar=str(link),
            extra=f'[map]\nfile = "{map_dir}"\n',
            ready=lambda c: [p for p in c.messages(Pose) if p.localization],
            timeout_s=30.0,
        ) as live:
            yield Rig(fake, live.daemon, live.client, live.collector, map_dir)
    finally:
        fake.stop()


def _localized(rig: Rig, since_s: float = 0.0) -> list[Pose]:
    return [
        p
        for p in rig.collector.messages(Pose, since_s)
        if p.frame == "map" and p.localization == "localized"
    ]


def test_the_pose_is_in_the_map_frame_where_the_robot_is(rig: Rig) -> None:
    """Found without an initial pose; then each localized pose is the truth of its scan (the
    simulator's world is the map's frame) within a few centimetres."""
    poll(lambda: len(_localized(rig)) >= 20, timeout_s=20.0)
    errors = []
    for pose in _localized(rig)[-20:]:
        truth = scan_of(rig.fake, pose).truth
        errors.append(math.hypot(pose.x - truth.x_m, pose.y - truth.y_m))
    print(f"map-frame error over 20 poses: mean {sum(errors) / 20:.4f} m, max {max(errors):.4f}")
    assert max(errors) < 0.08 and sum(errors) / len(errors) < 0.03
    assert all(math.isfinite(v) for p in _localized(rig) for v in (p.x, p.y, *p.covariance))


def test_odom_is_its_own_continuous_stream(rig: Rig) -> None:
    """`odom`: frame odom, one per pose (same seq), no jump between consecutive ones."""
    since = time.monotonic()
    poll(lambda: len(_odom(rig, since)) >= 15, timeout_s=10.0)
    odom = _odom(rig, since)
    assert all(p.frame == "odom" and p.localization == "" for p in odom)
    for a, b in itertools.pairwise(odom):
        if b.seq == a.seq + 1:
            assert math.hypot(b.x - a.x, b.y - a.y) < 0.5
    poses = {p.seq for p in rig.collector.messages(Pose, since) if p.frame == "map"}
    assert {p.seq for p in odom} & poses


def _odom(rig: Rig, since_s: float) -> list[Pose]:
    return [
        m
        for key, m, t in rig.collector.items()
        if key == KEYS.odom and isinstance(m, Pose) and t >= since_s
    ]


def test_status_tells_the_localisation(rig: Rig) -> None:
    ((ok, status),) = query(rig.client, KEYS.status)
    assert ok and isinstance(status, Status)
    loc = status.localization
    assert loc.map == str(rig.map_dir)
    assert loc.state == "localized" and 0.5 < loc.confidence <= 1.0
    assert loc.localizer_ms_median > 0.0


def test_the_map_is_a_queryable(rig: Rig) -> None:
    """Its metadata by default; `?image`, the map_server PGM itself."""
    ((ok, info),) = query(rig.client, KEYS.map)
    assert ok and isinstance(info, MapInfo)
    cells = warehouse_map(0).grid.cells
    assert (info.height, info.width) == cells.shape
    assert info.resolution == pytest.approx(0.05) and info.lines > 1000
    replies = list(rig.client.get(KEYS.map + "?image", timeout=5.0))
    assert len(replies) == 1 and replies[0].ok is not None
    data = replies[0].ok.payload.to_bytes()
    header = f"P5\n{info.width} {info.height}\n255\n".encode()
    assert data.startswith(header) and len(data) == len(header) + cells.size


def test_a_wrong_set_pose_is_refused(rig: Rig) -> None:
    """Told the robot is in the staging area while it drives the aisles: the reply says
    applied (a pose came after it), but the poses stay where the robot really is."""
    ((ok, _),) = query(rig.client, KEYS.set_pose, b'{"x": 20.0, "y": 2.5, "theta": 0.0}')
    assert ok
    since = time.monotonic()
    time.sleep(2.0)
    late = _localized(rig, since)
    assert len(late) >= 10
    for pose in late[-10:]:
        truth = scan_of(rig.fake, pose).truth
        assert math.hypot(pose.x - truth.x_m, pose.y - truth.y_m) < 0.08
    hints = [line for line in rig.daemon.logs().splitlines() if "set_pose_hint" in line]
    assert hints and all("refused" in line for line in hints)


@pytest.mark.parametrize("broken", ["missing", "bad-yaml"])
def test_a_bad_map_is_a_configuration_error(tmp_path: Path, broken: str) -> None:
    """exit 78 with one readable line, no traceback."""
    if broken == "missing":
        target = tmp_path / "nowhere"
    else:
        target = tmp_path / "broken"
        target.mkdir()
        (target / "map.yaml").write_text("image: map.pgm\nresolution: [\n")
    config = tmp_path / "c.toml"
    config.write_text(daemon_config("bad", free_port(), extra=f'[map]\nfile = "{target}"\n'))
    proc = subprocess.run(
        [sys.executable, "-m", "daemon", "run", "--config", str(config)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 78, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    assert "map" in proc.stderr
