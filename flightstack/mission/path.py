"""A smooth, time-parametrised path through waypoints: a spline in chord length, flown with speed ramps.

The curve C(u) interpolates the waypoints with u the cumulative chord length (so |C'| is close to 1), a
quintic spline (C4) when there are enough points, a cubic one otherwise; both ends start along the first
and last chord. The vehicle moves along it with u(t): the speed ramps from rest to the cruise speed with the
septic smoothstep of the helix, cruises, and ramps down to rest at the last waypoint. Position, velocity,
acceleration, jerk and snap follow by the chain rule, so the inner loop gets its feed-forward.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from flightstack.reference.helix import ramp_profile
from flightstack.reference.layout import R_ACC, R_JERK, R_POS, R_SNAP, R_VEL, R_YAW

MIN_RAMP_S = 1.0
#: Waypoints closer than this (m) to the previous one are merged into it.
MERGE_M = 0.01


class SplinePath:
    """Waypoints (N x 3, world z-up) flown from rest to rest at speed_m_s from t0_s."""

    def __init__(self, points, t0_s: float, speed_m_s: float, accel_m_s2: float, yaw_rad: float) -> None:
        pts = np.asarray(points, dtype=float)
        keep = [0]
        for i in range(1, len(pts)):
            if np.linalg.norm(pts[i] - pts[keep[-1]]) > MERGE_M:
                keep.append(i)
        self.kept = keep  # indices of the input points on the curve
        pts = pts[keep]
        self.points = pts
        self.yaw = float(yaw_rad)
        self.t0 = float(t0_s)
        chords = np.linalg.norm(np.diff(pts, axis=0), axis=1) if len(pts) > 1 else np.zeros(0)
        self.knots = np.concatenate([[0.0], np.cumsum(chords)])
        self.length = float(self.knots[-1])
        if len(pts) >= 2:
            from scipy.interpolate import make_interp_spline  # here: a vehicle without a mission starts faster

            d0 = (pts[1] - pts[0]) / chords[0]
            d1 = (pts[-1] - pts[-2]) / chords[-1]
            if len(pts) >= 6:
                bc = ([(1, d0), (2, np.zeros(3))], [(1, d1), (2, np.zeros(3))])
                self.curve = make_interp_spline(self.knots, pts, k=5, bc_type=bc)
            elif len(pts) >= 3:
                self.curve = make_interp_spline(self.knots, pts, k=3, bc_type=([(1, d0)], [(1, d1)]))
            else:
                self.curve = make_interp_spline(self.knots, pts, k=1)
            self.derivs = [self.curve.derivative(n) for n in range(1, min(self.curve.k, 4) + 1)]
        else:
            self.curve = None
            self.derivs = []
        speed = max(float(speed_m_s), 0.05)
        ramp = max(MIN_RAMP_S, 1.875 * speed / max(float(accel_m_s2), 0.1))
        if self.length < speed * ramp:  # too short to reach the speed: ramp straight into the ramp down
            speed = max(self.length / ramp, 1e-3)
        self.speed = speed
        self.ramp = ramp
        self.duration = self.length / speed + ramp if self.length > 0 else 0.0
        self.knot_times = np.empty(len(self.knots))
        _times_at(self.knots, self.speed, self.ramp, self.duration, self.length, self.knot_times)

    @property
    def end_time_s(self) -> float:
        """When the vehicle arrives at the last waypoint, sim s."""
        return self.t0 + self.duration

    def done(self, t_s: float) -> bool:
        """True once the path has been flown."""
        return t_s >= self.end_time_s

    def _progress(self, t: float) -> tuple[float, float, float, float, float]:
        """u and its first four time derivatives at time t after t0."""
        v, r = self.speed, self.ramp
        if t <= 0.0 or self.length <= 0.0:
            return 0.0, 0.0, 0.0, 0.0, 0.0
        if t >= self.duration:
            return self.length, 0.0, 0.0, 0.0, 0.0
        big_up, s_up, s1_up, s2_up, s3_up = ramp_profile(t, r)
        t_down = t - (self.duration - r)
        big_dn, s_dn, s1_dn, s2_dn, s3_dn = ramp_profile(t_down, r)
        # u' = v (s_up(t) - s_dn(t - (T - r))): up-ramp, cruise, down-ramp; the integrals of the same profile
        return (v * (big_up - big_dn), v * (s_up - s_dn), v * (s1_up - s1_dn), v * (s2_up - s2_dn),
                v * (s3_up - s3_dn))

    def time_at(self, u: float) -> float:
        """Time after t0 at which the path reaches curve parameter u (bisection on the monotone u(t))."""
        out = np.empty(1)
        _times_at(np.array([float(u)]), self.speed, self.ramp, self.duration, self.length, out)
        return float(out[0])

    def evaluate(self, t_s: float, out: np.ndarray) -> np.ndarray:
        """Fill out (R_*) with the reference at t_s (the last waypoint at rest after the end)."""
        out[:] = 0.0
        out[R_YAW] = self.yaw
        if self.curve is None:
            out[R_POS:R_POS + 3] = self.points[-1]
            return out
        u, u1, u2, u3, u4 = self._progress(t_s - self.t0)
        c0 = self.curve(u)
        d = [np.asarray(f(u)) for f in self.derivs] + [np.zeros(3)] * (4 - len(self.derivs))
        c1, c2, c3, c4 = d
        out[R_POS:R_POS + 3] = c0
        out[R_VEL:R_VEL + 3] = c1 * u1
        out[R_ACC:R_ACC + 3] = c2 * u1 * u1 + c1 * u2
        out[R_JERK:R_JERK + 3] = c3 * u1 ** 3 + 3 * c2 * u1 * u2 + c1 * u3
        out[R_SNAP:R_SNAP + 3] = (c4 * u1 ** 4 + 6 * c3 * u1 * u1 * u2 + c2 * (3 * u2 * u2 + 4 * u1 * u3)
                                  + c1 * u4)
        return out


@njit(cache=True)
def _u_at(t: float, speed: float, ramp: float, duration: float, length: float) -> float:
    """The curve parameter u (m) at time t after t0 (SplinePath._progress's first value)."""
    if t <= 0.0 or length <= 0.0:
        return 0.0
    if t >= duration:
        return length
    return speed * (ramp_profile(t, ramp)[0] - ramp_profile(t - (duration - ramp), ramp)[0])


@njit(cache=True)
def _times_at(us: np.ndarray, speed: float, ramp: float, duration: float, length: float, out: np.ndarray) -> None:
    """out[k] = the time after t0 at which u reaches us[k], by bisection on the monotone u(t) (s).

    Compiled: done in Python for the 200 knots of the helix mission it took ~40 ms, a stall of the vehicle's loop
    when the path leg began."""
    for k in range(us.shape[0]):
        lo, hi = 0.0, duration
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if _u_at(mid, speed, ramp, duration, length) < us[k]:
                lo = mid
            else:
                hi = mid
        out[k] = hi
