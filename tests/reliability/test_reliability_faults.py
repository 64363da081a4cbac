"""Faults injected while one daemon runs on a fake RPLIDAR: stalls, unplugs, bad subscribers.

One daemon serves the module (tests run in file order). Every test measures from outside, over
Zenoh: how soon `status` shows the fault, how soon poses resume once the device is back, that the
first pose after a gap carries `discontinuity`, and that threads and file descriptors come back to
their level before the fault (margins in reliability_support). The rig's teardown checks that no
payload was undecodable or held a non-finite number and that the daemon exits 0.
"""

from __future__ import annotations

import functools
import signal
import subprocess
import sys
import time

import pytest
from reliability_support import (
    ROOT,
    Figures,
    Received,
    Rig,
    assert_no_leak,
    baseline_counts,
    gaps_s,
    percentile,
    poll,
    silent_jumps,
    status_now,
)

SCAN_PERIOD_S = 0.1  # the fake RPLIDAR's 10 Hz


def wait_ok(rig: Rig, since_s: float, timeout_s: float = 5.0) -> Received:
    return poll(lambda: rig.watch.first_status("ok", since_s), timeout_s=timeout_s)


class TestDeviceFaults:
    def test_stall_of_two_seconds(self, rig: Rig, figures: Figures) -> None:
        """A 2 s silence: degraded within 1 s, poses within 1 s of its end, the first flagged."""
        wait_ok(rig, 0.0)
        before = baseline_counts(rig.daemon)
        stalled = time.monotonic()
        rig.fake.stall(2.0)
        resumed = stalled + 2.0
        degraded = poll(lambda: rig.watch.first_status("degraded", stalled), timeout_s=3.0)
        first = poll(lambda: rig.watch.first_pose(resumed), timeout_s=5.0)
        ok = wait_ok(rig, first.t_s)

        assert degraded.t_s - stalled < 1.0
        assert first.t_s - resumed < 1.0
        assert first.message.discontinuity  # type: ignore[attr-defined]
        assert ok.t_s - resumed < 1.5
        assert rig.daemon.alive()
        assert_no_leak(rig.daemon, before)
        figures.add("stall 2 s", "status degraded after stall start", degraded.t_s - stalled)
        figures.add("stall 2 s", "first pose after stall end", first.t_s - resumed)
        figures.add("stall 2 s", "status ok after stall end", ok.t_s - resumed)

    def test_unplug_and_replug_five_times(self, rig: Rig, figures: Figures) -> None:
        """Five unplug/replug cycles: no_device within 1 s, poses within 1 s of each replug.

        A thread or fd leaked per reconnect would show as +5, beyond the settled margin of 2.
        """
        wait_ok(rig, 0.0)
        before = baseline_counts(rig.daemon)
        opens_before = status_now(rig.client, rig.keys.status).counters.device_opens
        to_no_device: list[float] = []
        to_pose: list[float] = []
        for _ in range(5):
            unplugged = time.monotonic()
            rig.fake.unplug()
            no_device = poll(
                functools.partial(rig.watch.first_status, "no_device", unplugged), timeout_s=3.0
            )
            to_no_device.append(no_device.t_s - unplugged)
            time.sleep(0.3)  # unplugged over a few reconnect attempts
            replugged = time.monotonic()
            rig.fake.replug()
            first = poll(functools.partial(rig.watch.first_pose, replugged), timeout_s=5.0)
            to_pose.append(first.t_s - replugged)
            assert first.message.discontinuity  # type: ignore[attr-defined]
            wait_ok(rig, first.t_s)
        status = status_now(rig.client, rig.keys.status)

        assert max(to_no_device) < 1.0, to_no_device
        assert max(to_pose) < 1.0, to_pose
        assert status.state == "ok"
        assert status.counters.device_opens == opens_before + 5
        assert_no_leak(rig.daemon, before)
        figures.add("unplug/replug ×5", "status no_device after unplug, max", max(to_no_device))
        figures.add("unplug/replug ×5", "first pose after replug, median", sorted(to_pose)[2])
        figures.add("unplug/replug ×5", "first pose after replug, max", max(to_pose))


SLOW_SUBSCRIBER = """
import json, sys, time, zenoh
from daemon.zenoh_session import loopback_defaults
cfg = zenoh.Config.from_json5(json.dumps(loopback_defaults("client", connect=[sys.argv[1]])))
session = zenoh.open(cfg)
sub = session.declare_subscriber(sys.argv[2], lambda sample: time.sleep(0.5))  # slow
print("subscribed", flush=True)
while True:
    time.sleep(1)
"""


class TestSubscriberFaults:
    def test_slow_frozen_and_vanishing_subscriber(self, rig: Rig, figures: Figures) -> None:
        """A subscriber that is slow, then frozen (SIGSTOP), then killed does not disturb the rest.

        Meanwhile another subscriber's pose stream keeps the scan period (p99 gap < 3 × 0.1 s),
        the daemon stays ok and drops no scans, and once the bad one is gone its connection's
        thread and fd are released.
        """
        wait_ok(rig, 0.0)
        before = baseline_counts(rig.daemon)
        dropped_before = status_now(rig.client, rig.keys.status).counters.dropped
        sub = subprocess.Popen(
            [sys.executable, "-c", SLOW_SUBSCRIBER, rig.endpoint, rig.keys.all],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            text=True,
        )
        try:
            assert sub.stdout is not None and sub.stdout.readline().strip() == "subscribed"
            poll(lambda: rig.daemon.fds() > before[1], timeout_s=5.0)  # its link is counted
            since = time.monotonic()
            time.sleep(2.0)  # slow: 0.5 s per sample, 20 samples/s arrive
            sub.send_signal(signal.SIGSTOP)  # frozen: its socket buffers fill up
            time.sleep(3.0)
            sub.kill()  # gone without a goodbye
            sub.wait(5.0)
            time.sleep(1.0)
        finally:
            if sub.poll() is None:
                sub.kill()
                sub.wait(5.0)
        poses = rig.watch.poses(since)
        gaps = gaps_s(poses)
        status = status_now(rig.client, rig.keys.status)

        assert rig.daemon.alive()
        assert len(poses) > 50
        assert percentile(gaps, 0.99) < 3 * SCAN_PERIOD_S
        assert all(s.message.state == "ok" for s in rig.watch.statuses(since))  # type: ignore[attr-defined]
        assert status.counters.dropped - dropped_before <= 2
        after = assert_no_leak(rig.daemon, before, timeout_s=10.0)
        figures.add(
            "slow/frozen/killed subscriber",
            "other subscriber's pose gap p99",
            percentile(gaps, 0.99),
        )
        figures.add("slow/frozen/killed subscriber", "other subscriber's pose gap max", max(gaps))
        figures.add(
            "slow/frozen/killed subscriber",
            "fds released after kill (count)",
            float(after[1] - before[1]),
            "fd",
        )

    def test_stream_never_jumped_silently(self, rig: Rig) -> None:
        """Over the whole module, every jump in the pose stream carries the discontinuity flag."""
        poses = rig.watch.poses()
        assert len(poses) > 50
        assert silent_jumps(poses) == []
        seqs = [p.message.seq for p in poses]  # type: ignore[attr-defined]
        assert seqs == sorted(seqs)


@pytest.fixture(autouse=True)
def _daemon_alive(rig: Rig) -> None:
    assert rig.daemon.alive(), rig.daemon.logs()[-3000:]
