"""The short soak: `lidarloc bench soak` with 2 000 scans, as the CI version of the long run.

The full run (`lidarloc bench soak`, 100 000 scans) prints the figures for the README; this one
checks the same accounting on a short run: every revolution written is assembled, every assembled
scan is either superseded (the latest-only policy) or published as a pose, every pose arrives and
decodes to finite numbers, and the daemon's memory does not grow beyond a loose bound.
"""

from __future__ import annotations

import pytest
from reliability_support import Figures

from daemon.benchmarks.soak_bench import run_soak

SCANS = 2000
GROWTH_BOUND_MB = 20.0  # loose: a short run still sees allocator and import-cache warm-up


@pytest.mark.slow
def test_short_soak_loses_nothing_beyond_the_policy(figures: Figures) -> None:
    """2 000 back-to-back revolutions: no unexplained drop, no bad payload, bounded memory."""
    result = run_soak(SCANS, distinct=50, warmup=0.2, sample_s=0.25, timeout_s=120.0)

    assert result.scans_sent == SCANS
    assert result.scans_assembled == SCANS
    assert result.device_opens == 1 and result.frames_bad == 0
    assert result.poses_published > 0
    assert result.superseded + result.poses_published >= SCANS - 1
    assert result.unexplained_drops == 0, result.as_dict()["drops_beyond_policy"]
    assert result.bad_payloads == 0
    assert len(result.rss_samples) >= 3
    assert result.growth_mb < GROWTH_BOUND_MB, result.as_dict()["rss_mb"]
    figures.add(
        "soak 2 000 scans",
        "scans assembled per second",
        result.scans_assembled / result.elapsed_s,
        "1/s",
    )
    figures.add("soak 2 000 scans", "RSS growth after warm-up", result.growth_mb, "MB")
