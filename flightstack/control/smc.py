"""Sliding-mode inner loop of the seed's chapter 3 (eqs. 3.1-3.3) behind the seed's outer position loop.

With the angle error e = W - W_c (erratum 5: the seed writes omega - W_c) and the surface s = e' + lambda e,
s' = e'' + lambda e'. Asking s' = -K sw(s) gives W''_des = W''_c - lambda e' - K sw(s) and

    u2 = w x I w + I W''_des                              (seed: near hover, w ~ W', T ~ identity)

(the thesis prints eq. 3.3 as u2 = -I(... - k sign s), which gives +K sign(s) and destabilises: DESIGN.md's
erratum 8; this is the law of its derivation, u2 = beta^-1 (-alpha - K sign s))
    u2 = w x I w + I (T(W) W''_des + T'(W, W') W')        (exact = 1)

sw is sign() in the seed set (the published, chattering law) and the boundary-layer saturation
sat(s / boundary) when `boundary` > 0 (tuned). Thrust from the outer loop as in chapter 2.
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
    switch,
    thrust_along_body_z,
    thrust_envelope,
    wrap_pi,
)
from flightstack.reference.layout import A_BODY_RATE, A_EULER, A_RATE_ONLY
from sitl.dynamics import O_EULER, O_EULER_RATE, O_OMEGA
from sitl.params import P_GRAVITY
from sitl.rotation import body_acc_from_euler

NAME = "smc"
TITLE = "Sliding mode (chapter 3)"

G_LAMBDA = G_POSITION_BLOCK  # 3: surface slopes roll, pitch, yaw, 1/s
G_K = G_POSITION_BLOCK + 3  # 3: switching gains, rad/s^2
G_BOUNDARY = G_POSITION_BLOCK + 6  # boundary-layer width on s, rad/s (0 = sign())

GAINS = GainTable(
    position_gains(seed_kp=(20.0, 10.0, 4.0), seed_kd=(30.0, 10.0, 4.0),
                   tuned_kp=(144.0, 144.0, 144.0), tuned_kd=(24.0, 24.0, 24.0), tuned_ki=(0.0, 0.0, 0.0),
                   tuned_int_limit=1.0, tuned_dob=40.0)
    + [Gain(f"lambda_{a}", 100.0, 45.0, "1/s", f"sliding-surface slope for {a}") for a in ("phi", "theta", "psi")]
    + [Gain(f"k_{a}", 55.0, 515.0, "rad/s^2", f"switching gain for {a}") for a in ("phi", "theta", "psi")]
    + [Gain("boundary", 0.0, 1.3, "rad/s", "boundary-layer width on s (0 = the seed's sign())", 0.0, 100.0)],
    # robust (an earlier search over both profiles at once; `flightstack tune`, which replaced it, takes one profile a
    # search): `tools/tune.py smc --profile lab,field --maxiter 10 --popsize 5` (training seeds 1001-1003, cost
    # 0.274): position 6.968 rad/s, observer 27.75 rad/s, lambda 35.10, K 182.2, boundary 4.25
    robust={**{f"kp_{a}": 48.56 for a in "xyz"}, **{f"kd_{a}": 13.94 for a in "xyz"}, "dob_bw": 27.75,
            **{f"lambda_{a}": 35.10 for a in ("phi", "theta", "psi")},
            **{f"k_{a}": 182.2 for a in ("phi", "theta", "psi")}, "boundary": 4.25},
)

MEMORY_SIZE = M_COMMON


@njit(cache=True)
def law(obs: np.ndarray, ref: np.ndarray, gains: np.ndarray, model: np.ndarray, mem: np.ndarray,
        dt: float, out: np.ndarray) -> None:
    """Sliding-mode attitude law: writes [u1 N, tau body N m] into out (see flightstack.control.base)."""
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
    """Eq. 3.3 (erratum 8) for a commanded attitude att (A_EULER.. layout: ZXY angles, Euler rates, Euler
    accelerations; rad, rad/s, rad/s^2): body torques (N m, FLU) into out[1:4]."""
    wdd = np.empty(3)
    boundary = gains[G_BOUNDARY]
    for i in range(3):
        e = obs[O_EULER + i] - att[i]
        if i == 2:
            e = wrap_pi(e)
        rate = obs[O_EULER_RATE + i] if exact else obs[O_OMEGA + i]
        ed = rate - att[3 + i]
        s = ed + gains[G_LAMBDA + i] * e
        wdd[i] = att[6 + i] - gains[G_LAMBDA + i] * ed - gains[G_K + i] * switch(s, boundary)
    if exact:
        a0, a1, a2 = body_acc_from_euler(obs[O_EULER], obs[O_EULER + 1], obs[O_EULER_RATE],
                                         obs[O_EULER_RATE + 1], obs[O_EULER_RATE + 2], wdd[0], wdd[1], wdd[2])
    else:
        a0, a1, a2 = wdd[0], wdd[1], wdd[2]
    t0, t1, t2 = inertia_times(model, a0, a1, a2)
    g0, g1, g2 = gyroscopic(model, obs)
    out[1] = t0 + g0
    out[2] = t1 + g1
    out[3] = t2 + g2


@njit(cache=True)
def rate_torques(obs: np.ndarray, rate_c: np.ndarray, gains: np.ndarray, model: np.ndarray, exact: bool,
                 out: np.ndarray) -> None:
    """Sliding mode on the body-rate error (relative degree one): s = w - w_c, w'_des = -lambda s - K sw(s),
    u2 = I w'_des + w x I w; rate_c in rad/s (FLU), body torques (N m) into out[1:4]."""
    wd = np.empty(3)
    boundary = gains[G_BOUNDARY]
    for i in range(3):
        s = obs[O_OMEGA + i] - rate_c[i]
        wd[i] = -gains[G_LAMBDA + i] * s - gains[G_K + i] * switch(s, boundary)
    t0, t1, t2 = inertia_times(model, wd[0], wd[1], wd[2])
    g0, g1, g2 = gyroscopic(model, obs)
    out[1] = t0 + g0
    out[2] = t1 + g1
    out[3] = t2 + g2


@njit(cache=True)
def attitude_law(obs: np.ndarray, aref: np.ndarray, gains: np.ndarray, model: np.ndarray, mem: np.ndarray,
                 dt: float, out: np.ndarray) -> None:
    """Sliding-mode inner loop on an attitude or body-rate reference (layout A_*): [u1 N, tau body N m] into out."""
    exact = gains[G_EXACT] > 0.5
    if aref[A_RATE_ONLY] > 0.5:
        rate_torques(obs, aref[A_BODY_RATE:A_BODY_RATE + 3], gains, model, exact, out)
    else:
        attitude_torques(obs, aref[A_EULER:A_EULER + 9], gains, model, exact, out)
    direct_thrust(aref, mem, out)
