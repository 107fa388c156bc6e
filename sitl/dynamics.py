"""Newton-Euler rigid-body model of the seed (eqs. 1.7, 1.8) with drag, wind, actuator limits and ground.

World frame: z up (the seed's). State vector (layout X_*): position (m), velocity (m/s), attitude quaternion
(w, x, y, z, body to world) and body angular velocity (rad/s). The attitude is integrated as a quaternion
so the rotation stays orthonormal at any attitude; the ZXY Euler angles of eq. 1.2 are derived from it.

    m r''   = -m g e3 + R e3 u1 - k_drag (r' - V_wind)           (eq. 1.7 plus drag)
    I w'    = u2 - w x I w                                          (eq. 1.8)

No I/O and no clock: time is an argument.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sitl.params import P_GRAVITY, P_INERTIA, P_INERTIA_INV, P_KDRAG, P_MASS, P_TAU_MAX, P_U1_MAX, P_U1_MIN
from sitl.rotation import euler_rates_from_body, euler_zxy_to_quat, quat_to_euler_zxy
from sitl.wind import wind_component

X_POS = 0
X_VEL = 3
X_QUAT = 6
X_OMEGA = 10
X_SIZE = 13

#: Height (m) below which the vehicle counts as touching the ground plane z = 0.
GROUND_EPS_M = 1e-9


@njit(cache=True)
def clip_command(u1: float, tau: np.ndarray, params: np.ndarray, applied: np.ndarray) -> bool:
    """Clip thrust (N) and body torques (N m) to the actuator limits into applied[4]; True if any clipped."""
    clipped = False
    lo = params[P_U1_MIN]
    hi = params[P_U1_MAX]
    if not (u1 >= lo):  # also catches NaN
        applied[0] = lo
        clipped = True
    elif u1 > hi:
        applied[0] = hi
        clipped = True
    else:
        applied[0] = u1
    for i in range(3):
        lim = params[P_TAU_MAX + i]
        t = tau[i]
        if t > lim:
            applied[1 + i] = lim
            clipped = True
        elif t < -lim:
            applied[1 + i] = -lim
            clipped = True
        elif t == t:
            applied[1 + i] = t
        else:
            applied[1 + i] = 0.0
            clipped = True
    return clipped


@njit(cache=True)
def derivative(x: np.ndarray, cmd: np.ndarray, t: float, wind: np.ndarray, params: np.ndarray,
               dx: np.ndarray) -> None:
    """State derivative dx of state x under applied command cmd = [u1 N, tau_x, tau_y, tau_z N m] at time t s."""
    m = params[P_MASS]
    g = params[P_GRAVITY]
    kd = params[P_KDRAG]
    qw, qx, qy, qz = x[X_QUAT], x[X_QUAT + 1], x[X_QUAT + 2], x[X_QUAT + 3]
    wx, wy, wz = x[X_OMEGA], x[X_OMEGA + 1], x[X_OMEGA + 2]
    u1 = cmd[0]
    # thrust direction R e3
    bx = 2.0 * (qx * qz + qw * qy)
    by = 2.0 * (qy * qz - qw * qx)
    bz = 1.0 - 2.0 * (qx * qx + qy * qy)
    for i in range(3):
        dx[X_POS + i] = x[X_VEL + i]
    ax = (bx * u1 - kd * (x[X_VEL] - wind_component(wind, t, 0))) / m
    ay = (by * u1 - kd * (x[X_VEL + 1] - wind_component(wind, t, 1))) / m
    az = (bz * u1 - kd * (x[X_VEL + 2] - wind_component(wind, t, 2))) / m - g
    if x[X_POS + 2] <= GROUND_EPS_M and x[X_VEL + 2] <= 0.0 and az < 0.0:
        az = 0.0  # the ground pushes back: no acceleration through z = 0
    dx[X_VEL] = ax
    dx[X_VEL + 1] = ay
    dx[X_VEL + 2] = az
    # quaternion kinematics q' = 0.5 q (x) [0, w]
    dx[X_QUAT] = 0.5 * (-qx * wx - qy * wy - qz * wz)
    dx[X_QUAT + 1] = 0.5 * (qw * wx + qy * wz - qz * wy)
    dx[X_QUAT + 2] = 0.5 * (qw * wy + qz * wx - qx * wz)
    dx[X_QUAT + 3] = 0.5 * (qw * wz + qx * wy - qy * wx)
    # Euler's equation I w' = tau - w x I w
    inertia = params[P_INERTIA:P_INERTIA + 9]
    Ii = params[P_INERTIA_INV:P_INERTIA_INV + 9]
    hx = inertia[0] * wx + inertia[1] * wy + inertia[2] * wz
    hy = inertia[3] * wx + inertia[4] * wy + inertia[5] * wz
    hz = inertia[6] * wx + inertia[7] * wy + inertia[8] * wz
    rx = cmd[1] - (wy * hz - wz * hy)
    ry = cmd[2] - (wz * hx - wx * hz)
    rz = cmd[3] - (wx * hy - wy * hx)
    dx[X_OMEGA] = Ii[0] * rx + Ii[1] * ry + Ii[2] * rz
    dx[X_OMEGA + 1] = Ii[3] * rx + Ii[4] * ry + Ii[5] * rz
    dx[X_OMEGA + 2] = Ii[6] * rx + Ii[7] * ry + Ii[8] * rz


@njit(cache=True)
def _resting(x: np.ndarray, cmd: np.ndarray, params: np.ndarray) -> bool:
    """True when the thrust's vertical part cannot lift the vehicle's weight."""
    qx, qy = x[X_QUAT + 1], x[X_QUAT + 2]
    bz = 1.0 - 2.0 * (qx * qx + qy * qy)
    return bz * cmd[0] <= params[P_MASS] * params[P_GRAVITY]


@njit(cache=True)
def apply_ground(x: np.ndarray, cmd: np.ndarray, params: np.ndarray) -> bool:
    """Keep the vehicle on or above z = 0; at rest on the ground when thrust cannot lift it. True if touching."""
    if x[X_POS + 2] > GROUND_EPS_M:
        return False
    x[X_POS + 2] = 0.0
    if x[X_VEL + 2] < 0.0:
        x[X_VEL + 2] = 0.0
    qw, qx, qy, qz = x[X_QUAT], x[X_QUAT + 1], x[X_QUAT + 2], x[X_QUAT + 3]
    if _resting(x, cmd, params):
        # resting on the landing gear: no sliding, no rotation, level attitude with the yaw kept
        psi = math.atan2(-2.0 * (qx * qy - qw * qz), 1.0 - 2.0 * (qx * qx + qz * qz))
        x[X_VEL] = 0.0
        x[X_VEL + 1] = 0.0
        x[X_VEL + 2] = 0.0
        x[X_QUAT] = math.cos(0.5 * psi)
        x[X_QUAT + 1] = 0.0
        x[X_QUAT + 2] = 0.0
        x[X_QUAT + 3] = math.sin(0.5 * psi)
        for i in range(3):
            x[X_OMEGA + i] = 0.0
    return True


@njit(cache=True)
def rk4_step(x: np.ndarray, cmd: np.ndarray, t: float, dt: float, wind: np.ndarray, params: np.ndarray,
             work: np.ndarray) -> None:
    """Advance x in place by one RK4 step of dt s from time t s under the applied command (held constant).

    work is scratch space of shape (5, X_SIZE). The quaternion is renormalised and ground contact applied.
    """
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    xs = work[4]
    derivative(x, cmd, t, wind, params, k1)
    if x[X_POS + 2] <= GROUND_EPS_M and k1[X_VEL + 2] <= 0.0 and _resting(x, cmd, params):
        # resting on the landing gear (static friction holds it): nothing moves this step
        apply_ground(x, cmd, params)
        return
    for i in range(X_SIZE):
        xs[i] = x[i] + 0.5 * dt * k1[i]
    derivative(xs, cmd, t + 0.5 * dt, wind, params, k2)
    for i in range(X_SIZE):
        xs[i] = x[i] + 0.5 * dt * k2[i]
    derivative(xs, cmd, t + 0.5 * dt, wind, params, k3)
    for i in range(X_SIZE):
        xs[i] = x[i] + dt * k3[i]
    derivative(xs, cmd, t + dt, wind, params, k4)
    for i in range(X_SIZE):
        x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    n = math.sqrt(x[X_QUAT] ** 2 + x[X_QUAT + 1] ** 2 + x[X_QUAT + 2] ** 2 + x[X_QUAT + 3] ** 2)
    for i in range(4):
        x[X_QUAT + i] /= n
    apply_ground(x, cmd, params)


@njit(cache=True)
def rk4_steps_held(x: np.ndarray, u1: float, tau: np.ndarray, ticks0: int, step_us: int, n: int, wind: np.ndarray,
                   params: np.ndarray, applied: np.ndarray, work: np.ndarray) -> bool:
    """n RK4 steps under one command (thrust N, body torques N m) clipped once into `applied`, the k-th from sim
    time (ticks0 + k) * step_us us: what n calls of Quadrotor.step with that command do, bit for bit (an idle
    vehicle's chunk). True if the command was clipped."""
    clipped = clip_command(u1, tau, params, applied)
    dt = step_us * 1e-6
    for k in range(n):
        rk4_step(x, applied, ((ticks0 + k) * step_us) * 1e-6, dt, wind, params, work)
    return clipped


def initial_state(position_m=(0.0, 0.0, 0.0), velocity_m_s=(0.0, 0.0, 0.0), euler_zxy_rad=(0.0, 0.0, 0.0),
                  omega_rad_s=(0.0, 0.0, 0.0)) -> np.ndarray:
    """A state vector (layout X_*) from position, velocity (world z-up), ZXY Euler angles and body rates."""
    x = np.zeros(X_SIZE)
    x[X_POS:X_POS + 3] = position_m
    x[X_VEL:X_VEL + 3] = velocity_m_s
    x[X_QUAT:X_QUAT + 4] = euler_zxy_to_quat(*[float(a) for a in euler_zxy_rad])
    x[X_OMEGA:X_OMEGA + 3] = omega_rad_s
    return x


# Observation layout (what a controller sees of the vehicle; world z-up, ZXY Euler angles):
O_POS = 0  # position, m
O_VEL = 3  # velocity, m/s
O_EULER = 6  # phi, theta, psi, rad
O_EULER_RATE = 9  # phi', theta', psi', rad/s
O_OMEGA = 12  # body rates p, q, r, rad/s
O_SIZE = 15


@njit(cache=True)
def observe(x: np.ndarray, obs: np.ndarray) -> None:
    """Fill obs (layout O_*) from state x: position, velocity, ZXY Euler angles, their rates, body rates."""
    for i in range(3):
        obs[O_POS + i] = x[X_POS + i]
        obs[O_VEL + i] = x[X_VEL + i]
        obs[O_OMEGA + i] = x[X_OMEGA + i]
    phi, theta, psi = quat_to_euler_zxy(x[X_QUAT], x[X_QUAT + 1], x[X_QUAT + 2], x[X_QUAT + 3])
    obs[O_EULER] = phi
    obs[O_EULER + 1] = theta
    obs[O_EULER + 2] = psi
    phid, thetad, psid = euler_rates_from_body(phi, theta, x[X_OMEGA], x[X_OMEGA + 1], x[X_OMEGA + 2])
    obs[O_EULER_RATE] = phid
    obs[O_EULER_RATE + 1] = thetad
    obs[O_EULER_RATE + 2] = psid
