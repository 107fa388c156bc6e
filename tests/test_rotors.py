"""The rotors of the seed's + quadrotor (sitl.rotors) and their figures (sitl.airframe): the mixer of eq. 1.5
against r x F, its inverse and desaturation priorities (checked against a lexicographic linear program),
the first-order thrust lag, NaN safety, and the physical consistency of the airframe table.

Every test is written GIVEN / WHEN / THEN and asserts a physical quantity, so it fails if the model breaks.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import linprog

from sitl import QuadrotorParams
from sitl.airframe import (
    AF_ARM_LENGTH,
    AF_DRAG_MOMENT,
    AF_SIZE,
    AF_THRUST_MAX,
    AF_THRUST_MIN,
    AF_TIME_CONSTANT,
    SIH_T_TAU_S,
    Airframe,
)
from sitl.rotors import WR_SIZE, allocate, rotor_lag_step, wrench

AIRFRAME = Airframe()
AF = AIRFRAME.packed()
L = AIRFRAME.arm_length_m
KM = AIRFRAME.drag_moment_m
T_MIN = AIRFRAME.rotor_thrust_min_n
T_MAX = AIRFRAME.rotor_thrust_max_n
PLANT = QuadrotorParams()
HOVER_N = PLANT.mass_kg * PLANT.gravity_m_s2
#: The seed's independent torque box of sitl/params.py (QuadrotorParams.torque_max_n_m), N m.
SEED_TORQUE_BOX_N_M = PLANT.torque_max_n_m[0]

#: Rows of the mixer: wrench = A @ f, with [u1, tau_x, tau_y, tau_z] rows (eqs. 1.5, 1.8).
A_MIX = np.array([
    [1.0, 1.0, 1.0, 1.0],
    [0.0, L, 0.0, -L],
    [-L, 0.0, L, 0.0],
    [-KM, KM, -KM, KM],
])

#: Rounding allowance: a few ulp of the ~1 N thrusts, carried through sums of four terms (N or N m).
ROUND_ABS = 1e-15


def _wrench(f) -> np.ndarray:
    out = np.zeros(WR_SIZE)
    wrench(np.asarray(f, dtype=float), AF, out)
    return out


def _allocate(u1: float, tau, af: np.ndarray = AF) -> tuple[np.ndarray, bool]:
    f = np.zeros(4)
    sat = allocate(float(u1), np.asarray(tau, dtype=float), af, f)
    return f, bool(sat)


def _in_limits(f: np.ndarray) -> bool:
    return bool(np.all(np.isfinite(f)) and np.all(f >= T_MIN) and np.all(f <= T_MAX))


# --------------------------------------------------------------------------------------------- mixer


def test_mixer_is_the_sum_of_r_cross_f_and_drag_moments_of_the_seed_plus_layout():
    """GIVEN rotors 1..4 on +x, +y, -x, -y at L, thrusting along +z, rotors 2 and 4 with +z drag reaction
    WHEN the wrench kernel sums their thrusts
    THEN u1 and tau equal sum(F_i) and sum(r_i x F_i) + k_m (F2 + F4 - F1 - F3) e_z (seed eq. 1.5)."""
    positions = np.array([[L, 0, 0], [0, L, 0], [-L, 0, 0], [0, -L, 0]], dtype=float)
    spin_sign = np.array([-1.0, 1.0, -1.0, 1.0])  # sign of each rotor's reaction torque on the body, +z
    rng = np.random.default_rng(11)
    for _ in range(50):
        f = rng.uniform(T_MIN, T_MAX, 4)
        torque = np.zeros(3)
        for i in range(4):
            torque += np.cross(positions[i], np.array([0.0, 0.0, f[i]]))
            torque[2] += spin_sign[i] * KM * f[i]
        w = _wrench(f)
        assert w[0] == pytest.approx(f.sum(), rel=1e-15)
        np.testing.assert_allclose(w[1:], torque, rtol=1e-14, atol=ROUND_ABS)
        # the seed's own rows: L(F2 - F4), L(F3 - F1), M2 + M4 - M1 - M3
        np.testing.assert_allclose(
            w[1:], [L * (f[1] - f[3]), L * (f[2] - f[0]), KM * (f[1] + f[3] - f[0] - f[2])], rtol=1e-15
        )


def test_hover_gives_four_equal_thrusts_of_a_quarter_weight():
    """GIVEN the hover demand u1 = m g, tau = 0
    WHEN it is allocated
    THEN the four rotors carry m g / 4 each, nothing saturates."""
    f, sat = _allocate(HOVER_N, (0.0, 0.0, 0.0))
    assert not sat
    np.testing.assert_allclose(f, HOVER_N / 4.0, rtol=1e-15)


def test_allocation_is_the_exact_inverse_inside_the_limits():
    """GIVEN 2000 random wrenches that some in-limit rotor thrusts produce (seeded numpy Generator)
    WHEN each is allocated and the thrusts mixed back
    THEN the wrench is reproduced to 1e-12 relative, the thrusts are the originals, nothing saturates."""
    rng = np.random.default_rng(20240611)
    scale = np.array([AIRFRAME.max_total_thrust_n, AIRFRAME.max_roll_torque_n_m,
                      AIRFRAME.max_roll_torque_n_m, AIRFRAME.max_yaw_torque_n_m])
    for _ in range(2000):
        f_true = rng.uniform(T_MIN, T_MAX, 4)
        w = A_MIX @ f_true
        f, sat = _allocate(w[0], w[1:])
        assert not sat
        w_back = _wrench(f)
        # relative to the demand, plus the rounding floor of the axis (~1e-16 of its full range)
        assert np.all(np.abs(w_back - w) <= 1e-12 * np.abs(w) + 1e-15 * scale), (w, w_back)
        np.testing.assert_allclose(f, f_true, rtol=0, atol=1e-14)


# ------------------------------------------------------------------------------------ desaturation


def test_yaw_demand_that_saturates_a_rotor_is_reduced_alone():
    """GIVEN u1 = 3.5 N, a roll torque of 0.03 N m and a yaw demand of 0.02 N m, which would push rotor 2 past
    T_max (F2 = c + tau_x / 2L + tau_z / 4k_m = 1.25 N > 1.1025 N)
    WHEN allocated
    THEN u1 and roll/pitch are exact, yaw keeps its sign and is reduced to the largest that fits
    (rotor 2 at T_max), and every rotor is within limits."""
    u1, tau = 3.5, (0.03, 0.0, 0.02)
    assert 0.25 * u1 + tau[0] / (2 * L) + tau[2] / (4 * KM) > T_MAX  # the premise: it saturates
    f, sat = _allocate(u1, tau)
    w = _wrench(f)
    assert sat
    assert _in_limits(f)
    assert w[0] == pytest.approx(u1, rel=1e-12)
    assert w[1] == pytest.approx(tau[0], rel=1e-12)
    assert abs(w[2]) <= 1e-15
    assert 0.0 < w[3] < tau[2]
    assert f[1] == pytest.approx(T_MAX, rel=1e-12)  # the largest yaw: rotor 2 pinned at its maximum
    expected_yaw = 4 * KM * (T_MAX - 0.25 * u1 - tau[0] / (2 * L))
    assert w[3] == pytest.approx(expected_yaw, rel=1e-9)


def test_thrust_and_roll_pitch_come_before_yaw_when_they_saturate_together():
    """GIVEN a near-full collective (4.2 N of 4.41 N) with a roll torque that needs rotor 2 above T_max even
    without yaw, and a yaw demand of either sign
    WHEN allocated
    THEN roll/pitch are exact, every rotor is within limits, the collective drops only as far as needed,
    and yaw is what gives way: to 0 when it would need more thrust on rotor 2, to a reduced value of its
    own sign when it helps."""
    u1, tx = 4.2, 0.03
    r = tx / (2 * L)
    for tz in (0.02, -0.02):
        f, sat = _allocate(u1, (tx, 0.0, tz))
        w = _wrench(f)
        assert sat
        assert _in_limits(f)
        assert w[1] == pytest.approx(tx, rel=1e-12)
        assert abs(w[2]) <= 1e-15
        assert w[0] < u1
        if tz > 0:
            # yaw would load rotor 2 further: it goes to zero, the collective is the highest with F2 = T_max
            assert abs(w[3]) <= 1e-15
            assert w[0] == pytest.approx(4 * (T_MAX - r), rel=1e-12)
        else:
            # negative yaw unloads rotors 2 and 4: some is kept, and it lets the collective stay higher
            assert tz < w[3] < 0.0
            assert w[0] > 4 * (T_MAX - r)


def _lp(c_obj, a_ub, b_ub, a_eq, b_eq, bounds):
    res = linprog(c_obj, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=b_eq, bounds=bounds, method="highs")
    assert res.status == 0, res.message
    return res


def _lexicographic_reference(u1: float, tau) -> tuple[float, float]:
    """Smallest |u1 error|, then smallest |yaw error|, with roll/pitch exact and yaw between 0 and demand,
    by linear programming over x = [F1..F4, e]; returns (u1 error N, yaw error N m)."""
    bounds = [(T_MIN, T_MAX)] * 4 + [(0, None)]
    a_eq = np.hstack([A_MIX[1:3], np.zeros((2, 1))])
    b_eq = np.asarray(tau[:2], dtype=float)
    yaw_row = np.append(A_MIX[3], 0.0)
    u1_row = np.append(A_MIX[0], 0.0)
    lo_yaw, hi_yaw = min(0.0, tau[2]), max(0.0, tau[2])
    e = np.array([0, 0, 0, 0, 1.0])
    a_ub = [u1_row - e, -u1_row - e, yaw_row, -yaw_row]
    b_ub = [u1, -u1, hi_yaw, -lo_yaw]
    e_u1 = _lp(e, np.array(a_ub), np.array(b_ub), a_eq, b_eq, bounds).fun
    # stage 2: keep that u1 error (plus solver tolerance), minimise the yaw error
    a_ub2 = [u1_row, -u1_row, yaw_row - e, -yaw_row - e, yaw_row, -yaw_row]
    b_ub2 = [u1 + e_u1 + 1e-9, -u1 + e_u1 + 1e-9, tau[2], -tau[2], hi_yaw, -lo_yaw]
    e_yaw = _lp(e, np.array(a_ub2), np.array(b_ub2), a_eq, b_eq, bounds).fun
    return e_u1, e_yaw


def test_desaturation_is_the_lexicographic_optimum_roll_pitch_then_thrust_then_yaw():
    """GIVEN 300 random demands (seeded) with feasible roll/pitch, thrust from below 0 to above the maximum and
    yaw up to 1.2x the yaw authority, most of them saturating a rotor
    WHEN allocated
    THEN roll/pitch are exact, every rotor is in limits, yaw is never reversed nor amplified, and the thrust
    error and then the yaw error equal the minima a linear program finds (to its 1e-7 tolerance)."""
    rng = np.random.default_rng(7)
    n_saturated = 0
    for _ in range(300):
        u1 = rng.uniform(-0.5, 1.1 * AIRFRAME.max_total_thrust_n)
        tau = np.array([
            rng.uniform(-0.9, 0.9) * AIRFRAME.max_roll_torque_n_m,
            rng.uniform(-0.9, 0.9) * AIRFRAME.max_roll_torque_n_m,
            rng.uniform(-1.2, 1.2) * AIRFRAME.max_yaw_torque_n_m,
        ])
        f, sat = _allocate(u1, tau)
        n_saturated += sat
        w = _wrench(f)
        assert _in_limits(f)
        np.testing.assert_allclose(w[1:3], tau[:2], rtol=1e-12, atol=1e-15)
        assert w[3] * math.copysign(1.0, tau[2]) >= -ROUND_ABS  # never reversed (to rounding)
        assert abs(w[3]) <= abs(tau[2]) * (1 + 1e-12) + ROUND_ABS  # never amplified
        e_u1, e_yaw = _lexicographic_reference(u1, tau)
        assert abs(w[0] - u1) == pytest.approx(e_u1, abs=1e-7)
        assert abs(w[3] - tau[2]) == pytest.approx(e_yaw, abs=1e-7)
        if not sat:
            assert abs(w[0] - u1) <= 1e-12 * abs(u1) + ROUND_ABS and abs(w[3] - tau[2]) <= 1e-12 * abs(tau[2])
    assert n_saturated > 150  # the sample does exercise the desaturation


def test_roll_pitch_beyond_the_rotor_range_are_scaled_last_keeping_their_direction():
    """GIVEN roll and pitch demands of 0.3 and 0.2 N m, beyond the 0.095 N m that one pair can give
    WHEN allocated
    THEN every rotor is in limits, the roll/pitch torque keeps its direction (ratio 3:2), the larger axis
    gets the full L (T_max - T_min), and it reports saturation."""
    f, sat = _allocate(2.0, (0.3, 0.2, 0.0))
    w = _wrench(f)
    assert sat
    assert _in_limits(f)
    assert w[1] / w[2] == pytest.approx(1.5, rel=1e-12)
    assert w[1] == pytest.approx(AIRFRAME.max_roll_torque_n_m, rel=1e-12)


@pytest.mark.parametrize("u1, tau", [
    (math.nan, (0.0, 0.0, 0.0)),
    (HOVER_N, (math.nan, 0.0, 0.0)),
    (HOVER_N, (0.0, 0.0, math.nan)),
    (math.inf, (0.0, 0.0, 0.0)),
    (HOVER_N, (0.0, -math.inf, 0.0)),
])
def test_non_finite_demand_gives_finite_in_limit_thrusts_and_reports_saturation(u1, tau):
    """GIVEN a NaN or infinite thrust or torque demand
    WHEN allocated
    THEN the thrusts are finite, within limits (the minimum: motors idle), and saturation is reported."""
    f, sat = _allocate(u1, tau)
    assert sat
    assert _in_limits(f)
    np.testing.assert_array_equal(f, T_MIN)


# ---------------------------------------------------------------------------------------------- lag


@pytest.mark.parametrize("tau_s", [0.03, SIH_T_TAU_S])
def test_rotor_thrust_follows_a_step_with_the_configured_time_constant(tau_s):
    """GIVEN rotors at 0.2 N with a time constant tau (the lab's 30 ms, SIH_T_TAU's 50 ms), dt = 1 ms
    WHEN the command steps to 0.9 N and is held
    THEN after tau the thrust has covered 63.2 % of the step (1 - 1/e) within 0.5 %, after 3 tau 95.0 %,
    and it never overshoots."""
    af = AIRFRAME.with_time_constant(tau_s).packed()
    dt = 1e-3
    f = np.full(4, 0.2)
    cmd = np.full(4, 0.9)
    n_tau = round(tau_s / dt)
    history = []
    for _ in range(3 * n_tau):
        rotor_lag_step(f, cmd, af, dt)
        history.append(f[0])
    frac = (np.array(history) - 0.2) / 0.7
    assert frac[n_tau - 1] == pytest.approx(1 - math.exp(-1), rel=5e-3)
    assert frac[3 * n_tau - 1] == pytest.approx(1 - math.exp(-3), rel=5e-3)
    assert np.all(np.diff(frac) > 0) and np.all(frac < 1)
    np.testing.assert_array_equal(f, f[0])  # the four rotors alike


def test_lag_discretisation_is_exact_for_a_held_command_whatever_the_step():
    """GIVEN the same held step command
    WHEN integrated with 30 steps of 1 ms, 3 steps of 10 ms or 1 step of 30 ms
    THEN the thrusts agree to 1e-12 N (the step response is exact, not an Euler approximation)."""
    af = AIRFRAME.with_time_constant(0.02).packed()
    cmd = np.array([0.9, 0.1, 1.0, 0.5])
    results = []
    for n, dt in ((30, 1e-3), (3, 1e-2), (1, 3e-2)):
        f = np.full(4, 0.4)
        for _ in range(n):
            rotor_lag_step(f, cmd, af, dt)
        results.append(f.copy())
    expected = cmd + (0.4 - cmd) * math.exp(-0.03 / 0.02)
    for f in results:
        np.testing.assert_allclose(f, expected, rtol=0, atol=1e-12)


def test_zero_time_constant_is_an_exact_pass_through():
    """GIVEN the ideal airframe (time constant 0)
    WHEN one lag step of 1 ms is taken towards in-limit commands
    THEN the thrusts equal the commands bit for bit."""
    af = Airframe.ideal().packed()
    assert af[AF_TIME_CONSTANT] == 0.0
    rng = np.random.default_rng(3)
    for _ in range(100):
        f = rng.uniform(T_MIN, T_MAX, 4)
        cmd = rng.uniform(T_MIN, T_MAX, 4)
        rotor_lag_step(f, cmd, af, 1e-3)
        np.testing.assert_array_equal(f, cmd)


def test_lag_keeps_thrusts_in_limits_for_out_of_range_or_nan_commands():
    """GIVEN commands above T_max, below 0 and NaN
    WHEN the rotors follow them for 1 s
    THEN the thrusts stay within [T_min, T_max] and settle at the nearest limit (NaN: the minimum)."""
    af = AF
    f = np.full(4, 0.5)
    cmd = np.array([5.0, -1.0, math.nan, T_MAX])
    for _ in range(1000):
        rotor_lag_step(f, cmd, af, 1e-3)
        assert _in_limits(f)
    np.testing.assert_allclose(f, [T_MAX, T_MIN, T_MIN, T_MAX], atol=1e-6)


# ---------------------------------------------------------------------------------------- airframe


def test_airframe_figures_are_physically_consistent():
    """GIVEN the default airframe and the seed's 0.18 kg plant
    WHEN its hover thrust, thrust-to-weight and torque authority are computed
    THEN hover per rotor is below T_max with thrust-to-weight 2.5 (inside 2..4), the arm fits the inertia
    (four 1/4-mass point rotors at L would give m L^2 / 2 about x, the same order as Ixx), and the
    authority is reported beside the seed's 0.1 N m torque box."""
    hover_per_rotor = HOVER_N / 4
    tw = AIRFRAME.thrust_to_weight(PLANT.mass_kg, PLANT.gravity_m_s2)
    assert hover_per_rotor < T_MAX
    assert tw == pytest.approx(2.5, rel=1e-12)
    assert 2.0 <= tw <= 4.0
    ixx_point_rotors = PLANT.mass_kg * L**2 / 2
    assert 0.3 < PLANT.inertia[0, 0] / ixx_point_rotors < 3.0
    assert 0.0 < KM < L  # a drag moment arm is a few percent of the thrust's
    print(
        f"\nairframe: hover {hover_per_rotor:.4f} N/rotor of T_max {T_MAX:.4f} N (T/W {tw:.2f}); "
        f"max roll torque L*T_max = {AIRFRAME.max_roll_torque_n_m:.4f} N m, max yaw torque "
        f"2 k_m T_max = {AIRFRAME.max_yaw_torque_n_m:.4f} N m, vs the seed box {SEED_TORQUE_BOX_N_M} N m"
    )


def test_airframe_packs_its_figures_and_rejects_bad_ones():
    """GIVEN the airframe table
    WHEN packed, or built with a negative, zero, non-finite or inverted figure
    THEN the array holds the figures at the AF_* offsets, and every bad figure raises ValueError."""
    a = AIRFRAME.packed()
    assert a.shape == (AF_SIZE,) and a.dtype == np.float64
    assert (a[AF_ARM_LENGTH], a[AF_DRAG_MOMENT], a[AF_THRUST_MIN], a[AF_THRUST_MAX], a[AF_TIME_CONSTANT]) == (
        L, KM, T_MIN, T_MAX, AIRFRAME.time_constant_s)
    assert Airframe.ideal().is_ideal and not AIRFRAME.is_ideal
    bad = [
        {"arm_length_m": 0.0}, {"arm_length_m": -0.1}, {"arm_length_m": math.nan},
        {"drag_moment_m": 0.0}, {"drag_moment_m": math.inf},
        {"rotor_thrust_min_n": -0.1}, {"rotor_thrust_max_n": 0.0}, {"rotor_thrust_max_n": math.inf},
        {"rotor_thrust_min_n": 2.0, "rotor_thrust_max_n": 1.0},
        {"time_constant_s": -0.01}, {"time_constant_s": math.nan},
    ]
    for kwargs in bad:
        with pytest.raises(ValueError):
            Airframe(**kwargs)


def test_allocation_respects_a_nonzero_minimum_thrust():
    """GIVEN an airframe whose rotors idle at 0.05 N (motors never stop)
    WHEN a zero collective with a roll torque is allocated
    THEN no rotor goes below 0.05 N and the roll torque is exact."""
    af = Airframe(rotor_thrust_min_n=0.05).packed()
    f = np.zeros(4)
    sat = allocate(0.0, np.array([0.02, 0.0, 0.0]), af, f)
    w = np.zeros(4)
    wrench(f, af, w)
    assert sat
    assert np.all(f >= 0.05) and np.all(f <= T_MAX)
    assert w[1] == pytest.approx(0.02, rel=1e-12)
