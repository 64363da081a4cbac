"""`lidarloc eval LOG --map DIR [--initial x,y,theta]`: a simulated log localised in the map of
its warehouse (saved and loaded as a real map folder), scored on its relations."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
from sick_models import SICK
from support import cli_in_process

from daemon.benchmarks.localise_bench import warehouse_map
from drivers.sim.simulator import Simulator
from drivers.sim.trajectory import default_trajectory
from drivers.sim.world import default_warehouse
from maps import save_map

N_SCANS = 80  # 16 s of the 5 Hz SICK
# Each beam's time (stamped at the first beam, as the simulator's truth is).
SWEEP = ("--sweep-s", f"{float(SICK.beam_offsets_s()[-1]):.6f}", "--stamp", "first")


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    """A FLASER log of the default loop, its scan-to-scan relations, and the map folder."""
    d = tmp_path_factory.mktemp("evalmap")
    save_map(d / "map", warehouse_map(0))
    sim = Simulator(default_warehouse(), default_trajectory(), SICK, seed=3)
    log, rel = d / "sim.clf", d / "sim.relations"
    prev = None
    with log.open("w") as f, rel.open("w") as r:
        for i in range(N_SCANS):
            s = sim.scan(i)
            ranges = [x if v else 81.83 for x, v in zip(s.ranges_m.tolist(), s.valid, strict=True)]
            stamp = 1000.0 + s.start_s
            f.write(f"FLASER {len(ranges)} {' '.join(f'{x:.2f}' for x in ranges)} ")
            f.write(f"0 0 0 0 0 0 {stamp:.6f} sim {s.start_s:.6f}\n")
            if prev is not None:
                dp = prev[1].between(s.truth)
                r.write(f"{prev[0]:.6f} {stamp:.6f} {dp.x_m:.6f} {dp.y_m:.6f} 0 0 0 ")
                r.write(f"{dp.theta_rad:.6f}\n")
            prev = (stamp, s.truth)
    return log, rel, d / "map"


def _eval(*args: str) -> subprocess.CompletedProcess[str]:
    """`lidarloc eval ARGS` in this process (the CLI's exit codes and lines, see support.cli)."""
    return cli_in_process("eval", *args, *SWEEP)


def test_global_localisation_of_a_log(files: tuple[Path, Path, Path]) -> None:
    """No initial pose: locked within 2 s, localized nearly throughout, relations within
    centimetres, the map-frame trajectory written."""
    log, rel, map_dir = files
    out = map_dir.parent / "traj.txt"
    args = ("--relations", str(rel), "--map", str(map_dir), "--out", str(out), "--json")
    proc = _eval(str(log), *args)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert result["first_localized_s"] <= 2.0
    assert result["localized_share"] >= 0.9
    assert result["all"]["trans_m"]["mean"] <= 0.02
    assert result["all_localized"]["trans_m"]["mean"] <= 0.02
    rows = [line.split() for line in out.read_text().splitlines() if not line.startswith("#")]
    assert len(rows) == N_SCANS
    # The last pose is in the map frame: where the robot truly is.
    last = Simulator(default_warehouse(), default_trajectory(), SICK, seed=3).scan(N_SCANS - 1)
    x, y = float(rows[-1][1]), float(rows[-1][2])
    assert abs(x - last.truth.x_m) < 0.05 and abs(y - last.truth.y_m) < 0.05


@pytest.mark.parametrize(
    ("initial", "verdict"), [("12.609,9.1,0.0", "accepted"), ("20.0,3.0,1.0", "refused")]
)
def test_an_initial_pose_is_checked(
    files: tuple[Path, Path, Path], initial: str, verdict: str
) -> None:
    """The true first pose is accepted; a wrong one is refused, and the log is localised
    anyway."""
    log, rel, map_dir = files
    proc = _eval(
        str(log), "--relations", str(rel), "--map", str(map_dir), "--initial", initial, "--json"
    )
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert result["hint"] == verdict
    assert result["localized_share"] >= 0.9


def test_bad_map_and_bad_initial_are_clear_errors(
    files: tuple[Path, Path, Path], tmp_path: Path
) -> None:
    """A missing map or a broken YAML: exit 78 with one line; a malformed --initial, or one
    without --map: exit 2. No traceback in any."""
    log, rel, map_dir = files
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "map.yaml").write_text("image: nothing.pgm\nresolution: [\n")
    for args, code in (
        (["--map", str(tmp_path / "none")], 78),
        (["--map", str(broken)], 78),
        (["--map", str(map_dir), "--initial", "1,2"], 2),
        (["--map", str(map_dir), "--initial", "1,nan,0"], 2),
        (["--initial", "1,2,3"], 2),
    ):
        proc = _eval(str(log), "--relations", str(rel), *args)
        assert proc.returncode == code, (args, proc.stderr)
        assert "Traceback" not in proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
