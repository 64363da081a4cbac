"""MCAP recordings: `eval --mcap` from a log and `record --mcap` from a live daemon, read back with
the mcap reader: every channel, schema and count as expected, times increasing, values right."""

from __future__ import annotations

import itertools
import json
import math
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("foxglove", reason="lidarloc[mcap] is not installed")
pytest.importorskip("mcap_protobuf", reason="mcap-protobuf-support (test extra) is not installed")

from _support import live_daemon
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from drivers.carmen import FLASER_NO_RETURN_M, flaser_angles_rad, iter_log
from protocol.messages import Corners, Pose

ROOT = Path(__file__).resolve().parents[2]
LOG_EPOCH_S = 1_000_000_000.0  # the simulated log's clock, Unix-like
NO_ECHO_M = 81.91  # what a SICK logs for no return
EVAL = (sys.executable, "-m", "daemon", "eval")
RECORD = (sys.executable, "-m", "daemon", "record", "--mcap")


def write_sim_log(path: Path, n_scans: int, scenario: str = "warehouse-turns") -> None:
    """A CARMEN FLASER log of a SICK-like 180° laser driven along a simulated route: noise-free
    ranges ray-cast in the scenario's world, 10 Hz, the true pose as the line's odometry."""
    from drivers.sim.scenarios import make_scenario

    sc = make_scenario(scenario)
    world = sc.world.without_movers()
    angles = flaser_angles_rad(180)
    lines = ["# FLASER num_readings [ranges] x y theta odom_x odom_y odom_theta ipc_ts host ts"]
    for k in range(n_scans):
        t = 1.0 + 0.1 * k
        p = sc.motion.pose_at(t)
        r = world.cast(np.array([p.x_m, p.y_m]), p.theta_rad + angles, 30.0, t)
        r = np.where(np.isfinite(r), np.round(r, 3), NO_ECHO_M)
        pose = f"{p.x_m:.6f} {p.y_m:.6f} {p.theta_rad:.6f}"
        stamp = f"{LOG_EPOCH_S + t:.6f}"
        ranges = " ".join(f"{v:.3f}" for v in r)
        lines.append(f"FLASER 180 {ranges} {pose} {pose} {stamp} sim {stamp}")
    path.write_text("\n".join(lines) + "\n")


def read_mcap(path: Path) -> tuple[dict[str, tuple[str, str, int]], dict[str, list[Any]]]:
    """({topic: (schema name, message encoding, count in the summary)},
    {topic: [(log_time, decoded message)]} in file order)."""
    with path.open("rb") as f:
        reader = make_reader(f)
        protobuf = DecoderFactory()
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        channels = {
            ch.topic: (
                summary.schemas[ch.schema_id].name,
                ch.message_encoding,
                summary.statistics.channel_message_counts.get(cid, 0),
            )
            for cid, ch in summary.channels.items()
        }
        messages: dict[str, list[Any]] = defaultdict(list)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if channel.message_encoding == "json":
                decoded = json.loads(message.data)
            else:
                decode = protobuf.decoder_for(channel.message_encoding, schema)
                assert decode is not None, channel.topic
                decoded = decode(message.data)
            messages[channel.topic].append((message.log_time, decoded))
    return channels, messages


def increasing(times: list[int]) -> bool:
    return all(b > a for a, b in itertools.pairwise(times))


def stamp_ns(ts: Any) -> int:
    return int(ts.seconds) * 10**9 + int(ts.nanos)


def test_eval_mcap_holds_every_scan_pose_and_feature(tmp_path: Path) -> None:
    from estimator.features import extract
    from estimator.params import RobustParams
    from estimator.robust import RobustEstimator

    n = 80
    log, traj, rec = tmp_path / "sim.clf", tmp_path / "sim.txt", tmp_path / "sim.mcap"
    write_sim_log(log, n)
    done = subprocess.run(
        [*EVAL, str(log), "--out", str(traj), "--mcap", str(rec), "--json"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""  # --json: no progress bar
    result = json.loads(done.stdout)
    assert result["scans"] == n and result["mcap"]["file"] == str(rec)

    channels, messages = read_mcap(rec)
    assert channels == {
        "/robots/sim/scan": ("foxglove.LaserScan", "protobuf", n),
        "/robots/sim/pose": ("foxglove.PoseInFrame", "protobuf", n),
        "/tf": ("foxglove.FrameTransforms", "protobuf", n),
        "/robots/sim/features": ("foxglove.SceneUpdate", "protobuf", n),
    }
    assert result["mcap"]["messages"] == {topic: n for topic in channels}
    scans = list(iter_log(log))
    want_ns = [s.scan.stamp_ns for s in scans]
    for topic in channels:
        times = [t for t, _ in messages[topic]]
        assert increasing(times), topic
        assert times == want_ns, topic  # the scans' sensor times

    # The scans: the log's ranges, no return as +inf, the angles of a FLASER line.
    for (_, msg), item in zip(messages["/robots/sim/scan"], scans, strict=True):
        assert msg.frame_id == "laser" and stamp_ns(msg.timestamp) == item.scan.stamp_ns
        r = np.array(msg.ranges)
        raw = item.scan.ranges_m
        assert np.array_equal(np.isinf(r), raw >= FLASER_NO_RETURN_M)
        np.testing.assert_allclose(r[np.isfinite(r)], raw[raw < FLASER_NO_RETURN_M], atol=1e-6)
        assert math.isclose(msg.start_angle, -math.pi / 2) and math.isclose(
            msg.end_angle, math.radians(89.0)
        )
    # The poses: eval's own trajectory (the laser is at the base here), in odom.
    out = np.loadtxt(traj, comments="#")
    for (_, msg), (_, x, y, th) in zip(messages["/robots/sim/pose"], out, strict=True):
        assert msg.frame_id == "odom"
        assert msg.pose.position.x == pytest.approx(x, abs=1e-5)
        assert msg.pose.position.y == pytest.approx(y, abs=1e-5)
        assert 2 * math.atan2(msg.pose.orientation.z, msg.pose.orientation.w) == pytest.approx(
            th, abs=1e-5
        )
    moved = out[-1, 1:3] - out[0, 1:3]
    assert np.hypot(*moved) > 0.5  # the route moves: the poses are not all zero
    for _, msg in messages["/tf"]:
        frames = [(t.parent_frame_id, t.child_frame_id) for t in msg.transforms]
        assert frames == [("odom", "base_link"), ("base_link", "laser")]
    # The features: an estimator run here, untapped, finds the same corners; the lines are the
    # ones extracted afresh from each (undeskewed) scan's points.
    est = RobustEstimator()
    prm = RobustParams()
    n_lines = n_corners = 0
    for (_, msg), item in zip(messages["/robots/sim/features"], scans, strict=True):
        estimate = est.update(item.scan)
        est.finish()
        (entity,) = msg.entities
        assert entity.frame_id == "laser" and entity.id == "features"
        assert len(entity.spheres) == estimate.corners_seen
        green = [s.color.g > 0.6 and s.color.r < 0.5 for s in entity.spheres]
        assert green == [c.matched for c in estimate.corners]
        for s, c in zip(entity.spheres, estimate.corners, strict=True):
            assert (s.pose.position.x, s.pose.position.y) == pytest.approx((c.x_m, c.y_m))
        scan = item.scan
        ok = scan.valid & (scan.ranges_m > 0)
        a, r = scan.angles_rad[ok], scan.ranges_m[ok]
        xy = np.column_stack((r * np.cos(a), r * np.sin(a)))
        spacing = float(np.abs(np.diff(a)).mean())
        fresh = extract(xy, a, spacing, prm.segments, prm.corners, prm.range_sigma_m)
        points = sum(len(line.points) for line in entity.lines)
        assert points == 2 * len(fresh.lines)
        n_lines += len(fresh.lines)
        n_corners += estimate.corners_seen
    assert n_lines > 2 * n and n_corners > 0


def test_eval_mcap_with_a_map_adds_a_grid(tmp_path: Path) -> None:
    """In process: a LogRecording with a map writes one foxglove.Grid of the map's cells."""
    from daemon.mcap_out import LogRecording
    from estimator import make_estimator
    from estimator.mapping.model import OCCUPIED, UNKNOWN, Map, OccupancyGrid
    from estimator.types import Pose2

    cells = np.full((20, 30), UNKNOWN, dtype=np.int8)
    cells[5, :] = OCCUPIED
    m = Map(grid=OccupancyGrid(cells, 0.1, (-1.0, -2.0, 0.0)))
    log, rec = tmp_path / "sim.clf", tmp_path / "map.mcap"
    write_sim_log(log, 5)
    est = make_estimator("robust")
    with LogRecording(rec, robot="sim", mode="robust", map_=m) as recording:
        for item in iter_log(log):
            recording.add(item.scan, est.update(item.scan), Pose2())
    channels, messages = read_mcap(rec)
    assert channels["/map"] == ("foxglove.Grid", "protobuf", 1)
    assert channels["/tf_static"] == ("foxglove.FrameTransforms", "protobuf", 1)
    ((_, grid),) = messages["/map"]
    assert (grid.column_count, grid.row_stride, grid.cell_stride) == (30, 30, 1)
    assert grid.frame_id == "map" and grid.cell_size.x == pytest.approx(0.1)
    assert (grid.pose.position.x, grid.pose.position.y) == pytest.approx((-1.0, -2.0))
    data = np.frombuffer(grid.data, dtype=np.int8).reshape(20, 30)
    assert np.array_equal(data, cells)


def test_record_writes_what_a_live_daemon_publishes(tmp_path: Path) -> None:
    robot = "rec-01"
    # the points of two scans a second, as a monitor's robot sends them; a laser 0.2 m ahead
    extra = "[daemon]\npoints_hz = 2.0\n[lidar.mount]\nx = 0.2\nyaw = 0.1"
    with live_daemon(tmp_path, robot, extra=extra, timeout_s=30.0) as live:
        rec = tmp_path / "live.mcap"
        with_map = _saved_map(tmp_path / "map")
        done = subprocess.run(
            [*RECORD, str(rec), "--robot", robot, "--seconds", "3", "--connect", live.endpoint]
            + (["--map", str(with_map)] if with_map else []),
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=60,
        )
        time.sleep(0.2)
        published = {p.stamp_ns: p for p in live.collector.messages(Pose)}
        points = {c.stamp_ns: c.points for c in live.collector.messages(Corners) if c.points}
    assert done.returncode == 0, done.stderr
    assert f"{rec}:" in done.stdout and "from 1 robot(s)" in done.stdout

    channels, messages = read_mcap(rec)
    base = f"/robots/{robot}"
    topics = {f"{base}/pose", "/tf", f"{base}/features", f"{base}/status", f"{base}/points"}
    if with_map:
        assert channels.pop("/map") == ("foxglove.Grid", "protobuf", 1)
        ((_, grid),) = messages.pop("/map")
        assert grid.column_count == 30 and len(grid.data) == 20 * 30
    assert set(channels) == topics
    assert channels[f"{base}/pose"][:2] == ("foxglove.PoseInFrame", "protobuf")
    assert channels["/tf"][:2] == ("foxglove.FrameTransforms", "protobuf")
    assert channels[f"{base}/features"][:2] == ("foxglove.SceneUpdate", "protobuf")
    assert channels[f"{base}/status"][1] == "json"
    n_pose = channels[f"{base}/pose"][2]
    assert n_pose >= 10  # 3 s of a 10 Hz lidar, on a busy machine
    assert channels["/tf"][2] == n_pose
    assert abs(channels[f"{base}/features"][2] - n_pose) <= 2  # corners come with each pose
    assert channels[f"{base}/status"][2] >= 2  # 1 Hz
    assert channels[f"{base}/points"][:2] == ("foxglove.PointCloud", "protobuf")
    assert 2 <= channels[f"{base}/points"][2] <= 10  # 2 a second for 3 s
    for log_time, cloud in messages[f"{base}/points"]:
        assert cloud.frame_id == f"{robot}/laser" and cloud.point_stride == 8
        xy = np.frombuffer(cloud.data, "<f4").reshape(-1, 2)
        assert xy.shape[0] > 100  # the sim's 360 beams, thinned to at most 360
        assert xy == pytest.approx(np.array(points[log_time]), abs=2e-6)  # what was sent
    for topic in channels:
        assert increasing([t for t, _ in messages[topic]]), topic
    # Every recorded pose is one the daemon published, at its sensor time, with its values.
    for log_time, msg in messages[f"{base}/pose"]:
        assert msg.frame_id == f"{robot}/odom"
        assert stamp_ns(msg.timestamp) == log_time
        p = published[log_time]
        assert (msg.pose.position.x, msg.pose.position.y) == pytest.approx((p.x, p.y), abs=1e-9)
        assert 2 * math.atan2(msg.pose.orientation.z, msg.pose.orientation.w) == pytest.approx(
            p.theta, abs=1e-9
        )
    # The laser's mount comes from the robot's status: from the first status on, every
    # base_link → laser transform is the configured [lidar.mount].
    first_status = min(t for t, _ in messages[f"{base}/status"])
    mounts = []
    for log_time, msg in messages["/tf"]:
        assert [t.child_frame_id for t in msg.transforms] == [
            f"{robot}/base_link",
            f"{robot}/laser",
        ]
        laser = msg.transforms[1]
        yaw = 2 * math.atan2(laser.rotation.z, laser.rotation.w)
        mounts.append((log_time, laser.translation.x, laser.translation.y, yaw))
    after = [m[1:] for m in mounts if m[0] > first_status + 10**9]  # a status a second
    assert after and all(m == pytest.approx((0.2, 0.0, 0.1)) for m in after), mounts
    for _, status in messages[f"{base}/status"]:
        assert status["robot"] == robot and status["kind"] == "status"


def _saved_map(folder: Path) -> Path | None:
    """A small map folder written by the maps package, or None where it is not installed."""
    try:
        from maps import save_map
    except ImportError:
        return None
    from estimator.mapping.model import FREE, OCCUPIED, Map, OccupancyGrid

    cells = np.full((20, 30), FREE, dtype=np.int8)
    cells[0, :] = OCCUPIED
    save_map(folder, Map(grid=OccupancyGrid(cells, 0.1, (-1.5, -1.0, 0.0))))
    return folder


def test_record_without_a_daemon_says_so(tmp_path: Path, port: int) -> None:
    rec = tmp_path / "none.mcap"
    done = subprocess.run(
        [*RECORD, str(rec), "--connect", f"tcp/127.0.0.1:{port}", "--timeout", "1"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 1
    assert "nothing at tcp/127.0.0.1" in done.stderr and "Traceback" not in done.stderr
