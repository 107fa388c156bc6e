"""Template (see flightstack/control/specialize.py): n ticks of one controller's attitude path on the realistic
plant in one compiled call (the attitude reference A_* held over the chunk; flightstack.realistic)."""

import numpy as np
from numba import njit

from flightstack.control.common import record_applied_thrust
from flightstack.control.pd import attitude_law as law  # LAW-IMPORT
from flightstack.realistic import S_ALLOC, realistic_tick


@njit(cache=True)
def run(x, aref, n, t0, dt, gains, model, plant, mem, wind, obs, out, applied, rp, options):
    """n ticks from truth x on attitude reference aref; (ticks done, sum of allocated u1, finite). applied
    receives the last allocated wrench [u1 N, tau N m]."""
    thrust_sum = 0.0
    alloc = rp[15][S_ALLOC]
    for k in range(n):
        law(obs, aref, gains, model, mem, dt, out)
        for i in range(4):
            if not np.isfinite(out[i]):
                return k, thrust_sum, False
        u1 = realistic_tick(x, out, t0 + k * dt, dt, wind, plant, rp, options, True, False, obs)
        for i in range(4):
            applied[i] = alloc[i]
        record_applied_thrust(mem, u1)
        thrust_sum += u1
    return n, thrust_sum, True
