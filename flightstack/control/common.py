"""Control maths shared by the inner loops: the seed's outer position loop, a disturbance observer, the
attitude command with its derivatives, and small helpers. Pure functions, no I/O, no clock (dt is an
argument). World frame z-up, ZXY Euler angles, SI units.

Memory layout shared by every controller (M_*); a controller keeps its own extra memory after M_COMMON.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from flightstack.reference.layout import A_THRUST, R_ACC, R_JERK, R_POS, R_SNAP, R_VEL, R_YAW, R_YAW_ACC, R_YAW_RATE
from sitl.dynamics import O_EULER, O_OMEGA, O_POS, O_VEL
from sitl.params import P_GRAVITY, P_INERTIA, P_MASS

M_INT = 0  # integral of the position error, m s (3)
M_VHAT = 3  # observer velocity estimate, m/s (3)
M_DHAT = 6  # observer disturbance estimate, m/s^2 (3)
M_U1 = 9  # last thrust command, N
M_READY = 10  # 1 once the observer is initialised
M_COMMON = 11

#: Time step (s) of the Taylor differences that give the attitude command's rates and accelerations.
ATT_DIFF_EPS_S = 1e-3


@njit(cache=True)
def wrap_pi(a: float) -> float:
    """Angle wrapped to [-pi, pi), rad."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True)
def direct_thrust(aref: np.ndarray, mem: np.ndarray, out: np.ndarray) -> None:
    """The attitude path's thrust: u1 (N) = the reference's A_THRUST into out[0]; the observer is re-initialised
    when the position loop takes over again (its model input was not this loop's)."""
    out[0] = aref[A_THRUST]
    mem[M_U1] = aref[A_THRUST]
    mem[M_READY] = 0.0


@njit(cache=True)
def record_applied_thrust(mem: np.ndarray, u1_applied_n: float) -> None:
    """Tell the disturbance observer the thrust (N) actually applied after the actuator limits, not the command:
    under saturation the command's missing thrust is not a disturbance (issue 11's outside read)."""
    mem[M_U1] = u1_applied_n


@njit(cache=True)
def clamp(v: float, lo: float, hi: float) -> float:
    """v limited to [lo, hi]."""
    return lo if v < lo else (hi if v > hi else v)


@njit(cache=True)
def switch(s: float, boundary: float) -> float:
    """sign(s) when boundary is 0 (the seed's SMC), else the boundary-layer saturation sat(s / boundary)."""
    if boundary <= 0.0:
        if s > 0.0:
            return 1.0
        if s < 0.0:
            return -1.0
        return 0.0
    return clamp(s / boundary, -1.0, 1.0)


@njit(cache=True)
def thrust_axis(obs: np.ndarray) -> tuple[float, float, float]:
    """The body z axis R e3 (world z-up) of the observed ZXY attitude: column 3 of eq. 1.2."""
    phi, theta, psi = obs[O_EULER], obs[O_EULER + 1], obs[O_EULER + 2]
    cph, sph = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cps, sps = math.cos(psi), math.sin(psi)
    return cps * sth + cth * sph * sps, sps * sth - cps * cth * sph, cph * cth


@njit(cache=True)
def observer_update(obs: np.ndarray, model: np.ndarray, mem: np.ndarray, bandwidth: float, dt: float) -> None:
    """Advance the translational disturbance observer by dt s (poles at -bandwidth rad/s; 0 disables it).

    Model: v' = -g e3 + R e3 u1 / m + d. The estimate d (m/s^2) ends up holding drag, wind and model error.
    """
    if bandwidth <= 0.0:
        for i in range(3):
            mem[M_DHAT + i] = 0.0
        return
    if mem[M_READY] == 0.0:
        for i in range(3):
            mem[M_VHAT + i] = obs[O_VEL + i]
            mem[M_DHAT + i] = 0.0
        mem[M_READY] = 1.0
        return
    m = model[P_MASS]
    g = model[P_GRAVITY]
    b0, b1, b2 = thrust_axis(obs)
    f = mem[M_U1] / m
    l1 = 2.0 * bandwidth
    l2 = bandwidth * bandwidth
    for i in range(3):
        if i == 0:
            acc = b0 * f
        elif i == 1:
            acc = b1 * f
        else:
            acc = b2 * f - g
        err = obs[O_VEL + i] - mem[M_VHAT + i]
        mem[M_VHAT + i] += dt * (acc + mem[M_DHAT + i] + l1 * err)
        mem[M_DHAT + i] += dt * l2 * err


@njit(cache=True)
def integrate_position_error(obs: np.ndarray, ref: np.ndarray, mem: np.ndarray, ki: np.ndarray,
                             limit: float, dt: float) -> None:
    """Accumulate the position error (m s) on axes with ki != 0, each clamped to +-limit."""
    for i in range(3):
        if ki[i] != 0.0:
            mem[M_INT + i] = clamp(mem[M_INT + i] + dt * (ref[R_POS + i] - obs[O_POS + i]), -limit, limit)
        else:
            mem[M_INT + i] = 0.0


@njit(cache=True)
def outer_acceleration(obs: np.ndarray, ref: np.ndarray, kp: np.ndarray, kd: np.ndarray, ki: np.ndarray,
                       mem: np.ndarray, out: np.ndarray) -> None:
    """The seed's outer loop: commanded acceleration (m/s^2, world z-up) = feedforward + PD (+ I - d_hat)."""
    for i in range(3):
        out[i] = (ref[R_ACC + i] + kd[i] * (ref[R_VEL + i] - obs[O_VEL + i])
                  + kp[i] * (ref[R_POS + i] - obs[O_POS + i]) + ki[i] * mem[M_INT + i] - mem[M_DHAT + i])


@njit(cache=True)
def tilt_from_acceleration(a0: float, a1: float, a2: float, psi: float, g: float,
                           exact: bool) -> tuple[float, float]:
    """Roll and pitch (rad) that point the thrust along acceleration (a0, a1, a2) + g e3 at yaw psi.

    exact=False is the seed's hover linearisation (eq. 2.4); exact=True inverts R e3 of eq. 1.2 exactly.
    """
    cps, sps = math.cos(psi), math.sin(psi)
    if not exact:
        return (a0 * sps - a1 * cps) / g, (a0 * cps + a1 * sps) / g
    fz = a2 + g
    bx = cps * a0 + sps * a1  # thrust direction rotated by -psi: (sin th, -sin ph cos th, cos ph cos th)
    by = -sps * a0 + cps * a1
    phi = math.atan2(-by, fz)
    theta = math.atan2(bx, math.sqrt(by * by + fz * fz))
    return phi, theta


@njit(cache=True)
def attitude_reference(acc: np.ndarray, ref: np.ndarray, g: float, exact: bool, out: np.ndarray) -> None:
    """Commanded ZXY angles, rates and accelerations (out[0:3], out[3:6], out[6:9]; rad, rad/s, rad/s^2).

    The angles come from the commanded acceleration; their derivatives from the reference's jerk and snap
    (and yaw rate and acceleration) through second-order Taylor differences of the tilt map.
    """
    e = ATT_DIFF_EPS_S
    yaw = ref[R_YAW]
    yr = ref[R_YAW_RATE]
    ya = ref[R_YAW_ACC]
    ph0, th0 = tilt_from_acceleration(acc[0], acc[1], acc[2], yaw, g, exact)
    hp = 0.5 * e * e
    php, thp = tilt_from_acceleration(acc[0] + e * ref[R_JERK] + hp * ref[R_SNAP],
                                      acc[1] + e * ref[R_JERK + 1] + hp * ref[R_SNAP + 1],
                                      acc[2] + e * ref[R_JERK + 2] + hp * ref[R_SNAP + 2],
                                      yaw + e * yr + hp * ya, g, exact)
    phm, thm = tilt_from_acceleration(acc[0] - e * ref[R_JERK] + hp * ref[R_SNAP],
                                      acc[1] - e * ref[R_JERK + 1] + hp * ref[R_SNAP + 1],
                                      acc[2] - e * ref[R_JERK + 2] + hp * ref[R_SNAP + 2],
                                      yaw - e * yr + hp * ya, g, exact)
    out[0] = ph0
    out[1] = th0
    out[2] = yaw
    out[3] = (php - phm) / (2.0 * e)
    out[4] = (thp - thm) / (2.0 * e)
    out[5] = yr
    out[6] = (php - 2.0 * ph0 + phm) / (e * e)
    out[7] = (thp - 2.0 * th0 + thm) / (e * e)
    out[8] = ya


@njit(cache=True)
def thrust_along_body_z(acc: np.ndarray, obs: np.ndarray, model: np.ndarray, exact: bool) -> float:
    """Thrust (N) for commanded acceleration acc: the seed's m (g + a_z) (eq. 2.5), or, exact, the projection
    of m (acc + g e3) on the current body z axis."""
    m = model[P_MASS]
    g = model[P_GRAVITY]
    if not exact:
        return m * (g + acc[2])
    b0, b1, b2 = thrust_axis(obs)
    return m * (b0 * acc[0] + b1 * acc[1] + b2 * (acc[2] + g))


@njit(cache=True)
def inertia_times(model: np.ndarray, v0: float, v1: float, v2: float) -> tuple[float, float, float]:
    """I v (N m) for the model's full inertia matrix and a body vector v (rad/s^2)."""
    inertia = model[P_INERTIA:P_INERTIA + 9]
    return (inertia[0] * v0 + inertia[1] * v1 + inertia[2] * v2,
            inertia[3] * v0 + inertia[4] * v1 + inertia[5] * v2,
            inertia[6] * v0 + inertia[7] * v1 + inertia[8] * v2)


@njit(cache=True)
def gyroscopic(model: np.ndarray, obs: np.ndarray) -> tuple[float, float, float]:
    """w x I w (N m) at the observed body rates."""
    wx, wy, wz = obs[O_OMEGA], obs[O_OMEGA + 1], obs[O_OMEGA + 2]
    hx, hy, hz = inertia_times(model, wx, wy, wz)
    return wy * hz - wz * hy, wz * hx - wx * hz, wx * hy - wy * hx


# The position-loop block every gain table starts with (offsets into the packed gain vector).
G_KP = 0  # 3: position P gains x, y, z, 1/s^2
G_KD = 3  # 3: velocity D gains, 1/s
G_KI = 6  # 3: position I gains, 1/s^3
G_INT_LIMIT = 9  # clamp on each integral, m s
G_DOB = 10  # disturbance-observer bandwidth, rad/s (0 = off)
G_EXACT = 11  # 1 = exact attitude inversion and Euler kinematics, 0 = the seed's hover approximations
G_ACC_MAX_XY = 12  # limit on the commanded horizontal acceleration, m/s^2 (0 = none, the seed)
G_TILT_MAX = 13  # limit on the tilt of the commanded thrust, rad (0 = none, the seed)
G_LIFT_MIN = 14  # floor on the commanded vertical thrust acceleration, in g (0 = none, the seed)
G_POSITION_BLOCK = 15


def position_gains(seed_kp, seed_kd, tuned_kp, tuned_kd, tuned_ki, tuned_int_limit, tuned_dob):
    """The Gain entries of the shared position-loop block (seed: no I, no observer, hover approximations)."""
    from flightstack.control.base import Gain

    gains = []
    for axis, sp, tp in zip("xyz", seed_kp, tuned_kp, strict=True):
        gains.append(Gain(f"kp_{axis}", sp, tp, "1/s^2", f"position error gain along world {axis}"))
    for axis, sd, td in zip("xyz", seed_kd, tuned_kd, strict=True):
        gains.append(Gain(f"kd_{axis}", sd, td, "1/s", f"velocity error gain along world {axis}"))
    for axis, ti in zip("xyz", tuned_ki, strict=True):
        gains.append(Gain(f"ki_{axis}", 0.0, ti, "1/s^3", f"integral gain on the {axis} position error"))
    gains.append(Gain("int_limit", 1.0, tuned_int_limit, "m s", "clamp on each position-error integral"))
    gains.append(Gain("dob_bw", 0.0, tuned_dob, "rad/s",
                      "translational disturbance observer bandwidth (0 = off)", 0.0, 200.0))
    gains.append(Gain("exact", 0.0, 1.0, "-",
                      "1 = exact attitude inversion and Euler kinematics, 0 = hover approximations", 0.0, 1.0))
    gains.append(Gain("acc_max_xy", 0.0, 7.0, "m/s^2",
                      "limit on the commanded horizontal acceleration (0 = none)", 0.0, 50.0))
    gains.append(Gain("tilt_max", 0.0, math.radians(45.0), "rad",
                      "limit on the tilt of the commanded thrust, as PX4's MPC_TILTMAX_AIR (0 = none)", 0.0, 1.5))
    gains.append(Gain("lift_min", 0.0, 0.2, "g",
                      "floor on the commanded vertical thrust acceleration, as PX4's MPC_THR_MIN: the thrust "
                      "never points down (0 = none)", 0.0, 0.9))
    return gains


@njit(cache=True)
def position_loop(obs: np.ndarray, ref: np.ndarray, gains: np.ndarray, model: np.ndarray, mem: np.ndarray,
                  dt: float, acc: np.ndarray) -> None:
    """Observer, integrator and the outer PD loop: commanded acceleration acc (m/s^2, world z-up), before the
    thrust envelope (which the law applies to its final acceleration)."""
    observer_update(obs, model, mem, gains[G_DOB], dt)
    integrate_position_error(obs, ref, mem, gains[G_KI:G_KI + 3], gains[G_INT_LIMIT], dt)
    outer_acceleration(obs, ref, gains[G_KP:G_KP + 3], gains[G_KD:G_KD + 3], gains[G_KI:G_KI + 3], mem, acc)


@njit(cache=True)
def thrust_envelope(acc: np.ndarray, gains: np.ndarray, g: float) -> None:
    """Keep the commanded acceleration acc (m/s^2, world z-up) flyable, as PX4's position controller does:
    the vertical thrust acceleration at least lift_min g (the thrust never points down), the horizontal part at
    most acc_max_xy and at most tan(tilt_max) times the vertical thrust acceleration. Zero gains: no limit."""
    lift_min = gains[G_LIFT_MIN] * g
    if lift_min > 0.0 and acc[2] + g < lift_min:
        acc[2] = lift_min - g
    limit = gains[G_ACC_MAX_XY]
    if gains[G_TILT_MAX] > 0.0:
        by_tilt = math.tan(gains[G_TILT_MAX]) * max(acc[2] + g, 0.0)
        limit = by_tilt if limit <= 0.0 else min(limit, by_tilt)
    if limit > 0.0 or gains[G_TILT_MAX] > 0.0:
        horizontal = math.sqrt(acc[0] * acc[0] + acc[1] * acc[1])
        if horizontal > limit:
            scale = limit / horizontal
            acc[0] *= scale
            acc[1] *= scale


def wrap_pi_array(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi), rad (vectorised, for analysis outside the loop)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi
