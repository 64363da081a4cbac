"""The paper's method, kept faithful: Ozcan & Atali, "Lidar Based Position Estimation in
Warehouse Logistics" (`../shared/paper/lidar-position-estimation.md`).

Per scan: group consecutive points by the derivative of eq. 1, fit each group with the
least-squares line y = a + b·x (eqs. 2–4), intersect consecutive lines (eq. 8), match the
intersection points with those of the previous scan, and get the motion from two matched points
(eqs. 9–15). It stays as published so that the robust mode's gain is measured against the paper
itself; its known weaknesses (dx/dy and y = a + b·x on vertical runs, virtual intersections of
far or near-parallel lines, drift while standing still) are deliberately kept.

Readings the paper leaves open, and what this module chose:

* Eq. 1, grouping. The derivative f' = Δx/Δy of a step is compared through its arctangent, the
  step's direction angle modulo π (dx/dy = tan β for β = atan2(Δx, Δy), and dx/dy cannot tell a
  direction from its reverse). That never divides by Δy and treats every orientation alike. The
  group's derivative is that of the sum of its steps (its first to its latest point). A point
  whose step from the previous point turns by more than `split_angle_rad` from it starts a new
  group; repeated points (zero steps) have no direction and join the current group. The paper
  has no range-gap rule, so none is added.
* Eqs. 2–4 with the denominator n·Σx² − (Σx)² (the printed eq. 4 misplaces a parenthesis). A
  group whose denominator vanishes is vertical: y = a + b·x cannot represent it, so it is skipped
  and counted. Groups under `min_group_points` points are not fitted: the paper gives no minimum,
  but a line through two noisy points is noise.
* Eq. 8: consecutive fitted lines, in scan order, intersect unless b_i = b_{i−1}.
* Matching "with the previous intersection points": nearest neighbour within `match_gate_m`,
  one-to-one, closest pairs first, against the previous scan only (no keyframe, no prediction).
* Eqs. 9–15. The points' displacement Δd_i = P_i − P_{i−1} is a rotation part Δd_θi, perpendicular
  to the radius of the previous point (direction α_i = φ_i + π/2, magnitude l_i·Δθ), plus a
  translation Δd common to all points. Eq. 15 as printed needs Δd_θj = Δd_θi·l_j/l_i (eq. 9);
  eqs. 10 and 13 print the ratio inverted, which would not give eq. 15. Eq. 15 uses the x
  components; its y twin follows from the same eqs. 13–14 and is used for the pair and component
  with the larger denominator (the printed x form is singular when both points share a y).
  Of the matched points, the pair with the best-conditioned denominator is used: the paper
  solves with two points and says nothing on choosing them (on the CARMEN logs the closest
  pair, the two best matches or the two sharpest corners all did several times worse).
* The solution is first-order in Δθ (the paper's vectors). The points moved by the rigid
  transform (Δd, Δθ), so the laser moved by its inverse, composed into the trajectory. Fewer
  than two matches (the first scan, too) leave the pose where it was, with `updated` False.
* Covariance: the paper gives none. A fixed diagonal when updated, a large one when not.
* Not in the paper, so not here: the seam of 360° scans, motion distortion, keyframes.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from estimator.odometry import OdometryTrack
from estimator.scan import MAX_PLAUSIBLE_RANGE_M, FloatArray, Scan
from estimator.types import Corner, Pose2, PoseEstimate, wrap_angle

IntArray = npt.NDArray[np.intp]

_ORIGIN = Pose2()  # frozen, so a safe shared default


@dataclass(frozen=True, slots=True)
class PaperParams:
    """The paper mode's few choices; one set serves every log.

    Attributes:
        split_angle_rad: a step whose direction differs from its group's by more than this starts
            a new group (eq. 1's threshold, applied to the arctangent of the derivative). 45°
            lies between the step-direction noise of a 1° SICK at 2–3 m (about 20°) and the 90°
            of building corners; 30° and 60° score about the same on the CARMEN logs.
        min_group_points: smallest group that is fitted with a line.
        vertical_var_m2: a group whose x variance ((n·Σx² − (Σx)²)/n²) is at or below this is
            vertical and skipped (eq. 4's denominator vanishes, up to rounding).
        match_gate_m: largest distance between an intersection point and its match in the
            previous scan: 1.5 m/s at 5 Hz.
        sigma_xy_m: the fixed translation standard deviation reported when updated.
        sigma_theta_rad: the fixed rotation standard deviation reported when updated.
        lost_sigma_xy_m: translation standard deviation reported when not updated.
        lost_sigma_theta_rad: rotation standard deviation reported when not updated.
    """

    split_angle_rad: float = math.radians(45.0)
    min_group_points: int = 5
    vertical_var_m2: float = 1e-12
    match_gate_m: float = 0.3
    sigma_xy_m: float = 0.05
    sigma_theta_rad: float = math.radians(1.0)
    lost_sigma_xy_m: float = 10.0
    lost_sigma_theta_rad: float = math.pi


@dataclass(frozen=True, slots=True)
class Lines:
    """The fitted lines y = a + b·x of one scan, in scan order, and what could not be fitted."""

    a: FloatArray
    b: FloatArray
    vertical_skipped: int


@dataclass(frozen=True, slots=True)
class Motion:
    """The points' displacement between two scans by eqs. 9–15: p_new ≈ R(Δθ)·p_old + Δd."""

    dx_m: float
    dy_m: float
    dtheta_rad: float


def group_points(xy: FloatArray, split_angle_rad: float) -> IntArray:
    """Group consecutive points by the direction of their derivative (eq. 1).

    Args:
        xy: points in scan order, shape (n, 2).
        split_angle_rad: a step turning by more than this from its group's direction starts a
            new group.

    Returns:
        The group label of each point, shape (n,), non-decreasing from 0.
    """
    n = xy.shape[0]
    starts = np.zeros(n, dtype=np.intp)  # 1 where a point starts a new group
    if n == 0:
        return starts
    x = xy[:, 0].tolist()
    y = xy[:, 1].tolist()
    x_start, y_start = x[0], y[0]
    x_prev, y_prev = x_start, y_start
    cos_sq_limit = math.cos(split_angle_rad) ** 2
    for k in range(1, n):
        x_k, y_k = x[k], y[k]
        dx, dy = x_k - x_prev, y_k - y_prev
        # The group's derivative: that of the sum of its steps, first point to latest point.
        gx, gy = x_prev - x_start, y_prev - y_start
        dot = dx * gx + dy * gy
        # cos² of the angle between the two directions (modulo π, as dx/dy is) below the
        # limit's; zero-length steps or groups have no direction and never split.
        if dot * dot < cos_sq_limit * (dx * dx + dy * dy) * (gx * gx + gy * gy):
            starts[k] = 1
            x_start, y_start = x_k, y_k
        x_prev, y_prev = x_k, y_k
    return np.cumsum(starts)


def fit_lines(xy: FloatArray, labels: IntArray, min_points: int, vertical_var_m2: float) -> Lines:
    """Least-squares lines y = a + b·x of each group (eqs. 2–4), in group order.

    Args:
        xy: points, shape (n, 2).
        labels: non-decreasing group labels from `group_points`, shape (n,).
        min_points: groups with fewer points are not fitted.
        vertical_var_m2: groups whose x variance is at or below this are vertical: skipped and
            counted.

    Returns:
        The lines of the groups that could be fitted, and the number of vertical groups.
    """
    if xy.shape[0] == 0:
        empty = np.zeros(0)
        return Lines(empty, empty, 0)
    x = xy[:, 0]
    y = xy[:, 1]
    n = np.bincount(labels).astype(np.float64)
    sx = np.bincount(labels, weights=x)
    sy = np.bincount(labels, weights=y)
    sxx = np.bincount(labels, weights=x * x)
    sxy = np.bincount(labels, weights=x * y)
    denominator = n * sxx - sx * sx  # eq. 4 with its parenthesis where it belongs
    big = n >= min_points
    vertical = big & (denominator <= vertical_var_m2 * n * n)
    keep = big & ~vertical
    b = (n[keep] * sxy[keep] - sy[keep] * sx[keep]) / denominator[keep]  # eq. 4
    a = (sy[keep] - b * sx[keep]) / n[keep]  # eq. 3
    return Lines(a, b, int(np.count_nonzero(vertical)))


def intersect_consecutive(lines: Lines) -> tuple[FloatArray, FloatArray]:
    """Intersections of each line with the one before it (eq. 8).

    Returns:
        The points, shape (m, 2), and the angle between the two lines of each, in (0, π/2].
        Parallel pairs (b_i = b_{i−1}) and pairs whose intersection overflows are left out.
    """
    a, b = lines.a, lines.b
    if a.shape[0] < 2:
        return np.zeros((0, 2)), np.zeros(0)
    a0, a1, b0, b1 = a[:-1], a[1:], b[:-1], b[1:]
    meet = b1 != b0
    with np.errstate(over="ignore", invalid="ignore"):
        x = (a0[meet] - a1[meet]) / (b1[meet] - b0[meet])  # eq. 8
        y = a1[meet] + b1[meet] * x  # eq. 6
        points = np.column_stack((x, y))
        finite = np.isfinite(points).all(axis=1)
        # tan of the angle between the lines is |(b_i − b_{i−1}) / (1 + b_i·b_{i−1})|.
        angle = np.arctan2(np.abs(b1[meet] - b0[meet]), np.abs(1.0 + b1[meet] * b0[meet]))
    return points[finite], angle[finite]


def match_nearest(previous: FloatArray, current: FloatArray, gate_m: float) -> IntArray:
    """One-to-one nearest-neighbour matches within a gate, closest pairs first.

    Args:
        previous: the previous scan's intersection points, shape (p, 2).
        current: this scan's intersection points, shape (c, 2).
        gate_m: largest accepted distance.

    Returns:
        Pairs (index in previous, index in current), shape (k, 2), closest first.
    """
    if previous.shape[0] == 0 or current.shape[0] == 0:
        return np.zeros((0, 2), dtype=np.intp)
    dist = np.hypot(
        previous[:, None, 0] - current[None, :, 0], previous[:, None, 1] - current[None, :, 1]
    )
    prev_idx, cur_idx = np.nonzero(dist <= gate_m)
    order = np.argsort(dist[prev_idx, cur_idx], kind="stable")
    used_prev: set[int] = set()
    used_cur: set[int] = set()
    pairs: list[tuple[int, int]] = []
    for p, c in zip(prev_idx[order].tolist(), cur_idx[order].tolist(), strict=True):
        if p not in used_prev and c not in used_cur:
            used_prev.add(p)
            used_cur.add(c)
            pairs.append((p, c))
    return np.array(pairs, dtype=np.intp).reshape(-1, 2)


def motion_from_two_points(
    pi_prev: tuple[float, float],
    pi_cur: tuple[float, float],
    pj_prev: tuple[float, float],
    pj_cur: tuple[float, float],
    use_y: bool = False,
) -> Motion | None:
    """The points' rotation and translation from two matched intersection points (eqs. 9–15).

    Args:
        pi_prev, pi_cur: point i in the previous and in the current scan (laser frames).
        pj_prev, pj_cur: point j likewise.
        use_y: solve eq. 15's y twin instead of the printed x form.

    Returns:
        The motion of the points, or None when the chosen denominator vanishes.
    """
    # Radius l and direction α of the angular displacement (⟂ to the radius) of each point.
    li, lj = math.hypot(*pi_prev), math.hypot(*pj_prev)
    alpha_i = math.atan2(pi_prev[1], pi_prev[0]) + math.pi / 2.0
    alpha_j = math.atan2(pj_prev[1], pj_prev[0]) + math.pi / 2.0
    # Δd_i and Δd_j, the displacement vectors of the two points.
    ddi = (pi_cur[0] - pi_prev[0], pi_cur[1] - pi_prev[1])
    ddj = (pj_cur[0] - pj_prev[0], pj_cur[1] - pj_prev[1])
    trig = math.sin if use_y else math.cos
    k = 1 if use_y else 0
    denominator = lj * trig(alpha_j) - li * trig(alpha_i)
    if denominator == 0.0:
        return None
    # Eq. 15 divided by l_i: Δθ = Δd_θi / l_i (eq. 9), without dividing by l_i itself.
    dtheta = (ddj[k] - ddi[k]) / denominator
    dd_theta_i = dtheta * li  # eq. 15
    # Eq. 14: the translation common to all points.
    dx = ddi[0] - dd_theta_i * math.cos(alpha_i)
    dy = ddi[1] - dd_theta_i * math.sin(alpha_i)
    if not (math.isfinite(dx) and math.isfinite(dy) and math.isfinite(dtheta)):
        return None
    return Motion(dx, dy, dtheta)


def best_conditioned_pair(previous: FloatArray) -> tuple[int, int, bool] | None:
    """The two matched points and eq. 15 component with the largest denominator.

    Args:
        previous: the matched points in the previous scan, shape (k, 2), k ≥ 2.

    Returns:
        (i, j, use_y), or None when every denominator vanishes (all points coincide).
    """
    # l·cos α = −y and l·sin α = x for α = φ + π/2: the denominators are the coordinate gaps.
    gap_y = np.abs(previous[:, None, 1] - previous[None, :, 1])
    gap_x = np.abs(previous[:, None, 0] - previous[None, :, 0])
    use_y = bool(gap_x.max() > gap_y.max())
    gaps = gap_x if use_y else gap_y
    flat = int(np.argmax(gaps))
    if gaps.flat[flat] == 0.0:
        return None
    i, j = divmod(flat, previous.shape[0])
    return i, j, use_y


class PaperEstimator:
    """The paper's lines-and-intersections odometry, frame to frame (see the module docstring).

    Args:
        params: the method's choices; the defaults serve every log.
    """

    def __init__(self, params: PaperParams | None = None) -> None:
        self.params = params or PaperParams()
        self._pose = Pose2()
        self._reference: FloatArray = np.zeros((0, 2))
        self._reference_stamp_ns: int | None = None
        self.vertical_skipped = 0
        """Groups skipped since construction because y = a + b·x cannot represent them."""

    def reset(self, pose: Pose2 = _ORIGIN) -> None:
        """Forget the previous scan and continue from `pose` (laser in odom) at the next scan."""
        self._pose = pose
        self._reference = np.zeros((0, 2))
        self._reference_stamp_ns = None

    def finish(self) -> None:
        """Nothing is left over from an update (the reference is the last scan's points)."""

    def update(self, scan: Scan, odometry: OdometryTrack | None = None) -> PoseEstimate:
        """Take the next scan and return the pose after it; never raises on bad data.

        The paper's method predicts nothing and fuses nothing, so `odometry` is not used.
        """
        started = time.perf_counter()
        points, angles = self._intersections(scan)
        matches = match_nearest(self._reference, points, self.params.match_gate_m)
        motion: Motion | None = None
        residual_m = 0.0
        if matches.shape[0] >= 2:
            before = self._reference[matches[:, 0]]
            after = points[matches[:, 1]]
            pair = best_conditioned_pair(before)
            if pair is not None:
                i, j, use_y = pair
                (bi, bj), (ai, aj) = before[[i, j]].tolist(), after[[i, j]].tolist()
                motion = motion_from_two_points(
                    (bi[0], bi[1]), (ai[0], ai[1]), (bj[0], bj[1]), (aj[0], aj[1]), use_y
                )
                if motion is not None:
                    residual_m = _residual(motion, before[[i, j]], after[[i, j]])
                    # Points near the float limits (virtual intersections of almost parallel
                    # lines) can overflow here; nothing non-finite may leave the estimator.
                    moved = self._pose.compose(_laser_step(motion))
                    if not (math.isfinite(residual_m) and moved.is_finite()):
                        motion, residual_m = None, 0.0

        matched = np.zeros(points.shape[0], dtype=bool)
        matched[matches[:, 1]] = True
        corners = tuple(
            Corner(x, y, t, m)
            for (x, y), t, m in zip(points.tolist(), angles.tolist(), matched.tolist(), strict=True)
        )
        dt_s = (
            (scan.stamp_ns - self._reference_stamp_ns) * 1e-9
            if self._reference_stamp_ns is not None
            else 0.0
        )
        # The previous scan is always the next reference, used or not: that is the paper.
        self._reference = points
        self._reference_stamp_ns = scan.stamp_ns

        p = self.params
        if motion is None:
            return PoseEstimate(
                stamp_ns=scan.stamp_ns,
                pose=self._pose,
                covariance=np.diag([p.lost_sigma_xy_m**2] * 2 + [p.lost_sigma_theta_rad**2]),
                corners_seen=len(corners),
                corners_matched=int(matches.shape[0]),
                degenerate=True,
                updated=False,
                corners=corners,
                compute_s=time.perf_counter() - started,
            )
        step = _laser_step(motion)
        self._pose = self._pose.compose(step)
        velocity = (
            (step.x_m / dt_s, step.y_m / dt_s, step.theta_rad / dt_s) if dt_s > 0 else (0.0,) * 3
        )
        return PoseEstimate(
            stamp_ns=scan.stamp_ns,
            pose=self._pose,
            velocity=velocity,
            covariance=np.diag([p.sigma_xy_m**2] * 2 + [p.sigma_theta_rad**2]),
            corners_seen=len(corners),
            corners_matched=int(matches.shape[0]),
            residual_m=residual_m,
            degenerate=False,
            updated=True,
            corners=corners,
            compute_s=time.perf_counter() - started,
        )

    def _intersections(self, scan: Scan) -> tuple[FloatArray, FloatArray]:
        """The scan's intersection points (laser frame) and the angles between their lines."""
        ranges = np.asarray(scan.ranges_m, dtype=np.float64)
        bearings = np.asarray(scan.angles_rad, dtype=np.float64)
        shape = ranges.shape
        if len(shape) != 1 or bearings.shape != shape or np.shape(scan.valid) != shape:
            return np.zeros((0, 2)), np.zeros(0)
        # Trust `valid`, but never let a NaN, inf or non-positive reading through.
        with np.errstate(invalid="ignore"):
            use = (
                np.asarray(scan.valid, dtype=bool)
                & np.isfinite(ranges)
                & np.isfinite(bearings)
                & (ranges > 0.0)
                & (ranges < min(scan.max_range_m, MAX_PLAUSIBLE_RANGE_M))
            )
        r, t = ranges[use], bearings[use]
        xy = np.column_stack((r * np.cos(t), r * np.sin(t)))
        p = self.params
        labels = group_points(xy, p.split_angle_rad)
        lines = fit_lines(xy, labels, p.min_group_points, p.vertical_var_m2)
        self.vertical_skipped += lines.vertical_skipped
        return intersect_consecutive(lines)


def _laser_step(motion: Motion) -> Pose2:
    """The laser's motion: the points moved by (Δd, Δθ), so the laser moved by the inverse."""
    return Pose2(motion.dx_m, motion.dy_m, wrap_angle(motion.dtheta_rad)).inverse()


def _residual(motion: Motion, before: FloatArray, after: FloatArray) -> float:
    """RMS distance between the points moved by `motion` and where they were seen, metres."""
    c, s = math.cos(motion.dtheta_rad), math.sin(motion.dtheta_rad)
    moved_x = c * before[:, 0] - s * before[:, 1] + motion.dx_m
    moved_y = s * before[:, 0] + c * before[:, 1] + motion.dy_m
    return float(np.sqrt(np.mean((moved_x - after[:, 0]) ** 2 + (moved_y - after[:, 1]) ** 2)))
