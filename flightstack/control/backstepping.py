"""Backstepping inner loop of the seed's chapter 4 (eqs. 4.1-4.41), derived again consistently.

For each pair (x_i, x_i') with x_i' = a x_j x_k + b u (eq. 4.1): z1 = x_c - x, z2 = x' - x_c' - c1 z1.
V = (z1^2 + z2^2) / 2 and the choice z2' = z1 - c2 z2 give V' = -c1 z1^2 - c2 z2^2, hence

    u = (1 / b) (x_c'' + c1 (x_c' - x') - a x_j x_k + z1 - c2 z2)                  (eqs. 4.11, 4.21, 4.31)
    u1 = m / (cos phi cos theta) (z_c'' + c7 (z_c' - z') - c8 z8 + g + z7)         (eq. 4.41, errata 2-3)

with a1..a3, b1..b3 from the diagonal of the inertia (erratum 7: the plant's Ixz stays as model error).
x, y come from the seed's PD outer loop (Table 4.1). Seed: body rates stand in for the Euler rates as in eq.
4.1; `exact` = 1 uses the Euler rates and maps the Euler acceleration to the body frame. Tuned adds the
disturbance observer (x, y through the outer loop, z inside the altitude law); integral action (ki_*) exists but
every set here keeps ki = 0.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from flightstack.control.base import Gain, GainTable
from flightstack.control.common import (
    G_EXACT,
    G_KI,
    G_POSITION_BLOCK,
    M_COMMON,
    M_DHAT,
    M_INT,
    M_U1,
    attitude_reference,
    direct_thrust,
    position_gains,
    position_loop,
    thrust_envelope,
    wrap_pi,
)
from flightstack.reference.layout import A_BODY_RATE, A_EULER, A_RATE_ONLY, R_ACC, R_POS, R_VEL
from sitl.dynamics import O_EULER, O_EULER_RATE, O_OMEGA, O_POS, O_VEL
from sitl.params import P_GRAVITY, P_INERTIA, P_MASS
from sitl.rotation import body_acc_from_euler

NAME = "bsc"
TITLE = "Backstepping (chapter 4)"

G_C = G_POSITION_BLOCK  # 8: c1..c8 (roll, pitch, yaw pairs, then altitude c7, c8)

GAINS = GainTable(
    # kp_z / kd_z of the block are unused: the altitude is the backstepping law with c7, c8.
    position_gains(seed_kp=(10.0, 10.0, 0.0), seed_kd=(1.0, 1.0, 0.0),
                   tuned_kp=(196.0, 196.0, 0.0), tuned_kd=(28.0, 28.0, 0.0), tuned_ki=(0.0, 0.0, 0.0),
                   tuned_int_limit=1.0, tuned_dob=22.0)
    + [Gain(f"c{i}", 100.0, 100.0, "1/s", f"backstepping gain c{i} ({axis})")
       for i, axis in ((1, "roll"), (2, "roll"), (3, "pitch"), (4, "pitch"), (5, "yaw"), (6, "yaw"))]
    + [Gain("c7", 1.0, 10.6, "1/s", "backstepping gain c7 (altitude)"),
       Gain("c8", 1.0, 10.6, "1/s", "backstepping gain c8 (altitude)")],
    # robust (an earlier search over both profiles at once; `flightstack tune`, which replaced it, takes one profile a
    # search): `tools/tune.py bsc --profile lab,field --maxiter 10 --popsize 5` (training seeds 1001-1003, cost
    # 0.306): position 7.105 rad/s, observer 8.29 rad/s, c1..c6 19.94, c7 = c8 = 12.41
    robust={"kp_x": 50.49, "kp_y": 50.49, "kd_x": 14.21, "kd_y": 14.21, "dob_bw": 8.29,
            **{f"c{i}": 19.94 for i in range(1, 7)}, "c7": 12.41, "c8": 12.41},
)

MEMORY_SIZE = M_COMMON


@njit(cache=True)
def law(obs: np.ndarray, ref: np.ndarray, gains: np.ndarray, model: np.ndarray, mem: np.ndarray,
        dt: float, out: np.ndarray) -> None:
    """Backstepping law: writes [u1 N, tau body N m] into out (see flightstack.control.base)."""
    exact = gains[G_EXACT] > 0.5
    m = model[P_MASS]
    g = model[P_GRAVITY]
    acc = np.empty(3)
    att = np.empty(9)
    position_loop(obs, ref, gains, model, mem, dt, acc)
    # altitude backstepping: z7 = z_c - z, z8 = z' - z_c' - c7 z7
    c7 = gains[G_C + 6]
    c8 = gains[G_C + 7]
    z7 = ref[R_POS + 2] - obs[O_POS + 2]
    z7d = ref[R_VEL + 2] - obs[O_VEL + 2]
    z8 = obs[O_VEL + 2] - ref[R_VEL + 2] - c7 * z7
    acc[2] = (ref[R_ACC + 2] + c7 * z7d - c8 * z8 + z7
              + gains[G_KI + 2] * mem[M_INT + 2] - mem[M_DHAT + 2])
    thrust_envelope(acc, gains, g)
    attitude_reference(acc, ref, g, exact, att)
    phi, theta = obs[O_EULER], obs[O_EULER + 1]
    u1 = m * (g + acc[2]) / (math.cos(phi) * math.cos(theta))
    attitude_torques(obs, att, gains, model, exact, out)
    out[0] = u1
    mem[M_U1] = u1


@njit(cache=True)
def _body_torques(obs: np.ndarray, model: np.ndarray, v0: float, v1: float, v2: float, out: np.ndarray) -> None:
    """u = I_diag v - a_i x_j x_k of eq. 4.1 (diagonal inertia, body rates): torques (N m, FLU) into out[1:4]."""
    ixx = model[P_INERTIA]
    iyy = model[P_INERTIA + 4]
    izz = model[P_INERTIA + 8]
    p, q, r = obs[O_OMEGA], obs[O_OMEGA + 1], obs[O_OMEGA + 2]
    out[1] = ixx * v0 - (iyy - izz) * q * r
    out[2] = iyy * v1 - (izz - ixx) * p * r
    out[3] = izz * v2 - (ixx - iyy) * p * q


@njit(cache=True)
def attitude_torques(obs: np.ndarray, att: np.ndarray, gains: np.ndarray, model: np.ndarray, exact: bool,
                     out: np.ndarray) -> None:
    """Eqs. 4.11, 4.21, 4.31 for a commanded attitude att (A_EULER.. layout: ZXY angles, Euler rates, Euler
    accelerations; rad, rad/s, rad/s^2): body torques (N m, FLU) into out[1:4]."""
    v = np.empty(3)
    phi, theta = obs[O_EULER], obs[O_EULER + 1]
    for i in range(3):
        c_a = gains[G_C + 2 * i]
        c_b = gains[G_C + 2 * i + 1]
        z1 = att[i] - obs[O_EULER + i]
        if i == 2:
            z1 = wrap_pi(z1)
        rate = obs[O_EULER_RATE + i] if exact else obs[O_OMEGA + i]
        z2 = rate - att[3 + i] - c_a * z1
        v[i] = att[6 + i] + c_a * (att[3 + i] - rate) + z1 - c_b * z2
    if exact:
        v0, v1, v2 = body_acc_from_euler(phi, theta, obs[O_EULER_RATE], obs[O_EULER_RATE + 1],
                                         obs[O_EULER_RATE + 2], v[0], v[1], v[2])
    else:
        v0, v1, v2 = v[0], v[1], v[2]
    _body_torques(obs, model, v0, v1, v2, out)


@njit(cache=True)
def rate_torques(obs: np.ndarray, rate_c: np.ndarray, gains: np.ndarray, model: np.ndarray, exact: bool,
                 out: np.ndarray) -> None:
    """The rate stage of the backstepping pair alone: z = w - w_c, V = z^2 / 2 and z' = -c_b z (c2, c4, c6) give
    V' = -c_b z^2; rate_c in rad/s (FLU), body torques (N m) into out[1:4]."""
    v = np.empty(3)
    for i in range(3):
        v[i] = -gains[G_C + 2 * i + 1] * (obs[O_OMEGA + i] - rate_c[i])
    _body_torques(obs, model, v[0], v[1], v[2], out)


@njit(cache=True)
def attitude_law(obs: np.ndarray, aref: np.ndarray, gains: np.ndarray, model: np.ndarray, mem: np.ndarray,
                 dt: float, out: np.ndarray) -> None:
    """Backstepping inner loop on an attitude or body-rate reference (layout A_*): [u1 N, tau body N m] into out."""
    exact = gains[G_EXACT] > 0.5
    if aref[A_RATE_ONLY] > 0.5:
        rate_torques(obs, aref[A_BODY_RATE:A_BODY_RATE + 3], gains, model, exact, out)
    else:
        attitude_torques(obs, aref[A_EULER:A_EULER + 9], gains, model, exact, out)
    direct_thrust(aref, mem, out)
