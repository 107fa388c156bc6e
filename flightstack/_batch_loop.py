"""Template (see flightstack/control/specialize.py): a whole batch helix flight of one controller."""

import numpy as np
from numba import njit

from flightstack.control.common import record_applied_thrust
from flightstack.control.pd import law  # LAW-IMPORT
from flightstack.reference.helix import helix_eval
from flightstack.reference.layout import R_POS, R_SIZE, R_YAW
from sitl.dynamics import O_EULER, O_POS, O_SIZE, X_OMEGA, X_POS, X_SIZE, clip_command, observe, rk4_step

ENVELOPE_POSITION_M = 100.0
ENVELOPE_RATE_RAD_S = 200.0


@njit(cache=True)
def run(x, gains, model, plant, mem, wind, hp, dt, n_steps, t_log, pos_log, ref_log, eul_log, yref_log, cmd_log,
        clip_log):
    """Fly n_steps ticks, logging every tick; (steps done, exit status 0 complete / 1 non-finite / 2 diverged)."""
    obs = np.zeros(O_SIZE)
    ref = np.zeros(R_SIZE)
    out = np.zeros(4)
    applied = np.zeros(4)
    work = np.zeros((5, X_SIZE))
    for k in range(n_steps):
        t = k * dt
        observe(x, obs)
        helix_eval(hp, t, ref)
        law(obs, ref, gains, model, mem, dt, out)
        clipped = clip_command(out[0], out[1:4], plant, applied)
        record_applied_thrust(mem, applied[0])
        t_log[k] = t
        for i in range(3):
            pos_log[k, i] = obs[O_POS + i]
            ref_log[k, i] = ref[R_POS + i]
            eul_log[k, i] = obs[O_EULER + i]
        yref_log[k] = ref[R_YAW]
        for i in range(4):
            cmd_log[k, i] = applied[i]
        clip_log[k] = clipped
        for i in range(4):
            if not np.isfinite(out[i]):
                return k + 1, 1
        rk4_step(x, applied, t, dt, wind, plant, work)
        for i in range(X_SIZE):
            if not np.isfinite(x[i]):
                return k + 1, 1
        for i in range(3):
            if abs(x[X_POS + i] - ref[R_POS + i]) > ENVELOPE_POSITION_M or abs(x[X_OMEGA + i]) > ENVELOPE_RATE_RAD_S:
                return k + 1, 2
    return n_steps, 0
