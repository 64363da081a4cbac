"""Global localisation's exhaustive fallback: the scan correlated with the whole map.

Where a scan shows too few corners for the corner hash (`relocalise.CornerHash`) — aisles of
pallet faces seen square-on, a grid-only map's ragged walls — the pose is searched for
directly, coarse to fine. The rotation first: the scan's wall directions against the map's
(both histograms of normal angles modulo π, circularly correlated: a few peaks, each also
turned by π). Then, for each rotation, the translation over the whole map at once: the scan's
points rasterised and cross-correlated with the map's likelihood field by FFT (one product of
transforms, whatever the map's size), whose best separated peaks are the candidates. The fine
step is the caller's: each candidate is registered to the map (`localiser_fit.fit_to_map`)
and verified over several scans.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from estimator.mapping.map_index import COL_NX, COL_NY, COL_RHO, COL_RHO2, COL_W, COL_W2, MapIndex
from estimator.scan import FloatArray


@dataclass(frozen=True, slots=True)
class SearchParams:
    """The correlative search.

    Attributes:
        resolution_m: cell of the likelihood field and of the rasterised scan.
        sigma_m: the field's width (a point this far from the map scores e^-½).
        patch_m: side of the square the scan is rasterised into (twice the useful range).
        bins: directions histogram bins over π.
        smooth_rad: the histograms' smoothing.
        rotations: at most this many rotation peaks (each also turned by π) ...
        rotation_share: ... of at least this share of the best peak.
        peaks: translation candidates per rotation ...
        peak_sep_m: ... at least this far apart.
    """

    resolution_m: float = 0.1
    sigma_m: float = 0.1
    patch_m: float = 24.0
    bins: int = 360
    smooth_rad: float = math.radians(1.0)
    rotations: int = 2
    rotation_share: float = 0.5
    peaks: int = 4
    peak_sep_m: float = 1.0


@dataclass(frozen=True, slots=True, eq=False)
class FieldSearch:
    """The map's likelihood field (its FFT) and direction histogram.

    Attributes:
        spectrum: rfft2 of the zero-padded field.
        shape: the padded field's shape (rows, cols).
        field_shape: the unpadded field's shape.
        origin_xy: map position of the field's cell (0, 0) corner.
        histogram: (bins,) the map's normal directions modulo π.
        params: the search's parameters.
    """

    spectrum: np.ndarray
    shape: tuple[int, int]
    field_shape: tuple[int, int]
    origin_xy: tuple[float, float]
    histogram: FloatArray
    params: SearchParams

    @staticmethod
    def build(index: MapIndex, params: SearchParams | None = None) -> FieldSearch:
        prm = params if params is not None else SearchParams()
        res = prm.resolution_m
        fine = index.resolution_m
        rows_f, cols_f = index.cells.shape
        x0, y0 = index.origin_xy
        rows = math.ceil(rows_f * fine / res)
        cols = math.ceil(cols_f * fine / res)
        cx = x0 + (np.arange(cols) + 0.5) * res
        cy = y0 + (np.arange(rows) + 0.5) * res
        gx, gy = np.meshgrid(cx, cy)
        pts = np.column_stack((gx.reshape(-1), gy.reshape(-1)))
        row = index.lookup(pts)
        r = row[COL_NX] * pts[:, 0] + row[COL_NY] * pts[:, 1] - row[COL_RHO]
        r2 = row[COL_W2] * (pts[:, 1] - row[COL_RHO2])
        d2 = r * r + r2 * r2
        field = np.where(row[COL_W] > 0, np.exp(-0.5 * d2 / prm.sigma_m**2), 0.0)
        # Single precision: the FFTs are the search's cost, and a peak needs no more.
        field = field.reshape(rows, cols).astype(np.float32)
        patch = math.ceil(prm.patch_m / res)
        shape = (_fast_len(rows + patch), _fast_len(cols + patch))
        spectrum = np.fft.rfft2(field, s=shape)
        # Directions: every primitive's normal (lines weighted by nothing more than their
        # samples' share of the field: cells near them), as the field's cells vote.
        near = (row[COL_W] > 0) & (d2 < (0.5 * res) ** 2) & (row[COL_W2] == 0)
        alpha = np.arctan2(row[COL_NY][near], row[COL_NX][near])
        histogram = _histogram(alpha, np.ones(alpha.size), prm)
        return FieldSearch(spectrum, shape, (rows, cols), (x0, y0), histogram, prm)

    def rotations(self, normals_rad: FloatArray, weights: FloatArray) -> FloatArray:
        """Candidate rotations (laser → map) from the scan's normal directions."""
        prm = self.params
        h = _histogram(normals_rad, weights, prm)
        if not h.any() or not self.histogram.any():
            return np.zeros(0)
        # corr[k] = Σ h[i] · map[i + k]: the map's directions are the scan's turned by k bins.
        corr = np.fft.irfft(np.conj(np.fft.rfft(h)) * np.fft.rfft(self.histogram), n=prm.bins)
        width = math.pi / prm.bins
        out: list[float] = []
        c = corr.copy()
        best = float(c.max())
        sep = max(round(math.radians(5.0) / width), 1)
        for _ in range(prm.rotations):
            k = int(np.argmax(c))
            if c[k] < prm.rotation_share * best or c[k] <= 0:
                break
            # Sub-bin peak by a parabola through the neighbours.
            a, b, d = corr[(k - 1) % prm.bins], corr[k], corr[(k + 1) % prm.bins]
            denom = a - 2 * b + d
            frac = 0.5 * (a - d) / denom if denom < 0 else 0.0
            theta = (k + frac) * width
            out += [theta, theta + math.pi]
            for j in range(-sep, sep + 1):
                c[(k + j) % prm.bins] = -np.inf
        return np.asarray(np.remainder(np.array(out) + math.pi, math.tau) - math.pi)

    def translations(
        self, points_xy: FloatArray, theta_rad: float
    ) -> tuple[FloatArray, FloatArray]:
        """The best separated translations for the scan turned by `theta_rad`: (k, 2) and
        their scores (share of the points' best possible field sum)."""
        prm = self.params
        res = prm.resolution_m
        patch = math.ceil(prm.patch_m / res)
        half = 0.5 * patch * res
        c, s = math.cos(theta_rad), math.sin(theta_rad)
        qx = c * points_xy[:, 0] - s * points_xy[:, 1]
        qy = s * points_xy[:, 0] + c * points_xy[:, 1]
        j = np.floor((qx + half) / res).astype(np.intp)
        i = np.floor((qy + half) / res).astype(np.intp)
        ok = (i >= 0) & (i < patch) & (j >= 0) & (j < patch)
        image = np.zeros((patch, patch), np.float32)
        np.add.at(image, (i[ok], j[ok]), 1.0)
        n = max(int(ok.sum()), 1)
        spec = np.fft.rfft2(image, s=self.shape)
        corr = np.fft.irfft2(self.spectrum * np.conj(spec), s=self.shape)
        rows, cols = self.field_shape
        h, w = self.shape
        # Shifts a (rows) and b (cols): the patch cell (i, j) lands on field cell (i+a, j+b),
        # a translation of origin + (b, a)·res + half. Negative shifts wrap round.
        sep = max(round(prm.peak_sep_m / res), 1)
        out, scores = [], []
        for _ in range(prm.peaks):
            flat = int(np.argmax(corr))
            a, b = divmod(flat, w)
            value = float(corr[a, b])
            if value <= 0.0:
                break
            sa = a if a < h - patch else a - h
            sb = b if b < w - patch else b - w
            out.append((self.origin_xy[0] + sb * res + half, self.origin_xy[1] + sa * res + half))
            scores.append(value / n)
            ra = np.arange(a - sep, a + sep + 1) % h
            rb = np.arange(b - sep, b + sep + 1) % w
            corr[np.ix_(ra, rb)] = 0.0
        del rows, cols
        return np.array(out).reshape(-1, 2), np.array(scores)

    def candidates(
        self, points_xy: FloatArray, normals_rad: FloatArray, weights: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Candidate laser poses (k, 3) in the map, best first, and their scores."""
        poses, scores = [], []
        for theta in self.rotations(normals_rad, weights).tolist():
            t, sc = self.translations(points_xy, theta)
            for (x, y), v in zip(t.tolist(), sc.tolist(), strict=True):
                poses.append((x, y, theta))
                scores.append(v)
        if not poses:
            return np.zeros((0, 3)), np.zeros(0)
        order = np.argsort(-np.array(scores), kind="stable")
        return np.array(poses)[order], np.array(scores)[order]


def _histogram(alpha_rad: FloatArray, weights: FloatArray, prm: SearchParams) -> FloatArray:
    """Normal directions modulo π, binned and circularly smoothed."""
    width = math.pi / prm.bins
    k = np.floor(np.mod(alpha_rad, math.pi) / width).astype(np.intp) % prm.bins
    h = np.bincount(k, weights=weights, minlength=prm.bins).astype(np.float64)
    sigma = max(prm.smooth_rad / width, 0.5)
    offsets = np.arange(-int(3 * sigma) - 1, int(3 * sigma) + 2)
    kernel = np.exp(-0.5 * (offsets / sigma) ** 2)
    out = np.zeros_like(h)
    for o, kv in zip(offsets.tolist(), kernel.tolist(), strict=True):
        out += kv * np.roll(h, o)
    return out


def _fast_len(n: int) -> int:
    """The next size ≥ n with only factors 2, 3 and 5 (fast FFT)."""
    m = n
    while True:
        k = m
        for p in (2, 3, 5):
            while k % p == 0:
                k //= p
        if k == 1:
            return m
        m += 1
