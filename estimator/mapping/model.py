"""The in-memory map every mapping step shares: an occupancy grid, and lidarloc's vector layer.

A map made by lidarloc's `map build` has all of it; a plain ROS map_server map made by someone
else's SLAM has the grid only (`lines`, `corners` and `keyframes` empty), and localisation must
work from that too. The map frame is the first pose of the run that built it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from estimator.scan import FloatArray

# Occupancy values of `OccupancyGrid.cells`, as in nav_msgs/OccupancyGrid.
FREE, OCCUPIED, UNKNOWN = 0, 100, -1


def _empty(*shape: int) -> FloatArray:
    return np.zeros((0, *shape))


@dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """Cells of `resolution_m`, row 0 at the BOTTOM (smallest y), column 0 at the left.

    Note the map_server image is the other way up (its first row is the top): the file layer
    flips it, nothing else does.

    Attributes:
        cells: (rows, cols) int8 of FREE, OCCUPIED or UNKNOWN.
        resolution_m: side of one cell.
        origin: (x_m, y_m, yaw_rad) of the lower-left corner of cell (0, 0) in the map frame.
    """

    cells: np.ndarray
    resolution_m: float
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def occupied_xy(self) -> FloatArray:
        """(n, 2) centres of the occupied cells in the map frame."""
        rows, cols = np.nonzero(self.cells == OCCUPIED)
        x0, y0, yaw = self.origin
        u = (cols + 0.5) * self.resolution_m
        v = (rows + 0.5) * self.resolution_m
        c, s = np.cos(yaw), np.sin(yaw)
        return np.column_stack([x0 + c * u - s * v, y0 + s * u + c * v])


@dataclass(frozen=True, eq=False)
class Map:
    """A map: the grid, plus (for lidarloc's own maps) lines, corners and keyframes.

    Attributes:
        grid: the occupancy grid.
        lines: (n, 4) segment end points x1, y1, x2, y2 in the map frame (m).
        line_cov: (n, 2, 2) covariance of each line's (ρ, α) (m², m·rad, rad²).
        corners: (m, 3) x, y (m) and the angle between the corner's two lines (rad).
        corner_cov: (m, 2, 2) covariance of each corner's position (m²).
        keyframes: (k, 3) the optimised keyframe poses x, y, theta in the map frame.
        keyframe_stamps_ns: (k,) each keyframe's sensor time.
        keyframe_points: k arrays (p_i, 2) of each keyframe's scan points in its own frame.
        corner_alpha_rad: (m, 2) the normal angles of each corner's two lines in the map frame
            (their mean is the corner's bisector, what place recognition hashes); (0, 2) when
            unknown (a map written without it).
    """

    grid: OccupancyGrid
    lines: FloatArray = field(default_factory=lambda: _empty(4))
    line_cov: FloatArray = field(default_factory=lambda: _empty(2, 2))
    corners: FloatArray = field(default_factory=lambda: _empty(3))
    corner_cov: FloatArray = field(default_factory=lambda: _empty(2, 2))
    keyframes: FloatArray = field(default_factory=lambda: _empty(3))
    keyframe_stamps_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    keyframe_points: tuple[FloatArray, ...] = ()
    corner_alpha_rad: FloatArray = field(default_factory=lambda: _empty(2))

    @property
    def has_vectors(self) -> bool:
        """Whether this map has lidarloc's vector layer (not only a grid)."""
        return len(self.lines) > 0 or len(self.corners) > 0
