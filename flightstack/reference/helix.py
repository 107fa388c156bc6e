"""The seed's helix, x = R cos a(t), y = R sin a(t), z = z0 + c(t), started from rest with a smooth ramp.

The angular speed a'(t) and the climb rate c'(t) ramp from 0 to their nominal values over `ramp_s` with the
septic smoothstep s(tau) = 35 tau^4 - 84 tau^5 + 70 tau^6 - 20 tau^7, whose first three derivatives vanish
at both ends: velocity is C3, acceleration C2, jerk C1 and snap C0. Everything is closed form.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from flightstack.reference.layout import (
    R_ACC,
    R_JERK,
    R_POS,
    R_SNAP,
    R_VEL,
    R_YAW,
    R_YAW_ACC,
    R_YAW_RATE,
)
from flightstack.reference.lemniscate import SHAPE_HELIX, PackedPath, lemniscate_eval, shape_of
from flightstack.reference.ramp import ramp_profile

__all__ = ["H_CLIMB", "H_OMEGA", "H_RADIUS", "H_RAMP", "H_SHAPE", "H_SIZE", "H_YAW", "H_Z0", "Helix", "helix_eval",
           "ramp_profile"]

# Packed layout for the compiled evaluator.
H_RADIUS = 0
H_OMEGA = 1
H_CLIMB = 2
H_Z0 = 3
H_RAMP = 4
H_YAW = 5
H_SHAPE = 6  # the trajectory's shape (flightstack.reference.lemniscate.SHAPE_*): helix_eval dispatches on it
H_SIZE = 7


@dataclass(frozen=True)
class Helix(PackedPath):
    """Helix parameters: radius m, period s (one turn at full speed), climb m/s, start altitude m, ramp s."""

    radius_m: float = 2.0
    period_s: float = 20.0
    climb_m_s: float = 0.1
    z0_m: float = 1.0
    duration_s: float = 50.0
    ramp_s: float = 5.0
    yaw_rad: float = 0.0

    _kind = "helix"

    def __post_init__(self) -> None:
        self._check("radius_m", "radius")

    def packed(self) -> np.ndarray:
        """The array the compiled evaluator reads (layout H_*)."""
        return np.array([self.radius_m, self.omega_rad_s, self.climb_m_s, self.z0_m, self.ramp_s,
                         self.yaw_rad, SHAPE_HELIX])

    def start_m(self) -> np.ndarray:
        """Start point (t = 0), world z-up, m."""
        return np.array([self.radius_m, 0.0, self.z0_m])


@njit(cache=True)
def _put(out: np.ndarray, k: int, radius: float, ca: float, sa: float, re: float, im: float) -> None:
    """Write x, y of the k-th derivative R (re + i im) e^{i a} into out."""
    out[3 * k] = radius * (re * ca - im * sa)
    out[3 * k + 1] = radius * (re * sa + im * ca)


@njit(cache=True)
def helix_eval(hp: np.ndarray, t: float, out: np.ndarray) -> None:
    """Fill out (layout R_*) with the reference at time t s from packed parameters hp (layout H_*): the helix, or the
    shape hp[H_SHAPE] names (the compiled loops call this one evaluator for every shape)."""
    if shape_of(hp) != SHAPE_HELIX:
        lemniscate_eval(hp, t, out)
        return
    radius = hp[H_RADIUS]
    w = hp[H_OMEGA]
    climb = hp[H_CLIMB]
    big_s, s, s1, s2, s3 = ramp_profile(t, hp[H_RAMP])
    a0 = w * big_s
    a1 = w * s
    a2 = w * s1
    a3 = w * s2
    a4 = w * s3
    ca = math.cos(a0)
    sa = math.sin(a0)
    # P = R e^{i a}: the k-th derivative is R (re_k + i im_k) e^{i a}
    _put(out, 0, radius, ca, sa, 1.0, 0.0)
    _put(out, 1, radius, ca, sa, 0.0, a1)
    _put(out, 2, radius, ca, sa, -a1 * a1, a2)
    _put(out, 3, radius, ca, sa, -3.0 * a1 * a2, a3 - a1 * a1 * a1)
    _put(out, 4, radius, ca, sa, -4.0 * a1 * a3 - 3.0 * a2 * a2 + a1 ** 4, a4 - 6.0 * a1 * a1 * a2)
    out[R_POS + 2] = hp[H_Z0] + climb * big_s
    out[R_VEL + 2] = climb * s
    out[R_ACC + 2] = climb * s1
    out[R_JERK + 2] = climb * s2
    out[R_SNAP + 2] = climb * s3
    out[R_YAW] = hp[H_YAW]
    out[R_YAW_RATE] = 0.0
    out[R_YAW_ACC] = 0.0


Helix._eval = helix_eval  # the dispatching evaluator: the compiled loops call it for every shape
