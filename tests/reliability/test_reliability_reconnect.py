"""Faults around (re)connection: a late device, SIGTERM mid-reconnect, the Zenoh router restarting.

Each test starts its own daemon: these faults are about the daemon's state at start or at exit.
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import select
import signal
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh
from reliability_support import (
    SERIAL_PORT_FDS,
    Daemon,
    Figures,
    Watch,
    assert_no_leak,
    baseline_counts,
    client_session,
    daemon_toml,
    free_port,
    poll,
    query,
    start_rig,
    status_now,
    stop_rig,
)

from daemon.zenoh_session import loopback_defaults
from drivers.fake import make_fake
from protocol import Pose, Status, robot_keys


def test_device_appearing_after_the_daemon_started(tmp_path: Path, figures: Figures) -> None:
    """No device at start: no_device at once, retries leak nothing, poses within 1 s of plug-in."""
    rig = start_rig(tmp_path, "late", start_fake=False)
    try:
        first_status = poll(lambda: next(iter(rig.watch.statuses()), None), timeout_s=30.0)
        no_device = poll(lambda: rig.watch.first_status("no_device", 0.0), timeout_s=3.0)
        assert no_device.t_s - first_status.t_s < 1.0
        before = baseline_counts(rig.daemon)
        time.sleep(3.0)  # several failed opens with growing backoff
        status = status_now(rig.client, rig.keys.status)
        assert status.state == "no_device" and status.counters.device_errors >= 3
        assert status.last_error
        assert_no_leak(rig.daemon, before)
        assert rig.watch.poses() == []

        plugged = time.monotonic()
        rig.fake.start()  # the device (and its stable link) appear
        first = poll(lambda: rig.watch.first_pose(plugged), timeout_s=5.0)
        ok = poll(lambda: rig.watch.first_status("ok", plugged), timeout_s=5.0)
        pose = first.message
        assert isinstance(pose, Pose)
        # The very first pose starts the odom frame: there is nothing before it to jump from.
        assert pose.seq == 0 or pose.discontinuity
        assert first.t_s - plugged < 1.0
        assert ok.t_s - plugged < 1.5
        assert_no_leak(rig.daemon, before, extra_fds=SERIAL_PORT_FDS)
        figures.add(
            "device appears late",
            "status no_device after first status",
            no_device.t_s - first_status.t_s,
        )
        figures.add("device appears late", "first pose after plug-in", first.t_s - plugged)
    finally:
        logs = rig.daemon.logs()
        rc = stop_rig(rig)
    assert rc == 0, logs[-3000:]
    assert not rig.watch.bad


def test_sigterm_while_reconnecting_to_an_unplugged_device(
    tmp_path: Path, figures: Figures
) -> None:
    """SIGTERM during the reconnect backoff: exit 0 within 2 s."""
    rig = start_rig(tmp_path, "term")
    try:
        poll(lambda: rig.watch.poses(), timeout_s=30.0)
        unplugged = time.monotonic()
        rig.fake.unplug()
        poll(lambda: rig.watch.first_status("no_device", unplugged), timeout_s=3.0)
        time.sleep(1.0)  # inside a backoff wait
        sent = time.monotonic()
        rig.daemon.signal(signal.SIGTERM)
        rc = rig.daemon.wait(5.0)
        exit_s = time.monotonic() - sent
        assert rc == 0, rig.daemon.logs()[-3000:]
        assert exit_s < 2.0
        # its last word, published before the session closed
        poll(lambda: rig.watch.first_status("stopping", sent), timeout_s=2.0)
        figures.add("SIGTERM while reconnecting", "exit after SIGTERM (backoff)", exit_s)
    finally:
        stop_rig(rig)


@contextlib.contextmanager
def mute_device(link: Path) -> Iterator[int]:
    """A pty that never answers, at `link`; yields the master fd (what the daemon writes)."""
    master, slave = os.openpty()
    link.symlink_to(os.ttyname(slave))
    try:
        yield master
    finally:
        link.unlink()
        os.close(master)
        os.close(slave)


def test_sigterm_in_the_middle_of_a_device_handshake(tmp_path: Path, figures: Figures) -> None:
    """SIGTERM while the driver waits for a device's reply (a mute device): exit 0 within 2 s."""
    link = tmp_path / "lidar"
    with mute_device(link) as master:
        daemon = Daemon(
            tmp_path,
            "mute",
            daemon_toml("mute", port=str(link), listen=[f"tcp/127.0.0.1:{free_port()}"]),
        )
        try:
            received = b""
            deadline = time.monotonic() + 30.0
            # RPLIDAR requests start with 0xA5; GET_INFO is A5 50. Wait until the daemon asks.
            while b"\xa5\x50" not in received and time.monotonic() < deadline:
                if select.select([master], [], [], 0.1)[0]:
                    received += os.read(master, 4096)
            assert b"\xa5\x50" in received, "the daemon never asked the device"
            time.sleep(0.2)  # well inside its 1 s reply timeout
            sent = time.monotonic()
            daemon.signal(signal.SIGTERM)
            rc = daemon.wait(5.0)
            exit_s = time.monotonic() - sent
        finally:
            daemon.stop()
    assert rc == 0, daemon.logs()[-3000:]
    assert exit_s < 2.0
    figures.add("SIGTERM while reconnecting", "exit after SIGTERM (mid-handshake)", exit_s)


def open_router(endpoint: str) -> zenoh.Session:
    """A Python Zenoh router on loopback: the stand-in for zenohd (not installable here)."""
    config = json.dumps(loopback_defaults("router", listen=[endpoint]))

    def try_open() -> zenoh.Session | None:
        try:
            return zenoh.open(zenoh.Config.from_json5(config))
        except zenoh.ZError:
            return None  # the port of the previous router instance is not free yet

    return poll(try_open, timeout_s=10.0, interval_s=0.05)


def status_seen(watch: Watch, session: zenoh.Session, key: str, since_s: float) -> bool:
    """An ok status reached the monitor since `since_s`: published, or answered to a query.

    Either way counts: the 1 Hz publication alone would measure its period, and a query sent the
    instant the router is back may wait for the daemon's queryable to be routed again.
    """
    if watch.first_status("ok", since_s) is not None:
        return True
    replies = query(session, key, timeout_s=0.2)
    return any(ok and isinstance(m, Status) and m.state == "ok" for ok, m in replies)


@pytest.mark.slow
def test_router_restarting(tmp_path: Path, figures: Figures) -> None:
    """The router the daemon is a client of restarts three times; poses resume within 1 s each.

    The outages last 0.3, 1.3 and 3 s: a reconnect schedule that suits one length can miss another
    (with Zenoh's own retry schedule the 1.3 s outage took 1.28 s to recover from).

    The device never stopped, so the poses after the restart follow on (no discontinuity);
    what was published while no router was up is simply not delivered.
    """
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = open_router(endpoint)
    fake = make_fake("rplidar", link=tmp_path / "lidar", history=64)
    fake.start()
    daemon = Daemon(
        tmp_path,
        "fleet",
        daemon_toml("fleet", port=str(tmp_path / "lidar"), mode="client", connect=[endpoint]),
    )
    keys = robot_keys("fleet")
    monitor = client_session(endpoint)
    watch = Watch(monitor, "robots/fleet/lidarloc/*")
    resume_s: list[float] = []
    status_s: list[float] = []
    try:
        poll(lambda: watch.first_status("ok", 0.0), timeout_s=30.0)
        before = baseline_counts(daemon)
        for outage_s in (0.3, 1.3, 3.0):
            router.close()  # type: ignore[no-untyped-call]
            time.sleep(outage_s)
            router = open_router(endpoint)
            back = time.monotonic()
            first = poll(functools.partial(watch.first_pose, back), timeout_s=10.0)
            resume_s.append(first.t_s - back)
            poll(functools.partial(status_seen, watch, monitor, keys.status, back), timeout_s=3.0)
            status_s.append(time.monotonic() - back)
            assert not first.message.discontinuity  # type: ignore[attr-defined]
        assert status_now(monitor, keys.status).state == "ok"
        assert daemon.alive()
        seqs = [p.message.seq for p in watch.poses()]  # type: ignore[attr-defined]
        assert seqs == sorted(seqs)
        assert max(resume_s) < 1.0, resume_s
        assert max(status_s) < 1.0, status_s
        assert_no_leak(daemon, before)
        figures.add("router restart ×3", "first pose after router back, max", max(resume_s))
        figures.add("router restart ×3", "status (ok) seen after router back, max", max(status_s))
    finally:
        watch.close()
        monitor.close()  # type: ignore[no-untyped-call]
        rc = daemon.stop()
        router.close()  # type: ignore[no-untyped-call]
        fake.stop()
    assert rc == 0, daemon.logs()[-3000:]
    assert not watch.bad
