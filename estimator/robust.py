"""The robust estimator: lines and corners for the guess, points against lines for precision.

Per scan: predict with constant velocity, deskew, extract lines and corners, match corners
with the keyframe (RANSAC-checked), start from their closed-form fit, refine by Gauss-Newton
point-to-line against the keyframe's TLS lines with the corners and the prediction as extra
terms, then read an honest covariance off the information matrix.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from estimator.association import consistent_pairs, match_corners, rotation_from_lines
from estimator.covariance import covariance_from_information, rotate_covariance
from estimator.deskew import deskew
from estimator.features import Features, extract, refit
from estimator.keyframe import Keyframe, needs_new_keyframe
from estimator.motion import ConstantVelocity
from estimator.params import RobustParams
from estimator.registration import CornerTerms, Registration, register
from estimator.scan import MAX_PLAUSIBLE_RANGE_M, FloatArray, Scan
from estimator.solve import weighted_kabsch
from estimator.types import Corner, Pose2, PoseEstimate


@dataclass(frozen=True, slots=True, eq=False)
class CornerPairs:
    """Corners matched with the keyframe's.

    Attributes:
        cur: indices of the matched corners in the current scan.
        src, dst: (m, 2) their positions, current and keyframe frames.
        info: (m, 2, 2) information of each pair's difference.
    """

    cur: np.ndarray
    src: FloatArray
    dst: FloatArray
    info: FloatArray


class RobustEstimator:
    """Scan-to-keyframe lidar odometry from lines, corners and points (see the module doc).

    Args:
        params: the one parameter set, fixed for the estimator's life; the defaults serve
            every sensor and log.
    """

    def __init__(self, params: RobustParams | None = None) -> None:
        self.params = params if params is not None else RobustParams()
        prm = self.params
        # The prediction's information in the registration, fixed by the parameters.
        self._prior_info = np.diag(
            [prm.prior_sigma_m**-2, prm.prior_sigma_m**-2, prm.prior_sigma_rad**-2]
        )
        self._motion = ConstantVelocity()
        self._pose = Pose2()
        self._keyframe: Keyframe | None = None

    def reset(self, pose: Pose2 = Pose2()) -> None:  # noqa: B008 (Pose2 is frozen)
        """Forget the keyframe and the motion; continue from `pose` at the next scan."""
        self._pose = pose
        self._keyframe = None
        self._motion.reset()

    def finish(self) -> None:
        """Build the index of a keyframe the last update made: work the next update would
        otherwise do first, which a caller can do after publishing the pose."""
        if self._keyframe is not None:
            self._keyframe.index  # noqa: B018 (built on first access)

    def update(self, scan: Scan, motion_prior: Pose2 | None = None) -> PoseEstimate:
        """Register `scan` and return the pose after it (never raises on bad data, never NaN).

        `motion_prior`, the motion since the last scan from another source (wheel odometry),
        replaces the constant-velocity prediction where it is finite.
        """
        t0 = time.perf_counter()
        prm = self.params
        # Predict: with the prior when there is one, else with constant velocity.
        motion = (
            motion_prior
            if motion_prior is not None and motion_prior.is_finite()
            else self._motion.predict(scan.stamp_ns)
        )
        predicted = self._pose.compose(motion)
        # Preprocess: the valid points, deskewed into the frame at the stamp.
        raw, angles, tau, spacing = self._points(scan)
        if raw.shape[0] < prm.min_points:
            return self._coast(scan, predicted, t0)
        velocity = self._motion.velocity
        # Extract lines and corners.
        feats = extract(raw if tau is None else deskew(raw, tau, velocity), angles, spacing, prm)
        if not _usable(feats, prm.min_points):
            return self._coast(scan, predicted, t0)
        kf = self._keyframe
        if kf is None:
            self._keyframe = Keyframe(predicted, feats, scan.stamp_ns, prm)
            return self._accept(scan, predicted, np.zeros((3, 3)), feats, None, 0.0, t0)
        # Match corners with the keyframe's, keeping the rigidly consistent set.
        x_pred = _vec(kf.pose.between(predicted))
        pairs = self._match_corners(feats, kf, x_pred)
        # Starts: the prediction turned by the walls' vote; the prediction; still; the corners.
        starts = self._starts(feats, kf, x_pred, motion, pairs)
        # Refine on the points against the keyframe's lines; the best-supported start wins.
        reg = self._register(feats.xy, kf, starts, x_pred, pairs)
        redeskewed = False
        if tau is not None and reg.matched >= prm.min_points:
            # Deskew again with the velocity this scan itself implies and refine at the narrow
            # gate: deskewing with the last scan's velocity alone feeds its error back and
            # oscillates.
            implied = self._motion.implied_velocity(
                self._pose.between(kf.pose.compose(_pose(reg.x))), scan.stamp_ns
            )
            if _bend_m(velocity, implied, float(np.abs(tau).max())) > prm.range_sigma_m:
                velocity, redeskewed = implied, True
                reg = self._register(deskew(raw, tau, velocity), kf, [reg.x], x_pred, pairs, 2)
        if reg.matched < prm.min_points or not np.all(np.isfinite(reg.info_geometry)):
            # Lost: re-anchor on this scan at the predicted pose, so that tracking resumes.
            self._keyframe = Keyframe(predicted, feats, scan.stamp_ns, prm)
            return self._coast(scan, predicted, t0)
        # Covariance from the information; unconstrained directions inflated and flagged.
        cov, degenerate = covariance_from_information(
            reg.info_geometry,
            max(reg.residual_m / prm.range_sigma_m, 1.0),
            prm.degenerate_ratio,
            prm.degenerate_sigma_m,
        )
        # Accept the pose; renew the keyframe after enough motion or too little overlap.
        rel = _pose(reg.x)
        pose = kf.pose.compose(rel)
        if needs_new_keyframe(rel, reg.matched / reg.queried, prm):
            # A keyframe keeps the scan as deskewed by its own velocity.
            kf_feats = (
                refit(feats, deskew(raw, tau, velocity), prm)
                if redeskewed and tau is not None
                else feats
            )
            self._keyframe = Keyframe(pose, kf_feats, scan.stamp_ns, prm)
        matched = np.zeros(len(feats.corners), dtype=bool)
        matched[pairs.cur] = True
        cov = rotate_covariance(cov, kf.pose.theta_rad)
        return self._accept(
            scan, pose, cov, feats, matched, reg.residual_m, t0, degenerate=degenerate
        )

    # --- steps -------------------------------------------------------------------------------

    def _match_corners(self, feats: Features, kf: Keyframe, x: FloatArray) -> CornerPairs:
        """Gated nearest-neighbour corner matches around `x`, RANSAC-checked."""
        prm = self.params
        cur, ref = feats.corners, kf.features.corners
        ci, ri = match_corners(cur, ref, x, prm.corner_gate_m, prm.corner_angle_gate_rad)
        inl = consistent_pairs(cur.xy[ci], ref.xy[ri], prm.corner_inlier_m)
        ci, ri = ci[inl], ri[inl]
        return CornerPairs(
            ci, cur.xy[ci], ref.xy[ri], _pair_information(feats, kf.features, ci, ri, float(x[2]))
        )

    def _starts(
        self, feats: Features, kf: Keyframe, x_pred: FloatArray, motion: Pose2, pairs: CornerPairs
    ) -> list[FloatArray]:
        """Initial guesses for the registration, the most likely first."""
        prm = self.params
        x_vote = self._voted(feats, kf, x_pred)
        starts = [x_vote]
        if abs(x_vote[2] - x_pred[2]) > prm.rotation_sigma_rad:
            starts.append(x_pred)
        if abs(motion.theta_rad) > 0.5 * prm.rotation_window_rad:
            # A fast turn may have stopped (the vote's window around the prediction would then
            # miss it): also start from standing still.
            starts.append(self._voted(feats, kf, _vec(kf.pose.between(self._pose))))
        if pairs.cur.size >= 2:
            weight = np.trace(pairs.info, axis1=1, axis2=2)
            x_c = weighted_kabsch(pairs.src, pairs.dst, weight)
            if _close(x_c, x_pred, prm.corner_gate_m, prm.rotation_window_rad) and not any(
                _close(x_c, x, prm.icp_gate_m[1], prm.rotation_sigma_rad) for x in starts
            ):
                starts.append(x_c)
        return starts

    def _register(
        self,
        xy: FloatArray,
        kf: Keyframe,
        starts: list[FloatArray],
        x_pred: FloatArray,
        pairs: CornerPairs,
        last_iterations: int = 0,
    ) -> Registration:
        """Point-to-line registration of the points `xy` from each start's first (wide-gate)
        iterations; the best-supported one continues to the end of the schedule. With
        `last_iterations`, only that many of the narrowest iterations run (a refinement)."""
        prm = self.params
        prior = self._prior_info
        # Dense scans are thinned on the query side (the reference keeps every point).
        query = xy[:: -(-xy.shape[0] // prm.max_query_points)]
        corners = CornerTerms(pairs.src, pairs.dst, pairs.info)

        def run(x0: FloatArray, iterations: range) -> Registration:
            return register(query, kf.index, x0, x_pred, prior, corners, prm, iterations)

        if last_iterations:
            return run(starts[0], range(prm.icp_iterations - last_iterations, prm.icp_iterations))
        full = range(prm.icp_iterations)
        reg = run(starts[0], full)
        if len(starts) == 1 or reg.matched >= prm.good_overlap * reg.queried:
            return reg
        # The likeliest start did not explain the scan well: try the others too.
        wide = range(prm.icp_multistart_iterations)
        x_start = max((run(x, wide) for x in starts[1:]), key=lambda r: r.support).x
        other = run(x_start, full)
        return other if other.support > reg.support else reg

    # --- steps -------------------------------------------------------------------------------

    def _points(self, scan: Scan) -> tuple[FloatArray, FloatArray, FloatArray | None, float]:
        """Valid, finite, in-range points (laser frame, each in its own beam's sensor frame),
        their angles, their beam times when the scan has them, and the beam spacing."""
        with np.errstate(invalid="ignore"):
            ok = (
                scan.valid
                & np.isfinite(scan.ranges_m)
                & np.isfinite(scan.angles_rad)
                & (scan.ranges_m > 0.0)
                & (scan.ranges_m < min(scan.max_range_m, MAX_PLAUSIBLE_RANGE_M))
            )
        r, a = scan.ranges_m[ok], scan.angles_rad[ok]
        xy = np.column_stack((r * np.cos(a), r * np.sin(a)))
        tau = None
        offsets = scan.time_offsets_s
        if offsets is not None and offsets.shape == scan.ranges_m.shape:
            tau = offsets[ok]
            if not np.all(np.isfinite(tau)):
                tau = None
        # Mean beam step (wrapped, so that a scan crossing ±π is no special case).
        steps = np.diff(a)
        spacing = (
            float(np.abs(np.remainder(steps + math.pi, math.tau) - math.pi).mean())
            if steps.size
            else 0.0
        )
        return xy, a, tau, spacing

    def _voted(self, feats: Features, kf: Keyframe, x: FloatArray) -> FloatArray:
        """`x` with its rotation replaced by the walls' vote around it."""
        prm = self.params
        out = x.copy()
        out[2] = rotation_from_lines(
            feats.lines,
            kf.features.lines,
            float(x[2]),
            prm.rotation_window_rad,
            prm.rotation_sigma_rad,
        )
        return out

    def _accept(
        self,
        scan: Scan,
        pose: Pose2,
        cov: FloatArray,
        feats: Features,
        matched: np.ndarray | None,
        residual_m: float,
        t0: float,
        *,
        degenerate: bool = False,
    ) -> PoseEstimate:
        """Take `pose` as this scan's: move the motion model on and report."""
        if not (pose.is_finite() and np.all(np.isfinite(cov))):
            return self._coast(scan, self._pose.compose(self._motion.predict(scan.stamp_ns)), t0)
        self._motion.update(self._pose.between(pose), scan.stamp_ns)
        velocity = self._motion.velocity
        self._pose = pose
        c = feats.corners
        flags = matched if matched is not None else np.zeros(len(c), dtype=bool)
        corners = tuple(
            Corner(float(x), float(y), float(ang), bool(f))
            for (x, y), ang, f in zip(c.xy, c.angle_rad, flags, strict=True)
        )
        return PoseEstimate(
            stamp_ns=scan.stamp_ns,
            pose=pose,
            velocity=velocity,
            covariance=cov,
            corners_seen=len(c),
            corners_matched=int(flags.sum()),
            residual_m=residual_m if math.isfinite(residual_m) else 0.0,
            degenerate=degenerate,
            updated=True,
            corners=corners,
            compute_s=time.perf_counter() - t0,
        )

    def _coast(self, scan: Scan, predicted: Pose2, t0: float) -> PoseEstimate:
        """A scan that cannot be used: keep the motion model's pose, say so, inflate."""
        prm = self.params
        if not predicted.is_finite():
            predicted = self._pose
        self._motion.coast(scan.stamp_ns)
        self._pose = predicted
        cov = np.diag([prm.lost_sigma_m**2, prm.lost_sigma_m**2, prm.lost_sigma_rad**2])
        velocity = self._motion.velocity
        if not all(map(math.isfinite, velocity)):
            velocity = (0.0, 0.0, 0.0)
        return PoseEstimate(
            stamp_ns=scan.stamp_ns,
            pose=predicted,
            velocity=velocity,
            covariance=cov,
            degenerate=True,
            updated=False,
            compute_s=time.perf_counter() - t0,
        )


def _usable(feats: Features, min_points: int) -> bool:
    """Whether a scan's geometry can fix a pose: two lines (a corridor at least), or one line
    and enough other structure. A single wall alone cannot, nor can a cloud without lines."""
    n_lines = len(feats.lines)
    if n_lines >= 2:
        return True
    on_lines = int((feats.lines.stop - feats.lines.start).sum()) if n_lines else 0
    return n_lines == 1 and feats.xy.shape[0] - on_lines >= min_points


def _bend_m(a: tuple[float, float, float], b: tuple[float, float, float], tau_s: float) -> float:
    """How far points at 10 m, `tau_s` from the scan's stamp, move when deskewed with velocity
    b instead of a."""
    return tau_s * (math.hypot(a[0] - b[0], a[1] - b[1]) + 10.0 * abs(a[2] - b[2]))


def _pose(x: FloatArray) -> Pose2:
    return Pose2(float(x[0]), float(x[1]), float(x[2]))


def _vec(pose: Pose2) -> FloatArray:
    return np.array([pose.x_m, pose.y_m, pose.theta_rad])


def _close(a: FloatArray, b: FloatArray, dist_m: float, angle_rad: float) -> bool:
    return bool(
        math.hypot(a[0] - b[0], a[1] - b[1]) < dist_m
        and abs(math.remainder(float(a[2] - b[2]), math.tau)) < angle_rad
    )


def _pair_information(
    cur: Features, ref: Features, ci: np.ndarray, ri: np.ndarray, theta_rad: float
) -> FloatArray:
    """Information of R·c_cur − c_ref for each matched corner pair."""
    if ci.size == 0:
        return np.zeros((0, 2, 2))
    c, s = math.cos(theta_rad), math.sin(theta_rad)
    rot = np.array([[c, -s], [s, c]])
    cov = rot @ cur.corners.cov[ci] @ rot.T + ref.corners.cov[ri]
    # 2×2 inverses written out (numpy's batched inverse costs more at a handful of pairs);
    # every covariance holds the corner noise floor, so the determinant is positive.
    a, b, d = cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 1]
    inv_det = 1.0 / (a * d - b * b)
    inv = np.empty_like(cov)
    inv[:, 0, 0] = d * inv_det
    inv[:, 0, 1] = inv[:, 1, 0] = -b * inv_det
    inv[:, 1, 1] = a * inv_det
    return np.asarray(inv)
