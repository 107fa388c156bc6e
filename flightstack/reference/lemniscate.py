"""A figure-eight (the lemniscate of Gerono), x = A sin a(t), y = (A / 2) sin 2a(t), z = z0 + c(t), from rest.

The phase a(t) and the climb c(t) ramp up as the helix's do (flightstack.reference.ramp: the septic smoothstep,
velocity C3 ... snap C0), so the vehicle starts hovering at the crossing point (0, 0, z0). One period of a is one
whole figure eight. The derivatives are closed form: for f(a(t)) with a1 .. a4 the phase's derivatives (Faa di
Bruno)

    f' a1,  f'' a1^2 + f' a2,  f''' a1^3 + 3 f'' a1 a2 + f' a3,  f'''' a1^4 + 6 f''' a1^2 a2 + f'' (3 a2^2 + 4 a1 a3)
    + f' a4,

with the k-th derivative of sin(n a) being n^k sin(n a + k pi / 2).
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
    R_SIZE,
    R_SNAP,
    R_VEL,
    R_YAW,
    R_YAW_ACC,
    R_YAW_RATE,
)
from flightstack.reference.ramp import ramp_profile

#: Packed layout, the helix's (flightstack.reference.helix.H_*): the size (A), angular speed of the phase, climb,
#: start altitude, ramp, yaw and the shape.
L_SIZE_M = 0
L_OMEGA = 1
L_CLIMB = 2
L_Z0 = 3
L_RAMP = 4
L_YAW = 5
L_SHAPE = 6
L_PACKED = 7
#: Shapes of the packed array's L_SHAPE entry.
SHAPE_HELIX = 0.0
SHAPE_LEMNISCATE = 1.0


@njit(cache=True)
def shape_of(hp: np.ndarray) -> float:
    """The shape a packed trajectory names (SHAPE_HELIX for an array without the entry)."""
    return hp[L_SHAPE] if hp.shape[0] > L_SHAPE else SHAPE_HELIX


class PackedPath:
    """What every packed reference path (Helix, Lemniscate) shares: the checks of its common fields (period_s,
    climb_m_s, z0_m, duration_s, ramp_s, yaw_rad and its size field), omega_rad_s, and evaluate / sample / curve
    through its compiled evaluator `_eval(packed, t, out)`."""

    _eval = None  # the compiled evaluator (layout R_* out), set by each subclass
    _kind = ""  # the name its errors use

    def _check(self, size_name: str, size_words: str) -> None:
        """ValueError (one line) unless every field is finite and size, period, duration, ramp and z0 make sense."""
        for name in (size_name, "period_s", "climb_m_s", "z0_m", "duration_s", "ramp_s", "yaw_rad"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{self._kind} {name} must be a finite number")
        if getattr(self, size_name) <= 0:
            raise ValueError(f"{self._kind} {size_words} must be positive")
        if self.period_s <= 0:
            raise ValueError(f"{self._kind} period must be positive")
        if self.duration_s <= 0:
            raise ValueError(f"{self._kind} duration must be positive")
        if self.ramp_s <= 0 or self.ramp_s > self.duration_s:
            raise ValueError(f"{self._kind} ramp must be positive and no longer than the duration")
        if self.z0_m < 0:
            raise ValueError(f"{self._kind} start altitude must not be below the ground")

    @property
    def omega_rad_s(self) -> float:
        """Nominal angular speed of the path's phase, rad/s."""
        return 2.0 * math.pi / self.period_s

    def evaluate(self, t_s: float) -> np.ndarray:
        """Reference at t_s (layout flightstack.reference.layout.R_*)."""
        out = np.zeros(R_SIZE)
        type(self)._eval(self.packed(), float(t_s), out)
        return out

    def sample(self, times_s: np.ndarray) -> np.ndarray:
        """References at many times (N x R_SIZE)."""
        packed = self.packed()
        evaluate = type(self)._eval
        t = np.asarray(times_s, dtype=float)
        out = np.zeros((t.size, R_SIZE))
        for i in range(t.size):
            evaluate(packed, t[i], out[i])
        return out

    def curve(self, n: int = 2000) -> np.ndarray:
        """Dense points of the path (n x 3, world z-up, m) over the duration, for cross-track distance."""
        return self.sample(np.linspace(0.0, self.duration_s, n))[:, R_POS:R_POS + 3]


@dataclass(frozen=True)
class Lemniscate(PackedPath):
    """Figure-eight parameters: half-width A m (x in [-A, A], y in [-A/2, A/2]), period s of one figure eight at
    full speed, climb m/s, start altitude m, duration s, ramp s, yaw rad (world z-up)."""

    half_width_m: float = 2.0
    period_s: float = 20.0
    climb_m_s: float = 0.1
    z0_m: float = 1.0
    duration_s: float = 50.0
    ramp_s: float = 5.0
    yaw_rad: float = 0.0

    _kind = "lemniscate"

    def __post_init__(self) -> None:
        self._check("half_width_m", "half-width")

    def packed(self) -> np.ndarray:
        """The array the compiled evaluator reads (layout L_*, the helix's)."""
        return np.array([self.half_width_m, self.omega_rad_s, self.climb_m_s, self.z0_m, self.ramp_s, self.yaw_rad,
                         SHAPE_LEMNISCATE])

    def start_m(self) -> np.ndarray:
        """Start point (t = 0), world z-up, m: the figure's crossing point."""
        return np.array([0.0, 0.0, self.z0_m])


@njit(cache=True)
def _composite(out: np.ndarray, axis: int, amplitude: float, n: float, a0: float, a1: float, a2: float, a3: float,
               a4: float) -> None:
    """Write position .. snap of amplitude * sin(n a(t)) on one axis of out (layout R_*)."""
    half_pi = 0.5 * math.pi
    f1 = amplitude * n * math.sin(n * a0 + half_pi)
    f2 = amplitude * n * n * math.sin(n * a0 + 2.0 * half_pi)
    f3 = amplitude * n ** 3 * math.sin(n * a0 + 3.0 * half_pi)
    f4 = amplitude * n ** 4 * math.sin(n * a0 + 4.0 * half_pi)
    out[R_POS + axis] = amplitude * math.sin(n * a0)
    out[R_VEL + axis] = f1 * a1
    out[R_ACC + axis] = f2 * a1 * a1 + f1 * a2
    out[R_JERK + axis] = f3 * a1 ** 3 + 3.0 * f2 * a1 * a2 + f1 * a3
    out[R_SNAP + axis] = f4 * a1 ** 4 + 6.0 * f3 * a1 * a1 * a2 + f2 * (3.0 * a2 * a2 + 4.0 * a1 * a3) + f1 * a4


@njit(cache=True)
def lemniscate_eval(lp: np.ndarray, t: float, out: np.ndarray) -> None:
    """Fill out (layout R_*) with the figure-eight reference at time t s from packed parameters lp (layout L_*)."""
    w = lp[L_OMEGA]
    climb = lp[L_CLIMB]
    big_s, s, s1, s2, s3 = ramp_profile(t, lp[L_RAMP])
    size = lp[L_SIZE_M]
    _composite(out, 0, size, 1.0, w * big_s, w * s, w * s1, w * s2, w * s3)
    _composite(out, 1, 0.5 * size, 2.0, w * big_s, w * s, w * s1, w * s2, w * s3)
    out[R_POS + 2] = lp[L_Z0] + climb * big_s
    out[R_VEL + 2] = climb * s
    out[R_ACC + 2] = climb * s1
    out[R_JERK + 2] = climb * s2
    out[R_SNAP + 2] = climb * s3
    out[R_YAW] = lp[L_YAW]
    out[R_YAW_RATE] = 0.0
    out[R_YAW_ACC] = 0.0


__all__ = ["L_PACKED", "SHAPE_HELIX", "SHAPE_LEMNISCATE", "Lemniscate", "lemniscate_eval", "shape_of"]


Lemniscate._eval = lemniscate_eval
