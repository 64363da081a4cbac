"""The short soak with odometry flowing: the CI version of `lidarloc bench soak --scans 1000000`.

The million-scan run (figures in docs/reliability.md) feeds the daemon wheel odometry at 50 Hz
the whole time and samples its memory, descriptors and threads. This runs the same code for
2 000 scans and checks what must hold at any length: every revolution written is assembled,
every assembled scan is superseded or posed, every odometry sample published reaches the
daemon's odometry input and is accepted, and descriptors and threads stay flat.
"""

from __future__ import annotations

import pytest
from reliability_support import Figures

from daemon.benchmarks.soak_bench import run_soak

SCANS = 2000
# Poses are published with Zenoh's DROP congestion control (a slow subscriber must never stall
# the worker), so a subscriber starved of CPU on a loaded machine may miss a few; the daemon
# itself must lose nothing.
TRANSPORT_SLACK = 0.05


@pytest.mark.slow
def test_short_soak_with_odometry_keeps_descriptors_flat(figures: Figures) -> None:
    result = run_soak(SCANS, distinct=50, warmup=0.2, sample_s=0.2, timeout_s=120.0, odometry_hz=50)

    assert result.scans_sent == SCANS and result.scans_assembled == SCANS
    assert result.lost_before_assembly == 0 and result.lost_in_daemon == 0
    assert result.lost_in_transport <= TRANSPORT_SLACK * result.poses_published
    assert result.bad_payloads == 0 and result.frames_bad == 0
    odometry = result.odometry
    assert result.odometry_sent > 0
    # every sample the base put reached the daemon (one publisher, one subscriber, loopback)
    # and passed the input's checks (finite, in order, within the speed limits, clock aligned)
    assert odometry["received"] >= result.odometry_sent - 2  # the last ones may be in flight
    assert odometry["accepted"] == odometry["received"] and odometry["dropped"] == 0
    assert odometry["state"] in ("ok", "stale")  # stale: the base stopped before the query
    assert len(result.fd_samples) >= 3
    assert result.fds_final - result.fds_warm <= 1, result.as_dict()["descriptors_over_time"]
    low, high = result.threads_range
    assert high - low <= 1, (low, high)
    figures.add("soak 2 000 scans, odometry", "odometry samples accepted", odometry["accepted"], "")
    figures.add(
        "soak 2 000 scans, odometry", "descriptor growth", result.fds_final - result.fds_warm, ""
    )
