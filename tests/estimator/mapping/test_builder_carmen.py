"""`lidarloc eval --slam` on the first part of the Intel log (the shared data): the optimised
trajectory beats the tracker's own on all relations, and reaches the SLAM figure."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("gtsam", reason="the map extra (lidarloc[map]) is not installed")

from daemon.cli import main


@pytest.mark.data
@pytest.mark.slow
def test_slam_beats_the_tracker_on_all_relations(
    carmen_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = carmen_dir / "intel" / "intel.clf.gz"
    rel = carmen_dir / "intel" / "intel.relations"
    common = ["eval", str(log), "--relations", str(rel), "--json", "--quiet", "--max-scans", "3000"]
    assert main([*common]) == 0
    tracker = json.loads(capsys.readouterr().out)
    assert main([*common, "--slam"]) == 0
    slam = json.loads(capsys.readouterr().out)
    print(tracker["all"]["trans_m"], slam["all"]["trans_m"], slam["slam"])
    assert slam["all"]["n"] == tracker["all"]["n"] > 500
    assert slam["slam"]["closures_kept"] > 100
    # Loops closed: all relations about as good as the local ones, far below the drift.
    assert slam["all"]["trans_m"]["mean"] <= 0.025
    assert slam["all"]["rot_deg"]["mean"] <= 0.3
    assert slam["all"]["trans_m"]["mean"] < 0.2 * tracker["all"]["trans_m"]["mean"]
    assert slam["local"]["trans_m"]["mean"] <= 1.2 * tracker["local"]["trans_m"]["mean"]


@pytest.mark.data
@pytest.mark.slow
def test_aces_corridor_loops_close(carmen_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """ACES: corridors only, and a 3 s gap in the log while the robot turns on the spot (the
    tracker comes out of it 61° off). Corridor closures, kept with their axis free, close the
    loops through the gap: no relation folds (today's 44 m / 56° before they were admitted),
    and all relations are about as good as the local ones."""
    log = carmen_dir / "aces" / "aces.clf.gz"
    rel = carmen_dir / "aces" / "aces.relations"
    assert main(["eval", str(log), "--relations", str(rel), "--json", "--quiet", "--slam"]) == 0
    slam = json.loads(capsys.readouterr().out)
    print(slam["all"], slam["slam"])
    assert slam["all"]["n"] == 1279
    assert slam["all"]["trans_m"]["max"] <= 3.0
    assert slam["all"]["trans_m"]["mean"] <= 0.075
    assert slam["all"]["rot_deg"]["mean"] <= 0.45
    assert slam["all"]["trans_m"]["mean"] <= 2.0 * slam["local"]["trans_m"]["mean"]
