"""`lidarloc eval`: the whole offline path, on a log the simulator writes and on a real excerpt."""

from __future__ import annotations

import itertools
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
from sick_models import LMS_INTERLACED, SICK
from support import cli_in_process

from drivers.sim.sensor import SensorModel
from drivers.sim.simulator import Simulator
from drivers.sim.trajectory import default_trajectory
from drivers.sim.world import default_warehouse
from estimator.types import Pose2


def write_sim_log(
    tmp_path: Path,
    n_scans: int,
    *,
    odometry: bool = False,
    sensor: SensorModel = SICK,
    every: int = 1,
    drift: bool = False,
) -> tuple[Path, Path]:
    """A FLASER log of the simulated warehouse (every `every`-th revolution of `sensor`) and
    relations between consecutive truth poses (with `drift`, also from the first to each
    other, to score the drift over the run); with `odometry`, the
    true poses stand in for the wheel odometry. Each scan is stamped, and its truth taken, at
    its beams' mean time, as `eval --sweep-s` reads a stamp."""
    sim = Simulator(default_warehouse(), default_trajectory(), sensor, seed=3)
    middle_s = float(sensor.beam_offsets_s().mean()) if every > 1 else 0.0
    log, rel = tmp_path / "sim.clf", tmp_path / "sim.relations"
    truth: list[tuple[float, Pose2]] = []
    with log.open("w") as f:
        f.write("# simulated SICK log written by tests/daemon/test_eval.py\n")
        for i in range(n_scans):
            s = sim.scan(i * every)
            ranges = [r if v else 81.83 for r, v in zip(s.ranges_m.tolist(), s.valid, strict=True)]
            stamp = 1000.0 + s.start_s + middle_s
            t = sim.truth_laser_pose(s.start_s + middle_s)
            # The estimator reads the log's odometry only with `eval --odometry`.
            odo = f"{t.x_m} {t.y_m} {t.theta_rad} " * 2 if odometry else "0 0 0 0 0 0 "
            f.write(f"FLASER {len(ranges)} {' '.join(f'{r:.2f}' for r in ranges)} {odo}")
            f.write(f"{stamp:.6f} sim {s.start_s:.6f}\n")
            truth.append((stamp, t))
    pairs = list(itertools.pairwise(truth))
    if drift:
        pairs += [(truth[0], later) for later in truth[2:]]
    with rel.open("w") as f:
        for (t1, p1), (t2, p2) in pairs:
            d = p1.between(p2)
            f.write(f"{t1:.6f} {t2:.6f} {d.x_m:.6f} {d.y_m:.6f} 0 0 0 {d.theta_rad:.6f}\n")
    return log, rel


def in_process(*args: str) -> subprocess.CompletedProcess[str]:
    """`lidarloc eval ARGS --quiet` in this process (one test below runs the real one)."""
    return cli_in_process("eval", *args, "--quiet")


def run_eval(*args: str) -> dict[str, object]:
    done = in_process(*args, "--json")
    assert done.returncode == 0, done.stderr
    result: dict[str, object] = json.loads(done.stdout)
    return result


class TestEvalOnSimulatedLog:
    def test_robust_mode_tracks_the_simulated_truth(self, tmp_path: Path) -> None:
        """On a simulated SICK log, robust mode's local errors are a few mm and tenths of a degree,
        and the JSON carries the contract's fields."""
        log, rel = write_sim_log(tmp_path, 150)
        out = tmp_path / "traj.txt"
        r = run_eval(str(log), "--relations", str(rel), "--out", str(out))
        assert r["scans"] == 150 and r["mode"] == "robust"
        local = r["local"]
        assert isinstance(local, dict) and local["n"] == 149
        assert local["trans_m"]["mean"] < 0.02
        assert local["rot_deg"]["mean"] < 0.3
        assert set(r["time_ms"]) >= {"median", "p99"}  # type: ignore[arg-type]
        # The thread's CPU time per scan: positive, and (one thread) not above the wall clock's
        # beyond the two clocks' granularity.
        cpu, wall = r["cpu_ms"], r["time_ms"]
        assert 0.0 < cpu["median"] <= wall["median"] + 0.05  # type: ignore[index]
        assert cpu["p99"] <= wall["p99"] + 0.05  # type: ignore[index]
        assert len(out.read_text().splitlines()) == 151  # header + one line per scan

    def test_odometry_prior_is_used_when_asked(self, tmp_path: Path) -> None:
        """With `--odometry` the log's odometry (here the truth) predicts each scan; the JSON
        says so, the local errors stay small, and the odometry itself scores ~0."""
        log, rel = write_sim_log(tmp_path, 60, odometry=True)
        r = run_eval(str(log), "--relations", str(rel), "--odometry")
        assert r["odometry_fused"] is True and r["scans"] == 60
        local = r["local"]
        assert local["trans_m"]["mean"] < 0.02 and local["rot_deg"]["mean"] < 0.3  # type: ignore[index]
        assert r["odometry"]["local"]["trans_m"]["mean"] < 1e-3  # type: ignore[index]
        assert run_eval(str(log), "--relations", str(rel))["odometry_fused"] is False

    def test_paper_mode_runs_and_stays_finite(self, tmp_path: Path) -> None:
        """Paper mode runs the same log to the end and scores finite numbers."""
        log, rel = write_sim_log(tmp_path, 40)
        r = run_eval(str(log), "--relations", str(rel), "--mode", "paper")
        assert r["mode"] == "paper" and r["scans"] == 40
        assert math.isfinite(r["all"]["trans_m"]["mean"])  # type: ignore[index]

    def test_interlaced_sweeps_timed_beat_the_instant_scan(self, tmp_path: Path) -> None:
        """A SICK at 0.5° interleaves two sweeps 13.3 ms apart, so a turning robot sees its
        odd beams shifted from its even ones. Told so (`--sweep-s`, `--interlace 2`), eval
        deskews each beam and tracks the simulated truth better, locally and over the run."""
        log, rel = write_sim_log(tmp_path, 150, sensor=LMS_INTERLACED, every=15, drift=True)
        sweep_s = LMS_INTERLACED.n_beams * LMS_INTERLACED.beam_period_s
        instant = run_eval(str(log), "--relations", str(rel))
        timed = run_eval(
            str(log), "--relations", str(rel), "--sweep-s", f"{sweep_s}", "--interlace", "2"
        )
        assert timed["sweep_s"] == pytest.approx(sweep_s) and timed["interlace"] == 2
        for block, key in (("local", "rot_deg"), ("all", "trans_m"), ("all", "rot_deg")):
            assert timed[block][key]["mean"] < 0.9 * instant[block][key]["mean"]  # type: ignore[index]

    def test_bad_timing_options_exit_2(self, tmp_path: Path) -> None:
        """--interlace without a sweep time, or below 1, is refused with one line."""
        log, rel = write_sim_log(tmp_path, 2)
        for args in (["--interlace", "2"], ["--interlace", "0", "--sweep-s", "0.01"]):
            proc = in_process(str(log), "--relations", str(rel), *args)
            assert proc.returncode == 2, args
            assert "--interlace" in proc.stderr and "Traceback" not in proc.stderr

    def test_missing_file_is_a_clear_error(self, tmp_path: Path) -> None:
        """A missing log exits non-zero with one line naming it, no traceback."""
        rel = tmp_path / "r.relations"
        rel.write_text("1 2 0 0 0 0 0 0\n")
        proc = subprocess.run(
            [
                sys.executable,
                "-m",
                "daemon",
                "eval",
                str(tmp_path / "nope.clf"),
                "--relations",
                str(rel),
            ],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert proc.returncode == 1
        assert "nope.clf" in proc.stderr and "Traceback" not in proc.stderr


def test_a_malformed_line_is_skipped_and_said(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A log with a broken line scores exactly as the log without it, and says so in one
    warning line (and in the JSON); a log of nothing but broken lines is an error naming them."""
    from daemon.cli import main

    log, rel = write_sim_log(tmp_path, 12)
    lines = log.read_text().splitlines(keepends=True)
    broken = tmp_path / "broken.clf"
    broken.write_text("".join(lines[:6]) + lines[6][:300] + "\n" + "".join(lines[7:]))
    without = tmp_path / "without.clf"
    without.write_text("".join(lines[:6] + lines[7:]))

    assert main(["eval", str(without), "--relations", str(rel), "--json", "--quiet"]) == 0
    clean = json.loads(capsys.readouterr().out)
    assert main(["eval", str(broken), "--relations", str(rel), "--json", "--quiet"]) == 0
    out, err = capsys.readouterr()
    result = json.loads(out)
    assert err.startswith(f"lidarloc eval: warning: 1 malformed line skipped (first: {broken}:7:")
    assert err.count("\n") == 1
    assert result["skipped"]["lines"] == 1 and result["scans"] == clean["scans"] == 11
    assert result["local"] == clean["local"] and result["all"] == clean["all"]

    only_bad = tmp_path / "only-bad.clf"
    only_bad.write_text(lines[6][:300] + "\n")
    assert main(["eval", str(only_bad), "--out", str(tmp_path / "t.txt"), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert (
        err.startswith(f"lidarloc eval: {only_bad}: 1 malformed line skipped")
        and err.count("\n") == 1
    )


def shifted(relation: str, dt_s: float) -> str:
    """A relations line with both stamps moved by `dt_s`."""
    t1, t2, *rest = relation.split()
    return " ".join([f"{float(t1) + dt_s:.6f}", f"{float(t2) + dt_s:.6f}", *rest])


def eval_proc(*args: str) -> subprocess.CompletedProcess[str]:
    return in_process(*args)


class TestEvalRelations:
    def test_another_logs_relations_are_an_error(self, tmp_path: Path) -> None:
        """Relations of another log (here: the same route, stamped 500 s later) fall on none of
        the scans: exit 1 with one line saying so, not a score of zeros."""
        log, rel = write_sim_log(tmp_path, 20)
        other = tmp_path / "other.relations"
        other.write_text(
            "".join(shifted(line, 500.0) + "\n" for line in rel.read_text().splitlines())
        )
        proc = eval_proc(str(log), "--relations", str(other))
        assert proc.returncode == 1, proc.stdout
        (line,) = proc.stderr.strip().splitlines()
        assert "other.relations" in line and "none of its 19 relations" in line

    def test_relations_mostly_between_other_scans_are_an_error(self, tmp_path: Path) -> None:
        """Relations inside the log's time span but mostly not on its scans (a log recorded at
        the same hour) are refused: fewer than half name two of its scans."""
        log, rel = write_sim_log(tmp_path, 20)
        lines = rel.read_text().splitlines()
        # 13 ms: between two scans of the 5 Hz sensor, far beyond the stamps' tolerance.
        mixed = tmp_path / "mixed.relations"
        mixed.write_text("\n".join([shifted(x, 0.013) for x in lines[:15]] + lines[15:]) + "\n")
        proc = eval_proc(str(log), "--relations", str(mixed))
        assert proc.returncode == 1, proc.stdout
        assert "only 4 of its" in proc.stderr and "Traceback" not in proc.stderr
        # The log's own relations, and a part of the log read (--max-scans), pass.
        assert eval_proc(str(log), "--relations", str(rel), "--max-scans", "8").returncode == 0

    def test_out_alone_writes_the_trajectory(self, tmp_path: Path) -> None:
        """Without --relations, --out writes the trajectory and nothing is scored."""
        log, _rel = write_sim_log(tmp_path, 12)
        out = tmp_path / "traj.txt"
        proc = eval_proc(str(log), "--out", str(out), "--json")
        assert proc.returncode == 0, proc.stderr
        result = json.loads(proc.stdout)
        assert result["scans"] == 12 and "local" not in result and result["out"] == str(out)
        assert len(out.read_text().splitlines()) == 13
        table = eval_proc(str(log), "--out", str(out))
        assert table.returncode == 0 and "trajectory written to" in table.stdout

    def test_neither_relations_nor_out_says_what_to_do(self, tmp_path: Path) -> None:
        """With nothing to score and nothing to write, eval says which options to give."""
        log, _rel = write_sim_log(tmp_path, 2)
        proc = eval_proc(str(log))
        assert proc.returncode == 2
        (line,) = proc.stderr.strip().splitlines()
        assert "--relations" in line and "--out" in line


@pytest.mark.data
class TestEvalOnRealLog:
    def test_another_logs_relations_are_refused(self, carmen_dir: Path) -> None:
        """`eval aces.clf.gz --relations intel.relations` exits 1 (it used to print zeros)."""
        proc = eval_proc(
            str(carmen_dir / "aces" / "aces.clf.gz"),
            "--relations",
            str(carmen_dir / "intel" / "intel.relations"),
            "--max-scans",
            "100",
        )
        assert proc.returncode == 1 and "intel.relations" in proc.stderr

    def test_intel_excerpt_beats_wheel_odometry_rotation(self, carmen_dir: Path) -> None:
        """On the first 1500 Intel scans, robust mode's local rotation error is below the log's
        own wheel odometry (which the estimator never sees)."""
        d = carmen_dir / "intel"
        r = run_eval(
            str(d / "intel.clf.gz"),
            "--relations",
            str(d / "intel.relations"),
            "--max-scans",
            "1500",
        )
        local, odo = r["local"], r["odometry"]["local"]  # type: ignore[index]
        assert local["n"] > 50 and local["n"] == odo["n"]
        assert local["rot_deg"]["mean"] < 0.6 * odo["rot_deg"]["mean"]
        assert local["trans_m"]["mean"] < 0.03
