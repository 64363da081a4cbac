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
