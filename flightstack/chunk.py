"""Several physics ticks in one compiled call, for the MAVLink vehicle's loop.

A mode gives its reference once per I/O tick; between I/O ticks the reference is continued by its Taylor
series (position to snap, yaw to yaw acceleration), which is exact for the quintic moves and constant
setpoints the modes produce and off by the fifth derivative otherwise. Each tick then does exactly what the
batch loop does: observe, law, clip, RK4.
"""

from __future__ import annotations

import functools

import numpy as np
from numba import njit

from flightstack.reference.layout import R_ACC, R_JERK, R_POS, R_SNAP, R_VEL, R_YAW, R_YAW_ACC, R_YAW_RATE


@njit(cache=True)
def taylor_reference(base: np.ndarray, tau: float, out: np.ndarray) -> None:
    """The reference tau s after base (R_*), continued by its Taylor series."""
    t2 = tau * tau
    t3 = t2 * tau
    t4 = t3 * tau
    for i in range(3):
        p = base[R_POS + i]
        v = base[R_VEL + i]
        a = base[R_ACC + i]
        j = base[R_JERK + i]
        s = base[R_SNAP + i]
        out[R_POS + i] = p + v * tau + a * t2 / 2.0 + j * t3 / 6.0 + s * t4 / 24.0
        out[R_VEL + i] = v + a * tau + j * t2 / 2.0 + s * t3 / 6.0
        out[R_ACC + i] = a + j * tau + s * t2 / 2.0
        out[R_JERK + i] = j + s * tau
        out[R_SNAP + i] = s
    out[R_YAW] = base[R_YAW] + base[R_YAW_RATE] * tau + base[R_YAW_ACC] * t2 / 2.0
    out[R_YAW_RATE] = base[R_YAW_RATE] + base[R_YAW_ACC] * tau
    out[R_YAW_ACC] = base[R_YAW_ACC]


@functools.cache
def chunk_runner(module):
    """The compiled n-tick loop for one controller module (a cached specialisation of _chunk_loop)."""
    from flightstack import _chunk_loop
    from flightstack.control.specialize import specialized

    return specialized(_chunk_loop, module).run


@functools.cache
def attitude_chunk_runner(module):
    """The compiled n-tick loop of one controller's attitude path (a cached specialisation of
    _attitude_chunk_loop with the module's `attitude_law`)."""
    from flightstack import _attitude_chunk_loop
    from flightstack.control.specialize import specialized

    return specialized(_attitude_chunk_loop, module, "attitude_law").run


@functools.cache
def realistic_chunk_runner(module):
    """The compiled n-tick loop of one controller on the realistic plant (a cached specialisation of
    _realistic_chunk_loop)."""
    from flightstack import _realistic_chunk_loop
    from flightstack.control.specialize import specialized

    return specialized(_realistic_chunk_loop, module).run


@functools.cache
def realistic_attitude_chunk_runner(module):
    """The compiled n-tick loop of one controller's attitude path on the realistic plant (a cached specialisation
    of _realistic_attitude_chunk_loop with the module's `attitude_law`)."""
    from flightstack import _realistic_attitude_chunk_loop
    from flightstack.control.specialize import specialized

    return specialized(_realistic_attitude_chunk_loop, module, "attitude_law").run


def compile_all(modules) -> None:
    """Load (compile or read from the cache) every controller's loops now, so a switch in flight never stalls."""
    for module in modules:
        chunk_runner(module)
        attitude_chunk_runner(module)
