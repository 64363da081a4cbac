"""`lidarloc plot`: the pictures hold what the estimator found in the scan given, the trajectory
error is the real one, maps are drawn from their layers, and a missing extra says which."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("matplotlib", reason="lidarloc[plot] is not installed")

from daemon.plots.draw import COLORS, draw_map, draw_scan, draw_trajectory, image_pixels
from daemon.plots.found import Found, Replay
from daemon.plots.source import iter_source
from estimator import make_estimator
from estimator.mapping.model import FREE, OCCUPIED, UNKNOWN, Map, OccupancyGrid

ROOT = Path(__file__).resolve().parents[2]
SIM = "sim:warehouse-turns"
SIM_SCAN = 94  # a scan of that route with three corners matched against the keyframe


def _rgb(hex_color: str) -> np.ndarray:
    return np.array([int(hex_color[i : i + 2], 16) / 255.0 for i in (1, 3, 5)])


def pixels_near(path: Path, hex_color: str, tol: float = 0.06) -> int:
    """How many pixels of the PNG are within `tol` of the colour (each channel)."""
    img = image_pixels(path)[..., :3]
    return int(np.all(np.abs(img - _rgb(hex_color)) <= tol, axis=-1).sum())


def not_blank(path: Path) -> bool:
    img = image_pixels(path)[..., :3]
    return bool(img.std() > 0.05 and (img.min(axis=-1) < 0.5).mean() > 0.005)


def cli(*args: str, **kwargs: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "daemon", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        **kwargs,  # type: ignore[call-overload]
    )


@pytest.fixture(scope="module")
def sim_found() -> Found:
    """Scan SIM_SCAN of the simulated route as the robust estimator saw it."""
    found = None
    with Replay("robust") as replay:
        for k, item in enumerate(iter_source(SIM, limit=SIM_SCAN + 1)):
            found = replay.step(item.scan, detail=k == SIM_SCAN)
    assert found is not None
    return found


def run_cli(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    """`lidarloc ARGS` in this process: (exit code, stdout, stderr)."""
    from daemon.cli import main

    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def test_scan_picture_draws_that_scans_lines_and_corners(sim_found: Found, tmp_path: Path) -> None:
    found = sim_found
    assert found.index == SIM_SCAN
    # The same scans through an estimator nobody taps: the corners drawn are scan N's own.
    plain = make_estimator("robust")
    for item in iter_source(SIM, limit=SIM_SCAN + 1):
        estimate = plain.update(item.scan)
        plain.finish()
    assert len(found.corners) == estimate.corners_seen
    assert int(found.matched.sum()) == estimate.corners_matched >= 2
    assert found.pose == estimate.pose  # the tap changed nothing in the run

    drawn = draw_scan(found, tmp_path / "scan.png", title="sim scan")
    assert drawn.path.stat().st_size > 10_000
    w, h = drawn.size_px
    assert w == 1800 and 360 <= h <= 900
    assert image_pixels(drawn.path).shape[:2] == (h, w)
    assert not_blank(drawn.path)
    assert drawn.counts["lines"] == len(found.segments) >= 5
    assert drawn.counts["corners"] == estimate.corners_seen
    assert drawn.counts["matched"] == drawn.counts["pairs"] == estimate.corners_matched
    assert drawn.counts["points"] == len(found.points_xy)
    # Red lines, green matched corners and the blue keyframe are on the picture.
    assert pixels_near(drawn.path, COLORS["lines"]) > 500
    assert pixels_near(drawn.path, COLORS["corner"]) > 50
    assert pixels_near(drawn.path, COLORS["reference"]) > 200


def test_each_segment_lies_on_its_scans_points(sim_found: Found) -> None:
    """The lines drawn are fitted to this scan's points (not a keyframe's, not another scan's)."""
    found = sim_found
    for a, b in found.segments:
        d = b - a
        n = np.array([-d[1], d[0]]) / np.hypot(*d)
        near = np.abs((found.points_xy - a) @ n) < 0.03
        t = (found.points_xy - a) @ d / (d @ d)
        assert int((near & (t > -0.05) & (t < 1.05)).sum()) >= 5


@pytest.mark.data
def test_scan_picture_on_the_intel_log_matches_a_fresh_extraction(
    carmen_dir: Path, tmp_path: Path
) -> None:
    """A SICK log is not deskewed: the features extracted anew from the raw points of scan N
    are exactly the ones drawn."""
    from estimator.features import extract
    from estimator.params import RobustParams

    log = str(carmen_dir / "intel" / "intel.clf.gz")
    n = 2920
    with Replay("robust") as replay:
        for k, item in enumerate(iter_source(log, limit=n + 1)):
            found = replay.step(item.scan, detail=k == n)
            scan = item.scan
    assert found is not None
    a = scan.angles_rad[scan.valid & (scan.ranges_m > 0)]
    spacing = float(np.abs(np.diff(a)).mean())
    prm = RobustParams()
    fresh = extract(found.points_xy, a, spacing, prm.segments, prm.corners, prm.range_sigma_m)
    drawn = draw_scan(found, tmp_path / "intel.png", title="intel")
    assert drawn.counts["lines"] == len(fresh.lines) > 0
    assert drawn.counts["corners"] == len(fresh.corners)
    np.testing.assert_allclose(found.segments[:, 0], fresh.lines.first_xy)


def test_paper_mode_scan_matches_against_the_previous_scan(tmp_path: Path) -> None:
    n = 60
    with Replay("paper") as replay:
        for k, item in enumerate(iter_source(SIM, limit=n + 1)):
            found = replay.step(item.scan, detail=k == n)
    assert found is not None and found.ref_label == "previous scan"
    drawn = draw_scan(found, tmp_path / "paper.png", title="paper")
    assert drawn.counts["lines"] >= 3 and drawn.counts["corners"] >= 2
    assert drawn.counts["reference_corners"] > 0
    assert not_blank(drawn.path)


def _circle(t: np.ndarray) -> np.ndarray:
    th = 0.2 * t
    return np.column_stack((t, 5 * np.cos(th), 5 * np.sin(th), th + math.pi / 2))


def test_trajectory_error_is_measured_after_alignment_by_time(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    reference = _circle(np.arange(0.05, 30.0, 1.0))  # sparse keyframes, off the path's stamps
    path = _circle(np.arange(0.0, 30.0, 0.1))
    # The estimate in its own frame: turned and shifted (odom ≠ world), 1 cm of noise.
    c, s = math.cos(0.7), math.sin(0.7)
    xy = path[:, 1:3] @ np.array([[c, s], [-s, c]]) + (3.0, -2.0)
    noisy = np.column_stack((path[:, 0], xy + rng.normal(0, 0.01, xy.shape), path[:, 3] + 0.7))
    good = draw_trajectory(noisy, tmp_path / "good.png", title="t", reference=reference)
    assert good.counts["aligned"] == len(reference)
    assert good.figures["position_error_mean_m"] < 0.03
    assert good.figures["heading_error_mean_deg"] < 0.5
    # A path 20 % too long cannot be aligned away.
    stretched = noisy.copy()
    stretched[:, 1:3] *= 1.2
    bad = draw_trajectory(stretched, tmp_path / "bad.png", title="t", reference=reference)
    assert bad.figures["position_error_mean_m"] > 0.3
    assert not_blank(good.path)
    assert pixels_near(good.path, COLORS["estimate"]) > 300
    assert pixels_near(good.path, COLORS["truth"]) > 300


def test_trajectory_cli_and_its_bad_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ref, est = tmp_path / "ref.txt", tmp_path / "est.txt"
    np.savetxt(ref, _circle(np.arange(0.0, 20.0, 1.0)), header="t x y theta")
    np.savetxt(est, _circle(np.arange(0.0, 20.0, 0.1)), header="t x y theta")
    out = tmp_path / "traj.png"
    done = cli("plot", "trajectory", str(est), "--reference", str(ref), "--out", str(out))
    assert done.returncode == 0, done.stderr
    assert "1600×700 px" in done.stdout and out.stat().st_size > 10_000
    # Another log's reference: no common time.
    far = tmp_path / "far.txt"
    np.savetxt(far, _circle(np.arange(1000.0, 1020.0, 1.0)))
    code, _, err = run_cli(
        capsys, "plot", "trajectory", str(est), "--reference", str(far), "--out", str(out)
    )
    assert code == 78
    assert len(err.strip().splitlines()) == 1 and "same log" in err
    bad = tmp_path / "bad.txt"
    bad.write_text("1 2\n3 4\n")
    code, _, err = run_cli(capsys, "plot", "trajectory", str(bad), "--out", str(out))
    assert code == 78 and len(err.strip().splitlines()) == 1


def _room_map() -> Map:
    cells = np.full((80, 100), UNKNOWN, dtype=np.int8)
    cells[10:70, 10:90] = FREE
    cells[10, 10:90] = cells[69, 10:90] = OCCUPIED
    cells[10:70, 10] = cells[10:70, 89] = OCCUPIED
    grid = OccupancyGrid(cells, 0.05, (-1.0, -0.5, 0.0))
    x0, y0, x1, y1 = -0.5, 0.0, 3.45, 2.95
    lines = np.array(
        [(x0, y0, x1, y0), (x1, y0, x1, y1), (x1, y1, x0, y1), (x0, y1, x0, y0)], dtype=float
    )
    corners = np.array([(x0, y0, math.pi / 2), (x1, y0, math.pi / 2), (x1, y1, math.pi / 2)])
    t = np.linspace(0, 1, 12)
    keyframes = np.column_stack((0.5 + 2.0 * t, 1.5 + 0.5 * np.sin(3 * t), np.zeros_like(t)))
    return Map(
        grid=grid,
        lines=lines,
        line_cov=np.tile(np.diag([1e-4, 1e-5]), (4, 1, 1)),
        corners=corners,
        corner_cov=np.tile(np.eye(2) * 1e-4, (3, 1, 1)),
        keyframes=keyframes,
        keyframe_stamps_ns=np.arange(12, dtype=np.int64) * 10**9,
        keyframe_points=tuple(np.zeros((5, 2)) + k for k in range(12)),
    )


def test_map_picture_draws_grid_lines_corners_and_keyframes(tmp_path: Path) -> None:
    m = _room_map()
    drawn = draw_map(m, tmp_path / "map.png", title="room")
    assert drawn.counts == {"cells": 8000, "lines": 4, "corners": 3, "keyframes": 12}
    assert not_blank(drawn.path)
    assert pixels_near(drawn.path, COLORS["lines"]) > 300
    assert pixels_near(drawn.path, COLORS["corner"]) > 50
    assert pixels_near(drawn.path, COLORS["keyframes"]) > 50
    # Without its vector layer (a plain map_server map): the grid alone, no red.
    grid_only = draw_map(Map(grid=m.grid), tmp_path / "grid.png", title="grid")
    assert grid_only.counts["lines"] == 0
    assert pixels_near(grid_only.path, COLORS["lines"]) == 0
    assert pixels_near(grid_only.path, "#000000", tol=0.1) > 500  # the occupied walls


def test_map_cli_reads_a_map_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    maps = pytest.importorskip("maps", reason="the map folder reader is not installed")
    folder = tmp_path / "room"
    maps.save_map(folder, _room_map())
    out = tmp_path / "map.png"
    code, stdout, err = run_cli(capsys, "plot", "map", str(folder), "--out", str(out))
    assert code == 0, err
    assert "lines 4, corners 3, keyframes 12" in stdout and not_blank(out)
    code, _, err = run_cli(capsys, "plot", "map", str(tmp_path / "nowhere"), "--out", str(out))
    assert code == 78 and len(err.strip().splitlines()) == 1


def test_scan_cli_on_the_simulator_and_past_the_end(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "sim.png"
    done = cli("plot", "scan", "sim:corridor", "--scan", "12", "--out", str(out))
    assert done.returncode == 0, done.stderr
    assert out.stat().st_size > 10_000 and "lines" in done.stdout
    assert done.stderr == ""  # not a terminal: no progress bar
    code, _, err = run_cli(capsys, "plot", "scan", "sim:nowhere", "--scan", "1", "--out", str(out))
    assert code == 78 and "unknown scenario" in err
    log = tmp_path / "tiny.clf"
    log.write_text("FLASER 3 1.0 1.0 1.0 0 0 0 0 0 0 1.0 host 1.0\n")
    code, _, err = run_cli(capsys, "plot", "scan", str(log), "--scan", "5", "--out", str(out))
    assert code == 78 and "fewer than 6 scans" in err
    # A malformed line is skipped and named, and the scans are numbered as eval numbers them.
    log.write_text(
        "FLASER 3 1.0 1.0 1.0 0 0 0 0 0 0 1.0 host 1.0\n"
        "FLASER 3 1.0 1.0\n"
        "FLASER 3 2.0 2.0 2.0 0 0 0 0 0 0 2.0 host 2.0\n"
    )
    code, _, err = run_cli(capsys, "plot", "scan", str(log), "--scan", "1", "--out", str(out))
    assert code == 0, err
    assert err.strip() == (
        f"lidarloc plot: warning: 1 malformed line skipped (first: {log}:2: bad FLASER line: "
        "3 readings announced, 2 present)"
    )


BLOCK_MATPLOTLIB = """
import sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name == "matplotlib" or name.startswith("matplotlib."):
            raise ImportError("No module named 'matplotlib' (blocked by the test)")
        return None
sys.meta_path.insert(0, Block())
from daemon.cli import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.parametrize(
    "args",
    [
        ("scan", "sim:corridor", "--scan", "3"),
        ("trajectory", "whatever.txt"),
        ("map", "somewhere"),
    ],
)
def test_without_matplotlib_one_line_names_the_extra(tmp_path: Path, args: tuple[str, ...]) -> None:
    out = tmp_path / "x.png"
    done = subprocess.run(
        [sys.executable, "-c", BLOCK_MATPLOTLIB, "plot", *args, "--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 78
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert "pip install 'lidarloc[plot]'" in lines[0]
    assert not out.exists()
