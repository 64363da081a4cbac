"""The 180° spin between bare rack uprights (`racks` scenario), lidar alone: issue 9's target
for turns and spins (0.1° mean per 1 s window, never above 1°), and what it reaches today.

The spin's error was measured to come mostly from the deskew's angular velocity, not from the
association (see docs/spin-deskew.md): a causal constant-velocity guess lags the spin's
1.5 rad/s² by one to two sweeps, which moved the pose at the first beam by up to 0.4° while the
spin speeds up and slows down (0.223° mean). The deskew now carries the velocity to the sweep's
middle by the sustained acceleration (0.178°) and bends the sweep by it (0.156°); with every
beam deskewed by its true pose the same run gives 0.107° mean, the rest being the uprights' 1–4
points per box at 1° beams.
"""

from __future__ import annotations

import numpy as np
import pytest

from daemon.benchmarks.tracking_bench import Run, track_scenario, window_errors
from drivers.sim.scenarios import Scenario, make_scenario

# The scenario runs 1 s still, 26.9 m of aisle, the spin (27.9–31.4 s), then drives back: the
# run stops just after the spin.
_SECONDS = 32.0


@pytest.fixture(scope="module")
def spin() -> tuple[Scenario, Run]:
    scenario = make_scenario("racks")
    return scenario, track_scenario(scenario, "lidar", duration_s=_SECONDS)


def _spin_rotation_deg(scenario: Scenario, run: Run) -> np.ndarray:
    """Rotation errors (degrees) of the 1 s windows lying wholly inside the spin."""
    _, rot, t = window_errors(run, 1.0)
    inside = scenario.mask("spins", t) & scenario.mask("spins", t + 1.0)
    assert inside.sum() >= 20  # the spin lasts 3.4 s: about 24 windows at 10 Hz
    return rot[inside]


def test_racks_spin_does_not_get_worse(spin: tuple[Scenario, Run]) -> None:
    """Today's figure, 0.156° mean (max 0.50°; seeds 0–7: 0.119–0.193°, max ≤ 0.61°; 0.172–0.192°
    on seeds 0–2 before the deskew bent the sweep by its acceleration, 0.195–0.223° before it
    carried its velocity), bounded with margin: a change elsewhere in the estimator must not
    make the spin worse unnoticed."""
    rot = _spin_rotation_deg(*spin)
    print(f"racks spin rotation, 1 s windows: mean {rot.mean():.3f}°, max {rot.max():.3f}°")
    assert rot.mean() <= 0.25
    assert rot.max() <= 0.70


@pytest.mark.xfail(
    strict=True,
    reason="issue 9 not met here: 0.156° mean (0.107° even with a perfect deskew: the "
    "uprights' sampling); see docs/spin-deskew.md",
)
def test_racks_spin_meets_the_issue_9_target(spin: tuple[Scenario, Run]) -> None:
    """Issue 9: lidar-only rotation error in spins at or below 0.1° mean per 1 s window and
    never above 1°. (Strict: when this passes, the mark must go.)"""
    rot = _spin_rotation_deg(*spin)
    assert rot.mean() <= 0.1
    assert rot.max() <= 1.0
