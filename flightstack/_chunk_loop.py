"""Template (see flightstack/control/specialize.py): n physics ticks of one controller in one compiled call."""

import numpy as np
from numba import njit

from flightstack.chunk import taylor_reference
from flightstack.control.common import record_applied_thrust
from flightstack.control.pd import law  # LAW-IMPORT
from flightstack.reference.layout import R_SIZE
from sitl.dynamics import clip_command, observe, rk4_step


@njit(cache=True)
def run(x, base, n, t0, dt, gains, model, plant, mem, wind, obs, out, applied, work):
    """n ticks from state x with the reference continued from base; (ticks done, clipped, sum u1, finite)."""
    ref = np.zeros(R_SIZE)
    clipped = False
    thrust_sum = 0.0
    for k in range(n):
        observe(x, obs)
        taylor_reference(base, k * dt, ref)
        law(obs, ref, gains, model, mem, dt, out)
        for i in range(4):
            if not np.isfinite(out[i]):
                return k, clipped, thrust_sum, False
        if clip_command(out[0], out[1:4], plant, applied):
            clipped = True
        record_applied_thrust(mem, applied[0])
        thrust_sum += applied[0]
        rk4_step(x, applied, t0 + k * dt, dt, wind, plant, work)
    return n, clipped, thrust_sum, True
