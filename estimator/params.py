"""The robust estimator's parameters: one set for every sensor and every building.

Every value is physical (metres, radians, counts) and scales with what the scan itself says
(range, angular step), so the same numbers serve a 1° SICK, a 0.25° Hokuyo and a 12 m
triangulation lidar. Nothing here is tuned per log.

They are grouped by pipeline step (`SegmentParams`, `CornerParams`, `MatchParams`,
`RegistrationParams`, `KeyframeParams`, `CovarianceParams`, `MotionParams`); each step takes only
its own group, plus the few shared values of `RobustParams` it needs as arguments.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass(frozen=True, slots=True)
class SegmentParams:
    """Segmentation into lines, and the points on no line (the keyframe's clutter points).

    Attributes:
        breakpoint_lambda_rad: Borges & Aldon's λ: the shallowest incidence angle at which a wall
            is still seen as continuous; consecutive points farther apart than that allows are
            a break.
        split_tol_m: split a segment where a point lies farther than this from its chord ...
        split_tol_per_m: ... plus this much per metre of range (noise grows with range).
        min_points: shortest segment kept, in points.
        min_length_m: shortest segment kept, end to end.
        clutter_max_gap_m: a point on no line is a 2-D constraint only if a neighbour lies
            within this (plus `clutter_gap_spacings` beam spacings at its range); isolated
            points are ignored.
        clutter_gap_spacings: ... that many beam spacings at the point's range: 2.5 lets a
            surface seen at more than about 25° incidence count.
        clutter_normal_radius_m: such a point's neighbours within this radius ...
        clutter_planarity: ... when straight (smaller eigenvalue below this times the larger)
            give it a normal, and it becomes one point-to-line constraint instead of two.
        normal_window_rad: the neighbours fitted for that normal are those within about this
            bearing either side (and at least `NORMAL_MIN_BEAMS` beams, see
            `estimator.kernels.numpy_kernels`): ±6 beams of a 0.25° scanner.
    """

    breakpoint_lambda_rad: float = math.radians(10.0)
    split_tol_m: float = 0.03
    split_tol_per_m: float = 0.01
    min_points: int = 5
    min_length_m: float = 0.15
    clutter_max_gap_m: float = 0.03
    clutter_gap_spacings: float = 2.5
    clutter_normal_radius_m: float = 0.2
    clutter_planarity: float = 0.1
    normal_window_rad: float = math.radians(1.5)


@dataclass(frozen=True, slots=True)
class CornerParams:
    """Corners between neighbouring lines.

    Attributes:
        min_angle_rad: two neighbouring lines meeting at less than this are no corner.
        max_gap_m: the intersection must lie within this of both lines' adjacent ends.
        sigma_floor_m: floor of a corner's position noise, weights corners in the solve.
    """

    min_angle_rad: float = math.radians(40.0)
    max_gap_m: float = 0.25
    sigma_floor_m: float = 0.02


@dataclass(frozen=True, slots=True)
class MatchParams:
    """Corner association with the keyframe and the rotation vote of the line directions.

    Attributes:
        corner_gate_m: corner association gate around the predicted position.
        corner_angle_gate_rad: matched corners agree in shape and line directions within this.
        corner_inlier_m: RANSAC inlier distance for corner pairs.
        rotation_window_rad: the line-direction vote for the rotation searches this far either
            side of the prediction ...
        rotation_sigma_rad: ... with a kernel this wide.
        vote_length_cap_m: a line's weight in the vote is its length, capped at this: one long
            wall must not outvote every other direction of the scene.
    """

    corner_gate_m: float = 0.5
    corner_angle_gate_rad: float = math.radians(10.0)
    corner_inlier_m: float = 0.10
    rotation_window_rad: float = math.radians(20.0)
    rotation_sigma_rad: float = math.radians(1.0)
    vote_length_cap_m: float = 3.0


@dataclass(frozen=True, slots=True)
class RegistrationParams:
    """The point-to-line Gauss-Newton registration against the keyframe.

    Attributes:
        max_query_points: denser scans are thinned to about this many points for registration.
        iterations: Gauss-Newton iterations of point-to-line refinement.
        multistart_iterations: with several starts, each runs this many iterations and
            only the best-supported one runs the rest.
        good_overlap: a registration matching this share of the points is accepted without
            trying the other starts.
        fine_iterations: the last iterations associate each point with the nearest of
            three reference points around its bearing (the earlier ones: the one at it).
        gate_m: first and last association gate (it shrinks geometrically in between).
        kernel_m: scale of the Cauchy kernel, first and last iteration.
        prior_sigma_m: spread of the constant-velocity prediction per scan (translation) ...
        prior_sigma_rad: ... and rotation; the prediction fills what the geometry leaves open.
    """

    max_query_points: int = 360
    iterations: int = 6
    multistart_iterations: int = 2
    good_overlap: float = 0.9
    fine_iterations: int = 6
    gate_m: tuple[float, float] = (0.5, 0.1)
    kernel_m: tuple[float, float] = (0.10, 0.02)
    prior_sigma_m: float = 0.10
    prior_sigma_rad: float = math.radians(3.0)


@dataclass(frozen=True, slots=True)
class KeyframeParams:
    """When the keyframe is renewed.

    Attributes:
        dist_m: a new keyframe after this much translation ...
        angle_rad: ... or this much rotation since the current one ...
        min_overlap: ... or when fewer than this share of points matched it.
    """

    dist_m: float = 0.3
    angle_rad: float = math.radians(10.0)
    min_overlap: float = 0.6


@dataclass(frozen=True, slots=True)
class CovarianceParams:
    """What the scan sees, and the covariance reported for it.

    Attributes:
        degenerate_ratio: information eigenvalue ratio below which a direction is degenerate.
        degenerate_sigma_m: the standard deviation given to a degenerate direction.
        unseen_ratio: below this eigenvalue ratio a direction is not seen at all (a bare
            corridor's axis): its motion comes from the prediction alone, and the registration
            does not feed the velocity along it. Stricter than `degenerate_ratio`: a weakly
            seen direction still carries real information.
        weak_ratio: below this eigenvalue ratio a direction is weakly seen, and a step along
            it off the predicted path by more than `MotionParams.max_accel_mps2` allows is a
            wrong minimum (see there).
        model_sigma_m: a registration's error the information matrix cannot see (shared by all
            its points: deskew, fits to bent walls): this much ...
        model_sigma_per_m: ... plus this share of the translation since the keyframe ...
        model_sigma_rad: ... and in rotation this much ...
        model_sigma_per_rad: ... plus this share of the rotation since the keyframe.
        lost_sigma_m: the standard deviation of a predicted-only pose (translation) ...
        lost_sigma_rad: ... and rotation.
    """

    degenerate_ratio: float = 1e-3
    degenerate_sigma_m: float = 1.0
    unseen_ratio: float = 1e-4
    weak_ratio: float = 1e-2
    model_sigma_m: float = 0.0003
    model_sigma_per_m: float = 0.003
    model_sigma_rad: float = math.radians(0.005)
    model_sigma_per_rad: float = 0.003
    lost_sigma_m: float = 1.0
    lost_sigma_rad: float = 0.5


@dataclass(frozen=True, slots=True)
class MotionParams:
    """The robot's physical limits, the motion model, and the fusion with wheel odometry.

    Attributes:
        odometry_gate_chi2: where the lidar's answer and the wheel odometry's differ by more
            than this χ² (3 degrees of freedom: 99.9 %) ...
        alternative_support: ... a registration from the odometry's pose that agrees with it
            and is supported at least this share as well wins; else a scan that matched well
            keeps its own answer, and one that did not is rejected.
        max_speed_mps: the robot's physical speed limit: no estimate moves faster ...
        max_yaw_rate_rps: ... or turns faster (an AMR: about 2 m/s and 3 rad/s; margin above) ...
        max_accel_mps2: ... and a step along a weakly seen direction (see
            `CovarianceParams.weak_ratio`) off the predicted path by more than this
            acceleration allows (plus the registration's own noise) is a wrong minimum, not
            motion: that direction is then taken from the prediction. It also bounds the
            acceleration a sweep is deskewed with ...
        max_yaw_accel_rps2: ... as this bounds its angular acceleration (an AMR spins up at
            1–3 rad/s²; margin above).
        coast_damping: a scan that cannot be measured keeps the velocity times this (halved
            per lost scan: a blind estimator slows to a stop instead of extrapolating an old
            velocity without bound).
        period_clip: one time gap moves the tracked scan period at most to these multiples of
            it (a dropped scan, a stamp burst then moves it little).
        odometry_noise_rate: the wheels' noise is learnt from their disagreement with confident
            lidar steps over about 1 / this many scans ...
        odometry_distrust_rate: ... and a scan's disagreement beyond `odometry_doubt` times the
            average (and the model) moves it by this share at once (trust is lost faster than
            it is gained) ...
        odometry_noise_clip: ... each scan's squared normalised disagreement counting at most
            this much (the noise model's variance is multiplied by the average) ...
        odometry_noise_floor: ... never below this: wheels learnt to be better than the model
            (a default wide enough for any base) are trusted up to 1 / √this times more ...
        odometry_confirm_share: ... and never below this share of the lidar's own variance in
            the same units (averaged likewise): a few dozen differences cannot tell a wheel
            noise much below the lidar's from none.
        odometry_weak_sigmas: with the wheels fused, a step along a weakly seen direction off
            their path is a wrong minimum only beyond the acceleration limit plus this many of
            the wheels' own (learnt) σ along it: they are a measurement, not a guess, and may be
            what is wrong (a slip, an encoder that counts reversing as forward).
        odometry_doubt: while the wheels' learnt noise is at least this multiple of the model
            (in translation or rotation), the constant-velocity guess competes with theirs as a
            start of the registration.
    """

    odometry_gate_chi2: float = 16.3
    alternative_support: float = 0.9
    max_speed_mps: float = 3.0
    max_yaw_rate_rps: float = 4.0
    max_accel_mps2: float = 3.0
    max_yaw_accel_rps2: float = 6.0
    coast_damping: float = 0.5
    period_clip: tuple[float, float] = (0.5, 2.0)
    odometry_noise_rate: float = 0.1
    odometry_distrust_rate: float = 0.3
    odometry_noise_clip: float = 100.0
    odometry_noise_floor: float = 1e-4
    odometry_confirm_share: float = 0.1
    odometry_weak_sigmas: float = 3.0
    odometry_doubt: float = 4.0


@dataclass(frozen=True, slots=True)
class RobustParams:
    """Parameters of `RobustEstimator`: what every step shares, and one group per step.

    Attributes:
        min_points: fewer valid points than this and the scan is not used.
        range_sigma_m: range noise assumed for the breakpoint test and as the floor of line noise.
        segments: segmentation into lines, clutter points (`SegmentParams`).
        corners: corners between neighbouring lines (`CornerParams`).
        matching: corner association and the rotation vote (`MatchParams`).
        registration: the point-to-line registration (`RegistrationParams`).
        keyframes: when the keyframe is renewed (`KeyframeParams`).
        covariance: seen and unseen directions, the reported covariance (`CovarianceParams`).
        motion: physical limits, motion model, odometry fusion (`MotionParams`).
    """

    min_points: int = 20
    range_sigma_m: float = 0.01
    segments: SegmentParams = field(default_factory=SegmentParams)
    corners: CornerParams = field(default_factory=CornerParams)
    matching: MatchParams = field(default_factory=MatchParams)
    registration: RegistrationParams = field(default_factory=RegistrationParams)
    keyframes: KeyframeParams = field(default_factory=KeyframeParams)
    covariance: CovarianceParams = field(default_factory=CovarianceParams)
    motion: MotionParams = field(default_factory=MotionParams)
