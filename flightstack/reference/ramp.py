"""The septic smoothstep every reference starts from rest with (its integral and first three derivatives)."""

from __future__ import annotations

from numba import njit


@njit(cache=True)
def ramp_profile(t: float, ramp: float) -> tuple[float, float, float, float, float]:
    """Integral S, value s and derivatives s', s'', s''' (per second) of the septic ramp at t."""
    if t <= 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0
    if t >= ramp:
        return ramp * 0.5 + (t - ramp), 1.0, 0.0, 0.0, 0.0
    u = t / ramp
    u2 = u * u
    u3 = u2 * u
    u4 = u3 * u
    big_s = ramp * (7.0 * u4 * u - 14.0 * u4 * u2 + 10.0 * u4 * u3 - 2.5 * u4 * u4)
    s = 35.0 * u4 - 84.0 * u4 * u + 70.0 * u4 * u2 - 20.0 * u4 * u3
    s1 = (140.0 * u3 - 420.0 * u4 + 420.0 * u4 * u - 140.0 * u4 * u2) / ramp
    s2 = (420.0 * u2 - 1680.0 * u3 + 2100.0 * u4 - 840.0 * u4 * u) / (ramp * ramp)
    s3 = (840.0 * u - 5040.0 * u2 + 8400.0 * u3 - 4200.0 * u4) / (ramp * ramp * ramp)
    return big_s, s, s1, s2, s3
