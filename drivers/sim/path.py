"""Robot motion as a sequence of legs, each driven from rest to rest with a trapezoidal profile.

`PathMotion([Straight(5.0), Arc(math.pi / 2, 1.0), Spin(math.pi), Wait(2.0)], start=...)` is how
a warehouse base controller drives a route: every leg accelerates at a constant rate to its
speed limit (or as far as its length allows), cruises, and brakes to a stop. A differential
drive: the robot faces along its motion, body vy = 0.

Poses are closed form per leg (a line, a circle arc, a turn in place), so they are exact to
rounding and `velocities_at` is their exact derivative. The speed is continuous; the
acceleration steps between ±a_max and 0 (a trapezoid, not a jerk-limited S-curve: simpler to
state exactly, and the scan matcher only ever sees poses and velocities).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from estimator.scan import BoolArray, FloatArray
from estimator.types import Pose2

TWO_PI = 2.0 * math.pi
IntArray = npt.NDArray[np.intp]


@dataclass(frozen=True, slots=True)
class Straight:
    """Drive `distance_m` along the current heading (negative: reverse)."""

    distance_m: float
    v_max_mps: float = 1.5
    a_max_mps2: float = 0.7


@dataclass(frozen=True, slots=True)
class Arc:
    """Turn by `angle_rad` (positive: left, counter-clockwise) on a circle of `radius_m`, forward.

    The linear speed is ω·r. ω is limited to `omega_max_radps` and also to v_max / r, its rate of
    change to `alpha_max_radps2` and to a_max / r, so that the wheels never exceed the linear
    limits of a `Straight` on a wide arc.
    """

    angle_rad: float
    radius_m: float
    omega_max_radps: float = 1.0
    alpha_max_radps2: float = 1.5
    v_max_mps: float = 1.5
    a_max_mps2: float = 0.7


@dataclass(frozen=True, slots=True)
class Spin:
    """Turn in place by `angle_rad` (positive: counter-clockwise)."""

    angle_rad: float
    omega_max_radps: float = 1.2
    alpha_max_radps2: float = 1.5


@dataclass(frozen=True, slots=True)
class Wait:
    """Stand still for `duration_s`."""

    duration_s: float


Leg = Straight | Arc | Spin | Wait


@dataclass(frozen=True, slots=True)
class LegTiming:
    """When a leg runs and how its profile is shaped.

    Attributes:
        leg: the leg.
        start_s: time the leg starts (at rest).
        end_s: time it ends (at rest).
        peak_rate: the profile's top speed, m/s for a Straight, rad/s for an Arc or Spin
            (magnitude); 0 for a Wait.
        accel: the profile's acceleration magnitude, m/s² or rad/s².
    """

    leg: Leg
    start_s: float
    end_s: float
    peak_rate: float
    accel: float


def _wrap(theta_rad: FloatArray) -> FloatArray:
    """Wrap angles to (−π, π], leaving those already inside bit for bit as they are."""
    inside = (theta_rad > -np.pi) & (theta_rad <= np.pi)
    return np.asarray(np.where(inside, theta_rad, np.pi - np.mod(np.pi - theta_rad, TWO_PI)))


def _profile(amount: float, rate_max: float, accel_max: float) -> tuple[float, float, float]:
    """Peak rate, acceleration and duration of a rest-to-rest trapezoid covering |amount|."""
    size = abs(amount)
    if not (rate_max > 0.0 and accel_max > 0.0 and math.isfinite(size)):
        raise ValueError(f"need rate and acceleration limits > 0 and a finite amount, got {amount}")
    if size == 0.0:
        return 0.0, accel_max, 0.0
    if size >= rate_max * rate_max / accel_max:
        return rate_max, accel_max, size / rate_max + rate_max / accel_max
    peak = math.sqrt(size * accel_max)  # a triangle: never reaches the limit
    return peak, accel_max, 2.0 * peak / accel_max


def _timing(leg: Leg, start_s: float) -> LegTiming:
    if isinstance(leg, Wait):
        if not (leg.duration_s >= 0.0 and math.isfinite(leg.duration_s)):
            raise ValueError(f"a Wait needs a finite duration >= 0, got {leg}")
        return LegTiming(leg, start_s, start_s + leg.duration_s, 0.0, 0.0)
    if isinstance(leg, Straight):
        peak, accel, dur = _profile(leg.distance_m, leg.v_max_mps, leg.a_max_mps2)
    elif isinstance(leg, Arc):
        if not (leg.radius_m > 0.0 and math.isfinite(leg.radius_m)):
            raise ValueError(f"an Arc needs a finite radius > 0, got {leg}")
        rate = min(leg.omega_max_radps, leg.v_max_mps / leg.radius_m)
        accel_max = min(leg.alpha_max_radps2, leg.a_max_mps2 / leg.radius_m)
        peak, accel, dur = _profile(leg.angle_rad, rate, accel_max)
    else:
        peak, accel, dur = _profile(leg.angle_rad, leg.omega_max_radps, leg.alpha_max_radps2)
    return LegTiming(leg, start_s, start_s + dur, peak, accel)


class PathMotion:
    """A route of legs from a start pose at `start_s`; before it and after the last leg, at rest.

    Args:
        legs: the route, driven in order.
        start: the robot's pose in the world at `start_s`.
        start_s: time the first leg starts.

    Attributes:
        timings: each leg's times and profile, in order.
        duration_s: time from `start_s` to the end of the last leg.
        end_s: start_s + duration_s.
    """

    def __init__(
        self,
        legs: Sequence[Leg],
        *,
        start: Pose2 = Pose2(),  # noqa: B008 (frozen, immutable default)
        start_s: float = 0.0,
    ) -> None:
        if not legs:
            raise ValueError("a path needs at least one leg")
        if not math.isfinite(start_s):
            raise ValueError(f"start_s must be finite, got {start_s}")
        timings: list[LegTiming] = []
        t = float(start_s)
        for leg in legs:
            timings.append(_timing(leg, t))
            t = timings[-1].end_s
        self.timings = tuple(timings)
        self.start = start
        self.start_s = float(start_s)
        self.end_s = t
        self.duration_s = t - self.start_s

        # Per-leg coefficients, so that every leg kind is the same vectorised formula:
        #   q(τ)  the profile's signed progress (m or rad), from the trapezoid below;
        #   θ = θ0 + turn·q,  s = s0 + line·q + radius·turn·q  (distance driven along body x);
        #   xy = xy0 + line·q·(cos θ0, sin θ0) + R·(sin θ − sin θ0, cos θ0 − cos θ),
        # with R the signed turn radius of an Arc (centre on the left for a left turn).
        n = len(timings)
        self._t0 = np.array([lt.start_s for lt in timings])
        self._peak = np.array([lt.peak_rate for lt in timings])
        self._accel = np.array([lt.accel for lt in timings])
        self._dur = np.array([lt.end_s - lt.start_s for lt in timings])
        self._ramp = np.where(self._accel > 0.0, self._peak / np.maximum(self._accel, 1e-300), 0.0)
        self._sign = np.ones(n)
        self._line = np.zeros(n)
        self._turn = np.zeros(n)
        self._radius = np.zeros(n)  # signed R of Arcs
        self._amount = np.zeros(n)  # |q| at the leg's end, exactly
        for k, leg in enumerate(legs):
            if isinstance(leg, Straight):
                self._line[k] = 1.0
                self._sign[k] = math.copysign(1.0, leg.distance_m)
                self._amount[k] = abs(leg.distance_m)
            elif isinstance(leg, Arc | Spin):
                self._turn[k] = 1.0
                self._sign[k] = math.copysign(1.0, leg.angle_rad)
                self._amount[k] = abs(leg.angle_rad)
                if isinstance(leg, Arc):
                    self._radius[k] = self._sign[k] * leg.radius_m
        # Start pose (θ unwrapped) and odometer of every leg, from the exact end of the one before.
        x0, y0, th0, s0 = np.zeros(n + 1), np.zeros(n + 1), np.zeros(n + 1), np.zeros(n + 1)
        x0[0], y0[0], th0[0] = start.x_m, start.y_m, start.theta_rad
        for k in range(n):
            q = self._sign[k] * self._amount[k]
            th0[k + 1] = th0[k] + self._turn[k] * q
            r, line = self._radius[k], self._line[k]
            c, s = math.cos(th0[k]), math.sin(th0[k])
            x0[k + 1] = x0[k] + line * q * c + r * (math.sin(th0[k + 1]) - s)
            y0[k + 1] = y0[k] + line * q * s + r * (c - math.cos(th0[k + 1]))
            s0[k + 1] = s0[k] + line * q + abs(r) * self._amount[k] * self._turn[k]
        self._x0, self._y0, self._th0, self._s0 = x0, y0, th0, s0
        self.end = Pose2(float(x0[n]), float(y0[n]), float(_wrap(th0[n : n + 1])[0]))

    # -- the profile --------------------------------------------------------------------------

    def _progress(self, t: FloatArray) -> tuple[IntArray, FloatArray, FloatArray, BoolArray]:
        """Leg index, signed progress q and its rate dq/dt at times t, and which t are past the end.

        q is the integral of the trapezoid min(a·τ, v_peak, a·(T − τ)) over the leg's time τ:
        up the ramp, along the cruise, down the ramp.
        """
        k = np.searchsorted(self._t0, t, side="right") - 1
        before = k < 0
        k = np.maximum(k, 0)
        tau = np.minimum(np.maximum(t - self._t0[k], 0.0), self._dur[k])
        a, peak, ramp, dur = self._accel[k], self._peak[k], self._ramp[k], self._dur[k]
        up = np.minimum(tau, ramp)
        down = np.maximum(tau - (dur - ramp), 0.0)
        cruise = np.maximum(np.minimum(tau, dur - ramp) - ramp, 0.0)
        q = 0.5 * a * up * up + peak * cruise + peak * down - 0.5 * a * down * down
        # q would be exact at τ = T up to rounding; pin it so the legs join without a seam.
        at_end = tau >= dur
        q = np.where(at_end, self._amount[k], q)
        rate = np.minimum(np.minimum(a * tau, peak), a * (dur - tau))
        rate = np.where(before | at_end, 0.0, np.maximum(rate, 0.0))
        return k, self._sign[k] * q, self._sign[k] * rate, before

    def poses_at(self, t_s: npt.ArrayLike) -> FloatArray:
        """Robot poses at times t_s: (n, 3) of x_m, y_m, theta_rad (wrapped to (−π, π])."""
        t = np.asarray(t_s, dtype=np.float64).reshape(-1)
        k, q, _, before = self._progress(t)
        q = np.where(before, 0.0, q)
        th0 = self._th0[k]
        th = th0 + self._turn[k] * q
        c0, s0 = np.cos(th0), np.sin(th0)
        line, r = self._line[k] * q, self._radius[k]
        x = self._x0[k] + line * c0 + r * (np.sin(th) - s0)
        y = self._y0[k] + line * s0 + r * (c0 - np.cos(th))
        return np.column_stack((x, y, _wrap(th)))

    def pose_at(self, t_s: float) -> Pose2:
        """Robot pose at t_s."""
        x, y, th = self.poses_at([t_s])[0]
        return Pose2(float(x), float(y), float(th))

    def velocities_at(self, t_s: npt.ArrayLike) -> FloatArray:
        """Body-frame velocities at t_s: (n, 3) of vx m/s, vy m/s (always 0), ω rad/s."""
        t = np.asarray(t_s, dtype=np.float64).reshape(-1)
        k, _, rate, _ = self._progress(t)
        omega = self._turn[k] * rate
        vx = self._line[k] * rate + self._radius[k] * omega
        return np.column_stack((vx, np.zeros_like(vx), omega))

    def velocity_at(self, t_s: float) -> tuple[float, float, float]:
        """Body-frame (vx m/s, vy m/s, ω rad/s) at t_s."""
        vx, vy, w = self.velocities_at([t_s])[0]
        return float(vx), float(vy), float(w)

    def odometer_at(self, t_s: npt.ArrayLike) -> FloatArray:
        """Signed distance driven along body x since start_s, (n,) metres: ∫ vx dt, exactly."""
        t = np.asarray(t_s, dtype=np.float64).reshape(-1)
        k, q, _, before = self._progress(t)
        q = np.where(before, 0.0, q)
        return np.asarray(self._s0[k] + self._line[k] * q + self._radius[k] * self._turn[k] * q)

    def heading_at(self, t_s: npt.ArrayLike) -> FloatArray:
        """Heading at t_s, not wrapped (continuous from start.theta_rad), (n,) radians."""
        t = np.asarray(t_s, dtype=np.float64).reshape(-1)
        k, q, _, before = self._progress(t)
        return np.asarray(self._th0[k] + self._turn[k] * np.where(before, 0.0, q))
