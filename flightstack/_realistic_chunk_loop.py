"""Template (see flightstack/control/specialize.py): n ticks of one controller on the realistic plant in one
compiled call (flightstack.realistic: the law reads the EKF's estimate in obs, its command goes through the
mixer, the rotors' lag and RK4, then the sensors and the EKF update obs)."""

import numpy as np
from numba import njit

from flightstack.chunk import taylor_reference
from flightstack.control.common import record_applied_thrust
from flightstack.control.pd import law  # LAW-IMPORT
from flightstack.realistic import S_ALLOC, realistic_tick
from flightstack.reference.layout import R_SIZE


@njit(cache=True)
def run(x, base, n, t0, dt, gains, model, plant, mem, wind, obs, out, applied, rp, options):
    """n ticks from truth x with the reference continued from base; (ticks done, sum of allocated u1, finite).

    applied receives the last allocated wrench [u1 N, tau N m]."""
    ref = np.zeros(R_SIZE)
    thrust_sum = 0.0
    alloc = rp[15][S_ALLOC]
    for k in range(n):
        taylor_reference(base, k * dt, ref)
        law(obs, ref, gains, model, mem, dt, out)
        for i in range(4):
            if not np.isfinite(out[i]):
                return k, thrust_sum, False
        u1 = realistic_tick(x, out, t0 + k * dt, dt, wind, plant, rp, options, True, False, obs)
        for i in range(4):
            applied[i] = alloc[i]
        record_applied_thrust(mem, u1)
        thrust_sum += u1
    return n, thrust_sum, True
