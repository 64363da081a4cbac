"""`lidarloc bench startup`: the daemon's start, to its listener and to its first pose."""

from __future__ import annotations

import json

import pytest
from support import SHIPPED_KERNELS

from daemon.benchmarks.process import DAEMON_UP_S
from daemon.benchmarks.startup_bench import main


def test_prints_the_two_times_of_each_start(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    # The start as shipped: loading the compiled kernels is part of it.
    for name, value in SHIPPED_KERNELS.items():
        monkeypatch.setenv(name, value)
    assert main(["--runs", "2", "--json"]) == 0
    figures = json.loads(capsys.readouterr().out)
    assert figures["runs"] == 2
    listening, first = figures["listening_s"], figures["first_pose_s"]
    # the listener comes before the first pose, both within the benchmark's own deadline (the
    # 2 s target is the benchmark's to show, not a timed test's on a shared machine)
    assert 0.0 < listening["median"] <= listening["max"] < DAEMON_UP_S
    assert 0.0 < first["median"] <= first["max"] < DAEMON_UP_S
    assert listening["median"] < first["median"]


def test_runs_must_be_positive(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--runs", "0"])
    assert exc.value.code == 2
    assert "--runs" in capsys.readouterr().err
