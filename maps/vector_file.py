"""lidarloc's vector layer: one NumPy `.npz` archive next to the map YAML (see docs/maps.md).

Arrays (float64 unless said, all in the map frame, metres and radians):
  format: the string "lidarloc-map-vectors"; version: int64, 1.
  lines (n, 4) x1 y1 x2 y2; line_cov (n, 2, 2) of (ρ, α).
  corners (m, 3) x y angle; corner_cov (m, 2, 2); corner_alpha (m, 2) the lines' normal angles.
  keyframes (k, 3) x y θ; keyframe_stamps_ns (k,) int64;
  keyframe_point_counts (k,) int64 and keyframe_points (Σ counts, 2): each keyframe's scan
  points in its own laser frame, one keyframe after the other.
Read with `allow_pickle=False`: the file holds arrays only, never code.
"""

from __future__ import annotations

import io
import zipfile
import zlib
from pathlib import Path

import numpy as np

from estimator.mapping.model import Map, OccupancyGrid
from maps.errors import MapError

FORMAT = "lidarloc-map-vectors"
VERSION = 1

_SHAPES = {
    "lines": (4,),
    "line_cov": (2, 2),
    "corners": (3,),
    "corner_cov": (2, 2),
    "corner_alpha": (2,),
    "keyframes": (3,),
    "keyframe_points": (2,),
}


def write_vectors(path: Path, m: Map) -> None:
    """Write `m`'s vector layer to `path` (.npz)."""
    counts = np.array([p.shape[0] for p in m.keyframe_points], dtype=np.int64)
    points = (
        np.concatenate([np.asarray(p, dtype=float).reshape(-1, 2) for p in m.keyframe_points])
        if m.keyframe_points
        else np.zeros((0, 2))
    )
    buf = io.BytesIO()
    np.savez_compressed(
        buf,
        format=np.array(FORMAT),
        version=np.array(VERSION, dtype=np.int64),
        lines=np.asarray(m.lines, dtype=float).reshape(-1, 4),
        line_cov=np.asarray(m.line_cov, dtype=float).reshape(-1, 2, 2),
        corners=np.asarray(m.corners, dtype=float).reshape(-1, 3),
        corner_cov=np.asarray(m.corner_cov, dtype=float).reshape(-1, 2, 2),
        corner_alpha=np.asarray(m.corner_alpha_rad, dtype=float).reshape(-1, 2),
        keyframes=np.asarray(m.keyframes, dtype=float).reshape(-1, 3),
        keyframe_stamps_ns=np.asarray(m.keyframe_stamps_ns, dtype=np.int64),
        keyframe_point_counts=counts,
        keyframe_points=points,
    )
    path.write_bytes(buf.getvalue())


def read_vectors(path: Path, grid: OccupancyGrid) -> Map:
    """The map of `grid` with the vector layer read from `path`."""
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise MapError(f"{path}: the map's vector layer is missing") from None
    except OSError as exc:
        raise MapError(f"{path}: cannot read the vector layer: {exc.strerror or exc}") from None
    except (
        ValueError,
        EOFError,
        zipfile.BadZipFile,
        zlib.error,  # a damaged deflated entry
        NotImplementedError,  # an entry compressed by a method zipfile lacks
        RuntimeError,  # an encrypted entry
    ):
        # Whatever the damage (the fuzzer found each of these), one readable MapError.
        raise MapError(f"{path}: not a lidarloc vector layer (.npz of arrays)") from None
    if str(arrays.get("format", "")) != FORMAT:
        raise MapError(f"{path}: not a lidarloc vector layer (format {FORMAT!r} expected)")
    version = arrays.get("version")
    if version is None or int(version) != VERSION:
        raise MapError(f"{path}: vector layer version {version} is not {VERSION}")
    for key, tail in _SHAPES.items():
        a = arrays.get(key)
        if a is None:
            raise MapError(f"{path}: the vector layer lacks {key!r}")
        if not isinstance(a, np.ndarray):  # np.load gives an entry not in .npy form as bytes
            raise MapError(f"{path}: {key!r} is not an array")
        if a.ndim != 1 + len(tail) or a.shape[1:] != tail or a.dtype.kind != "f":
            raise MapError(
                f"{path}: {key!r} must be (n, {', '.join(map(str, tail))}) floats, not {a.shape}"
            )
        if not np.all(np.isfinite(a)):
            raise MapError(f"{path}: {key!r} holds a non-finite value")
    n_lines, n_corners, n_kf = (arrays[k].shape[0] for k in ("lines", "corners", "keyframes"))
    stamps = arrays.get("keyframe_stamps_ns")
    counts = arrays.get("keyframe_point_counts")
    points = arrays["keyframe_points"]
    if (
        arrays["line_cov"].shape[0] != n_lines
        or arrays["corner_cov"].shape[0] != n_corners
        or arrays["corner_alpha"].shape[0] not in (0, n_corners)
        or stamps is None
        or stamps.shape != (n_kf,)
        or stamps.dtype.kind != "i"
        or counts is None
        or counts.shape != (n_kf,)
        or counts.dtype.kind != "i"
        or np.any(counts < 0)
        or int(counts.sum()) != points.shape[0]
    ):
        raise MapError(f"{path}: the vector layer's arrays do not agree in length")
    split = np.cumsum(counts)[:-1] if n_kf else np.zeros(0, dtype=np.int64)
    return Map(
        grid=grid,
        lines=arrays["lines"],
        line_cov=arrays["line_cov"],
        corners=arrays["corners"],
        corner_cov=arrays["corner_cov"],
        keyframes=arrays["keyframes"],
        keyframe_stamps_ns=stamps.astype(np.int64),
        keyframe_points=tuple(np.split(points, split)) if n_kf else (),
        corner_alpha_rad=arrays["corner_alpha"],
    )
