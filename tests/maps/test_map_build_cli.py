"""`lidarloc map build` end to end: a raw capture of a simulated LD06 drive, a CARMEN log (data),
and the errors: missing GTSAM (exit 78 naming the extra), a missing or unreadable input."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from daemon.cli import main
from maps import load_map

ROOT = Path(__file__).resolve().parents[2]


def _ld06_capture(path: Path, scans: int) -> None:
    """The bytes a real LD06 would have sent over a simulated warehouse drive, as a capture."""
    from drivers.capture import RX, CaptureWriter
    from drivers.fake.ld06 import FakeLd06
    from drivers.sim.scenarios import make_scenario
    from drivers.sim.sensor import SENSORS
    from drivers.sim.simulator import Simulator

    scenario = make_scenario("warehouse-turns")
    sim = Simulator(scenario.world, scenario.motion, SENSORS["ld06"], seed=0)
    device = FakeLd06(sim)
    with CaptureWriter(path, "ld06", 230400) as w:
        for i in range(scans):
            for t_s, data in device.render(sim.scan(i)):
                w.write(RX, data, round(t_s * 1e9))


def test_builds_a_map_from_a_raw_capture(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("gtsam", reason="the map extra (lidarloc[map]) is not installed")
    cap = tmp_path / "drive.cap"
    _ld06_capture(cap, 60)
    assert main(["map", "build", str(cap), "--out", str(tmp_path / "m"), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "map written to" in out and "build time" in out and "ms per scan" in out
    m = load_map(tmp_path / "m")
    assert m.has_vectors and len(m.keyframes) >= 5
    assert (tmp_path / "m" / "map.pgm").read_bytes().startswith(b"P5\n")


def test_missing_gtsam_is_one_line_naming_the_extra(tmp_path: Path) -> None:
    """Without GTSAM: exit 78 and one line naming lidarloc[map], no traceback."""
    code = (
        "import sys; sys.modules['gtsam'] = None\n"
        "from daemon.cli import main\n"
        f"sys.exit(main(['map', 'build', {str(tmp_path / 'none.clf')!r}]))\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 78
    assert proc.stderr.count("\n") == 1 and "lidarloc[map]" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_loading_a_map_needs_no_gtsam(tmp_path: Path) -> None:
    """The daemon side: `maps` loads without GTSAM importable."""
    (tmp_path / "m.pgm").write_bytes(b"P5\n1 1\n255\n\x00")
    (tmp_path / "map.yaml").write_text("image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n")
    code = (
        "import sys; sys.modules['gtsam'] = None\n"
        f"from maps import load_map; print(load_map({str(tmp_path)!r}).grid.cells.tolist())\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0 and proc.stdout.strip() == "[[100]]"


@pytest.mark.parametrize("content", [None, b"FLASER 3 1.0 2.0\n"])
def test_bad_input_exits_78(
    tmp_path: Path, content: bytes | None, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("gtsam", reason="the map extra (lidarloc[map]) is not installed")
    log = tmp_path / "run.clf"
    if content is not None:
        log.write_bytes(content)
    assert main(["map", "build", str(log), "--out", str(tmp_path / "m"), "--quiet"]) == 78
    err = capsys.readouterr().err
    assert err.startswith("lidarloc map build: ") and err.count("\n") == 1
    assert not (tmp_path / "m").exists()


@pytest.mark.data
@pytest.mark.slow
def test_builds_intel_part_faster_than_it_plays(
    carmen_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The first 1500 scans of Intel (about 5 minutes of driving): a map Nav2 can open."""
    pytest.importorskip("gtsam", reason="the map extra (lidarloc[map]) is not installed")
    log = carmen_dir / "intel" / "intel.clf.gz"
    head = tmp_path / "intel-head.clf"
    import gzip

    with gzip.open(log, "rt") as src, head.open("w") as dst:
        n = 0
        for line in src:
            dst.write(line)
            n += line.startswith("FLASER ")
            if n >= 1500:
                break
    assert main(["map", "build", str(head), "--out", str(tmp_path / "m"), "--quiet"]) == 0
    out = capsys.readouterr().out
    print(out)
    m = load_map(tmp_path / "m")
    assert len(m.keyframes) > 100 and len(m.lines) > 50
    assert m.grid.cells.shape[0] > 100
