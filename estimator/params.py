"""The robust estimator's parameters: one set for every sensor and every building.

Every value is physical (metres, radians, counts) and scales with what the scan itself says
(range, angular step), so the same numbers serve a 1° SICK, a 0.25° Hokuyo and a 12 m
triangulation lidar. Nothing here is tuned per log.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class RobustParams:
    """Parameters of `RobustEstimator`, grouped by pipeline step.

    Attributes:
        min_points: fewer valid points than this and the scan is not used.
        range_sigma_m: range noise assumed for the breakpoint test and as the floor of line noise.
        breakpoint_lambda_rad: Borges & Aldon's λ: the shallowest incidence angle at which a wall
            is still seen as continuous; consecutive points farther apart than that allows are
            a break.
        split_tol_m: split a segment where a point lies farther than this from its chord ...
        split_tol_per_m: ... plus this much per metre of range (noise grows with range).
        segment_min_points: shortest segment kept, in points.
        segment_min_length_m: shortest segment kept, end to end.
        corner_min_angle_rad: two neighbouring lines meeting at less than this are no corner.
        corner_max_gap_m: the intersection must lie within this of both lines' adjacent ends.
        corner_gate_m: corner association gate around the predicted position.
        corner_angle_gate_rad: matched corners agree in shape and line directions within this.
        corner_inlier_m: RANSAC inlier distance for corner pairs.
        rotation_window_rad: the line-direction vote for the rotation searches this far either
            side of the prediction ...
        rotation_sigma_rad: ... with a kernel this wide.
        clutter_max_gap_m: a point on no line is a 2-D constraint only if a neighbour lies
            within this (plus 2.5 beam spacings at its range); isolated points are ignored.
        clutter_normal_radius_m: such a point's neighbours within this radius ...
        clutter_planarity: ... when straight (smaller eigenvalue below this times the larger)
            give it a normal, and it becomes one point-to-line constraint instead of two.
        max_query_points: denser scans are thinned to about this many points for registration.
        icp_iterations: Gauss-Newton iterations of point-to-line refinement.
        icp_multistart_iterations: with several starts, each runs this many iterations and
            only the best-supported one runs the rest.
        good_overlap: a registration matching this share of the points is accepted without
            trying the other starts.
        icp_fine_iterations: the last iterations associate each point with the nearest of
            three reference points around its bearing (the earlier ones: the one at it).
        icp_gate_m: first and last association gate (it shrinks geometrically in between).
        icp_kernel_m: scale of the Cauchy kernel, first and last iteration.
        prior_sigma_m: spread of the constant-velocity prediction per scan (translation) ...
        prior_sigma_rad: ... and rotation; the prediction fills what the geometry leaves open.
        corner_sigma_floor_m: floor of a corner's position noise, weights corners in the solve.
        keyframe_dist_m: a new keyframe after this much translation ...
        keyframe_angle_rad: ... or this much rotation since the current one ...
        keyframe_min_overlap: ... or when fewer than this share of points matched it.
        degenerate_ratio: information eigenvalue ratio below which a direction is degenerate.
        degenerate_sigma_m: the standard deviation given to a degenerate direction.
        unseen_ratio: below this eigenvalue ratio a direction is not seen at all (a bare
            corridor's axis): its motion comes from the prediction alone, and the registration
            does not feed the velocity along it. Stricter than `degenerate_ratio`: a weakly
            seen direction still carries real information.
        model_sigma_m: a registration's error the information matrix cannot see (shared by all
            its points: deskew, fits to bent walls): this much ...
        model_sigma_per_m: ... plus this share of the translation since the keyframe ...
        model_sigma_rad: ... and in rotation this much ...
        model_sigma_per_rad: ... plus this share of the rotation since the keyframe.
        lost_sigma_m: the standard deviation of a predicted-only pose (translation) ...
        lost_sigma_rad: ... and rotation.
        odometry_gate_chi2: where the lidar's answer and the wheel odometry's differ by more
            than this χ² (3 degrees of freedom: 99.9 %) ...
        alternative_support: ... a registration from the odometry's pose that agrees with it
            and is supported at least this share as well wins; else a scan that matched well
            keeps its own answer, and one that did not is rejected.
        max_speed_mps: the robot's physical speed limit: no estimate moves faster ...
        max_yaw_rate_rps: ... or turns faster (an AMR: about 2 m/s and 3 rad/s; margin above) ...
        weak_ratio: below this eigenvalue ratio a direction is weakly seen ...
        max_accel_mps2: ... and a step along it off the predicted path by more
            than this acceleration allows (plus the registration's own noise) is a wrong
            minimum, not motion: that direction is then taken from the prediction.
    """

    min_points: int = 20
    range_sigma_m: float = 0.01
    breakpoint_lambda_rad: float = math.radians(10.0)
    split_tol_m: float = 0.03
    split_tol_per_m: float = 0.01
    segment_min_points: int = 5
    segment_min_length_m: float = 0.15
    corner_min_angle_rad: float = math.radians(40.0)
    corner_max_gap_m: float = 0.25
    corner_gate_m: float = 0.5
    corner_angle_gate_rad: float = math.radians(10.0)
    corner_inlier_m: float = 0.10
    rotation_window_rad: float = math.radians(20.0)
    rotation_sigma_rad: float = math.radians(1.0)
    max_query_points: int = 360
    clutter_max_gap_m: float = 0.03
    clutter_normal_radius_m: float = 0.2
    clutter_planarity: float = 0.1
    icp_iterations: int = 6
    icp_multistart_iterations: int = 2
    good_overlap: float = 0.9
    icp_fine_iterations: int = 6
    icp_gate_m: tuple[float, float] = (0.5, 0.1)
    icp_kernel_m: tuple[float, float] = (0.10, 0.02)
    prior_sigma_m: float = 0.10
    prior_sigma_rad: float = math.radians(3.0)
    corner_sigma_floor_m: float = 0.02
    keyframe_dist_m: float = 0.3
    keyframe_angle_rad: float = math.radians(10.0)
    keyframe_min_overlap: float = 0.6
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
    odometry_gate_chi2: float = 16.3
    alternative_support: float = 0.9
    max_speed_mps: float = 3.0
    max_yaw_rate_rps: float = 4.0
    max_accel_mps2: float = 3.0
