"""The robust estimator: lines and corners for the guess, points against lines for precision.

Per scan: predict with constant velocity, deskew, extract lines and corners, match corners
with the keyframe (RANSAC-checked), start from their closed-form fit, refine by Gauss-Newton
point-to-line against the keyframe's TLS lines with the corners and the prediction as extra
terms, then read an honest covariance off the information matrix.

Poses are `Pose2` throughout; the Gauss-Newton state is an (x, y, θ) array inside the
registration only (`_solver` converts at that boundary, losslessly), and the lever-scaled
linear algebra of `_constrained` and `_disagrees` works on component differences.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from estimator import kernels
from estimator.covariance import (
    LEVER_SCALE,
    covariance_from_eigen,
    eigen,
    rotate_covariance,
    weak_directions,
)
from estimator.deskew import deskew
from estimator.features import Features, extract, refit
from estimator.keyframe import Keyframe, needs_new_keyframe
from estimator.matching import consistent_pairs, match_corners, rotation_from_lines
from estimator.motion import ConstantVelocity
from estimator.odometry import OdometryTrack
from estimator.params import CovarianceParams, RobustParams
from estimator.registration import CornerTerms, Registration, register, thinned
from estimator.scan import MAX_PLAUSIBLE_RANGE_M, FloatArray, Scan
from estimator.solve import weighted_kabsch
from estimator.types import Corner, Pose2, PoseEstimate

# (vx m/s, vy m/s, ω rad/s) in the laser frame, as the motion model and the deskew take it.
Velocity = tuple[float, float, float]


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


@dataclass(frozen=True, slots=True, eq=False)
class Prediction:
    """Where the scan is expected before it is registered, and how sure that is.

    Attributes:
        pose: the predicted laser pose in odom.
        start: where the registration starts: the last pose moved by `motion` (the odometry's
            increment since the keyframe carries every scan's error since then; its last step
            only one).
        motion: the predicted motion since the last scan, in the last laser frame.
        rel: the predicted pose in the keyframe's frame (None before the first keyframe).
        info: (3, 3) information of `rel` as a term of the registration.
        cov: (3, 3) covariance of `rel`: what the pose falls back on where the scan sees
            nothing (a corridor's axis) or is rejected.
        odometry: the prediction is the wheel odometry's (else constant velocity).
        model_cov: (3, 3) the noise model's covariance of the wheels' `rel` (nominal, not
            learnt), against which their disagreement with the lidar is measured (None where
            `rel` is not the wheels' own increment since the keyframe).
    """

    pose: Pose2
    start: Pose2
    motion: Pose2
    rel: Pose2 | None
    info: FloatArray
    cov: FloatArray
    odometry: bool
    model_cov: FloatArray | None = None


@dataclass(frozen=True, slots=True, eq=False)
class Solution:
    """What the scan says its pose in the keyframe's frame is, as it will be taken.

    Attributes:
        fit: the registration it comes from.
        eig: the eigen decomposition of `fit`'s geometric information (lever-scaled).
        rel: the pose in the keyframe's frame, with what the scan cannot see taken from the
            prediction (or the prediction alone, `rejected`).
        cov: (3, 3) covariance of `rel`.
        degenerate: some direction was unseen by the geometry.
        rejected: the lidar was not believed for this scan: the prediction carries the pose.
        wheel_gain: (3, 3) how `rel` moves with the wheels' increment (∂rel / ∂odometry): 0
            where the scan alone decides, the identity where the wheels carry the pose; None
            without odometry.
    """

    fit: Registration
    eig: tuple[FloatArray, FloatArray]
    rel: Pose2
    cov: FloatArray
    degenerate: bool
    rejected: bool = False
    wheel_gain: FloatArray | None = None


class RobustEstimator:
    """Scan-to-keyframe lidar odometry from lines, corners and points (see the module doc),
    fused with wheel odometry when it is given.

    Args:
        params: the one parameter set, fixed for the estimator's life; the defaults serve
            every sensor and log.
    """

    def __init__(self, params: RobustParams | None = None) -> None:
        self.params = params if params is not None else RobustParams()
        # Compiled kernels compile (or load from their cache) now, not at the first scan.
        kernels.prepare()
        reg = self.params.registration
        # The constant-velocity prediction's information in the registration, fixed.
        self._prior_info = np.diag(
            [reg.prior_sigma_m**-2, reg.prior_sigma_m**-2, reg.prior_sigma_rad**-2]
        )
        self._prior_cov = np.diag(
            [reg.prior_sigma_m**2, reg.prior_sigma_m**2, reg.prior_sigma_rad**2]
        )
        self._motion = ConstantVelocity(self.params.motion)
        self._pose = Pose2()
        self._keyframe: Keyframe | None = None
        self._stamp_ns: int | None = None
        # Covariances: of the pose in odom, of the keyframe's pose in odom, and of the last
        # pose in the keyframe's frame.
        self._cov = np.zeros((3, 3))
        self._kf_cov = np.zeros((3, 3))
        self._rel_cov = np.zeros((3, 3))
        self._unseen_since_ns: int | None = None  # since when some direction is unseen
        # The wheels' scale as the lidar measures it (x, y, θ): a 2 % error in the deskew is
        # millimetres, but the same millimetres every scan, and so a drift.
        self._odometry_scale = np.ones(3)
        # The wheels' noise as the lidar measures it: variance multipliers of the noise model
        # (translation, rotation), learnt from their disagreement with confident lidar solves
        # (`_learn_odometry_noise`). One noise model cannot fit every robot's wheels, nor the
        # same wheels on carpet and on tiles; wheels that keep disagreeing weigh less.
        self._odometry_noise = np.ones(2)
        # The lidar's variance in the same units (translation, rotation), averaged the same way:
        # how small a wheel noise the lidar can confirm.
        self._odometry_resolution = np.ones(2)
        # How well that scale is known (variances of the per-step ratios' average, x and θ), and
        # the error a scale known only that well has accumulated along the path since the reset
        # (a covariance in odom, `_drift_cov`): shared by consecutive scans, it adds up faster
        # than the chain of keyframe covariances can express, and is published on top of it.
        self._odometry_scale_var = np.zeros(2)
        self._scale_drift = np.zeros((3, 3))  # a covariance of (x, y, θ) in odom
        self._scale_run = np.zeros(3)  # the motion still correlated with the scale's error

    def reset(self, pose: Pose2 = Pose2()) -> None:  # noqa: B008 (Pose2 is frozen)
        """Forget the keyframe and the motion; continue from `pose` at the next scan."""
        self._pose = pose
        self._keyframe = None
        self._stamp_ns = None
        self._motion.reset()
        self._cov = np.zeros((3, 3))
        self._rel_cov = np.zeros((3, 3))
        self._unseen_since_ns = None
        self._scale_drift = np.zeros((3, 3))
        self._scale_run = np.zeros(3)

    def finish(self) -> None:
        """Build the index of a keyframe the last update made: work the next update would
        otherwise do first, which a caller can do after publishing the pose."""
        if self._keyframe is not None:
            self._keyframe.index  # noqa: B018 (built on first access)

    def update(self, scan: Scan, odometry: OdometryTrack | None = None) -> PoseEstimate:
        """Register `scan` and return the pose after it (never raises on bad data, never NaN).

        `odometry`, the robot's wheel odometry, is fused where it covers the scan's time:
        its increment since the keyframe is a term of the solve weighed by its noise model
        (at the noise learnt from the wheels' disagreement with confident lidar steps,
        `_learn_odometry_noise`), its motion during the sweep deskews the beams, and where it
        and the lidar disagree beyond both uncertainties the lidar is settled or rejected for
        this scan (`_settle`).
        """
        started = time.perf_counter()
        estimate = self._update(scan, odometry)
        # Set in place: the estimate is new and nobody holds it yet (a copy of its 14 fields
        # would cost more than some of the steps it times).
        object.__setattr__(estimate, "compute_s", time.perf_counter() - started)
        return estimate

    def _update(self, scan: Scan, odometry: OdometryTrack | None) -> PoseEstimate:
        """`update`, the steps in order, untimed."""
        min_points = self.params.min_points
        last_stamp_ns, self._stamp_ns = self._stamp_ns, scan.stamp_ns
        pred = self._predict(scan.stamp_ns, last_stamp_ns, odometry)
        raw, angles, tau, spacing = self._points(scan)
        if raw.shape[0] < min_points:
            return self._coast(scan, pred)
        velocity, measured = self._sweep_velocity(scan.stamp_ns, tau, pred, odometry)
        # (The wheels' motion during the sweep is measured as a mean velocity; the lidar's
        # own guess also changes at the sustained acceleration.)
        accel = (0.0, 0.0, 0.0) if measured else self._motion.sweep_acceleration()
        feats = self._features(raw, angles, tau, spacing, velocity, accel)
        if not _usable(feats, min_points):
            return self._coast(scan, pred)
        kf = self._keyframe
        if kf is None or pred.rel is None:
            return self._first_scan(scan, pred, feats)
        start = kf.pose.between(pred.start)
        pairs = self._match_corners(feats, kf, start)
        starts = self._starts(feats, kf, start, pred.motion, pairs)
        if pred.odometry and self._odometry_noise.max() >= self.params.motion.odometry_doubt:
            # Wheels can be wrong for seconds (a slipping or reversed encoder): while they are
            # in doubt the lidar's own constant-velocity guess competes as a start, so that the
            # scan, not the wheels, decides which basin it is in when the first start does not
            # explain it well. (Always, it would cost where the guess is poor: large motion.)
            guess = kf.pose.between(self._pose.compose(self._motion.predict(scan.stamp_ns)))
            gate_m = self.params.registration.gate_m[1]
            rot = self.params.matching.rotation_sigma_rad
            if not any(_close(guess, x, gate_m, rot) for x in starts):
                starts.append(self._voted(feats, kf, guess))
        fit = self._register(feats.xy, kf, starts, pred, pairs)
        # (A velocity the wheels measured stands; a guessed one the scan may correct.)
        redeskewed = (
            None if measured else self._redeskew(raw, tau, velocity, accel, fit, kf, pred, pairs)
        )
        if redeskewed is not None:
            fit, velocity = redeskewed
        if _lost(fit, min_points):
            return self._reanchor(scan, pred, feats, kf)
        sol = self._constrained(fit, eigen(fit.info_geometry), pred)
        sol = self._vetted(sol, kf, pred, feats.xy, pairs)
        pose, cov = self._in_odom(kf, sol)
        if pred.odometry and not (sol.rejected or sol.degenerate):
            alone = self._lidar_alone(sol.fit, pred)
            if alone is not None:
                self._learn_odometry_noise(
                    odometry, pred, sol.fit, *alone, fused=self._pose.between(pose)
                )
                self._learn_odometry_scale(
                    self._pose.between(kf.pose.compose(_pose(alone[0]))), pred.motion
                )
        kf_velocity = velocity if redeskewed is not None else None
        self._renew_keyframe(scan, spacing, sol, pose, cov, feats, raw, tau, kf_velocity, accel)
        return self._accept(
            scan,
            pred,
            pose,
            cov,
            feats,
            None if sol.rejected else pairs.cur,
            sol.fit.residual_m,
            degenerate=sol.degenerate,
            rejected=sol.rejected,
            # (turned from the keyframe's frame into odom's, as a covariance is)
            wheel_gain=None
            if sol.wheel_gain is None
            else rotate_covariance(sol.wheel_gain, kf.pose.theta_rad),
        )

    # --- the steps of `_update`, in order ----------------------------------------------------

    def _predict(
        self, stamp_ns: int, last_stamp_ns: int | None, odometry: OdometryTrack | None
    ) -> Prediction:
        """The wheel odometry's motion where it covers the scan, else constant velocity: the
        registration's start, its prior term, and what the pose falls back on."""
        kf = self._keyframe
        if odometry is not None and last_stamp_ns is not None:
            # Since the keyframe directly, when the track reaches back to it: the increment
            # the registration estimates, with the noise of that whole increment.
            x_odo = odometry.laser_between(kf.stamp_ns, stamp_ns) if kf is not None else None
            step = odometry.laser_between(last_stamp_ns, stamp_ns)
            # At the scale the lidar measures them at: a 2 % scale error is a drift of 2 %.
            x_odo, step = self._scaled(x_odo), self._scaled(step)
            if kf is not None and x_odo is not None and step is not None:
                cov = self._odometry_cov(odometry, x_odo)
                start = self._pose.compose(step)
                return Prediction(
                    kf.pose.compose(x_odo),
                    start,
                    step,
                    x_odo,
                    _inverse3(cov),
                    cov,
                    True,
                    odometry.covariance(x_odo),
                )
            if step is not None:
                pose = self._pose.compose(step)
                cov = self._rel_cov + self._odometry_cov(odometry, step)
                rel = kf.pose.between(pose) if kf is not None else None
                return Prediction(pose, pose, step, rel, _inverse3(cov), cov, True)
        motion = self._motion.predict(stamp_ns)
        pose = self._pose.compose(motion)
        rel = kf.pose.between(pose) if kf is not None else None
        return Prediction(
            pose, pose, motion, rel, self._prior_info, self._rel_cov + self._prior_cov, False
        )

    def _points(self, scan: Scan) -> tuple[FloatArray, FloatArray, FloatArray | None, float]:
        """Valid, finite, in-range points (laser frame, each in its own beam's sensor frame),
        their angles, their beam times when the scan has them, and the beam spacing."""
        ok, xy, a, spacing = kernels.active().valid_points(
            _kernel_array(scan.ranges_m, np.float64),
            _kernel_array(scan.angles_rad, np.float64),
            _kernel_array(scan.valid, np.bool_),
            float(min(scan.max_range_m, MAX_PLAUSIBLE_RANGE_M)),
        )
        tau = None
        offsets = scan.time_offsets_s
        if offsets is not None and offsets.shape == scan.ranges_m.shape:
            tau = offsets[ok]
            # Beam times a second or more from the stamp are a clock gone wrong (a replay
            # squeezed in time, a device clock resynchronising), not a sweep: deskewing by
            # them would move points by kilometres. The scan is then taken as instantaneous.
            if not np.all(np.isfinite(tau)) or (tau.size and np.abs(tau).max() > MAX_SWEEP_S):
                tau = None
        # (The spacing: the mean beam step, wrapped, so that a scan crossing ±π is no special
        # case.)
        return xy, a, tau, float(spacing)

    def _sweep_velocity(
        self,
        stamp_ns: int,
        tau: FloatArray | None,
        pred: Prediction,
        odometry: OdometryTrack | None,
    ) -> tuple[Velocity, bool]:
        """The velocity to deskew the sweep with, and whether it was measured (the wheels').

        The wheels' over this very sweep where they cover it, fitted to their motion at the
        beams' times (each beam's own interpolated pose would bend every scan with the
        samples' random walk), at the scale the lidar measures them at: a measurement, which
        the scan's own registration must not overrule (`_redeskew`). Else the constant
        velocity, a guess the scan may correct.
        """
        beam_motion = (
            odometry.laser_motion_during(stamp_ns, tau)
            if pred.odometry and odometry is not None and tau is not None
            else None
        )
        if tau is None:
            return self._motion.velocity, False  # no beam times: nothing is deskewed
        if beam_motion is None:
            return self._motion.sweep_velocity(stamp_ns, _mean_tau(tau)), False
        return _mean_velocity(beam_motion * self._odometry_scale, tau), True

    def _features(
        self,
        raw: FloatArray,
        angles: FloatArray,
        tau: FloatArray | None,
        spacing: float,
        velocity: Velocity,
        accel: Velocity,
    ) -> Features:
        """Lines and corners of the points as they were at the stamp: a sweep taken while
        moving bends walls, and bent walls break into short lines and false corners."""
        prm = self.params
        return extract(
            raw if tau is None else deskew(raw, tau, velocity, accel),
            angles,
            spacing,
            prm.segments,
            prm.corners,
            prm.range_sigma_m,
        )

    def _first_scan(self, scan: Scan, pred: Prediction, feats: Features) -> PoseEstimate:
        """The first usable scan (or the first after a reset) has nothing to register against:
        it becomes the keyframe at the predicted pose, and the pose is taken as it is."""
        self._new_keyframe(pred.pose, feats, scan.stamp_ns, self._cov)
        return self._accept(scan, pred, pred.pose, np.zeros((3, 3)), feats, None, 0.0)

    def _match_corners(self, feats: Features, kf: Keyframe, start: Pose2) -> CornerPairs:
        """Gated nearest-neighbour corner matches around `start`, RANSAC-checked: corners are
        few and distinct, so they anchor the registration where points alone are ambiguous,
        but only as a rigidly consistent set (one wrong match would pull the whole solve)."""
        mp = self.params.matching
        cur, ref = feats.corners, kf.features.corners
        ci, ri = match_corners(cur, ref, _vec(start), mp.corner_gate_m, mp.corner_angle_gate_rad)
        inl = consistent_pairs(cur.xy[ci], ref.xy[ri], mp.corner_inlier_m)
        ci, ri = ci[inl], ri[inl]
        return CornerPairs(
            ci,
            cur.xy[ci],
            ref.xy[ri],
            _pair_information(feats, kf.features, ci, ri, start.theta_rad),
        )

    def _starts(
        self, feats: Features, kf: Keyframe, start: Pose2, motion: Pose2, pairs: CornerPairs
    ) -> list[Pose2]:
        """Initial guesses for the registration, the most likely first: the point-to-line
        basin is a few degrees wide, so the prediction turned by the walls' vote leads, and
        the prediction itself, standing still and the corners' fit cover where it is wrong."""
        mp = self.params.matching
        vote = self._voted(feats, kf, start)
        starts = [vote]
        if abs(vote.theta_rad - start.theta_rad) > mp.rotation_sigma_rad:
            starts.append(start)
        if abs(motion.theta_rad) > 0.5 * mp.rotation_window_rad:
            # A fast turn may have stopped (the vote's window around the prediction would then
            # miss it): also start from standing still.
            starts.append(self._voted(feats, kf, kf.pose.between(self._pose)))
        if pairs.cur.size >= 2:
            weight = np.trace(pairs.info, axis1=1, axis2=2)
            corners = _pose(weighted_kabsch(pairs.src, pairs.dst, weight))
            gate_m = self.params.registration.gate_m
            if _close(corners, start, mp.corner_gate_m, mp.rotation_window_rad) and not any(
                _close(corners, x, gate_m[1], mp.rotation_sigma_rad) for x in starts
            ):
                starts.append(corners)
        return starts

    def _register(
        self,
        xy: FloatArray,
        kf: Keyframe,
        starts: list[Pose2],
        pred: Prediction,
        pairs: CornerPairs,
    ) -> Registration:
        """Point-to-line registration of the points `xy` from the likeliest start; where it
        does not explain the scan well, every other start runs the first (wide-gate)
        iterations and the best-supported one continues to the end of the schedule: a wrong
        start costs a few wide iterations, not a full solve, and the better fit wins."""
        rp = self.params.registration
        run = self._solver(xy, kf, pred, pairs)
        full = range(rp.iterations)
        fit = run(starts[0], full)
        if len(starts) == 1 or fit.matched >= rp.good_overlap * fit.queried:
            return fit
        # The likeliest start did not explain the scan well: try the others too.
        wide = range(rp.multistart_iterations)
        best = max((run(x, wide) for x in starts[1:]), key=lambda f: f.support).pose
        other = run(best, full)
        return other if other.support > fit.support else fit

    def _refine(
        self,
        xy: FloatArray,
        kf: Keyframe,
        start: Pose2,
        pred: Prediction,
        pairs: CornerPairs,
        iterations: int,
    ) -> Registration:
        """The registration from one start already near the answer: only the last, narrowest
        `iterations` of the schedule run (the wide ones would only re-open what is settled)."""
        n = self.params.registration.iterations
        return self._solver(xy, kf, pred, pairs)(start, range(n - iterations, n))

    def _redeskew(
        self,
        raw: FloatArray,
        tau: FloatArray | None,
        velocity: Velocity,
        accel: Velocity,
        fit: Registration,
        kf: Keyframe,
        pred: Prediction,
        pairs: CornerPairs,
    ) -> tuple[Registration, Velocity] | None:
        """The registration after deskewing again with the velocity this scan itself implies,
        and that velocity; None where that would not move a point by the range noise.

        The constant velocity is the last scan's: deskewing with it alone feeds its error
        back and oscillates. The registered pose gives this scan's own velocity (carried to
        the sweep's middle by the sustained acceleration, `ConstantVelocity.sweep_velocity`);
        where it bends the sweep visibly otherwise, the points are deskewed with it and
        refined at the narrow gate. (A scan without beam times, or matched too poorly to say,
        is kept.)
        """
        prm = self.params
        if tau is None or fit.matched < prm.min_points:
            return None
        assert self._stamp_ns is not None  # this scan's, set by `_update`
        implied = self._motion.sweep_velocity(
            self._stamp_ns, _mean_tau(tau), self._pose.between(kf.pose.compose(fit.pose))
        )
        if not _bend_m(velocity, implied, float(np.abs(tau).max())) > prm.range_sigma_m:
            return None
        redeskewed = deskew(raw, tau, implied, accel)
        return self._refine(redeskewed, kf, fit.pose, pred, pairs, 2), implied

    def _reanchor(
        self, scan: Scan, pred: Prediction, feats: Features, kf: Keyframe
    ) -> PoseEstimate:
        """Lost (the scan does not match the keyframe): re-anchor on this scan at the predicted
        pose, so that tracking resumes from the next scan instead of failing against an old
        view, and take the prediction for this one."""
        self._new_keyframe(pred.pose, feats, scan.stamp_ns, self._pose_cov(kf, pred))
        return self._coast(scan, pred, keyframe_made=True)

    def _constrained(
        self, fit: Registration, eig: tuple[FloatArray, FloatArray], pred: Prediction
    ) -> Solution:
        """The registered pose with what the scan cannot see taken from the prediction alone,
        its covariance, and whether any direction was unseen.

        In a direction the geometry does not constrain (a corridor's axis, a lone wall) the
        solve's answer is noise plus the prediction's pull; taking the prediction there, and not
        feeding the registration back into the velocity along it, is what keeps a featureless
        aisle from accelerating the estimate.
        """
        prm = self.params
        cv, mo = prm.covariance, prm.motion
        assert pred.rel is not None
        x_pred = _vec(pred.rel)
        noise = max(fit.residual_m / prm.range_sigma_m, 1.0)
        lam, vec = eig
        # The solve's step off the prediction, lever-scaled.
        d = _to_scaled(fit.x - x_pred)
        d[2] = math.remainder(float(d[2]), math.tau)
        degenerate = False
        weak, ratio = weak_directions(lam, vec, cv.weak_ratio)
        if weak.shape[1]:
            degenerate = bool(np.any(ratio <= cv.degenerate_ratio))
            # Weakly seen directions: unseen below `unseen_ratio`, and so is a step along them
            # off the predicted path by more than the robot's acceleration allows (a few wall
            # ends pulling a corridor's axis into a wrong minimum).
            dt = self._motion.period_s(self._stamp_ns or 0) or 0.1
            limit = mo.max_accel_mps2 * dt * dt + 10.0 * prm.range_sigma_m
            if pred.odometry:
                # The wheels are a measurement, not a guess: a step off them within their own
                # (learnt) uncertainty may be motion they missed (a slip, a reversed encoder).
                cov_u = pred.cov * LEVER_SCALE[:, None] * LEVER_SCALE[None, :]
                sigma = np.sqrt(np.einsum("ik,ij,jk->k", weak, cov_u, weak))
                limit = limit + mo.odometry_weak_sigmas * sigma
            weak = weak[:, (ratio <= cv.unseen_ratio) | (np.abs(weak.T @ d) > limit)]
        rel = fit.pose
        if weak.shape[1]:
            # x = x_pred + (I − W Wᵀ)(x − x_pred) in the lever-scaled coordinates.
            rel = _pose(x_pred + _from_scaled(d - weak @ (weak.T @ d)))
        if not weak.shape[1]:
            self._unseen_since_ns = None
        # The fused covariance: the scan's information (at its measured noise) and the
        # prediction's, where the prediction is a measurement (the odometry) ...
        info = fit.info_geometry / (noise * noise)
        gain = None
        if pred.odometry:
            cov = _inverse3(info + pred.info)
            # The fused answer moves with the wheels' by (H + P)⁻¹ P, and where the scan's is
            # not taken (unseen), one for one.
            gain = cov @ pred.info
            if weak.shape[1]:
                unseen = _unscaled_projector(weak)
                gain = unseen + (np.eye(3) - unseen) @ gain
        else:
            cov, _ = covariance_from_eigen(
                lam, vec, noise, cv.degenerate_ratio, cv.degenerate_sigma_m
            )
            if weak.shape[1]:
                # ... and, alone, the constant velocity's uncertainty where unseen: its
                # velocity may be off by anything the robot can do, so the position's σ grows
                # in proportion to the time it has been unseen (not its square root).
                unseen = _unscaled_projector(weak)
                seen = np.eye(3) - unseen
                if self._unseen_since_ns is None:
                    self._unseen_since_ns = self._keyframe_stamp_ns()
                t_s = max(((self._stamp_ns or 0) - self._unseen_since_ns) * 1e-9, 0.0)
                sigma_v, sigma_w = 0.5 * mo.max_speed_mps * t_s, 0.5 * mo.max_yaw_rate_rps * t_s
                grown = pred.cov + np.diag([sigma_v**2, sigma_v**2, sigma_w**2])
                cov = seen @ cov @ seen.T + unseen @ grown @ unseen.T
        cov = 0.5 * (cov + cov.T)
        cov.flat[::4] += _model_variance(rel, cv)  # the diagonal
        return Solution(fit, eig, rel, cov, degenerate, wheel_gain=gain)

    def _vetted(
        self,
        sol: Solution,
        kf: Keyframe,
        pred: Prediction,
        xy: FloatArray,
        pairs: CornerPairs,
    ) -> Solution:
        """`sol` checked against what the robot can do and, where the wheels are fused,
        against them: a registration in a wrong minimum fits its scan well and is still wrong,
        and only a second opinion tells. An implausible one is rejected, a disagreement with
        the wheels settled (`_settle`) or rejected; rejected, the prediction carries the pose.
        """
        assert self._stamp_ns is not None  # this scan's, set by `_update`
        rejected = self._implausible(sol.rel, kf, self._stamp_ns)
        if not rejected and pred.odometry and self._disagrees(sol.fit, sol.eig, sol.rel, pred):
            # The lidar and the wheels disagree: settle it (see `_settle`).
            settled = self._settle(xy, kf, sol.fit, pred, pairs)
            if settled is not None:
                return self._constrained(settled, eigen(settled.info_geometry), pred)
            rejected = True
        if not rejected:
            return sol
        # The odometry (or, alone, the prediction) carries the pose for this scan.
        assert pred.rel is not None
        return dataclasses.replace(
            sol, rel=pred.rel, cov=pred.cov, rejected=True, wheel_gain=np.eye(3)
        )

    def _in_odom(self, kf: Keyframe, sol: Solution) -> tuple[Pose2, FloatArray]:
        """The pose in odom and its covariance: the keyframe's carried by the lever of the
        relative pose, plus the relative pose's own (kept for the next scan's prediction)."""
        self._rel_cov = sol.cov
        return kf.pose.compose(sol.rel), self._compose_cov(kf, sol.rel, sol.cov)

    def _renew_keyframe(
        self,
        scan: Scan,
        spacing: float,
        sol: Solution,
        pose: Pose2,
        cov: FloatArray,
        feats: Features,
        raw: FloatArray,
        tau: FloatArray | None,
        redeskew_velocity: Velocity | None,
        accel: Velocity,
    ) -> None:
        """Make this scan the keyframe after enough motion or too little overlap: the shared
        view shrinks with the distance, and errors compose once per keyframe, not per scan.

        A keyframe is the reference of every scan until the next, so it keeps the scan as
        deskewed by its own velocity (`redeskew_velocity`, where `_redeskew` found one): its
        lines and corners are refitted to the points deskewed with it.
        """
        prm = self.params
        fit = sol.fit
        full_turn = spacing * len(scan) >= FULL_TURN_SHARE * math.tau
        if not needs_new_keyframe(
            sol.rel, fit.matched / fit.queried, prm.keyframes, full_turn=full_turn
        ):
            return
        kf_feats = (
            refit(feats, deskew(raw, tau, redeskew_velocity, accel), prm.corners, prm.range_sigma_m)
            if redeskew_velocity is not None and tau is not None
            else feats
        )
        self._new_keyframe(pose, kf_feats, scan.stamp_ns, cov)

    def _accept(
        self,
        scan: Scan,
        pred: Prediction,
        pose: Pose2,
        cov: FloatArray,
        feats: Features,
        matched: np.ndarray | None,
        residual_m: float,
        *,
        degenerate: bool = False,
        rejected: bool = False,
        wheel_gain: FloatArray | None = None,
    ) -> PoseEstimate:
        """Take `pose` as this scan's: move the motion model on and report (`matched`: the
        indices of the corners matched with the keyframe's)."""
        if not (pose.is_finite() and np.isfinite(cov).all()):
            return self._coast(scan, pred)
        step = self._pose.between(pose)
        self._motion.update(step, scan.stamp_ns)
        velocity = self._motion.velocity
        self._pose = pose
        self._cov = cov
        published = cov + self._drift_cov(step, pred, pose.theta_rad, wheel_gain)
        c = feats.corners
        flags = np.zeros(len(c), dtype=bool)
        if matched is not None:
            flags[matched] = True
        # Python floats first (`tolist`): the same values, without a numpy scalar per number.
        corners = tuple(
            Corner(x, y, ang, f)
            for (x, y), ang, f in zip(
                c.xy.tolist(), c.angle_rad.tolist(), flags.tolist(), strict=True
            )
        )
        return PoseEstimate(
            stamp_ns=scan.stamp_ns,
            pose=pose,
            velocity=velocity,
            covariance=published,
            corners_seen=len(c),
            corners_matched=int(np.count_nonzero(flags)),
            residual_m=residual_m if math.isfinite(residual_m) else 0.0,
            degenerate=degenerate,
            updated=True,
            corners=corners,
            odometry_fused=pred.odometry,
            lidar_rejected=rejected,
            lines=np.concatenate((feats.lines.first_xy, feats.lines.last_xy), axis=1),
        )

    def _coast(self, scan: Scan, pred: Prediction, *, keyframe_made: bool = False) -> PoseEstimate:
        """A scan that cannot be used: take the prediction (the odometry's, when there is
        one), say so, and grow the covariance."""
        prm = self.params
        predicted = pred.pose if pred.pose.is_finite() else self._pose
        kf = self._keyframe
        if pred.odometry:
            # The odometry is a measurement: the pose follows it, as uncertain as it is.
            self._motion.update(self._pose.between(predicted), scan.stamp_ns)
            cov = self._pose_cov(kf, pred) if kf is not None and not keyframe_made else self._cov
            if kf is not None and not keyframe_made and pred.rel is not None:
                self._rel_cov = pred.cov
        else:
            self._motion.coast(scan.stamp_ns)
            cv = prm.covariance
            lost = np.diag([cv.lost_sigma_m**2, cv.lost_sigma_m**2, cv.lost_sigma_rad**2])
            cov = self._cov + lost
            if keyframe_made:
                self._kf_cov = cov
        if not np.all(np.isfinite(cov)):
            cov = np.diag([1e6, 1e6, 1e6])
        step = self._pose.between(predicted)
        published = cov + self._drift_cov(step, pred, predicted.theta_rad, np.eye(3))
        self._pose = predicted
        self._cov = cov
        velocity = self._motion.velocity
        if not all(map(math.isfinite, velocity)):
            velocity = (0.0, 0.0, 0.0)
        return PoseEstimate(
            stamp_ns=scan.stamp_ns,
            pose=predicted,
            velocity=velocity,
            covariance=published,
            degenerate=True,
            updated=False,
            odometry_fused=pred.odometry,
        )

    # --- the registration boundary, checks, helpers ------------------------------------------

    def _solver(
        self, xy: FloatArray, kf: Keyframe, pred: Prediction, pairs: CornerPairs
    ) -> Callable[[Pose2, range], Registration]:
        """The registration of `xy` against `kf`, as a function of the start and the steps of
        the gate schedule: the one place where poses become the Gauss-Newton state (an array,
        which the kernels iterate on) and back, both ways exactly."""
        prm = self.params
        rp = prm.registration
        assert pred.rel is not None
        x_pred, prior = _vec(pred.rel), pred.info
        query = thinned(xy, rp)
        corners = CornerTerms(pairs.src, pairs.dst, pairs.info)

        def run(start: Pose2, iterations: range) -> Registration:
            return register(
                query,
                kf.index,
                _vec(start),
                x_pred,
                prior,
                corners,
                rp,
                prm.range_sigma_m,
                iterations,
            )

        return run

    def _voted(self, feats: Features, kf: Keyframe, x: Pose2) -> Pose2:
        """`x` with its rotation replaced by the walls' vote around it."""
        prm = self.params
        theta = rotation_from_lines(feats.lines, kf.features.lines, x.theta_rad, prm.matching)
        return dataclasses.replace(x, theta_rad=theta)

    def _disagrees(
        self,
        fit: Registration,
        eig: tuple[FloatArray, FloatArray],
        rel: Pose2,
        pred: Prediction,
    ) -> bool:
        """Whether the lidar's own answer and the odometry differ beyond both uncertainties
        (χ² of their difference over the directions the scan sees)."""
        prm = self.params
        assert pred.rel is not None
        lam, vec = eig
        seen = lam > max(float(lam[-1]), 1e-12) * prm.covariance.degenerate_ratio
        v, lam_s = vec[:, seen], lam[seen]  # the seen directions, lever-scaled
        noise = max(fit.residual_m / prm.range_sigma_m, 1.0)
        e = _vec(rel) - _vec(pred.rel)
        e[2] = math.remainder(float(e[2]), math.tau)
        # In the seen directions u = Vᵀ S⁻¹ (S: the lever scaling), H is diag(λ): the lidar-only
        # optimum lies H⁻¹ P e beyond the fused one (H (x − x_lidar) = −P (x − x_pred)).
        scale = LEVER_SCALE
        p_u = pred.info / scale[:, None] / scale[None, :]  # P in the scaled coordinates
        e_u = e * scale
        d = v.T @ e_u + (v.T @ (p_u @ e_u)) / lam_s
        # Rejecting the lidar is drastic: the wheels are judged at their model's noise at least,
        # whatever they were learnt to be (trust gained on straights is lost in the next slip).
        cov = pred.cov
        if pred.model_cov is not None:
            g = np.sqrt(np.maximum(self._odometry_noise[[0, 0, 1]], 1.0))
            cov = pred.model_cov * np.outer(g, g)
        cov_u = cov * scale[:, None] * scale[None, :]
        s_k = np.diag(noise * noise / lam_s) + v.T @ cov_u @ v
        chi2 = float(d @ np.linalg.solve(s_k, d))
        return chi2 > prm.motion.odometry_gate_chi2

    def _settle(
        self,
        xy: FloatArray,
        kf: Keyframe,
        fit: Registration,
        pred: Prediction,
        pairs: CornerPairs,
    ) -> Registration | None:
        """The registration to keep where the lidar's answer and the wheels' disagree, or None
        to let the odometry carry the pose.

        An aliased scene (rack uprights at a fixed pitch) or a wrong minimum has another answer
        that fits the scan about as well: registered from the odometry's pose, if that one
        agrees with the wheels and is supported nearly as well, it is the one. Where the scan
        matched the keyframe well and nothing near the odometry fits as well, the wheels slipped
        (or the robot was pushed) and the lidar is kept. Where it matched poorly (a person
        filling the view, a scene changed), neither answer is known: the odometry carries.
        """
        prm = self.params
        assert pred.rel is not None
        alt = self._refine(xy, kf, pred.rel, pred, pairs, prm.registration.iterations)
        if (
            alt.matched >= prm.min_points
            and alt.support >= prm.motion.alternative_support * fit.support
            and not self._disagrees(alt, eigen(alt.info_geometry), alt.pose, pred)
        ):
            return alt
        if fit.matched >= prm.keyframes.min_overlap * fit.queried:
            # The wheels are wrong here: the lidar's own answer, without their pull.
            alone = dataclasses.replace(
                pred, info=self._prior_info, cov=self._prior_cov, odometry=False
            )
            return self._refine(xy, kf, fit.pose, alone, pairs, 2)
        return None

    def _implausible(self, rel: Pose2, kf: Keyframe, stamp_ns: int) -> bool:
        """Whether the pose `rel` (keyframe frame) means a motion since the last scan faster
        than the robot can move."""
        prm = self.params
        dt = self._motion.period_s(stamp_ns)
        if dt is None:
            return False
        step = self._pose.between(kf.pose.compose(rel))
        # A margin for the registration's own noise (a still robot's pose jitters).
        mo = prm.motion
        return (
            math.hypot(step.x_m, step.y_m) > mo.max_speed_mps * dt + 5.0 * prm.range_sigma_m
            or abs(step.theta_rad) > mo.max_yaw_rate_rps * dt + prm.matching.rotation_sigma_rad
        )

    def _learn_odometry_scale(self, lidar: Pose2, wheels: Pose2) -> None:
        """Track the ratio of the lidar alone's step to the wheels' raw one (slowly, where both
        moved); `wheels` is their step at the scale learnt so far."""
        sc, var = self._odometry_scale, self._odometry_scale_var
        rate = ODOMETRY_SCALE_RATE
        dist = math.hypot(wheels.x_m, wheels.y_m)
        if dist > 0.02:
            ratio = min(max(math.hypot(lidar.x_m, lidar.y_m) / dist, 0.8), 1.25) * sc[0]
            # (An average over about 1 / rate samples: its variance is the samples' times that
            # share, rate / (2 − rate) for an exponential one.)
            var[0] += rate * ((ratio - sc[0]) ** 2 * rate / (2.0 - rate) - var[0])
            sc[:2] += rate * (ratio - sc[0])
        if abs(wheels.theta_rad) > math.radians(0.5):
            ratio = min(max(lidar.theta_rad / wheels.theta_rad, 0.8), 1.25) * sc[2]
            var[1] += rate * ((ratio - sc[2]) ** 2 * rate / (2.0 - rate) - var[1])
            sc[2] += rate * (ratio - sc[2])
        np.clip(sc, 0.8, 1.25, out=sc)

    def _drift_cov(
        self, step: Pose2, pred: Prediction, heading_rad: float, gain: FloatArray | None
    ) -> FloatArray:
        """The accumulated error of the wheels' learnt scale after `step` (taken at odom
        heading `heading_rad`), as a covariance to add to the pose's: it grows only as far as
        the wheels moved the pose (`gain`, ∂pose / ∂odometry in odom's axes: where the scan
        saw the motion, the wheels' scale did not make it)."""
        if pred.odometry:
            # The scale's error e wanders like its average does (an AR(1) of coefficient ρ = 1 −
            # the rate), and each scan's motion m (a vector in odom, and a signed turn) adds
            # e m to the error: E_k = E_{k−1} + e_k m_k. With b_k = ρ b_{k−1} + m_k, the motion
            # still correlated with this scan's error, Cov(E) grows by σ² (b_k b_kᵀ − ρ² b_{k−1}
            # b_{k−1}ᵀ). Signed: the way back undoes the way out's error; a constant error
            # (ρ = 1) grows with the net displacement, an independent one with the root of the
            # distance.
            rho = 1.0 - ODOMETRY_SCALE_RATE
            h = heading_rad - step.theta_rad  # the step is in the frame of the pose it left
            c, s = math.cos(h), math.sin(h)
            mx, my, mt = c * step.x_m - s * step.y_m, s * step.x_m + c * step.y_m, step.theta_rad
            if gain is not None:
                g = gain.tolist()
                mx, my, mt = g[0][0] * mx + g[0][1] * my, g[1][0] * mx + g[1][1] * my, g[2][2] * mt
            bx, by, bt = self._scale_run.tolist()
            px, py, pt = rho * bx, rho * by, rho * bt
            bx, by, bt = px + mx, py + my, pt + mt
            self._scale_run[:] = (bx, by, bt)
            var_t, var_r = self._odometry_scale_var.tolist()
            d = self._scale_drift
            d[0, 0] = max(float(d[0, 0]) + var_t * (bx * bx - px * px), 0.0)
            d[1, 1] = max(float(d[1, 1]) + var_t * (by * by - py * py), 0.0)
            # (Kept positive semi-definite where a changing σ² would not.)
            bound = math.sqrt(float(d[0, 0] * d[1, 1]))
            cross = min(max(float(d[0, 1]) + var_t * (bx * by - px * py), -bound), bound)
            d[0, 1] = d[1, 0] = cross
            d[2, 2] = max(float(d[2, 2]) + var_r * (bt * bt - pt * pt), 0.0)
        return self._scale_drift

    def _scaled(self, increment: Pose2 | None) -> Pose2 | None:
        """A wheel increment at the scale the lidar measures the wheels at."""
        if increment is None:
            return None
        sc = self._odometry_scale
        return Pose2(increment.x_m * sc[0], increment.y_m * sc[1], increment.theta_rad * sc[2])

    def _odometry_cov(self, odometry: OdometryTrack, increment: Pose2) -> FloatArray:
        """The covariance of a wheel increment: the noise model's, at the noise learnt."""
        g = np.sqrt(self._odometry_noise[[0, 0, 1]])
        return np.asarray(odometry.covariance(increment) * np.outer(g, g))

    def _lidar_alone(
        self, fit: Registration, pred: Prediction
    ) -> tuple[FloatArray, FloatArray] | None:
        """What the lidar alone says `rel` is, (x, y, θ), without the wheels' pull on the fused
        answer, and its variances (the information's, at the measured noise, plus what it cannot
        see); None where the information cannot be inverted."""
        prm = self.params
        assert pred.rel is not None
        try:
            h_inv = np.linalg.inv(fit.info_geometry)
        except np.linalg.LinAlgError:
            return None
        e = fit.x - _vec(pred.rel)
        e[2] = math.remainder(float(e[2]), math.tau)
        # The lidar-alone optimum lies H⁻¹ P e beyond the fused one (see `_disagrees`).
        x = fit.x + h_inv @ (pred.info @ e)
        noise = max(fit.residual_m / prm.range_sigma_m, 1.0)
        var = np.diag(h_inv) * noise * noise + _model_variance(fit.pose, prm.covariance)
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(var)) and np.all(var >= 0.0)):
            return None
        return x, var

    def _learn_odometry_noise(
        self,
        odometry: OdometryTrack | None,
        pred: Prediction,
        fit: Registration,
        lidar: FloatArray,
        var_l: FloatArray,
        *,
        fused: Pose2,
    ) -> None:
        """Track how far the wheels' increment since the keyframe and a confident lidar's (one
        that matched the keyframe well) disagree, in units of the noise model: an average of
        the squared difference less the lidar's own variance (of the lidar alone's answer,
        `lidar`, not the fused one, which the wheels pulled), per translation and rotation,
        each scan's share clipped (one wrong minimum is not the wheels' noise).

        The difference's variance is the wheels' plus the lidar's: without taking the lidar's
        out, wheels better than the lidar could never be learnt as such (encoders on a hard
        floor, a scene of a few posts). A component the lidar sees no better than the model's
        wheels tells nothing about them and is not learnt from.
        """
        prm = self.params
        mo = prm.motion
        if (
            odometry is None
            or pred.model_cov is None
            or pred.rel is None
            or fit.matched < prm.keyframes.min_overlap * fit.queried
        ):
            return
        # (Scalars: two components, where numpy's per-call cost would be most of the time.)
        rel, wheels = pred.rel, pred.motion
        lx, ly, lt = lidar.tolist()
        vx, vy, vt = var_l.tolist()
        wt, wr = float(pred.model_cov[0, 0]), float(pred.model_cov[2, 2])
        d_r = math.remainder(lt - rel.theta_rad, math.tau)
        step_cov = odometry.covariance(wheels)
        st, sr = float(step_cov[0, 0]), float(step_cov[2, 2])
        # Per component (translation, rotation): the lidar's difference less its own variance,
        # and its own variance, in units of the model's; where the lidar sees a component no
        # better than the model's wheels (a weakly seen corridor axis) its variance swamps the
        # difference, and the fused step's own departure from the wheels' (what the lidar
        # pulled it to against their prior) says instead whether they disagree.
        fused_r = math.remainder(fused.theta_rad - wheels.theta_rad, math.tau)
        parts = (
            (
                ((lx - rel.x_m) ** 2 + (ly - rel.y_m) ** 2 - vx - vy) / (2.0 * wt),
                (vx + vy) / (2.0 * wt),
                ((fused.x_m - wheels.x_m) ** 2 + (fused.y_m - wheels.y_m) ** 2) / (2.0 * st),
            ),
            ((d_r * d_r - vt) / wr, vt / wr, fused_r * fused_r / sr),
        )
        noise, resolution = self._odometry_noise, self._odometry_resolution
        rate = mo.odometry_noise_rate
        for k, (diff, res, departure) in enumerate(parts):
            sees = res < 1.0
            sample = min(max(diff if sees else departure, 0.0), mo.odometry_noise_clip)
            current = float(noise[k])
            # A component the lidar does not see well cannot vouch for the wheels, but may
            # still say they are worse (a weakly seen corridor axis, a reversed encoder).
            if sees or sample > current:
                # Trust is lost faster than it is gained: a disagreement that would put the
                # wheels in doubt (`odometry_doubt`) is a slip or a reversed encoder, not
                # noise, and wheels that agreed for a straight mile may be wrong from the next
                # metre on.
                doubt = sample > mo.odometry_doubt * max(current, 1.0)
                current += (mo.odometry_distrust_rate if doubt else rate) * (sample - current)
            if sees:
                resolution[k] += rate * (res - float(resolution[k]))
            # An average of a few dozen differences cannot tell a variance much below the
            # lidar's own from zero: the wheels are never trusted beyond that share of it.
            floor = max(mo.odometry_noise_floor, mo.odometry_confirm_share * float(resolution[k]))
            noise[k] = max(current, floor)

    def _keyframe_stamp_ns(self) -> int:
        return self._keyframe.stamp_ns if self._keyframe is not None else self._stamp_ns or 0

    def _pose_cov(self, kf: Keyframe, pred: Prediction) -> FloatArray:
        """The covariance of the predicted pose in odom."""
        if pred.rel is None:
            return self._cov
        return self._compose_cov(kf, pred.rel, pred.cov)

    def _compose_cov(self, kf: Keyframe, rel: Pose2, cov_rel: FloatArray) -> FloatArray:
        """Covariance in odom of kf.pose ∘ rel: the keyframe's, carried by the lever of `rel`,
        plus that of `rel` turned into odom axes."""
        c, s = math.cos(kf.pose.theta_rad), math.sin(kf.pose.theta_rad)
        tx, ty = c * rel.x_m - s * rel.y_m, s * rel.x_m + c * rel.y_m
        j = np.array([[1.0, 0.0, -ty], [0.0, 1.0, tx], [0.0, 0.0, 1.0]])
        cov = j @ self._kf_cov @ j.T + rotate_covariance(cov_rel, kf.pose.theta_rad)
        return np.asarray(0.5 * (cov + cov.T))

    def _new_keyframe(self, pose: Pose2, feats: Features, stamp_ns: int, cov: FloatArray) -> None:
        self._keyframe = Keyframe(pose, feats, stamp_ns, self.params.segments)
        self._kf_cov = cov
        self._rel_cov = np.zeros((3, 3))


def _model_variance(rel: Pose2, cv: CovarianceParams) -> FloatArray:
    """The variances (x, y, θ) no information knows: errors shared by all the points (a deskew
    off by the velocity's error, a line fitted to a bent wall), in proportion to the motion
    `rel` since the keyframe."""
    d_m, a_rad = math.hypot(rel.x_m, rel.y_m), abs(rel.theta_rad)
    s_m = cv.model_sigma_m + cv.model_sigma_per_m * d_m
    s_rad = cv.model_sigma_rad + cv.model_sigma_per_rad * a_rad
    return np.array([s_m * s_m, s_m * s_m, s_rad * s_rad])


def _lost(fit: Registration, min_points: int) -> bool:
    """Whether the registration failed: too few points matched, or its information is not a
    number (a solve that diverged), so that nothing it says can be believed."""
    return fit.matched < min_points or not np.isfinite(fit.info_geometry).all()


def _usable(feats: Features, min_points: int) -> bool:
    """Whether a scan's geometry can fix a pose: two lines (a corridor at least), or enough
    structure off its lines (rack uprights, pillars, shelving: points that each constrain the
    pose where they have neighbours). A single wall alone cannot."""
    n_lines = len(feats.lines)
    if n_lines >= 2:
        return True
    off = np.ones(feats.xy.shape[0], dtype=bool)
    for start, stop in zip(feats.lines.start.tolist(), feats.lines.stop.tolist(), strict=True):
        off[start:stop] = False
    if int(off.sum()) < min_points:
        return False
    # Structure, not one blob: the points off the lines spread in both directions.
    spread = np.linalg.eigvalsh(np.cov(feats.xy[off].T))
    return bool(spread[0] >= MIN_SPREAD_M**2)


def _mean_velocity(motion: FloatArray, tau: FloatArray) -> tuple[float, float, float]:
    """The constant velocity (laser frame) closest to the beams' motion (n, 3) at times τ."""
    tt = float(tau @ tau)
    if tt <= 0.0:
        return (0.0, 0.0, 0.0)
    vx, vy, w = (tau @ motion / tt).tolist()
    return (vx, vy, w)


def _mean_tau(tau: FloatArray) -> float:
    """The beams' mean time after the stamp (s): where the sweep's middle lies."""
    return float(tau.mean()) if tau.size else 0.0


def _bend_m(a: tuple[float, float, float], b: tuple[float, float, float], tau_s: float) -> float:
    """How far points at `DESKEW_LEVER_M`, `tau_s` from the scan's stamp, move when deskewed
    with velocity b instead of a."""
    return tau_s * (math.hypot(a[0] - b[0], a[1] - b[1]) + DESKEW_LEVER_M * abs(a[2] - b[2]))


def _kernel_array(a: np.ndarray, dtype: type) -> np.ndarray:
    """`a` as a compiled kernel takes it: of `dtype`, contiguous, and writable as well (a
    driver's read-only buffer would be another type to it, compiled anew at the first scan);
    copied only when it is not (`np.require` alone costs more than the check)."""
    if a.dtype == dtype and a.flags.c_contiguous and a.flags.writeable:
        return a
    return np.require(a, dtype, ("C", "W"))


def _pose(x: FloatArray) -> Pose2:
    """The pose of an (x, y, θ) array (the solver's state, a closed-form fit), as it is."""
    return Pose2(float(x[0]), float(x[1]), float(x[2]))


def _vec(pose: Pose2) -> FloatArray:
    """The (x, y, θ) array of a pose, for the array code (the solver, the corner matcher,
    component differences in the lever-scaled algebra)."""
    return np.array([pose.x_m, pose.y_m, pose.theta_rad])


def _close(a: Pose2, b: Pose2, dist_m: float, angle_rad: float) -> bool:
    """Whether two poses lie within `dist_m` and `angle_rad` of each other (components)."""
    return bool(
        math.hypot(a.x_m - b.x_m, a.y_m - b.y_m) < dist_m
        and abs(math.remainder(a.theta_rad - b.theta_rad, math.tau)) < angle_rad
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


def _inverse3(m: FloatArray) -> FloatArray:
    """The inverse of a symmetric positive 3×3 (an information or a covariance)."""
    return np.asarray(np.linalg.inv(0.5 * (m + m.T)))


# No 2-D lidar sweeps slower than 1 Hz: beam times further from the stamp are wrong.
MAX_SWEEP_S = 1.0
# A scan whose beams cover this share of a turn is a 360° scan (a few beams may be missing).
FULL_TURN_SHARE = 0.95
# Points off the lines must spread at least this much (σ of their smaller axis) to fix a pose.
MIN_SPREAD_M = 0.1
# The odometry scale is learnt over about this many scans' worth (1 / the rate).
ODOMETRY_SCALE_RATE = 0.05
# A deskew's angular-velocity error is judged by how far it moves a point this far away: the
# range of a typical indoor wall, where a rotation error bends the scan most. Not
# `covariance.LEVER_M` (1 m) on purpose: that one is the unit in which rotation *information*
# is compared with translation (a metre of wall per radian); this one is a distance in the
# scene at which the bend must stay below the range noise before a second deskew is worth it.
DESKEW_LEVER_M = 10.0


def _to_scaled(x: FloatArray) -> FloatArray:
    return np.asarray(x * LEVER_SCALE)


def _from_scaled(u: FloatArray) -> FloatArray:
    return np.asarray(u / LEVER_SCALE)


def _unscaled_projector(weak: FloatArray) -> FloatArray:
    """The projector, in (x, y, θ), onto the weak directions given in scaled coordinates."""
    return np.asarray((weak @ weak.T) * LEVER_SCALE[None, :] / LEVER_SCALE[:, None])
