"""Dryden turbulence (MIL-F-8785C low-altitude form) and discrete 1-cosine gusts, seeded, in the z-up world.

Dryden model, low altitude (MIL-F-8785C sec. 3.7.2; MIL-HDBK-1797 Appendix A), altitude h in feet, valid
below 1000 ft:

    L_w = h,  L_u = L_v = h / (0.177 + 0.000823 h)^1.2                       (ft)
    sigma_w = 0.1 W20,  sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4
    W20 (wind speed at 20 ft) = 15 / 30 / 45 knots for light / moderate / severe

and the spectra Phi_u ~ sigma_u^2 (2 L_u / pi V) / (1 + (L_u w / V)^2),
Phi_v ~ sigma_v^2 (L_v / pi V) (1 + 3 (L_v w / V)^2) / (1 + (L_v w / V)^2)^2 (w alike), i.e. the shaping
filters H_u = 1 / (1 + T_u s) and H_v = (1 + sqrt(3) T_v s) / (1 + T_v s)^2 with T = L / V. Their
autocorrelations are R_u(tau) = sigma_u^2 exp(-tau / T_u) (integral time scale T_u = L_u / V) and
R_v(tau) = sigma_v^2 (1 - tau / (2 T_v)) exp(-tau / T_v) (zero at tau = 2 T_v, integral scale T_v / 2).

Implementation, in SI (feet and knots converted at the edges): each filter is discretised exactly at the step
dt (zero-order-hold-free: the continuous white noise is integrated in closed form), on states normalised to
unit stationary variance, so the output variance is exactly sigma^2 at every step even while V and h, hence
the time constants, change. u is a first-order Gauss-Markov process; v and w are the cascade
x1 = n / (1 + T s), x2 = x1 / (1 + T s) with the output sqrt(3) x1 + (1 - sqrt(3)) x2 (up to scale). Random
numbers come from sitl.noise (one generator per turbulence field, in the caller's uint64 array).

Floors: the low-altitude form is used between 10 ft (3.048 m; the model's lower bound in MIL-HDBK-1797 and
MathWorks' Dryden block) and 1000 ft (304.8 m, clamped above: the medium/high-altitude forms are not
implemented). The airspeed is floored at `min_airspeed_m_s`, by default the intensity's W20: at hover the
frozen turbulence is carried past the vehicle by the mean wind (Taylor's hypothesis with the mean wind as the
transport speed), and W20 is that wind for the intensity.

Frame: the standard resolves u along the flight path / mean relative wind, v to the side and w vertical
(positive down in aircraft axes; the processes are zero-mean and symmetric, so the sign is immaterial). Here
the axes are fixed in the world: u along the horizontal azimuth `mean_wind_azimuth_rad` (the direction the
mean wind blows towards, counter-clockwise from east), v 90 degrees to its left (horizontal), w up. A
hovering quadrotor has no flight path, and the boundary layer's anisotropy is tied to the mean wind, so that
is the choice at hover and in forward flight alike. The output is the turbulence + gust velocity in the world
ENU frame (x east, y north, z up), m/s, to add to the mean wind.

1-cosine gusts: v(t) = A / 2 (1 - cos(2 pi (t - t0) / D)) along a fixed world direction for t0 <= t <= t0 + D
(peak A at t0 + D / 2, zero outside), as the discrete gust of MIL-F-8785C sec. 3.7.3 written in time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from sitl.noise import NOISE_STATE_SIZE, _check_id, gauss, noise_seed

FT_M = 0.3048  # metres per foot
KNOT_M_S = 1852.0 / 3600.0  # metres per second per knot

#: W20 (wind speed at 20 ft) per intensity, knots: MIL-F-8785C Fig. 11 / MIL-HDBK-1797 low-altitude model.
W20_KNOTS = {"none": 0.0, "light": 15.0, "moderate": 30.0, "severe": 45.0}
#: Range of the low-altitude model, m: 10 ft to 1000 ft.
MIN_ALTITUDE_M = 10.0 * FT_M
MAX_ALTITUDE_M = 1000.0 * FT_M
#: Noise stream id (sitl.noise) of a turbulence field; a vehicle's is vehicle * 64 + this.
STREAM_TURBULENCE = 6
MAX_GUSTS = 8

# Packed spec layout (TurbulenceSpec.packed())
TS_SIGMA_W = 0  # m/s
TS_COS_AZ = 1
TS_SIN_AZ = 2
TS_H_MIN_M = 3
TS_H_MAX_M = 4
TS_V_MIN_M_S = 5
TS_N_GUSTS = 6
TS_GUSTS = 7  # MAX_GUSTS blocks of GUST_SIZE
G_START_S = 0
G_DURATION_S = 1
G_AMPLITUDE_M_S = 2
G_DIRECTION = 3  # 3, unit vector, world ENU
GUST_SIZE = 6
TS_SIZE = TS_GUSTS + MAX_GUSTS * GUST_SIZE

# State layout (float64; the generator lives in a separate uint64[NOISE_STATE_SIZE] array)
TT_TIME_S = 0  # time of the current output, s (advanced by dt each step)
TT_U = 1  # normalised u state
TT_V1 = 2  # normalised v cascade states
TT_V2 = 3
TT_W1 = 4  # normalised w cascade states
TT_W2 = 5
TT_DRYDEN = 6  # 3: the last Dryden velocity in wind axes (u, v, w), m/s (diagnostic)
TT_SIZE = 9

_SQRT2 = math.sqrt(2.0)
_SQRT3 = math.sqrt(3.0)
_C1 = math.sqrt(1.5)  # output weights of the normalised v/w cascade: y = sigma (C1 z1 + C2 z2)
_C2 = 0.5 * (1.0 - _SQRT3)
_R12 = 1.0 / _SQRT2  # stationary correlation of the normalised z1, z2
_SERIES_BELOW = 0.1
_SERIES_TERMS = 14


@dataclass(frozen=True)
class Gust:
    """A discrete 1-cosine gust: amplitude (m/s) along a world ENU direction from start_s for duration_s."""

    start_s: float
    duration_s: float
    amplitude_m_s: float
    direction: tuple[float, float, float] = (1.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        values = (self.start_s, self.duration_s, self.amplitude_m_s, *self.direction)
        if len(self.direction) != 3 or not all(math.isfinite(v) for v in values):
            raise ValueError("a gust needs finite start, duration, amplitude and a 3-component direction")
        if self.start_s < 0 or self.duration_s <= 0:
            raise ValueError("a gust needs start_s >= 0 and duration_s > 0")
        if math.hypot(*self.direction) == 0.0:
            raise ValueError("a gust's direction must not be the zero vector")

    @property
    def unit_direction(self) -> tuple[float, float, float]:
        """The direction normalised to length 1 (world ENU)."""
        n = math.hypot(*self.direction)
        return (self.direction[0] / n, self.direction[1] / n, self.direction[2] / n)


@dataclass(frozen=True)
class TurbulenceSpec:
    """Dryden turbulence of an intensity (none / light / moderate / severe), its seed, and discrete gusts."""

    intensity: str = "none"
    seed: int = 0
    gusts: tuple[Gust, ...] = ()
    #: Azimuth of the u axis (where the mean wind blows), rad, counter-clockwise from east (world ENU).
    mean_wind_azimuth_rad: float = 0.0
    #: Airspeed floor of the shaping filters, m/s; None: the intensity's W20 (see the module docstring).
    min_airspeed_m_s: float | None = None
    min_altitude_m: float = MIN_ALTITUDE_M
    max_altitude_m: float = MAX_ALTITUDE_M

    def __post_init__(self) -> None:
        if self.intensity not in W20_KNOTS:
            raise ValueError(f"turbulence intensity must be one of {sorted(W20_KNOTS)}, got {self.intensity!r}")
        _check_id(self.seed, "seed")
        if len(self.gusts) > MAX_GUSTS or not all(isinstance(g, Gust) for g in self.gusts):
            raise ValueError(f"gusts must be at most {MAX_GUSTS} Gust objects")
        if not math.isfinite(self.mean_wind_azimuth_rad):
            raise ValueError("mean_wind_azimuth_rad must be finite")
        if self.min_airspeed_m_s is not None and not (math.isfinite(self.min_airspeed_m_s)
                                                      and self.min_airspeed_m_s > 0):
            raise ValueError("min_airspeed_m_s must be a positive number of m/s (or None)")
        if not (math.isfinite(self.min_altitude_m) and math.isfinite(self.max_altitude_m)
                and 0 < self.min_altitude_m <= self.max_altitude_m):
            raise ValueError("need 0 < min_altitude_m <= max_altitude_m")

    @property
    def w20_m_s(self) -> float:
        """Wind speed at 20 ft that defines the intensity, m/s."""
        return W20_KNOTS[self.intensity] * KNOT_M_S

    @property
    def sigma_w_m_s(self) -> float:
        """Vertical turbulence intensity sigma_w = 0.1 W20, m/s."""
        return 0.1 * self.w20_m_s

    @property
    def airspeed_floor_m_s(self) -> float:
        """The airspeed floor in force, m/s (W20 unless set; 1 m/s for intensity none)."""
        if self.min_airspeed_m_s is not None:
            return float(self.min_airspeed_m_s)
        return self.w20_m_s if self.w20_m_s > 0 else 1.0

    def packed(self) -> np.ndarray:
        """The array the turbulence kernel reads (layout TS_*)."""
        p = np.zeros(TS_SIZE)
        p[TS_SIGMA_W] = self.sigma_w_m_s
        p[TS_COS_AZ] = math.cos(self.mean_wind_azimuth_rad)
        p[TS_SIN_AZ] = math.sin(self.mean_wind_azimuth_rad)
        p[TS_H_MIN_M] = self.min_altitude_m
        p[TS_H_MAX_M] = self.max_altitude_m
        p[TS_V_MIN_M_S] = self.airspeed_floor_m_s
        p[TS_N_GUSTS] = len(self.gusts)
        for i, g in enumerate(self.gusts):
            b = TS_GUSTS + i * GUST_SIZE
            p[b + G_START_S] = g.start_s
            p[b + G_DURATION_S] = g.duration_s
            p[b + G_AMPLITUDE_M_S] = g.amplitude_m_s
            p[b + G_DIRECTION:b + G_DIRECTION + 3] = g.unit_direction
        return p

    def arrays(self, vehicle: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(spec, state, rng) for a run: the generator is stream vehicle * 64 + 6 of `seed`, state stationary."""
        vehicle = _check_id(vehicle, "vehicle")
        spec = self.packed()
        state = np.zeros(TT_SIZE)
        rng = np.zeros(NOISE_STATE_SIZE, dtype=np.uint64)
        noise_seed(rng, self.seed, vehicle * 64 + STREAM_TURBULENCE)
        turbulence_init(state, rng, spec)
        return spec, state, rng


def dryden_scales(intensity: str, altitude_m: float) -> tuple[float, float, float, float]:
    """(sigma_u, sigma_w, L_u, L_w) in m/s and m of the low-altitude Dryden model (sigma_v = sigma_u, L_v = L_u)."""
    h_ft = min(max(altitude_m, MIN_ALTITUDE_M), MAX_ALTITUDE_M) / FT_M
    k = 0.177 + 0.000823 * h_ft
    sigma_w = 0.1 * W20_KNOTS[intensity] * KNOT_M_S
    return sigma_w / k**0.4, sigma_w, h_ft / k**1.2 * FT_M, h_ft * FT_M


@njit(cache=True, inline="always")
def _exp_moments(h: float) -> tuple[float, float, float]:
    """(I0, I1, I2) with I_n = integral_0^h s^n exp(-2 s) ds, accurate for small h too."""
    if h < _SERIES_BELOW:
        i0 = 0.0
        i1 = 0.0
        i2 = 0.0
        term = h  # (-2)^k h^(k+1) / k!
        for k in range(_SERIES_TERMS):
            i0 += term / (k + 1)
            i1 += term * h / (k + 2)
            i2 += term * h * h / (k + 3)
            term *= -2.0 * h / (k + 1)
            if abs(term) < 1e-18 * h:
                break
        return i0, i1, i2
    e = math.exp(-2.0 * h)
    m = -math.expm1(-2.0 * h)  # 1 - e
    return 0.5 * m, 0.25 * (m - e * 2.0 * h), 0.25 * (m - e * (2.0 * h + 2.0 * h * h))


@njit(cache=True, inline="always")
def _cascade(z1: float, z2: float, h: float, n1: float, n2: float) -> tuple[float, float]:
    """The normalised Dryden v/w cascade (z1, z2) advanced exactly by h = dt / T with standard normals n1, n2."""
    a = math.exp(-h)
    i0, i1, i2 = _exp_moments(h)
    q11 = 2.0 * i0
    l11 = math.sqrt(q11)
    l21 = 2.0 * _SQRT2 * i1 / l11
    det = 8.0 * (i0 * i2 - i1 * i1)
    l22 = math.sqrt(det / q11) if det > 0.0 else 0.0
    return a * z1 + l11 * n1, a * z2 + _SQRT2 * h * a * z1 + l21 * n1 + l22 * n2


@njit(cache=True)
def turbulence_init(state: np.ndarray, rng: np.ndarray, spec: np.ndarray) -> None:
    """Draw the normalised filter states from their stationary law (no start-up transient); time 0."""
    state[TT_TIME_S] = 0.0
    for i in range(5):  # u, v1, (v2 part), w1, (w2 part)
        state[TT_U + i] = gauss(rng)
    state[TT_V2] = _R12 * state[TT_V1] + _R12 * state[TT_V2]  # corr(z1, z2) = r, sqrt(1 - r^2) = r = 1/sqrt(2)
    state[TT_W2] = _R12 * state[TT_W1] + _R12 * state[TT_W2]
    for i in range(3):
        state[TT_DRYDEN + i] = 0.0


@njit(cache=True, inline="always")
def _gust_sum(spec: np.ndarray, t: float) -> tuple[float, float, float]:
    """Sum of the spec's 1-cosine gusts at time t (s), world ENU, m/s."""
    gx = 0.0
    gy = 0.0
    gz = 0.0
    for i in range(int(spec[TS_N_GUSTS])):
        b = TS_GUSTS + i * GUST_SIZE
        tau = t - spec[b + G_START_S]
        dur = spec[b + G_DURATION_S]
        if tau >= 0.0 and tau <= dur:
            v = 0.5 * spec[b + G_AMPLITUDE_M_S] * (1.0 - math.cos(2.0 * math.pi * tau / dur))
            gx += v * spec[b + G_DIRECTION]
            gy += v * spec[b + G_DIRECTION + 1]
            gz += v * spec[b + G_DIRECTION + 2]
    return gx, gy, gz


@njit(cache=True)
def gust_wind(spec: np.ndarray, t: float, out_wind3: np.ndarray) -> None:
    """Sum of the spec's 1-cosine gusts at time t (s) into out_wind3 (world ENU, m/s; overwritten)."""
    gx, gy, gz = _gust_sum(spec, t)
    out_wind3[0] = gx
    out_wind3[1] = gy
    out_wind3[2] = gz


@njit(cache=True)
def turbulence_step(state: np.ndarray, rng: np.ndarray, spec: np.ndarray, altitude_m: float, airspeed_m_s: float,
                    dt: float, out_wind3: np.ndarray) -> None:
    """Advance the turbulence by dt (s) at altitude (m, up) and airspeed (m/s); its + the gusts' velocity there.

    out_wind3 receives the world ENU velocity (m/s) at the new time state[TT_TIME_S]; add it to the mean wind.
    """
    t = state[TT_TIME_S] + dt
    state[TT_TIME_S] = t
    gx, gy, gz = _gust_sum(spec, t)
    sigma_w = spec[TS_SIGMA_W]
    if sigma_w <= 0.0:
        out_wind3[0] = gx
        out_wind3[1] = gy
        out_wind3[2] = gz
        return
    h_m = altitude_m
    if not (h_m >= spec[TS_H_MIN_M]):  # also NaN
        h_m = spec[TS_H_MIN_M]
    elif h_m > spec[TS_H_MAX_M]:
        h_m = spec[TS_H_MAX_M]
    v = airspeed_m_s
    if not (v >= spec[TS_V_MIN_M_S]):
        v = spec[TS_V_MIN_M_S]
    lk = math.log(0.177 + 0.000823 * h_m / FT_M)
    sigma_u = sigma_w * math.exp(-0.4 * lk)
    l_u = h_m * math.exp(-1.2 * lk)  # (h_ft / k^1.2) ft, in m
    hu = v * dt / l_u
    hw = v * dt / h_m  # L_w = h
    nu = nv1 = nv2 = nw1 = nw2 = 0.0
    for d in range(5):  # one draw site: each inlined ziggurat costs compile time
        n = gauss(rng)
        if d == 0:
            nu = n
        elif d == 1:
            nv1 = n
        elif d == 2:
            nv2 = n
        elif d == 3:
            nw1 = n
        else:
            nw2 = n
    zu = math.exp(-hu) * state[TT_U] + math.sqrt(-math.expm1(-2.0 * hu)) * nu
    zv1, zv2 = _cascade(state[TT_V1], state[TT_V2], hu, nv1, nv2)
    zw1, zw2 = _cascade(state[TT_W1], state[TT_W2], hw, nw1, nw2)
    state[TT_U] = zu
    state[TT_V1] = zv1
    state[TT_V2] = zv2
    state[TT_W1] = zw1
    state[TT_W2] = zw2
    u = sigma_u * zu
    vv = sigma_u * (_C1 * zv1 + _C2 * zv2)
    w = sigma_w * (_C1 * zw1 + _C2 * zw2)
    state[TT_DRYDEN] = u
    state[TT_DRYDEN + 1] = vv
    state[TT_DRYDEN + 2] = w
    c = spec[TS_COS_AZ]
    s = spec[TS_SIN_AZ]
    out_wind3[0] = gx + c * u - s * vv
    out_wind3[1] = gy + s * u + c * vv
    out_wind3[2] = gz + w
