"""The ROS map_server map: a YAML file and its image, to and from an `OccupancyGrid`.

YAML keys as nav2_map_server reads them: `image` (relative to the YAML file), `mode`
(trinary, the default, | scale | raw), `resolution` (m per pixel), `origin` (x, y, yaw of the
LOWER-LEFT pixel), `negate`, `occupied_thresh`, `free_thresh`. A pixel's occupancy is
p = (255 − v) / 255 (v / 255 with `negate`): above `occupied_thresh` occupied, below
`free_thresh` free, else unknown. `scale` maps the same way (its in-between grey levels are
degrees of belief that the trinary grid keeps as unknown); `raw` takes v as the occupancy in
percent (0–100, anything else unknown). The image's first row is the top of the map (largest
y); `OccupancyGrid` row 0 is the bottom, so the image is flipped here and nowhere else.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from estimator.mapping.model import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from maps.errors import MapError
from maps.pgm import read_pgm, write_pgm

# What map_saver writes: occupied black, free white, unknown grey 205.
PIXEL_OCCUPIED, PIXEL_FREE, PIXEL_UNKNOWN = 0, 254, 205
OCCUPIED_THRESH = 0.65
FREE_THRESH = 0.196  # map_saver's: its unknown grey 205 (p = 0.19608) stays unknown
MODES = ("trinary", "scale", "raw")


def read_yaml(path: Path) -> dict[str, Any]:
    """The map YAML as a mapping (`yaml.safe_load`)."""
    try:
        text = path.read_text()
    except OSError as exc:
        raise MapError(f"{path}: cannot read the map file: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise MapError(f"{path}: not a text (YAML) file") from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise MapError(f"{path}: not valid YAML{where}") from None
    if not isinstance(doc, dict):
        raise MapError(
            f"{path}: a map YAML must be a mapping of keys (image, resolution, origin, ...)"
        )
    return doc


def _number(doc: dict[str, Any], key: str, path: Path, default: float | None = None) -> float:
    value = doc.get(key, default)
    if value is None:
        raise MapError(f"{path}: missing key {key!r}")
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise MapError(f"{path}: {key!r} must be a finite number, not {value!r}")
    return float(value)


def read_grid(path: Path, doc: dict[str, Any]) -> OccupancyGrid:
    """The grid of a map YAML `doc` read from `path` (its image relative to it)."""
    image = doc.get("image")
    if not isinstance(image, str) or not image:
        raise MapError(f"{path}: missing key 'image' (the map image's file name)")
    resolution = _number(doc, "resolution", path)
    if resolution <= 0:
        raise MapError(f"{path}: 'resolution' must be positive, not {resolution}")
    origin = doc.get("origin")
    if (
        not isinstance(origin, list)
        or len(origin) != 3
        or any(
            isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v)
            for v in origin
        )
    ):
        raise MapError(
            f"{path}: 'origin' must be [x, y, yaw], three finite numbers, not {origin!r}"
        )
    mode = doc.get("mode", "trinary")
    if mode not in MODES:
        raise MapError(f"{path}: 'mode' must be one of {', '.join(MODES)}, not {mode!r}")
    negate = doc.get("negate", 0)
    if negate not in (0, 1, True, False):
        raise MapError(f"{path}: 'negate' must be 0 or 1, not {negate!r}")
    occ = _number(doc, "occupied_thresh", path, OCCUPIED_THRESH)
    free = _number(doc, "free_thresh", path, FREE_THRESH)
    if not 0.0 <= free <= occ <= 1.0:
        raise MapError(f"{path}: need 0 ≤ free_thresh ≤ occupied_thresh ≤ 1, not {free} and {occ}")
    pixels, maxval = read_pgm(path.parent / image)
    cells = np.full(pixels.shape, UNKNOWN, dtype=np.int8)
    if mode == "raw":
        cells[(pixels >= 0) & (pixels <= 100)] = FREE
        cells[(pixels >= occ * 100) & (pixels <= 100)] = OCCUPIED
        cells[(pixels > free * 100) & (pixels < occ * 100)] = UNKNOWN
    else:
        p = pixels / maxval if negate else (maxval - pixels) / maxval
        cells[p > occ] = OCCUPIED
        cells[p < free] = FREE
    x, y, yaw = (float(v) for v in origin)
    return OccupancyGrid(np.flipud(cells).copy(), resolution, (x, y, yaw))


def write_grid(directory: Path, grid: OccupancyGrid, image: str = "map.pgm") -> dict[str, Any]:
    """Write the grid's image into `directory`; return the YAML keys that describe it."""
    pixels = np.full(grid.cells.shape, PIXEL_UNKNOWN, dtype=np.uint8)
    pixels[grid.cells == OCCUPIED] = PIXEL_OCCUPIED
    pixels[grid.cells == FREE] = PIXEL_FREE
    write_pgm(directory / image, np.flipud(pixels))
    x, y, yaw = grid.origin
    return {
        "image": image,
        "mode": "trinary",
        "resolution": float(grid.resolution_m),
        "origin": [float(x), float(y), float(yaw)],
        "negate": 0,
        "occupied_thresh": OCCUPIED_THRESH,
        "free_thresh": FREE_THRESH,
    }
