"""The pictures, drawn with matplotlib's Agg canvas (no display, no pyplot global state).

Each `draw_*` writes one PNG and returns what it drew (counts per kind), so that a test can check
the picture against the data it was given. Colours are fixed (`COLORS`) for the same reason and
so that every picture reads alike: grey points, red lines, green matched and orange unmatched
corners, blue references.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import matplotlib

matplotlib.use("Agg")  # before anything draws: no display on a robot or in CI

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure

from daemon.plots.found import Found
from estimator.mapping.model import OCCUPIED, UNKNOWN, Map
from estimator.scan import FloatArray
from estimator.types import Pose2

COLORS = {
    "points": "#7f7f7f",
    "lines": "#d62728",
    "corner": "#2ca02c",  # matched with the reference
    "corner_unmatched": "#ff7f0e",
    "reference": "#1f77b4",
    "match": "#000000",
    "pose": "#9467bd",
    "estimate": "#d62728",
    "truth": "#1f77b4",
    "keyframes": "#9467bd",
}
DPI = 100


@dataclass(frozen=True, slots=True)
class Drawn:
    """What a picture holds.

    Attributes:
        path: the PNG written.
        size_px: (width, height).
        counts: how many of each kind were drawn ("lines", "corners", ...).
        figures: numbers shown on the picture (e.g. the error's mean), by name.
    """

    path: Path
    size_px: tuple[int, int]
    counts: dict[str, int]
    figures: dict[str, float] = field(default_factory=dict)


def draw_scan(found: Found, out: Path, *, title: str) -> Drawn:
    """The paper's Figure 4 for one scan, in three panels of the laser frame: (a) the points and
    the lines fitted to them, (b) the lines' intersections, the corners, (c) the corners matched
    against the reference (keyframe or previous scan) and the pose change since the last scan."""
    fig = Figure(figsize=(18, 6.4), dpi=DPI)
    axes = fig.subplots(1, 3, sharex=True, sharey=True)
    fig.suptitle(title)
    xy, segs = found.points_xy, found.segments
    matched = found.matched
    corners = found.corners

    a, b, c = axes
    a.set_title("(a) points and lines")
    a.scatter(xy[:, 0], xy[:, 1], s=3, c=COLORS["points"], label=f"points ({len(xy)})")
    _segments(a, segs, COLORS["lines"], 2.0, f"lines ({len(segs)})")

    b.set_title("(b) intersections of neighbouring lines")
    _segments(b, segs, COLORS["lines"], 1.2, f"lines ({len(segs)})", alpha=0.5)
    _corners(b, corners, matched)

    c.set_title(f"(c) matches against the {found.ref_label}, pose change")
    c.scatter(xy[:, 0], xy[:, 1], s=2, c=COLORS["points"], alpha=0.5)
    _segments(
        c,
        found.ref_segments,
        COLORS["reference"],
        1.2,
        f"{found.ref_label} lines ({len(found.ref_segments)})",
        style="--",
    )
    if len(found.ref_corners):
        c.scatter(
            found.ref_corners[:, 0],
            found.ref_corners[:, 1],
            s=40,
            facecolors="none",
            edgecolors=COLORS["reference"],
            linewidths=1.2,
            label=f"{found.ref_label} corners ({len(found.ref_corners)})",
            zorder=3,
        )
    _corners(c, corners, matched)
    if len(found.pairs):
        c.add_collection(
            LineCollection(list(found.pairs), colors=COLORS["match"], linewidths=1.5, zorder=5)
        )
    # The laser now (origin) and where it was a scan ago, in this scan's frame.
    before = found.pose.between(found.previous)
    step = found.step
    for ax in axes:
        _laser(ax, Pose2(), COLORS["pose"], "laser now" if ax is c else None)
    c.annotate(
        "",
        xy=(0.0, 0.0),
        xytext=(before.x_m, before.y_m),
        arrowprops={"arrowstyle": "->", "color": COLORS["pose"], "lw": 2},
    )
    c.text(
        0.02,
        0.02,
        f"pose change: Δx {step.x_m:+.3f} m  Δy {step.y_m:+.3f} m  "
        f"Δθ {math.degrees(step.theta_rad):+.2f}°"
        + ("" if found.updated else "  (not updated: predicted)"),
        transform=c.transAxes,
        fontsize=9,
        bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "none"},
    )
    for ax in axes:
        _metres(ax, "box")  # shared axes: the boxes adapt, the limits stay
        ax.legend(loc="upper right", fontsize=8)
    # The figure as tall as the scene needs: three equal-aspect panels side by side.
    x_m, y_m = _fit(axes[0], _in_view(xy, segs))
    fig.set_size_inches(18, min(max(1.6 + 5.4 * y_m / x_m, 3.6), 9.0))
    counts = {
        "points": len(xy),
        "lines": len(segs),
        "corners": len(corners),
        "matched": int(matched.sum()),
        "pairs": len(found.pairs),
        "reference_lines": len(found.ref_segments),
        "reference_corners": len(found.ref_corners),
    }
    return _save(fig, out, counts)


def draw_trajectory(
    path: FloatArray,
    out: Path,
    *,
    title: str,
    reference: FloatArray | None = None,
    path_label: str = "estimate",
    reference_label: str = "reference",
) -> Drawn:
    """The paper's Figure 5: the path driven (left), against a reference when given (aligned by
    time: the estimate is interpolated at the reference's stamps, and moved onto it by the
    least-squares rigid fit), with the position and heading error along the path (right).

    Args:
        path: (n, 4) t, x, y, theta.
        reference: (m, 4) t, x, y, theta, or None.
    """
    fig = Figure(figsize=(16, 7), dpi=DPI)
    fig.suptitle(title)
    counts = {"path": len(path), "reference": 0, "aligned": 0}
    figures: dict[str, float] = {}
    if reference is None:
        ax = fig.subplots(1, 1)
        ax.plot(path[:, 1], path[:, 2], color=COLORS["estimate"], lw=1.2, label=path_label)
        _ends(ax, path[:, 1:3])
        _metres(ax)
        ax.legend(loc="best", fontsize=9)
        return _save(fig, out, counts, figures)
    left, right = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.2, 1.0]})
    t_ref, est_at_ref = interpolate_at(path, reference[:, 0])
    ref = reference[np.isin(reference[:, 0], t_ref)]
    counts["reference"] = len(reference)
    counts["aligned"] = len(ref)
    if len(ref) < 2:
        raise ValueError(
            f"the path ({path[0, 0]:.3f}–{path[-1, 0]:.3f} s) and the reference "
            f"({reference[0, 0]:.3f}–{reference[-1, 0]:.3f} s) share fewer than two stamps: "
            "are they of the same log?"
        )
    from estimator.solve import apply, weighted_kabsch

    x = weighted_kabsch(est_at_ref[:, :2], ref[:, 1:3], np.ones(len(ref)))
    moved = apply(x, path[:, 1:3])
    moved_at_ref = apply(x, est_at_ref[:, :2])
    err_m = np.hypot(*(moved_at_ref - ref[:, 1:3]).T)
    err_deg = np.degrees(
        np.abs(np.remainder(est_at_ref[:, 2] + x[2] - ref[:, 3] + math.pi, math.tau) - math.pi)
    )
    left.plot(ref[:, 1], ref[:, 2], color=COLORS["truth"], lw=1.2, label=reference_label)
    left.plot(moved[:, 0], moved[:, 1], color=COLORS["estimate"], lw=1.0, label=path_label)
    _ends(left, moved)
    _metres(left)
    left.set_title("path (estimate rigidly aligned to the reference)")
    left.legend(loc="best", fontsize=9)
    t0 = float(ref[0, 0])
    right.plot(ref[:, 0] - t0, err_m, color=COLORS["estimate"], lw=1.0, label="position error")
    right.set_xlabel("time since start (s)")
    right.set_ylabel("position error (m)")
    right.grid(True, alpha=0.3)
    twin = right.twinx()
    twin.plot(
        ref[:, 0] - t0, err_deg, color=COLORS["truth"], lw=0.8, alpha=0.7, label="heading error"
    )
    twin.set_ylabel("heading error (deg)")
    figures = {
        "position_error_mean_m": float(err_m.mean()),
        "position_error_max_m": float(err_m.max()),
        "heading_error_mean_deg": float(err_deg.mean()),
    }
    right.set_title(
        f"error along the path: {figures['position_error_mean_m']:.3f} m mean, "
        f"{figures['position_error_max_m']:.3f} m max; "
        f"{figures['heading_error_mean_deg']:.2f}° mean"
    )
    handles = right.get_legend_handles_labels()
    twin_handles = twin.get_legend_handles_labels()
    right.legend(handles[0] + twin_handles[0], handles[1] + twin_handles[1], loc="upper left")
    return _save(fig, out, counts, figures)


def draw_map(m: Map, out: Path, *, title: str) -> Drawn:
    """A map: the occupancy grid as an image, its lines, corners and the keyframes' path."""
    fig = Figure(figsize=(11, 10), dpi=DPI)
    ax = fig.subplots(1, 1)
    ax.set_title(title)
    grid = m.grid
    rows, cols = grid.cells.shape
    x0, y0, yaw = grid.origin
    res = grid.resolution_m
    # Free white, unknown grey, occupied black; row 0 is the bottom (origin="lower").
    shade = np.full(grid.cells.shape, 0.78)
    shade[grid.cells == 0] = 1.0
    shade[grid.cells == OCCUPIED] = 0.0
    shade[(grid.cells != UNKNOWN) & (grid.cells != 0) & (grid.cells != OCCUPIED)] = 0.5
    if abs(yaw) < 1e-9:
        ax.imshow(
            shade,
            cmap="gray",
            vmin=0.0,
            vmax=1.0,
            origin="lower",
            extent=(x0, x0 + cols * res, y0, y0 + rows * res),
            interpolation="nearest",
        )
    else:  # a rotated grid: its occupied cells as points (imshow cannot turn an image)
        occ = grid.occupied_xy()
        ax.scatter(occ[:, 0], occ[:, 1], s=1, c="black", marker="s", label="occupied")
    counts = {"cells": int(grid.cells.size), "lines": len(m.lines), "corners": len(m.corners)}
    if len(m.lines):
        n = len(m.lines)
        _segments(ax, m.lines.reshape(-1, 2, 2), COLORS["lines"], 1.0, f"lines ({n})")
    if len(m.corners):
        ax.scatter(
            m.corners[:, 0],
            m.corners[:, 1],
            s=25,
            c=COLORS["corner"],
            edgecolors="black",
            linewidths=0.4,
            label=f"corners ({len(m.corners)})",
            zorder=3,
        )
    counts["keyframes"] = len(m.keyframes)
    if len(m.keyframes):
        kf = m.keyframes
        ax.plot(
            kf[:, 0],
            kf[:, 1],
            color=COLORS["keyframes"],
            lw=1.0,
            marker=".",
            ms=3,
            label=f"keyframes ({len(kf)})",
            zorder=4,
        )
    ax.plot([], [], color="black", lw=4, label="occupied cells")
    _metres(ax)
    ax.legend(loc="upper right", fontsize=9)
    return _save(fig, out, counts)


def interpolate_at(path: FloatArray, t_s: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The stamps of `t_s` within the path's time span, and the path's (x, y, theta) there,
    linearly interpolated (theta unwrapped first). The path is sorted by time first (some logs'
    stamps step back)."""
    order = np.argsort(path[:, 0], kind="stable")
    p = path[order]
    keep = np.concatenate(([True], np.diff(p[:, 0]) > 0))
    p = p[keep]
    inside = t_s[(t_s >= p[0, 0]) & (t_s <= p[-1, 0])]
    theta = np.unwrap(p[:, 3])
    out = np.column_stack([np.interp(inside, p[:, 0], v) for v in (p[:, 1], p[:, 2], theta)])
    return inside, out


def _segments(
    ax: Axes,
    segs: FloatArray,
    color: str,
    width: float,
    label: str,
    *,
    style: str = "-",
    alpha: float = 1.0,
) -> None:
    if len(segs) == 0:
        return
    ax.add_collection(
        LineCollection(
            list(segs),
            colors=color,
            linewidths=width,
            linestyles=style,
            alpha=alpha,
            label=label,
            zorder=2,
        )
    )


def _corners(ax: Axes, corners: FloatArray, matched: np.ndarray) -> None:
    """Corners, green where matched with the reference and orange where not."""
    for sel, color, what in (
        (matched, COLORS["corner"], "matched"),
        (~matched, COLORS["corner_unmatched"], "unmatched"),
    ):
        ax.scatter(
            corners[sel, 0],
            corners[sel, 1],
            s=55,
            c=color,
            edgecolors="black",
            linewidths=0.5,
            label=f"{what} corners ({int(sel.sum())})",
            zorder=4,
        )


def _laser(ax: Axes, pose: Pose2, color: str, label: str | None) -> None:
    """A small triangle pointing along the laser's x axis."""
    c, s = math.cos(pose.theta_rad), math.sin(pose.theta_rad)
    tri = np.array([(0.35, 0.0), (-0.15, 0.15), (-0.15, -0.15), (0.35, 0.0)])
    pts = tri @ np.array([[c, s], [-s, c]]) + (pose.x_m, pose.y_m)
    ax.fill(pts[:, 0], pts[:, 1], color=color, alpha=0.8, label=label, zorder=6)


def _ends(ax: Axes, xy: FloatArray) -> None:
    ax.plot(*xy[0], marker="o", color="black", ms=6, label="start", ls="none")
    ax.plot(*xy[-1], marker="s", color="black", ms=6, label="end", ls="none")


def _metres(ax: Axes, adjustable: Literal["box", "datalim"] = "datalim") -> None:
    ax.set_aspect("equal", adjustable=adjustable)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, alpha=0.3)


def _in_view(xy: FloatArray, segs: FloatArray) -> FloatArray:
    """The points worth framing: all but the farthest 5 % strays (a lone return at 17 m would
    shrink the scene to a corner), never cutting off a line."""
    if xy.shape[0] < 50:
        return xy
    r = np.hypot(xy[:, 0], xy[:, 1])
    reach = float(np.percentile(r, 95))
    if len(segs):
        reach = max(reach, float(np.hypot(segs[..., 0], segs[..., 1]).max()))
    return np.asarray(xy[r <= reach * 1.05])


def _fit(ax: Axes, xy: FloatArray) -> tuple[float, float]:
    """Limits around the points and the laser (the shared axes follow), with a margin; the
    spans (x, y) they give."""
    if xy.shape[0] == 0:
        xy = np.array([(-5.0, -5.0), (5.0, 5.0)])
    lo, hi = np.minimum(xy.min(axis=0), -0.5), np.maximum(xy.max(axis=0), 0.5)
    pad = 0.05 * float(max(hi - lo)) + 0.2
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    return float(hi[0] - lo[0] + 2 * pad), float(hi[1] - lo[1] + 2 * pad)


def _save(
    fig: Figure, out: Path, counts: dict[str, int], figures: dict[str, float] | None = None
) -> Drawn:
    canvas = FigureCanvasAgg(fig)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    canvas.print_png(str(out))  # type: ignore[no-untyped-call]
    w, h = canvas.get_width_height()
    return Drawn(out, (int(w), int(h)), counts, figures or {})


def image_pixels(path: Path) -> Any:
    """The PNG's pixels as an (h, w, 3|4) float array (for tests and checks)."""
    import matplotlib.image as mpimg

    return mpimg.imread(str(path))


__all__ = ["COLORS", "Drawn", "draw_map", "draw_scan", "draw_trajectory", "interpolate_at"]
