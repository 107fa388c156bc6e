"""Dryden turbulence and 1-cosine gusts (sitl.turbulence): variance, correlation length, floors, gusts, seeds.

GIVEN / WHEN / THEN. The Dryden figures the tests expect are computed here from the standard's formulas in
feet and knots (MIL-F-8785C low altitude), not taken from the module, so the SI conversion is checked too.
Long seeded samples: 20000 s at 100 Hz (about 22000 integral time scales of u), so the variance is known to
~1 % and the autocorrelation to ~0.7 % per lag; the 10 % tolerances are the issue's.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit
from scipy.optimize import curve_fit

from sitl.turbulence import (
    MAX_GUSTS,
    TT_DRYDEN,
    Gust,
    TurbulenceSpec,
    dryden_scales,
    gust_wind,
    turbulence_step,
)

FT = 0.3048
KT = 1852.0 / 3600.0


def _standard(intensity_w20_kt: float, h_m: float) -> tuple[float, float, float, float]:
    """(sigma_u, sigma_w, L_u, L_w) in SI from MIL-F-8785C's low-altitude formulas in ft and knots."""
    h = h_m / FT
    sigma_w_kt = 0.1 * intensity_w20_kt
    sigma_u_kt = sigma_w_kt / (0.177 + 0.000823 * h) ** 0.4
    l_u_ft = h / (0.177 + 0.000823 * h) ** 1.2
    return sigma_u_kt * KT, sigma_w_kt * KT, l_u_ft * FT, h * FT


@njit
def _drive(state, rng, spec, h, v, dt, out, diag):
    """Step the turbulence len(out) times at altitudes h[k] (m) and airspeeds v[k] (m/s)."""
    w = np.zeros(3)
    for k in range(out.shape[0]):
        turbulence_step(state, rng, spec, h[k], v[k], dt, w)
        for i in range(3):
            out[k, i] = w[i]
            diag[k, i] = state[TT_DRYDEN + i]


def _run(spec: TurbulenceSpec, n: int, dt: float, h, v, vehicle: int = 0):
    """World-frame outputs and wind-axis Dryden velocities of n steps."""
    s, state, rng = spec.arrays(vehicle=vehicle)
    h = np.broadcast_to(np.asarray(h, float), (n,)).copy()
    v = np.broadcast_to(np.asarray(v, float), (n,)).copy()
    out = np.zeros((n, 3))
    diag = np.zeros((n, 3))
    _drive(state, rng, s, h, v, dt, out, diag)
    return out, diag


def _acf(x: np.ndarray, max_lag: int) -> np.ndarray:
    """Normalised autocorrelation of x for lags 0..max_lag-1 (unbiased, via FFT)."""
    x = x - x.mean()
    n = x.size
    f = np.fft.rfft(x, 2 * n)
    r = np.fft.irfft(f * np.conj(f))[:max_lag] / (n - np.arange(max_lag))
    return r / r[0]


# Case: moderate turbulence at 5 m and 40 m/s, 100 Hz for 20000 s
H_M, V_M_S, DT, N = 5.0, 40.0, 0.01, 2_000_000
SIG_U, SIG_W, L_U, L_W = _standard(30.0, H_M)


@pytest.fixture(scope="module")
def moderate():
    """20000 s of seeded moderate turbulence at 5 m altitude and 40 m/s."""
    out, diag = _run(TurbulenceSpec("moderate", seed=17), N, DT, H_M, V_M_S)
    return out, diag


def test_dryden_scales_match_the_standard_in_feet_and_knots():
    """GIVEN light turbulence at 100 ft
    WHEN the module's scales are asked for
    THEN sigma_w = 1.5 kt, L_w = 100 ft, and sigma_u, L_u follow (0.177 + 0.000823 h)^-0.4 / ^-1.2."""
    su, sw, lu, lw = dryden_scales("light", 100 * FT)
    assert sw == pytest.approx(1.5 * KT, rel=1e-12)
    assert lw == pytest.approx(100 * FT, rel=1e-12)
    assert (su, lu) == pytest.approx(_standard(15.0, 100 * FT)[::2], rel=1e-12)
    assert lu == pytest.approx(100.0 / 0.2593 ** 1.2 * FT, rel=1e-3)


def test_dryden_variance_per_axis_matches_the_spec(moderate):
    """GIVEN 20000 s of moderate turbulence at 5 m and 40 m/s (azimuth 0: east = u, north = v, up = w)
    WHEN the sample variance of each world axis is taken
    THEN it is sigma_u^2, sigma_v^2 = sigma_u^2 and sigma_w^2 of the standard within 10 %, and within 5
    standard errors of a variance estimated over that many integral time scales; the means are ~0."""
    out, _ = moderate
    total = N * DT
    expected = np.array([SIG_U, SIG_U, SIG_W]) ** 2
    # integral of rho^2 over all lags: T for the exponential (u), 5 T / 8 for the transverse (v, w) form
    rho2 = np.array([L_U / V_M_S, 5.0 / 8.0 * L_U / V_M_S, 5.0 / 8.0 * L_W / V_M_S])
    rel_se = np.sqrt(2.0 * rho2 / total)
    ratio = out.var(axis=0) / expected
    assert np.all(np.abs(ratio - 1.0) < 0.10)
    assert np.all(np.abs(ratio - 1.0) < 5.0 * rel_se)
    assert np.all(np.abs(out.mean(axis=0)) < 5.0 * np.sqrt(expected * 2.0 * rho2 / total))


def test_dryden_correlation_lengths_match_the_spec(moderate):
    """GIVEN the same sample
    WHEN the autocorrelations are fitted with the Dryden forms exp(-x / L) (u) and
    (1 - x / 2L) exp(-x / L) (v, w), x = V tau, over lags up to 3 L / V
    THEN the fitted L are L_u, L_v = L_u and L_w = h of the standard within 10 %, and the transverse
    autocorrelations cross zero at x = 2 L within 10 %."""
    out, _ = moderate
    longitudinal = lambda x, length: np.exp(-x / length)  # noqa: E731
    transverse = lambda x, length: (1.0 - x / (2.0 * length)) * np.exp(-x / length)  # noqa: E731
    for axis, form, length in ((0, longitudinal, L_U), (1, transverse, L_U), (2, transverse, L_W)):
        lags = int(3.0 * length / V_M_S / DT)
        rho = _acf(out[:, axis], lags)
        x = np.arange(lags) * DT * V_M_S
        (fitted,), _ = curve_fit(form, x, rho, p0=[length * 0.5])
        assert abs(fitted / length - 1.0) < 0.10, (axis, fitted, length)
        if form is transverse:
            crossing = x[np.argmax(rho < 0.0)]
            assert abs(crossing / (2.0 * length) - 1.0) < 0.10


def test_dryden_integral_time_scale_of_u_is_l_over_v(moderate):
    """GIVEN the same sample WHEN the u autocorrelation is integrated up to 5 L_u / V
    THEN the integral time scale is L_u / V within 10 % (the exponential's tail beyond 5 T holds 0.7 %)."""
    out, _ = moderate
    lags = int(5.0 * L_U / V_M_S / DT)
    rho = _acf(out[:, 0], lags)
    scale = np.trapezoid(rho, dx=DT)
    assert abs(scale / (L_U / V_M_S) - 1.0) < 0.10


def test_dryden_stays_stationary_while_airspeed_and_altitude_change():
    """GIVEN light turbulence whose airspeed (5-40 m/s) and altitude (5-60 m) change randomly every step,
    with coarse steps (0.05 s, so the exact discretisation's closed-form branch is used too)
    WHEN 400000 steps are taken
    THEN each wind-axis component divided by its local sigma has unit variance within 10 %."""
    n = 400_000
    gen = np.random.default_rng(3)
    h = gen.uniform(5.0, 60.0, n)
    v = gen.uniform(5.0, 40.0, n)
    _, diag = _run(TurbulenceSpec("light", seed=5), n, 0.05, h, v)
    sig = np.array([_standard(15.0, hk) for hk in h])
    normalised = diag / sig[:, [0, 0, 1]]
    assert np.all(np.abs(normalised.var(axis=0) - 1.0) < 0.10)


def test_dryden_at_hover_uses_the_floors():
    """GIVEN severe turbulence, the vehicle hovering on the ground (airspeed 0, altitude 0, then NaN)
    WHEN 4000 s are sampled at 100 Hz
    THEN the output is finite, has the standard's sigma at 10 ft (within 10 %), and the u correlation time
    is L_u(10 ft) / W20 (45 kt), the default airspeed floor, within 10 %."""
    n = 400_000
    out, _ = _run(TurbulenceSpec("severe", seed=8), n, 0.01, np.where(np.arange(n) % 2 == 0, 0.0, np.nan), 0.0)
    assert np.all(np.isfinite(out))
    su, sw, lu, _ = _standard(45.0, 10 * FT)
    assert np.all(np.abs(out.var(axis=0) / np.array([su, su, sw]) ** 2 - 1.0) < 0.10)
    t_u = lu / (45.0 * KT)
    rho = _acf(out[:, 0], int(3 * t_u / 0.01))
    (fitted,), _ = curve_fit(lambda tau, tt: np.exp(-tau / tt), np.arange(rho.size) * 0.01, rho, p0=[t_u / 2])
    assert abs(fitted / t_u - 1.0) < 0.10


def test_turbulence_axes_follow_the_mean_wind_azimuth():
    """GIVEN the same seed with azimuth 0 and azimuth 90 deg (u towards north)
    WHEN both run 1000 steps
    THEN the second's north component is the first's east one and its east the first's -north (v to the left)."""
    a, _ = _run(TurbulenceSpec("light", seed=1), 1000, 0.001, 10.0, 5.0)
    b, _ = _run(TurbulenceSpec("light", seed=1, mean_wind_azimuth_rad=math.pi / 2), 1000, 0.001, 10.0, 5.0)
    assert np.allclose(b[:, 1], a[:, 0], atol=1e-12)
    assert np.allclose(b[:, 0], -a[:, 1], atol=1e-12)
    assert np.array_equal(b[:, 2], a[:, 2])


# ------------------------------------------------------------------------------------------------ gusts
def test_one_cosine_gust_peak_and_duration_are_exact():
    """GIVEN no turbulence and one 1-cosine gust of 4 m/s along (1, 1, 0) from t = 2 s for 3 s
    WHEN it is evaluated at its start, middle and end, and stepped at 1 kHz for 10 s
    THEN it is 0 at 2 s and 5 s and exactly 4 m/s (2.83 m/s on east and north) at 3.5 s; the stepped
    magnitude peaks at 4 m/s at t = 3.5 s, is non-zero only inside (2, 5) s, is half the peak 0.75 s either
    side of the peak (half-width D / 2), and its integral is A D / 2 = 6 m (to the step's quadrature error)."""
    gust = Gust(start_s=2.0, duration_s=3.0, amplitude_m_s=4.0, direction=(1.0, 1.0, 0.0))
    spec = TurbulenceSpec("none", gusts=(gust,))
    p = spec.packed()
    w = np.zeros(3)
    gust_wind(p, 3.5, w)
    assert np.array_equal(w, [4.0 / math.sqrt(2.0), 4.0 / math.sqrt(2.0), 0.0])
    assert math.hypot(*w) == pytest.approx(4.0, rel=1e-15)
    for t in (2.0, 5.0, 1.999, 5.001):
        gust_wind(p, t, w)
        assert np.all(np.abs(w) < 1e-15)
    gust_wind(p, 3.5 - 0.75, w)
    assert math.hypot(*w) == pytest.approx(2.0, rel=1e-12)
    out, _ = _run(spec, 10_000, 1e-3, 10.0, 0.0)
    t = np.arange(1, 10_001) * 1e-3
    mag = np.linalg.norm(out, axis=1)
    assert mag.max() == pytest.approx(4.0, rel=1e-12)
    assert t[np.argmax(mag)] == pytest.approx(3.5, abs=1e-9)
    nonzero = t[mag > 1e-12]
    assert nonzero.min() > 2.0 and nonzero.min() < 2.0 + 1.5e-3
    assert nonzero.max() < 5.0 and nonzero.max() > 5.0 - 1.5e-3
    assert np.sum(mag) * 1e-3 == pytest.approx(4.0 * 3.0 / 2.0, rel=1e-6)


def test_gusts_add_to_the_turbulence_without_changing_its_sequence():
    """GIVEN light turbulence with and without two overlapping gusts, same seed
    WHEN both run 8 s at 1 kHz
    THEN their difference is exactly the sum of the two gusts at each step's time."""
    gusts = (Gust(1.0, 2.0, 3.0, (0.0, 0.0, 1.0)), Gust(2.0, 4.0, -1.5, (1.0, 0.0, 0.0)))
    plain, _ = _run(TurbulenceSpec("light", seed=4), 8000, 1e-3, 20.0, 3.0)
    gusty, _ = _run(TurbulenceSpec("light", seed=4, gusts=gusts), 8000, 1e-3, 20.0, 3.0)
    p = TurbulenceSpec("none", gusts=gusts).packed()
    expected = np.zeros_like(plain)
    w = np.zeros(3)
    t = 0.0
    for k in range(8000):
        t += 1e-3  # the kernel's own clock: the sum of its steps
        gust_wind(p, t, w)
        expected[k] = w
    assert np.allclose(gusty - plain, expected, atol=1e-12)
    assert np.abs(expected).max() > 2.9


# ------------------------------------------------------------------------------------------------ seeds
def test_same_seed_identical_different_seed_or_vehicle_different():
    """GIVEN moderate turbulence with seed 9 twice, seed 10, and seed 9 as vehicle 1
    WHEN each runs 2000 steps
    THEN the seed-9 runs are bit-identical and the others differ at every step."""
    a, _ = _run(TurbulenceSpec("moderate", seed=9), 2000, 1e-3, 15.0, 8.0)
    b, _ = _run(TurbulenceSpec("moderate", seed=9), 2000, 1e-3, 15.0, 8.0)
    assert np.array_equal(a, b)
    for other in (_run(TurbulenceSpec("moderate", seed=10), 2000, 1e-3, 15.0, 8.0)[0],
                  _run(TurbulenceSpec("moderate", seed=9), 2000, 1e-3, 15.0, 8.0, vehicle=1)[0]):
        assert np.all(np.any(a != other, axis=1))


def test_no_turbulence_no_gust_is_calm():
    """GIVEN intensity none and no gusts WHEN stepped THEN the output is exactly zero."""
    out, _ = _run(TurbulenceSpec(), 100, 1e-3, 10.0, 5.0)
    assert not np.any(out)


@pytest.mark.parametrize("make", [
    lambda: TurbulenceSpec("gale"),
    lambda: TurbulenceSpec(seed=-1),
    lambda: TurbulenceSpec(gusts=tuple(Gust(0.0, 1.0, 1.0) for _ in range(MAX_GUSTS + 1))),
    lambda: TurbulenceSpec(min_airspeed_m_s=0.0),
    lambda: TurbulenceSpec(min_altitude_m=10.0, max_altitude_m=5.0),
    lambda: Gust(1.0, 0.0, 2.0),
    lambda: Gust(-1.0, 1.0, 2.0),
    lambda: Gust(1.0, 1.0, 2.0, (0.0, 0.0, 0.0)),
    lambda: Gust(1.0, 1.0, math.nan),
])
def test_specs_reject_invalid_values(make):
    """GIVEN an unknown intensity, a negative seed, too many gusts, a zero airspeed floor, inverted altitude
    bounds, a zero duration, a negative start, a zero direction or a NaN amplitude WHEN made THEN ValueError."""
    with pytest.raises(ValueError):
        make()
