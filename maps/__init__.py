"""Map folders: `map.yaml` + `map.pgm` in the ROS map_server format, plus lidarloc's vector layer.

`load_map` reads a folder (or its YAML file) made by `lidarloc map build`, or a plain map_server
map made by someone else's SLAM (grid only); `save_map` writes one. Bad or missing files raise
`MapError` with one readable line. The format is described in `docs/maps.md`. This package
imports only numpy, PyYAML and `estimator` (the in-memory `Map` lives in
`estimator.mapping.model`), so the daemon loads maps without any map-building dependency.
"""

from __future__ import annotations

from maps.errors import MapError
from maps.folder import load_map, save_map

__all__ = ["MapError", "load_map", "save_map"]
