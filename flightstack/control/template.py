"""Template of a controller module (copy it to ``<name>.py`` and fill in the laws; see ``base.py``).

This file is not a controller (``controller_modules()`` skips it). A module declares ``NAME``, ``TITLE``,
``GAINS`` (the shared position block from ``common.position_gains`` first, then its own gains; its ``robust``
argument names the gains whose robust value (from a robust search, ``flightstack tune``) differs from the tuned
one), ``MEMORY_SIZE``
and two numba-compiled pure functions with the signatures below: ``law`` (position reference R_* -> [u1, tau])
and ``attitude_law`` (attitude / body-rate reference A_* -> [u1, tau]), both built on the module's own
``attitude_torques`` and ``rate_torques``. The contract tests in ``tests/test_controllers.py`` run on every
module found, so they check a new controller at once.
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

NAME = "template"
TITLE = "Template (not a controller)"

G_KP_ATT = G_POSITION_BLOCK  # 3: attitude gains, 1/s^2
G_KD_ATT = G_POSITION_BLOCK + 3  # 3: body-rate gains, 1/s

GAINS = GainTable(
    position_gains(seed_kp=(4.0, 4.0, 25.0), seed_kd=(4.0, 4.0, 10.0), tuned_kp=(4.0, 4.0, 25.0),
                   tuned_kd=(4.0, 4.0, 10.0), tuned_ki=(0.0, 0.0, 0.0), tuned_int_limit=1.0, tuned_dob=0.0)
    + [Gain(f"kp_{a}", 625.0, 625.0, "1/s^2", f"{a} angle error gain") for a in ("phi", "theta", "psi")]
    + [Gain(f"kd_{a}", 50.0, 50.0, "1/s", f"{a} rate error gain") for a in ("phi", "theta", "psi")],
    robust={},  # the tuned set holds across the realistic profiles here (a real controller's search result)
)

MEMORY_SIZE = M_COMMON


@njit(cache=True)
def attitude_torques(obs: np.ndarray, att: np.ndarray, gains: np.ndarray, model: np.ndarray, exact: bool,
                     out: np.ndarray) -> None:
    """Body torques (N m, FLU) into out[1:4] for the commanded ZXY attitude att (angles, rates, accelerations)."""
    v = np.empty(3)
    for i in range(3):
        e = att[i] - obs[O_EULER + i]
        if i == 2:
            e = wrap_pi(e)
        v[i] = gains[G_KP_ATT + i] * e + gains[G_KD_ATT + i] * (att[3 + i] - obs[O_OMEGA + i])
    out[1], out[2], out[3] = inertia_times(model, v[0], v[1], v[2])


@njit(cache=True)
def rate_torques(obs: np.ndarray, rate_c: np.ndarray, gains: np.ndarray, model: np.ndarray, exact: bool,
                 out: np.ndarray) -> None:
    """Body torques (N m, FLU) into out[1:4] for the commanded body rates rate_c (rad/s, FLU)."""
    v = np.empty(3)
    for i in range(3):
        v[i] = gains[G_KD_ATT + i] * (rate_c[i] - obs[O_OMEGA + i])
    out[1], out[2], out[3] = inertia_times(model, v[0], v[1], v[2])


@njit(cache=True)
def law(obs: np.ndarray, ref: np.ndarray, gains: np.ndarray, model: np.ndarray, mem: np.ndarray,
        dt: float, out: np.ndarray) -> None:
    """Position reference (R_*) -> [u1 N, tau body N m] in out: outer loop, attitude command, attitude_torques."""
    exact = gains[G_EXACT] > 0.5
    acc = np.empty(3)
    att = np.empty(9)
    position_loop(obs, ref, gains, model, mem, dt, acc)
    thrust_envelope(acc, gains, model[P_GRAVITY])
    attitude_reference(acc, ref, model[P_GRAVITY], exact, att)
    out[0] = thrust_along_body_z(acc, obs, model, exact)
    attitude_torques(obs, att, gains, model, exact, out)
    mem[M_U1] = out[0]


@njit(cache=True)
def attitude_law(obs: np.ndarray, aref: np.ndarray, gains: np.ndarray, model: np.ndarray, mem: np.ndarray,
                 dt: float, out: np.ndarray) -> None:
    """Attitude / body-rate reference (A_*) -> [u1 N, tau body N m] in out, bypassing the position loop."""
    exact = gains[G_EXACT] > 0.5
    if aref[A_RATE_ONLY] > 0.5:
        rate_torques(obs, aref[A_BODY_RATE:A_BODY_RATE + 3], gains, model, exact, out)
    else:
        attitude_torques(obs, aref[A_EULER:A_EULER + 9], gains, model, exact, out)
    direct_thrust(aref, mem, out)
