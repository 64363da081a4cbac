"""Robot motion for the simulator: where the robot is (and how fast it moves) at any time.

`Trajectory` drives a closed loop of straight lines whose corners are rounded by turns of smooth
curvature (κ rises from 0 and falls back to 0 as 1 − cos), so heading, speed and angular rate are
all continuous: the velocity is C1. Speed drops from `v_max` on straights to `v_min` at the peak
curvature. The robot waits `standstill_s`, speeds up smoothly over `ramp_s`, then repeats the loop
forever. A differential-drive robot: it always faces along the path, so body vy = 0.

`ConstantTwist` is the closed-form motion at a constant body velocity (a circle arc, a straight
line or a spin in place), for tests that need an exactly known motion.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, TypeVar

import numpy as np
import numpy.typing as npt

from drivers.sim.world import AISLE_CENTRES_Y_M
from estimator.scan import FloatArray
from estimator.types import Pose2

TWO_PI = 2.0 * math.pi
IntArray = npt.NDArray[np.intp]
_A = TypeVar("_A", FloatArray, IntArray)
# 5-point Gauss–Legendre on [0, 1]: exact for the smooth integrands over one 2 cm table step.
_GL_X, _GL_W = np.polynomial.legendre.leggauss(5)
_GL_X = 0.5 * (_GL_X + 1.0)
_GL_W = 0.5 * _GL_W


class Motion(Protocol):
    """What the simulator needs of a robot motion."""

    def poses_at(self, t_s: npt.ArrayLike) -> FloatArray: ...

    def pose_at(self, t_s: float) -> Pose2: ...

    def velocity_at(self, t_s: float) -> tuple[float, float, float]: ...


def _wrap(theta_rad: FloatArray) -> FloatArray:
    """Wrap angles to (−π, π]."""
    wrapped = np.pi - np.mod(np.pi - theta_rad, TWO_PI)
    return np.asarray(wrapped)


def _clamp(x: _A, lo: float, hi: float) -> _A:
    """np.clip without its per-call dtype-limit checks, which cost more than the work here."""
    return np.minimum(np.maximum(x, lo), hi)


def _hermite(
    x: FloatArray,
    nodes: FloatArray,
    values: FloatArray,
    slopes: FloatArray,
    *,
    derivative: bool = False,
) -> FloatArray:
    """Cubic Hermite interpolation on sorted `nodes` with known values and slopes (C1).

    With `derivative`, the interpolant's derivative at x instead of its value.
    """
    k = _clamp(np.searchsorted(nodes, x, side="right") - 1, 0, len(nodes) - 2)
    h = nodes[k + 1] - nodes[k]
    u = (x - nodes[k]) / h
    u2 = u * u
    if derivative:
        d00 = (6 * u2 - 6 * u) / h
        basis = (d00, 3 * u2 - 4 * u + 1, -d00, 3 * u2 - 2 * u)
    else:
        u3 = u2 * u
        basis = (2 * u3 - 3 * u2 + 1, (u3 - 2 * u2 + u) * h, -2 * u3 + 3 * u2, (u3 - u2) * h)
    b00, b10, b01, b11 = basis
    if values.ndim == 2:
        b00, b10, b01, b11 = b00[:, None], b10[:, None], b01[:, None], b11[:, None]
    return np.asarray(b00 * values[k] + b10 * slopes[k] + b01 * values[k + 1] + b11 * slopes[k + 1])


def _turn_tangent_length(delta_rad: float, length_m: float) -> float:
    """Distance from a rounded corner's vertex to where its turn starts (and ends).

    The turn is symmetric, so the triangle (start, vertex, end) is isosceles with base angles
    Δ/2: the chord c relates to the tangent length d by c = 2·d·cos(Δ/2).
    """
    x, w = np.polynomial.legendre.leggauss(64)  # the integrand is smooth: ~1e-15 relative
    u = 0.5 * (x + 1.0)
    theta = delta_rad * (u - np.sin(TWO_PI * u) / TWO_PI)
    chord_x = 0.5 * float(w @ np.cos(theta)) * length_m
    chord_y = 0.5 * float(w @ np.sin(theta)) * length_m
    return float(math.hypot(chord_x, chord_y) / (2.0 * math.cos(delta_rad / 2.0)))


class Trajectory:
    """A looping path through waypoints, timed with a smooth speed profile.

    Args:
        waypoints_xy: corners of a closed polygon (the last joins the first), world frame, m.
        v_max_mps: speed on straights.
        v_min_mps: speed at the tightest point of a turn.
        curvature_max_per_m: peak curvature of every turn (1 / smallest radius).
        standstill_s: time at rest at the start.
        ramp_s: time to reach speed after the standstill.
        start_fraction: where on the first edge's straight part the robot starts (0..1).
        table_step_m: spacing of the interpolation tables along the path.

    Raises:
        ValueError: a corner too sharp (|turn| ≥ 170°) or an edge too short for its two turns.
    """

    def __init__(
        self,
        waypoints_xy: Sequence[tuple[float, float]],
        *,
        v_max_mps: float = 1.2,
        v_min_mps: float = 0.5,
        curvature_max_per_m: float = 1.6,
        standstill_s: float = 2.0,
        ramp_s: float = 2.0,
        start_fraction: float = 0.5,
        table_step_m: float = 0.02,
    ) -> None:
        if not 0.0 < v_min_mps <= v_max_mps:
            raise ValueError("need 0 < v_min_mps <= v_max_mps")
        if not (curvature_max_per_m > 0.0 and ramp_s > 0.0 and table_step_m > 0.0):
            raise ValueError("curvature_max_per_m, ramp_s and table_step_m must be > 0")
        if not (standstill_s >= 0.0 and math.isfinite(v_max_mps)):
            raise ValueError("need standstill_s >= 0 and a finite v_max_mps")
        pts = np.asarray(waypoints_xy, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 3:
            raise ValueError("need at least three (x, y) waypoints")
        self.v_max_mps = float(v_max_mps)
        self.v_min_mps = float(v_min_mps)
        self.curvature_max_per_m = float(curvature_max_per_m)
        self.standstill_s = float(standstill_s)
        self.ramp_s = float(ramp_s)

        # Corners → pieces: (start heading, heading change Δ, length); straights have Δ = 0.
        edges = np.roll(pts, -1, axis=0) - pts
        edge_len = np.hypot(edges[:, 0], edges[:, 1])
        heading = np.arctan2(edges[:, 1], edges[:, 0])
        turn = _wrap(np.roll(heading, -1) - heading)  # turn[i]: at the end of edge i
        if np.any(np.abs(turn) >= math.radians(170.0)):
            raise ValueError("a waypoint turns by 170° or more; add a waypoint to round it")
        turn_len = 2.0 * np.abs(turn) / self.curvature_max_per_m
        tangent = np.array(
            [
                _turn_tangent_length(float(d), float(L)) if L > 0 else 0.0
                for d, L in zip(turn, turn_len, strict=True)
            ]
        )
        straight = edge_len - tangent - np.roll(tangent, 1)
        if np.any(straight < 0.0):
            bad = int(np.argmin(straight))
            raise ValueError(f"edge {bad} is too short for the turns at its ends")
        frac = float(np.clip(start_fraction, 0.0, 1.0))
        pieces: list[tuple[float, float, float]] = [(heading[0], 0.0, straight[0] * (1 - frac))]
        for i in range(len(pts)):
            pieces.append((heading[i], float(turn[i]), float(turn_len[i])))
            nxt = (i + 1) % len(pts)
            part = straight[nxt] * frac if nxt == 0 else straight[nxt]
            pieces.append((heading[nxt], 0.0, float(part)))
        pieces = [p for p in pieces if p[2] > 0.0]
        self._p_delta = np.array([p[1] for p in pieces])
        self._p_len = np.array([p[2] for p in pieces])
        self._p_s0 = np.concatenate(([0.0], np.cumsum(self._p_len)[:-1]))
        # Start headings from the turns so far: continuous (unwrapped) across pieces.
        self._p_th0 = pieces[0][0] + np.concatenate(([0.0], np.cumsum(self._p_delta)[:-1]))
        self.length_m = float(self._p_len.sum())
        start_xy = pts[0] + edges[0] / edge_len[0] * (tangent[-1] + straight[0] * frac)

        # Position and time tables along the arc length, integrated by Gauss–Legendre.
        n = max(math.ceil(self.length_m / table_step_m), 2) + 1
        self._s = np.linspace(0.0, self.length_m, n)
        step = np.diff(self._s)
        quad_s = self._s[:-1, None] + step[:, None] * _GL_X[None, :]
        quad_th = self._heading(quad_s)
        dx = (np.cos(quad_th) @ _GL_W) * step
        dy = (np.sin(quad_th) @ _GL_W) * step
        dtau = ((1.0 / self._speed_along(quad_s)) @ _GL_W) * step
        self._xy = start_xy + np.column_stack(
            (np.concatenate(([0.0], np.cumsum(dx))), np.concatenate(([0.0], np.cumsum(dy))))
        )
        closure_m = float(np.hypot(*(self._xy[-1] - self._xy[0])))
        if closure_m > 1e-6:
            raise ValueError(f"internal: the loop does not close ({closure_m:.3g} m)")
        self._xy[-1] = self._xy[0]
        th = self._heading(self._s)
        self._tangent = np.column_stack((np.cos(th), np.sin(th)))
        self._tau = np.concatenate(([0.0], np.cumsum(dtau)))
        self._speed_nodes = self._speed_along(self._s)
        self.loop_s = float(self._tau[-1])

    # -- along the path (arc length s, metres) ------------------------------------------------

    def _piece(self, s: FloatArray) -> tuple[IntArray, FloatArray]:
        """Index of the piece holding each s and the fraction u ∈ [0, 1] through it."""
        k = _clamp(np.searchsorted(self._p_s0, s, side="right") - 1, 0, len(self._p_s0) - 1)
        u = _clamp((s - self._p_s0[k]) / self._p_len[k], 0.0, 1.0)
        return k, np.asarray(u, dtype=np.float64)

    def _heading(self, s: FloatArray) -> FloatArray:
        k, u = self._piece(s)
        return np.asarray(self._p_th0[k] + self._p_delta[k] * (u - np.sin(TWO_PI * u) / TWO_PI))

    def _curvature(self, s: FloatArray) -> FloatArray:
        k, u = self._piece(s)
        return np.asarray(self._p_delta[k] / self._p_len[k] * (1.0 - np.cos(TWO_PI * u)))

    def _speed_along(self, s: FloatArray) -> FloatArray:
        """Cruise speed at arc length s: v_max on straights, v_min at peak curvature."""
        slow = np.abs(self._curvature(s)) / self.curvature_max_per_m
        return np.asarray(self.v_max_mps - (self.v_max_mps - self.v_min_mps) * slow)

    # -- in time ------------------------------------------------------------------------------

    def _clock(self, t: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Loop time τ (s into the loop, wrapped) and the ramp factor g = dτ/dt at each t.

        g rises as the smoothstep 3u² − 2u³ over the ramp, so the acceleration is continuous;
        τ is its integral, ramp_s·(u³ − u⁴/2), then grows at rate 1.
        """
        u = _clamp((t - self.standstill_s) / self.ramp_s, 0.0, 1.0)
        gain = u * u * (3.0 - 2.0 * u)
        tau = self.ramp_s * (u**3 - 0.5 * u**4) + np.maximum(
            t - self.standstill_s - self.ramp_s, 0.0
        )
        return np.mod(tau, self.loop_s), gain

    def _arc_length(self, tau: FloatArray) -> FloatArray:
        return _hermite(tau, self._tau, self._s, self._speed_nodes)

    def poses_at(self, t_s: npt.ArrayLike) -> FloatArray:
        """Robot poses at times t_s: (n, 3) of x_m, y_m, theta_rad (robot in world)."""
        t = np.asarray(t_s, dtype=np.float64).reshape(-1)
        tau, _ = self._clock(t)
        s = self._arc_length(tau)
        xy = _hermite(s, self._s, self._xy, self._tangent)
        return np.column_stack((xy, _wrap(self._heading(s))))

    def pose_at(self, t_s: float) -> Pose2:
        """Robot pose at t_s."""
        x, y, th = self.poses_at([t_s])[0]
        return Pose2(float(x), float(y), float(th))

    def velocities_at(self, t_s: npt.ArrayLike) -> FloatArray:
        """Body-frame velocities at times t_s: (n, 3) of vx m/s, vy m/s, ω rad/s."""
        t = np.asarray(t_s, dtype=np.float64).reshape(-1)
        tau, gain = self._clock(t)
        s = self._arc_length(tau)
        # ds/dt from the same interpolant that places the robot, so that velocities are the
        # exact derivative of poses_at (to ~1e-7), not the cruise profile it approximates.
        ds_dtau = _hermite(tau, self._tau, self._s, self._speed_nodes, derivative=True)
        speed = gain * ds_dtau
        return np.column_stack((speed, np.zeros_like(speed), speed * self._curvature(s)))

    def velocity_at(self, t_s: float) -> tuple[float, float, float]:
        """Body-frame (vx m/s, vy m/s, ω rad/s) at t_s."""
        vx, vy, w = self.velocities_at([t_s])[0]
        return float(vx), float(vy), float(w)


@dataclass(frozen=True, slots=True)
class ConstantTwist:
    """Motion at a constant body velocity from `start` at t = 0 (closed form).

    Attributes:
        start: robot pose at t = 0, world frame.
        vx_mps: forward speed, body frame.
        vy_mps: sideways speed, body frame.
        omega_radps: angular rate, counter-clockwise.
    """

    start: Pose2 = Pose2()  # noqa: RUF009 (Pose2 is frozen: a shared default is safe)
    vx_mps: float = 0.0
    vy_mps: float = 0.0
    omega_radps: float = 0.0

    def poses_at(self, t_s: npt.ArrayLike) -> FloatArray:
        """Robot poses at t_s: (n, 3) of x_m, y_m, theta_rad."""
        t = np.asarray(t_s, dtype=np.float64).reshape(-1)
        dth = self.omega_radps * t
        # ∫ R(ωτ) dτ over [0, t] applied to the body velocity; (sin x)/x → 1 as ω → 0.
        small = np.abs(dth) < 1e-9
        safe = np.where(small, 1.0, dth)
        a = np.where(small, t, np.sin(safe) / np.where(small, 1.0, self.omega_radps))
        b = np.where(small, 0.0, (1.0 - np.cos(safe)) / np.where(small, 1.0, self.omega_radps))
        dx_body = a * self.vx_mps - b * self.vy_mps
        dy_body = b * self.vx_mps + a * self.vy_mps
        c, s = math.cos(self.start.theta_rad), math.sin(self.start.theta_rad)
        x = self.start.x_m + c * dx_body - s * dy_body
        y = self.start.y_m + s * dx_body + c * dy_body
        return np.column_stack((x, y, _wrap(self.start.theta_rad + dth)))

    def pose_at(self, t_s: float) -> Pose2:
        x, y, th = self.poses_at([t_s])[0]
        return Pose2(float(x), float(y), float(th))

    def velocity_at(self, t_s: float) -> tuple[float, float, float]:
        return self.vx_mps, self.vy_mps, self.omega_radps


def default_trajectory() -> Trajectory:
    """The default warehouse loop: about 2 s standing in aisle 1, then aisles 1, 2, 3 and the
    staging area, at 0.5–1.2 m/s with turns up to about 0.8 rad/s, repeating forever.

    Fits `drivers.sim.world.default_warehouse` (any seed), keeping at least 1 m from its walls,
    racks and pillars and from the people's walks.
    """
    a1, a2, a3 = AISLE_CENTRES_Y_M
    west_x, east_x, outer_x, staging_y = 3.0, 33.5, 36.5, 3.0
    return Trajectory(
        [
            (west_x, a1),  # aisle 1 eastward (the start, 30 % along it)
            (east_x, a1),
            (east_x, a2),  # aisle 2 westward
            (west_x, a2),
            (west_x, a3),  # aisle 3 eastward, past the rack ends
            (outer_x, a3),
            (outer_x, staging_y),  # down the east side, then west through the staging area
            (west_x, staging_y),
        ],
        start_fraction=0.3,
    )
