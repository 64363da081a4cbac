"""`raster.rasterise`: beams to an occupancy grid; a corrupt beam or a far keyframe cannot
make it kilometres wide."""

from __future__ import annotations

import numpy as np
import pytest

from estimator.mapping.model import FREE, OCCUPIED, UNKNOWN
from estimator.mapping.raster import MAX_BEAM_M, GridTooLarge, rasterise


def room_points(n: int = 360, radius_m: float = 3.0) -> np.ndarray:
    a = np.linspace(-np.pi, np.pi, n, endpoint=False)
    return np.column_stack((radius_m * np.cos(a), radius_m * np.sin(a)))


def test_a_ring_of_beams_is_a_wall_around_free_space() -> None:
    grid = rasterise(np.zeros((1, 3)), [room_points()], 0.1)
    cells = grid.cells
    centre = ((0 - grid.origin[1]) / 0.1, (0 - grid.origin[0]) / 0.1)
    assert cells[int(centre[0]), int(centre[1])] == FREE
    assert (cells == OCCUPIED).sum() >= 150 and (cells == UNKNOWN).any()


def test_a_corrupt_beam_is_left_out() -> None:
    """One point 16 km out (a garbage range) changes nothing: the grid is the room's."""
    clean = rasterise(np.zeros((1, 3)), [room_points()], 0.1)
    garbage = np.vstack((room_points(), [[16_000.0, 3.0]]))
    dirty = rasterise(np.zeros((1, 3)), [garbage], 0.1)
    assert dirty.cells.shape == clean.cells.shape and np.array_equal(dirty.cells, clean.cells)
    assert MAX_BEAM_M < 16_000.0


def test_keyframes_kilometres_apart_are_an_error_not_out_of_memory() -> None:
    poses = np.array([[0.0, 0.0, 0.0], [5_000.0, 4_000.0, 0.0]])
    with pytest.raises(GridTooLarge, match=r"the keyframes span 5008 × 4008 m"):
        rasterise(poses, [room_points(), room_points()], 0.05)
