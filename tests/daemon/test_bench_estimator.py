"""`lidarloc bench estimator`: prints a timing line per input and mode, and with `--stages` the
share of each pipeline step."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from daemon.benchmarks.estimator_bench import STAGES, main


def test_prints_times_and_stage_shares(capsys: pytest.CaptureFixture[str]) -> None:
    """Every input gets a robust timing line with positive median ≤ p99; the stage shares are
    percentages, and extraction and registration take a real part of the time."""
    assert main(["--modes", "robust", "--scans", "5", "--sim-scans", "6", "--stages"]) == 0
    out = capsys.readouterr().out
    timing = re.findall(r"^(.+?)\s+robust\s+(\d+)\s+([\d.]+)\s+([\d.]+)$", out, re.M)
    labels = [label.strip() for label, *_ in timing]
    assert "sim hokuyo (1081 beams, 270°)" in labels
    for _label, n, median, p99 in timing:
        assert int(n) > 0 and 0.0 < float(median) <= float(p99)
    shares = {
        label.strip(): float(v) for label, v in re.findall(r"^  (.+?)\s+([\d.]+) %$", out, re.M)
    }
    assert set(shares) == {label.strip() for _f, _n, label in STAGES}
    assert all(0.0 <= v <= 100.0 for v in shares.values())
    assert shares["line and corner extraction (per scan)"] > 5.0
    assert shares["point-to-line registration"] > 5.0


def test_a_data_folder_that_is_not_there_is_an_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`--data` naming a folder without the logs fails with one line (it used to fall back to
    the default data, or to the simulated input alone, and print figures as if all was well)."""
    assert main(["--data", str(tmp_path / "nonexistent"), "--scans", "2", "--sim-scans", "2"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    (line,) = captured.err.strip().splitlines()
    assert "--data" in line and "nonexistent" in line
