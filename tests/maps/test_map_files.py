"""Map folders: round trip of lidarloc's own maps, plain map_server maps made by hand, and bad
files (one readable `MapError` line, never a traceback)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from estimator.mapping.model import FREE, OCCUPIED, UNKNOWN, Map, OccupancyGrid
from maps import MapError, load_map, save_map


def _pgm(path: Path, pixels: np.ndarray, comment: bool = True) -> None:
    rows, cols = pixels.shape
    head = f"P5\n{'# made by hand' + chr(10) if comment else ''}{cols} {rows}\n255\n"
    path.write_bytes(head.encode() + pixels.astype(np.uint8).tobytes())


def _random_map(rng: np.random.Generator) -> Map:
    cells = rng.choice(np.array([FREE, OCCUPIED, UNKNOWN], dtype=np.int8), size=(7, 11))
    k = 4
    return Map(
        grid=OccupancyGrid(cells, 0.05, (-1.25, 2.5, 0.0)),
        lines=rng.normal(size=(5, 4)),
        line_cov=np.tile(np.diag([1e-4, 1e-5]), (5, 1, 1)),
        corners=rng.normal(size=(3, 3)),
        corner_cov=np.tile(np.eye(2) * 1e-4, (3, 1, 1)),
        keyframes=rng.normal(size=(k, 3)),
        keyframe_stamps_ns=np.arange(k, dtype=np.int64) * 10**8 + 7,
        keyframe_points=tuple(rng.normal(size=(n, 2)) for n in (3, 0, 5, 2)),
        corner_alpha_rad=rng.normal(size=(3, 2)),
    )


def test_round_trip_keeps_every_array(tmp_path: Path) -> None:
    """save_map then load_map gives back the same grid, origin and vector layer."""
    m = _random_map(np.random.default_rng(1))
    yaml_path = save_map(tmp_path / "site", m)
    assert yaml_path == tmp_path / "site" / "map.yaml"
    for source in (tmp_path / "site", yaml_path):
        back = load_map(source)
        assert np.array_equal(back.grid.cells, m.grid.cells)
        assert back.grid.resolution_m == m.grid.resolution_m
        assert back.grid.origin == m.grid.origin
        for name in ("lines", "line_cov", "corners", "corner_cov", "keyframes", "corner_alpha_rad"):
            assert np.array_equal(getattr(back, name), getattr(m, name)), name
        assert np.array_equal(back.keyframe_stamps_ns, m.keyframe_stamps_ns)
        assert [p.shape for p in back.keyframe_points] == [p.shape for p in m.keyframe_points]
        for a, b in zip(back.keyframe_points, m.keyframe_points, strict=True):
            assert np.array_equal(a, b)
        assert back.has_vectors


def test_written_image_is_map_server_trinary(tmp_path: Path) -> None:
    """The PGM has map_saver's grey levels with the first row at the top (largest y)."""
    cells = np.full((2, 3), FREE, dtype=np.int8)
    cells[1, 0] = OCCUPIED  # top-left in the image (row 1 is the top of a 2-row grid)
    cells[0, 2] = UNKNOWN
    save_map(tmp_path, Map(grid=OccupancyGrid(cells, 0.1, (0.0, 0.0, 0.0))))
    data = (tmp_path / "map.pgm").read_bytes()
    assert data.startswith(b"P5\n3 2\n255\n")
    pixels = np.frombuffer(data[-6:], dtype=np.uint8).reshape(2, 3)
    assert pixels.tolist() == [[0, 254, 254], [254, 254, 205]]
    text = (tmp_path / "map.yaml").read_text()
    assert "image: map.pgm" in text and "mode: trinary" in text
    assert not load_map(tmp_path).has_vectors  # a grid-only map writes no vector layer key


def test_loads_a_plain_map_server_map_made_by_hand(tmp_path: Path) -> None:
    """Someone else's map: image in a sub-folder, relative path, comment in the PGM header;
    origin is the lower-left pixel and the image's first row the top."""
    (tmp_path / "img").mkdir()
    # 3 rows × 4 cols: black = occupied, white = free, 205 grey = unknown (p = 0.196).
    img = np.array([[0, 255, 255, 205], [255, 255, 255, 255], [205, 205, 0, 0]])
    _pgm(tmp_path / "img" / "floor.pgm", img)
    (tmp_path / "floor.yaml").write_text(
        "image: img/floor.pgm\nresolution: 0.05\norigin: [-2.0, -1.5, 0.0]\nnegate: 0\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    m = load_map(tmp_path / "floor.yaml")
    assert not m.has_vectors and len(m.keyframes) == 0
    # Grid row 0 is the image's last row.
    assert m.grid.cells[0].tolist() == [UNKNOWN, UNKNOWN, OCCUPIED, OCCUPIED]
    assert m.grid.cells[2].tolist() == [OCCUPIED, FREE, FREE, UNKNOWN]
    assert m.grid.origin == (-2.0, -1.5, 0.0)
    occ = m.grid.occupied_xy()
    # The top-left occupied pixel's centre: x = −2 + 0.025, y = −1.5 + 2.5 × 0.05.
    assert np.any(np.all(np.isclose(occ, [-1.975, -1.375]), axis=1))


def test_negate_and_scale_modes(tmp_path: Path) -> None:
    """negate: 1 reads white as occupied; scale mode keeps in-between greys unknown."""
    _pgm(tmp_path / "m.pgm", np.array([[0, 255, 128]]), comment=False)
    (tmp_path / "neg.yaml").write_text(
        "image: m.pgm\nresolution: 1\norigin: [0, 0, 0]\nnegate: 1\n"
    )
    assert load_map(tmp_path / "neg.yaml").grid.cells.tolist() == [[FREE, OCCUPIED, UNKNOWN]]
    (tmp_path / "sc.yaml").write_text(
        "image: m.pgm\nmode: scale\nresolution: 1\norigin: [0, 0, 0]\n"
    )
    assert load_map(tmp_path / "sc.yaml").grid.cells.tolist() == [[OCCUPIED, FREE, UNKNOWN]]


@pytest.mark.parametrize(
    ("yaml_text", "image", "needle"),
    [
        (None, None, "no such map file"),
        ("image: [unclosed\n", None, "not valid YAML"),
        ("- a list\n", None, "must be a mapping"),
        ("resolution: 0.05\norigin: [0, 0, 0]\n", None, "missing key 'image'"),
        ("image: m.pgm\norigin: [0, 0, 0]\n", b"P5\n1 1\n255\n\x00", "missing key 'resolution'"),
        ("image: m.pgm\nresolution: -1\norigin: [0, 0, 0]\n", b"P5\n1 1\n255\n\x00", "positive"),
        ("image: m.pgm\nresolution: .nan\norigin: [0, 0, 0]\n", b"P5\n1 1\n255\n\x00", "finite"),
        ("image: m.pgm\nresolution: 1\norigin: [0, 0]\n", b"P5\n1 1\n255\n\x00", "'origin'"),
        (
            "image: m.pgm\nresolution: 1\norigin: [0, 0, 0]\nmode: fancy\n",
            b"P5\n1 1\n255\n\x00",
            "'mode'",
        ),
        ("image: gone.pgm\nresolution: 1\norigin: [0, 0, 0]\n", None, "cannot read the map image"),
        ("image: m.pgm\nresolution: 1\norigin: [0, 0, 0]\n", b"\x89PNG\r\n\x1a\n", "PNG"),
        (
            "image: m.pgm\nresolution: 1\norigin: [0, 0, 0]\n",
            b"P2\n1 1\n255\n0\n",
            "not a binary PGM",
        ),
        (
            "image: m.pgm\nresolution: 1\norigin: [0, 0, 0]\n",
            b"P5\n4 4\n255\n\x00\x00",
            "truncated",
        ),
        (
            "image: m.pgm\nresolution: 1\norigin: [0, 0, 0]\nlidarloc_vectors: v.npz\n",
            b"P5\n1 1\n255\n\x00",
            "vector layer is missing",
        ),
        (
            "image: m.pgm\nresolution: 1\norigin: [0, 0, 0]\nlidarloc_vectors: m.pgm\n",
            b"P5\n1 1\n255\n\x00",
            "not a lidarloc vector layer",
        ),
    ],
)
def test_bad_files_raise_one_readable_line(
    tmp_path: Path, yaml_text: str | None, image: bytes | None, needle: str
) -> None:
    path = tmp_path / "map.yaml"
    if yaml_text is not None:
        path.write_text(yaml_text)
    if image is not None:
        (tmp_path / "m.pgm").write_bytes(image)
    with pytest.raises(MapError) as info:
        load_map(tmp_path)
    message = str(info.value)
    assert needle in message
    assert "\n" not in message and str(tmp_path) in message


def test_vector_layer_with_inconsistent_lengths_is_rejected(tmp_path: Path) -> None:
    m = _random_map(np.random.default_rng(2))
    save_map(tmp_path, m)
    with np.load(tmp_path / "map.vectors.npz") as z:
        arrays = {k: z[k] for k in z.files}
    arrays["line_cov"] = arrays["line_cov"][:2]
    np.savez(tmp_path / "map.vectors.npz", **arrays)
    with pytest.raises(MapError, match="do not agree"):
        load_map(tmp_path)
    arrays["line_cov"] = np.full((5, 2, 2), np.nan)
    np.savez(tmp_path / "map.vectors.npz", **arrays)
    with pytest.raises(MapError, match="non-finite"):
        load_map(tmp_path)
