"""A map folder: `map.yaml`, `map.pgm` and (lidarloc's own maps) `map.vectors.npz`.

The YAML is a plain map_server YAML with one more key, `lidarloc_vectors`, naming the vector
layer (map_server, Nav2 and RViz ignore keys they do not know). A YAML without it is a plain
map_server map: its `Map` has the grid only.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import yaml

from estimator.mapping.model import Map
from maps.errors import MapError
from maps.grid_file import read_grid, read_yaml, write_grid
from maps.vector_file import read_vectors, write_vectors

YAML_NAME = "map.yaml"
IMAGE_NAME = "map.pgm"
VECTORS_NAME = "map.vectors.npz"
VECTORS_KEY = "lidarloc_vectors"


def load_map(path: str | os.PathLike[str]) -> Map:
    """The map of a folder (its `map.yaml`) or of a map YAML file.

    Raises:
        MapError: a missing or malformed file (one readable line naming it).
    """
    p = Path(path)
    if p.is_dir():
        p = p / YAML_NAME
    if not p.exists():
        raise MapError(f"{p}: no such map file")
    doc = read_yaml(p)
    grid = read_grid(p, doc)
    vectors = doc.get(VECTORS_KEY)
    if vectors is None:
        return Map(grid=grid)
    if not isinstance(vectors, str) or not vectors:
        raise MapError(f"{p}: {VECTORS_KEY!r} must name the vector layer's file")
    return read_vectors(p.parent / vectors, grid)


def save_map(directory: str | os.PathLike[str], m: Map) -> Path:
    """Write `m` into `directory` (created if needed); return the YAML's path.

    Each file is written under a temporary name and renamed, so a reader never sees half a map
    file; the YAML, which names the others, goes last.

    Raises:
        MapError: the folder cannot be written.
    """
    d = Path(directory)
    try:
        d.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=d, prefix=".map-") as tmp:
            t = Path(tmp)
            doc = write_grid(t, m.grid, IMAGE_NAME)
            if m.has_vectors or len(m.keyframes):
                write_vectors(t / VECTORS_NAME, m)
                doc[VECTORS_KEY] = VECTORS_NAME
            (t / YAML_NAME).write_text(yaml.safe_dump(doc, sort_keys=False))
            for name in (IMAGE_NAME, VECTORS_NAME, YAML_NAME):
                if (t / name).exists():
                    os.replace(t / name, d / name)
    except OSError as exc:
        raise MapError(f"{d}: cannot write the map: {exc.strerror or exc}") from None
    return d / YAML_NAME
