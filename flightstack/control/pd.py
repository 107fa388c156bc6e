"""PD inner loop of the seed's chapter 2 (eqs. 2.4-2.6) behind the seed's outer position loop.

    u1 = m (g + z''_c)                                  (2.5)
    u2 = I [kp (W_c - W) + kd (w_c - w)]                (2.6), w_c = T(W) W'_c (eq. 1.6)

The tuned set adds, with `exact` = 1, the angular-acceleration feedforward and gyroscopic compensation,
u2 = I [w'_c + kp (W_c - W) + kd (w_c - w)] + w x I w, and the exact attitude inversion; and a disturbance
observer in the outer loop. The outer loop has integral action too (ki_*), but every set here keeps ki = 0: the
observer already removes the steady wind error.

Interpretation (the thesis gives eq. 2.6 without saying how w_c is obtained): the commanded body rates are
w_c = T(W) W'_c (eq. 1.6, T at the measured angles), W'_c the rate of the commanded attitude, a central difference
of the tilt map along the reference's jerk and snap (flightstack.control.common.attitude_reference).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from flightstack.control.base import Gain, GainTable
from flightstack.control.common import (
    G_EXACT,
    G_POSITION_BLOCK,
    M_COMMON,
    M_U1,
    attitude_reference,
    direct_thrust,
    gyroscopic,
    inertia_times,
    position_gains,
    position_loop,
    thrust_along_body_z,
    thrust_envelope,
    wrap_pi,
)
from flightstack.reference.layout import A_BODY_RATE, A_EULER, A_RATE_ONLY
from sitl.dynamics import O_EULER, O_OMEGA
from sitl.params import P_GRAVITY
from sitl.rotation import body_acc_from_euler, body_from_euler_rates

NAME = "pd"
TITLE = "PD (chapter 2)"

G_KP_ATT = G_POSITION_BLOCK  # 3: attitude P gains roll, pitch, yaw, 1/s^2
G_KD_ATT = G_POSITION_BLOCK + 3  # 3: body-rate D gains, 1/s

GAINS = GainTable(
    position_gains(seed_kp=(4.0, 4.0, 25.0), seed_kd=(4.0, 4.0, 10.0),
                   tuned_kp=(49.0, 49.0, 49.0), tuned_kd=(14.0, 14.0, 14.0), tuned_ki=(0.0, 0.0, 0.0),
                   tuned_int_limit=1.0, tuned_dob=30.0)
    + [Gain(f"kp_{a}", 625.0, 6400.0, "1/s^2", f"{a} angle error gain") for a in ("phi", "theta", "psi")]
    + [Gain(f"kd_{a}", 50.0, 160.0, "1/s", f"{a} rate error gain") for a in ("phi", "theta", "psi")],
    # robust (an earlier search over both profiles at once; `flightstack tune`, which replaced it, takes one profile a
    # search): `tools/tune.py pd --profile lab,field --maxiter 10 --popsize 6` found position 7.18, observer 21.8,
    # attitude 25.0 rad/s on training seeds 1001-1003; on ten (1001-1010) it crashed in 4 field runs, so the set is
    # the best of a scan around it on those ten (cost 0.582, none diverged): position 6, observer 12, attitude 20
    # rad/s (critically damped pairs: kp = w^2, kd = 2 w)
    robust={**{f"kp_{a}": 36.0 for a in "xyz"}, **{f"kd_{a}": 12.0 for a in "xyz"}, "dob_bw": 12.0,
            **{f"kp_{a}": 400.0 for a in ("phi", "theta", "psi")},
            **{f"kd_{a}": 40.0 for a in ("phi", "theta", "psi")}},
)

MEMORY_SIZE = M_COMMON


@njit(cache=True)
def law(obs: np.ndarray, ref: np.ndarray, gains: np.ndarray, model: np.ndarray, mem: np.ndarray,
        dt: float, out: np.ndarray) -> None:
    """PD attitude law: writes [u1 N, tau body N m] into out (see flightstack.control.base)."""
    exact = gains[G_EXACT] > 0.5
    acc = np.empty(3)
    att = np.empty(9)
    position_loop(obs, ref, gains, model, mem, dt, acc)
    thrust_envelope(acc, gains, model[P_GRAVITY])
    attitude_reference(acc, ref, model[P_GRAVITY], exact, att)
    u1 = thrust_along_body_z(acc, obs, model, exact)
    attitude_torques(obs, att, gains, model, exact, out)
    out[0] = u1
    mem[M_U1] = u1


@njit(cache=True)
def attitude_torques(obs: np.ndarray, att: np.ndarray, gains: np.ndarray, model: np.ndarray, exact: bool,
                     out: np.ndarray) -> None:
    """Eq. 2.6 for a commanded attitude att (A_EULER.. layout: ZXY angles, Euler rates, Euler accelerations; rad,
    rad/s, rad/s^2): body torques (N m, FLU) into out[1:4]."""
    phi, theta = obs[O_EULER], obs[O_EULER + 1]
    wc0, wc1, wc2 = body_from_euler_rates(phi, theta, att[3], att[4], att[5])
    e0 = att[0] - phi
    e1 = att[1] - theta
    e2 = wrap_pi(att[2] - obs[O_EULER + 2])
    v0 = gains[G_KP_ATT] * e0 + gains[G_KD_ATT] * (wc0 - obs[O_OMEGA])
    v1 = gains[G_KP_ATT + 1] * e1 + gains[G_KD_ATT + 1] * (wc1 - obs[O_OMEGA + 1])
    v2 = gains[G_KP_ATT + 2] * e2 + gains[G_KD_ATT + 2] * (wc2 - obs[O_OMEGA + 2])
    if exact:
        a0, a1, a2 = body_acc_from_euler(phi, theta, att[3], att[4], att[5], att[6], att[7], att[8])
        v0 += a0
        v1 += a1
        v2 += a2
    t0, t1, t2 = inertia_times(model, v0, v1, v2)
    if exact:
        g0, g1, g2 = gyroscopic(model, obs)
        t0 += g0
        t1 += g1
        t2 += g2
    out[1] = t0
    out[2] = t1
    out[3] = t2


@njit(cache=True)
def rate_torques(obs: np.ndarray, rate_c: np.ndarray, gains: np.ndarray, model: np.ndarray, exact: bool,
                 out: np.ndarray) -> None:
    """The D part of eq. 2.6 alone for commanded body rates rate_c (rad/s, FLU): u2 = I kd (w_c - w) (+ w x I w
    with exact), body torques (N m) into out[1:4]."""
    v0 = gains[G_KD_ATT] * (rate_c[0] - obs[O_OMEGA])
    v1 = gains[G_KD_ATT + 1] * (rate_c[1] - obs[O_OMEGA + 1])
    v2 = gains[G_KD_ATT + 2] * (rate_c[2] - obs[O_OMEGA + 2])
    t0, t1, t2 = inertia_times(model, v0, v1, v2)
    if exact:
        g0, g1, g2 = gyroscopic(model, obs)
        t0 += g0
        t1 += g1
        t2 += g2
    out[1] = t0
    out[2] = t1
    out[3] = t2


@njit(cache=True)
def attitude_law(obs: np.ndarray, aref: np.ndarray, gains: np.ndarray, model: np.ndarray, mem: np.ndarray,
                 dt: float, out: np.ndarray) -> None:
    """PD inner loop on an attitude or body-rate reference (layout A_*): writes [u1 N, tau body N m] into out."""
    exact = gains[G_EXACT] > 0.5
    if aref[A_RATE_ONLY] > 0.5:
        rate_torques(obs, aref[A_BODY_RATE:A_BODY_RATE + 3], gains, model, exact, out)
    else:
        attitude_torques(obs, aref[A_EULER:A_EULER + 9], gains, model, exact, out)
    direct_thrust(aref, mem, out)
