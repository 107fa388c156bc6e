"""Smooth point-to-point references for the flight modes (world z-up, SI units).

A `MinJerkSegment` moves from rest at A to rest at B along a straight line with the quintic min-jerk
profile, its duration chosen from a speed and an acceleration limit. References fill the R_* layout
(position, velocity, acceleration, jerk, snap, yaw) so every inner loop gets its feed-forward terms.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from flightstack.reference.layout import R_ACC, R_JERK, R_POS, R_SIZE, R_SNAP, R_VEL, R_YAW

# QuinticSegment's packed array: rows 0-5 the coefficients c0..c5, then the end point and the end velocity.
_END = 6
_END_VEL = 7
_PACKED_ROWS = 8

# Peak speed and acceleration of the quintic s(u) = 10u^3 - 15u^4 + 6u^5 per unit distance and time.
_PEAK_SPEED = 1.875
_PEAK_ACC = 5.7735026918962584  # 10 / sqrt(3)


def hold_reference(position_m, yaw_rad: float, out: np.ndarray | None = None) -> np.ndarray:
    """A reference at rest at position_m (world z-up) with yaw_rad."""
    ref = np.zeros(R_SIZE) if out is None else out
    ref[:] = 0.0
    ref[R_POS:R_POS + 3] = position_m
    ref[R_YAW] = yaw_rad
    return ref


class QuinticSegment:
    """Quintic per axis from (p0, v0, a0) at t0_s to (p1, v1, a1) after duration_s (world z-up)."""

    def __init__(self, p0, v0, a0, p1, v1, a1, t0_s: float, duration_s: float, yaw_rad: float = 0.0) -> None:
        self.t0 = float(t0_s)
        self.duration = max(float(duration_s), 0.0)
        self.yaw = float(yaw_rad)
        # the coefficients c0..c5 (rows 0-5, per axis), the end point and the end velocity in one array: the compiled
        # evaluator's one array argument (coeffs, end and end_vel are views of it)
        self._packed = np.zeros((_PACKED_ROWS, 3))
        self.coeffs = self._packed[:_END]
        self.end = self._packed[_END]
        self.end_vel = self._packed[_END_VEL]
        self.end[:] = np.asarray(p1, dtype=float)
        self.end_vel[:] = np.asarray(v1, dtype=float)
        T = self.duration
        p0, v0, a0 = (np.asarray(v, dtype=float) for v in (p0, v0, a0))
        v1, a1 = self.end_vel, np.asarray(a1, dtype=float)
        if T <= 0.0:
            self.coeffs[0] = self.end
            return
        # c0 + c1 t + ... + c5 t^5 with the six boundary conditions
        c3 = (20 * (self.end - p0) - (8 * v1 + 12 * v0) * T - (3 * a0 - a1) * T ** 2) / (2 * T ** 3)
        c4 = (30 * (p0 - self.end) + (14 * v1 + 16 * v0) * T + (3 * a0 - 2 * a1) * T ** 2) / (2 * T ** 4)
        c5 = (12 * (self.end - p0) - (6 * v1 + 6 * v0) * T - (a0 - a1) * T ** 2) / (2 * T ** 5)
        self.coeffs[:] = (p0, v0, a0 / 2, c3, c4, c5)

    @property
    def end_time_s(self) -> float:
        """When the segment ends, sim s."""
        return self.t0 + self.duration

    def done(self, t_s: float) -> bool:
        """True once the segment has ended."""
        return t_s >= self.end_time_s

    def evaluate(self, t_s: float, out: np.ndarray) -> np.ndarray:
        """Fill out (R_*) with the reference at t_s (after the end: the end point, moving at the end velocity)."""
        _evaluate(self._packed, self.t0, self.t0 + self.duration, self.yaw, float(t_s), out)
        return out


@njit(cache=True)
def _evaluate(c: np.ndarray, t0: float, t_end: float, yaw: float, t_s: float, out: np.ndarray) -> None:
    """QuinticSegment.evaluate compiled (one call per I/O tick instead of a dozen small numpy operations); c is the
    segment's packed array (coefficients, end point row _END, end velocity row _END_VEL)."""
    out[:] = 0.0
    out[R_YAW] = yaw
    if t_s >= t_end:
        for i in range(3):
            out[R_POS + i] = c[_END, i] + c[_END_VEL, i] * (t_s - t_end)
            out[R_VEL + i] = c[_END_VEL, i]
        return
    t = max(0.0, t_s - t0)
    for i in range(3):
        c0, c1, c2, c3, c4, c5 = c[0, i], c[1, i], c[2, i], c[3, i], c[4, i], c[5, i]
        out[R_POS + i] = c0 + t * (c1 + t * (c2 + t * (c3 + t * (c4 + t * c5))))
        out[R_VEL + i] = c1 + t * (2 * c2 + t * (3 * c3 + t * (4 * c4 + t * 5 * c5)))
        out[R_ACC + i] = 2 * c2 + t * (6 * c3 + t * (12 * c4 + t * 20 * c5))
        out[R_JERK + i] = 6 * c3 + t * (24 * c4 + t * 60 * c5)
        out[R_SNAP + i] = 24 * c4 + t * 120 * c5


#: A stop takes at least this long (s): a shorter quintic would carry huge jerk and snap terms.
MIN_STOP_S = 0.5
#: Below this speed (m/s) the vehicle just holds where it is.
STOP_SPEED_M_S = 0.01


def stop_segment(position_m, velocity_m_s, t0_s: float, accel_m_s2: float, yaw_rad: float) -> QuinticSegment:
    """A smooth stop from the current motion to rest (a hold point ahead of the vehicle).

    Regression: a takeoff ending at ~1 mm/s used to get a 0.7 ms stop whose jerk (1e4) and snap (4e7), continued
    over a 10 ms chunk, asked for ~1700 m/s^2 and nearly flipped the vehicle.
    """
    v = np.asarray(velocity_m_s, dtype=float)
    speed = float(np.linalg.norm(v))
    accel = max(float(accel_m_s2), 0.1)
    if speed < STOP_SPEED_M_S:
        v = np.zeros(3)
        duration = 0.0
    else:
        duration = max(2.0 * speed / accel, MIN_STOP_S)
    end = np.asarray(position_m, dtype=float) + 0.5 * v * duration
    return QuinticSegment(position_m, v, np.zeros(3), end, np.zeros(3), np.zeros(3), t0_s, duration, yaw_rad)


class MinJerkSegment(QuinticSegment):
    """Rest-to-rest straight move from start_m to end_m starting at t0_s, under speed and accel limits: the
    quintic with zero end velocities and accelerations (the min-jerk profile), its duration from the limits."""

    def __init__(self, start_m, end_m, t0_s: float, speed_m_s: float, accel_m_s2: float,
                 yaw_rad: float = 0.0) -> None:
        start = np.asarray(start_m, dtype=float)
        length = float(np.linalg.norm(np.asarray(end_m, dtype=float) - start))
        speed = max(float(speed_m_s), 1e-3)
        accel = max(float(accel_m_s2), 1e-3)
        duration = max(_PEAK_SPEED * length / speed, math.sqrt(_PEAK_ACC * length / accel)) if length > 0 else 0.0
        zero = np.zeros(3)
        super().__init__(start, zero, zero, end_m, zero, zero, t0_s, duration, yaw_rad)
