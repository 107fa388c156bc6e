"""Four rotors of the seed's + quadrotor: the mixer (eqs. 1.5, 1.8), its inverse with desaturation, and a lag.

Body frame x forward, y left, z up; every rotor thrusts along +body z. The seed's Figure 1.1 and eq. 1.5
put rotor 1 on +x, 2 on +y, 3 on -x and 4 on -y, each at the arm length L from the centre of mass:

    r1 = ( L, 0, 0)   r2 = (0,  L, 0)   r3 = (-L, 0, 0)   r4 = (0, -L, 0)   F_i = (0, 0, F_i)

The moment of a thrust about the centre of mass is r x F = (r_y F_z - r_z F_y, r_z F_x - r_x F_z,
r_x F_y - r_y F_x) = (r_y F_i, -r_x F_i, 0), so

    rotor 1: (0, -L F1, 0)   rotor 2: (L F2, 0, 0)   rotor 3: (0, L F3, 0)   rotor 4: (-L F4, 0, 0)
    tau_x = L (F2 - F4),   tau_y = L (F3 - F1)                               (eq. 1.5, rows 1 and 2)

Each rotor also loads the body with the reaction of its aerodynamic drag moment, M_i = k_m F_i along -/+z
(the seed's row 3, M2 + M4 - M1 - M3: rotors 2 and 4 turn clockwise seen from above and push the body
towards +z, rotors 1 and 3 counter-clockwise and push it towards -z), and the thrusts add up along body z:

    tau_z = k_m (F2 + F4 - F1 - F3),   u1 = F1 + F2 + F3 + F4                 (eqs. 1.5, 1.8)

The inverse, with c = u1 / 4, r = tau_x / (2 L), p = tau_y / (2 L), y = tau_z / (4 k_m):

    F1 = c - p - y,   F2 = c + r + y,   F3 = c + p - y,   F4 = c - r + y

Rotors 1 and 3 form a pair of mean c - y and half-difference p; rotors 2 and 4 one of mean c + y and
half-difference r. Every rotor is inside [T_min, T_max] exactly when

    T_min + |p| <= c - y <= T_max - |p|   and   T_min + |r| <= c + y <= T_max - |r|,

a convex polygon in (c, y) for given (p, r). `allocate` picks its point by priority, the order PX4's
multicopter allocation keeps (ControlAllocationSequentialDesaturation: roll/pitch and thrust are
desaturated first and yaw is mixed in afterwards, reduced so that it does not saturate them again). The
collective is shifted both ways to keep roll/pitch, as PX4 does with MC_AIRMODE = 1 (roll/pitch airmode);
PX4's default MC_AIRMODE = 0 would only lower it, and cut roll/pitch at low thrust instead. This is a
re-derivation of those priorities in closed form, not PX4's iterative gains:

1. roll/pitch: kept exactly unless a pair's half-difference alone exceeds half the thrust range; then
   (r, p) is scaled down by one factor (direction of the roll/pitch torque kept), the last resort;
2. collective thrust: the closest c to the demand for which some yaw between 0 and the demand fits;
   when none fits, c moves (up or down, like PX4's airmode) to the nearest value that does;
3. yaw: the closest to the demand inside what is left, always between 0 and the demand (never reversed).

Each step is closed form (the bounds of a piecewise-linear convex function over an interval), so the
result is the exact lexicographic optimum, with no iteration. Inside the limits it is the exact inverse.

All kernels are allocation-free and run inside the 1 kHz compiled loop. Units: N, N m, m, s.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sitl.airframe import AF_ARM_LENGTH, AF_DRAG_MOMENT, AF_THRUST_MAX, AF_THRUST_MIN, AF_TIME_CONSTANT

# Layout of a wrench array: [u1 N, tau_x, tau_y, tau_z N m] (body frame), as dynamics' command array.
WR_U1 = 0
WR_TAU = 1
WR_SIZE = 4


@njit(cache=True)
def wrench(f: np.ndarray, af: np.ndarray, out: np.ndarray) -> None:
    """Rotor thrusts f[4] (N) -> out[4] = [u1 N, tau_x, tau_y, tau_z N m], body frame (eqs. 1.5, 1.8)."""
    arm = af[AF_ARM_LENGTH]
    km = af[AF_DRAG_MOMENT]
    f1, f2, f3, f4 = f[0], f[1], f[2], f[3]
    out[0] = f1 + f2 + f3 + f4
    out[1] = arm * (f2 - f4)
    out[2] = arm * (f3 - f1)
    out[3] = km * (f2 + f4 - f1 - f3)


@njit(cache=True)
def _clip(v: float, lo: float, hi: float) -> float:
    """v limited to [lo, hi] (lo <= hi)."""
    if v < lo:
        return lo
    if v > hi:
        return hi
    return v


@njit(cache=True)
def allocate(u1: float, tau: np.ndarray, af: np.ndarray, f_out: np.ndarray) -> bool:
    """Thrust u1 (N) and body torques tau[3] (N m) -> rotor thrusts f_out[4] (N) in limits; True if saturated.

    Exact inverse of `wrench` inside the limits; outside, roll/pitch before thrust before yaw (module
    docstring). A non-finite input gives every rotor its minimum thrust (a safe, finite output) and True.
    """
    lo = af[AF_THRUST_MIN]
    hi = af[AF_THRUST_MAX]
    tx = tau[0]
    ty = tau[1]
    tz = tau[2]
    if not (math.isfinite(u1) and math.isfinite(tx) and math.isfinite(ty) and math.isfinite(tz)):
        for i in range(4):
            f_out[i] = lo
        return True
    inv_2l = 0.5 / af[AF_ARM_LENGTH]
    c = 0.25 * u1
    r = tx * inv_2l
    p = ty * inv_2l
    y_dem = tz * (0.25 / af[AF_DRAG_MOMENT])
    saturated = False

    # 1. roll/pitch: a pair's half-difference cannot exceed half the thrust range; scale both alike.
    half = 0.5 * (hi - lo)
    big = max(abs(p), abs(r))
    if big > half:
        s = half / big
        p *= s
        r *= s
        saturated = True
    ap = abs(p)
    ar = abs(r)

    # Yaw is searched between 0 and its demand, and |y| <= y_max keeps both pairs' means feasible.
    y_max = max(0.0, half - 0.5 * (ap + ar))
    y_lim = _clip(y_dem, -y_max, y_max)
    ya = min(0.0, y_lim)
    yb = max(0.0, y_lim)

    # 2. collective: [c_lo, c_hi] is the projection on c of the feasible (c, y) with y in [ya, yb].
    #    c_lo = T_min + min_y max(|p| + y, |r| - y), c_hi = T_max - min_y max(|p| - y, |r| + y).
    y1 = _clip(0.5 * (ar - ap), ya, yb)
    c_lo = lo + max(ap + y1, ar - y1)
    y2 = _clip(0.5 * (ap - ar), ya, yb)
    c_hi = hi - max(ap - y2, ar + y2)
    if c < c_lo:
        c = c_lo
        saturated = True
    elif c > c_hi:
        c = c_hi
        saturated = True

    # 3. yaw: the closest to its demand among those that fit with this c (the interval holds one point
    #    at least, by construction of step 2).
    y_lo = max(max(c - hi + ap, lo + ar - c), ya)
    y_hi = min(min(c - lo - ap, hi - ar - c), yb)
    y = y_dem
    if y > y_hi:
        y = y_hi
        saturated = True
    if y < y_lo:
        y = y_lo
        saturated = True

    # The final clip only absorbs rounding (a few ulp) at a boundary.
    f_out[0] = _clip(c - p - y, lo, hi)
    f_out[1] = _clip(c + r + y, lo, hi)
    f_out[2] = _clip(c + p - y, lo, hi)
    f_out[3] = _clip(c - r + y, lo, hi)
    return saturated


@njit(cache=True)
def rotor_lag_step(f: np.ndarray, f_cmd: np.ndarray, af: np.ndarray, dt: float) -> None:
    """Advance rotor thrusts f[4] (N, in place) dt s towards commands f_cmd[4] (N) held constant over the step.

    First-order lag tau f' = f_cmd - f, discretised exactly: f += (f_cmd - f) (1 - exp(-dt / tau)). A
    time constant of 0 (or dt >> tau) makes f = f_cmd exactly. Commands and thrusts are kept in
    [T_min, T_max]; a NaN command counts as T_min, a NaN or negative dt leaves f unchanged.
    """
    lo = af[AF_THRUST_MIN]
    hi = af[AF_THRUST_MAX]
    tau = af[AF_TIME_CONSTANT]
    if tau > 0.0:
        alpha = -math.expm1(-dt / tau)
    else:
        alpha = 1.0
    if not (alpha > 0.0):  # dt <= 0 or NaN
        alpha = 0.0
    for i in range(4):
        cmd = f_cmd[i]
        if not (cmd >= lo):  # also NaN
            cmd = lo
        elif cmd > hi:
            cmd = hi
        if alpha >= 1.0:
            v = cmd
        else:
            v = f[i] + (cmd - f[i]) * alpha
        if not (v >= lo):  # also a NaN state
            v = lo
        elif v > hi:
            v = hi
        f[i] = v
