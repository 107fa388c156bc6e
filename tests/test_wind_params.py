"""Wind fields (sitl.wind), plant parameters (sitl.params, seed Table 1.1) and the sim clock (sitl.clock).

Every test is written GIVEN / WHEN / THEN.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl import GRAVITY_M_S2, Quadrotor, QuadrotorParams, SimClock, WindField
from sitl.params import (
    P_GRAVITY,
    P_INERTIA,
    P_INERTIA_INV,
    P_KDRAG,
    P_MASS,
    P_SIZE,
    P_TAU_MAX,
    P_U1_MAX,
    P_U1_MIN,
)
from sitl.wind import W_SIZE, wind_component

# ------------------------------------------------------------------------------------------------ wind


def _kernel_wind(wind: WindField, t: float) -> np.ndarray:
    packed = wind.packed()
    return np.array([wind_component(packed, t, axis) for axis in range(3)])


def test_no_wind_is_calm_at_all_times():
    """GIVEN WindField.none()
    WHEN it is read at any time, in Python and through the compiled kernel
    THEN the wind is zero and the field reports calm."""
    wind = WindField.none()
    assert wind.is_calm
    assert wind.packed().shape == (W_SIZE,)
    for t in (0.0, 25.0, 1e6):
        assert np.array_equal(wind.at(t), np.zeros(3))
        assert np.array_equal(_kernel_wind(wind, t), np.zeros(3))


def test_constant_wind_is_the_same_from_time_zero():
    """GIVEN WindField.constant((1, -2, 0.5))
    WHEN it is read at t = 0 and later
    THEN it is (1, -2, 0.5) m/s throughout."""
    wind = WindField.constant((1, -2, 0.5))
    assert not wind.is_calm
    for t in (0.0, 1e-6, 10.0, 1e6):
        assert np.array_equal(wind.at(t), [1.0, -2.0, 0.5])
        assert np.array_equal(_kernel_wind(wind, t), [1.0, -2.0, 0.5])


def test_step_wind_is_calm_before_and_full_from_step_time():
    """GIVEN WindField.step((3, 0, -1), at_s=7.5)
    WHEN it is read just before, at and after 7.5 s
    THEN it is zero before and (3, 0, -1) m/s from 7.5 s on (the step time belongs to the new wind)."""
    wind = WindField.step((3, 0, -1), at_s=7.5)
    for reader in (wind.at, lambda t: _kernel_wind(wind, t)):
        assert np.array_equal(reader(0.0), np.zeros(3))
        assert np.array_equal(reader(7.5 - 1e-9), np.zeros(3))
        assert np.array_equal(reader(7.5), [3.0, 0.0, -1.0])
        assert np.array_equal(reader(100.0), [3.0, 0.0, -1.0])


def test_seed_step_is_five_five_five_at_twenty_five_seconds():
    """GIVEN the seed's wind disturbance
    WHEN it is read before and after 25 s
    THEN it is zero before and (5, 5, 5) m/s (z up) from 25 s on."""
    wind = WindField.seed_step()
    assert wind.step_time_s == 25.0
    assert wind.before_m_s == (0.0, 0.0, 0.0)
    assert wind.after_m_s == (5.0, 5.0, 5.0)
    for reader in (wind.at, lambda t: _kernel_wind(wind, t)):
        assert np.array_equal(reader(0.0), np.zeros(3))
        assert np.array_equal(reader(24.999), np.zeros(3))
        assert np.array_equal(reader(25.0), [5.0, 5.0, 5.0])
        assert np.array_equal(reader(50.0), [5.0, 5.0, 5.0])


def test_quadrotor_set_wind_replaces_the_field():
    """GIVEN a hovering quadrotor in calm air
    WHEN a constant wind is set and one step is taken
    THEN the vehicle is accelerated downwind by the new field."""
    quad = Quadrotor(state=np.array([0, 0, 5.0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0]))
    quad.set_wind(WindField.constant((2.0, 0.0, 0.0)))
    quad.step(QuadrotorParams().hover_thrust_n, (0.0, 0.0, 0.0))
    assert quad.velocity_m_s[0] > 0.0
    assert quad.velocity_m_s[0] == pytest.approx(0.05 * 2.0 / 0.18 * quad.dt_s, rel=1e-3)


@pytest.mark.parametrize("kwargs", [
    {"before_m_s": (math.nan, 0.0, 0.0)},
    {"after_m_s": (0.0, math.inf, 0.0)},
    {"after_m_s": (1.0, 2.0)},
    {"before_m_s": (1.0, 2.0, 3.0, 4.0)},
    {"step_time_s": -1.0},
    {"step_time_s": math.nan},
])
def test_invalid_wind_raises(kwargs):
    """GIVEN wind parameters with NaN/inf components, the wrong number of components, or a bad step time
    WHEN a WindField is built
    THEN ValueError is raised."""
    with pytest.raises(ValueError):
        WindField(**kwargs)


def test_invalid_wind_through_constructors_raises():
    """GIVEN bad arguments to the named constructors
    WHEN constant/step are called
    THEN ValueError is raised."""
    with pytest.raises(ValueError):
        WindField.constant((math.nan, 0.0, 0.0))
    with pytest.raises(ValueError):
        WindField.constant((1.0, 2.0))
    with pytest.raises(ValueError):
        WindField.step((5.0, 5.0, 5.0), at_s=-25.0)
    with pytest.raises(ValueError):
        WindField.step((5.0, 5.0, 5.0), at_s=math.nan)


# ------------------------------------------------------------------------------------------ parameters


def test_default_params_are_seed_table_1_1():
    """GIVEN QuadrotorParams()
    WHEN its fields are read
    THEN m = 0.18 kg, g = 9.8 m/s^2 and I is the Table 1.1 matrix with Ixz = Izx = 2.55e-6 kg m^2."""
    params = QuadrotorParams()
    assert params.mass_kg == 0.18
    assert params.gravity_m_s2 == 9.8 == GRAVITY_M_S2
    expected = np.array([[0.00025, 0.0, 2.55e-6], [0.0, 0.000232, 0.0], [2.55e-6, 0.0, 0.0003738]])
    assert np.array_equal(params.inertia, expected)
    assert params.inertia[0, 2] == params.inertia[2, 0] == 2.55e-6
    assert params.hover_thrust_n == pytest.approx(0.18 * 9.8)
    assert params.drag_n_s_per_m == 0.05
    assert params.thrust_min_n == 0.0 < params.hover_thrust_n < params.thrust_max_n


def test_packed_params_layout_and_inverse_inertia():
    """GIVEN the default parameters
    WHEN they are packed for the kernels
    THEN every field sits at its P_* slot and the packed inverse inertia is the inverse of the packed
    inertia."""
    params = QuadrotorParams()
    p = params.packed()
    assert p.shape == (P_SIZE,)
    assert p[P_MASS] == 0.18 and p[P_GRAVITY] == 9.8 and p[P_KDRAG] == 0.05
    assert p[P_U1_MIN] == params.thrust_min_n and p[P_U1_MAX] == params.thrust_max_n
    assert np.array_equal(p[P_TAU_MAX:P_TAU_MAX + 3], params.torque_max_n_m)
    inertia = p[P_INERTIA:P_INERTIA + 9].reshape(3, 3)
    inertia_inv = p[P_INERTIA_INV:P_INERTIA_INV + 9].reshape(3, 3)
    assert np.array_equal(inertia, params.inertia)
    assert np.allclose(inertia @ inertia_inv, np.eye(3), rtol=0.0, atol=1e-12)
    assert np.allclose(inertia_inv @ inertia, np.eye(3), rtol=0.0, atol=1e-12)
    assert inertia_inv[0, 2] < 0.0 and inertia_inv[0, 2] == inertia_inv[2, 0]  # the coupling survives


@pytest.mark.parametrize("kwargs", [
    {"mass_kg": -0.18},
    {"mass_kg": 0.0},
    {"mass_kg": math.nan},
    {"mass_kg": math.inf},
    {"gravity_m_s2": 0.0},
    {"drag_n_s_per_m": -0.01},
    {"thrust_min_n": -1.0},
    {"thrust_min_n": 5.0, "thrust_max_n": 4.0},
    {"thrust_max_n": math.inf},
    {"torque_max_n_m": (0.1, 0.0, 0.1)},
    {"torque_max_n_m": (0.1, math.nan, 0.1)},
    {"inertia_kg_m2": ((1e-4, 0, 0), (0, -1e-4, 0), (0, 0, 1e-4))},  # indefinite
    {"inertia_kg_m2": ((1e-4, 0, 2e-4), (0, 1e-4, 0), (2e-4, 0, 1e-4))},  # symmetric, not positive definite
    {"inertia_kg_m2": ((1e-4, 1e-6, 0), (0, 1e-4, 0), (0, 0, 1e-4))},  # not symmetric
    {"inertia_kg_m2": ((1e-4, 0), (0, 1e-4))},  # not 3x3
    {"inertia_kg_m2": ((math.nan, 0, 0), (0, 1e-4, 0), (0, 0, 1e-4))},
])
def test_invalid_params_raise(kwargs):
    """GIVEN physically meaningless parameters (non-positive or non-finite mass, bad limits, inertia that is
    not a symmetric positive-definite 3x3 matrix)
    WHEN QuadrotorParams is built
    THEN ValueError is raised."""
    with pytest.raises(ValueError):
        QuadrotorParams(**kwargs)


# ----------------------------------------------------------------------------------------------- clock


def test_sim_clock_counts_integer_microseconds():
    """GIVEN a SimClock with a 1000 us step
    WHEN it is advanced a million times
    THEN time_us is exactly 1e9 (an int, no float drift) and time_s is 1000 s."""
    clock = SimClock(1000)
    assert clock.time_us == 0 and clock.step_s == 1e-3
    for _ in range(1_000_000):
        clock.advance()
    assert clock.time_us == 1_000_000_000
    assert isinstance(clock.time_us, int)
    assert clock.time_s == 1000.0


def test_sim_clock_rejects_non_positive_step():
    """GIVEN a zero or negative step
    WHEN a SimClock is built
    THEN ValueError is raised."""
    for step in (0, -1000):
        with pytest.raises(ValueError):
            SimClock(step)


def test_sim_clock_rejects_step_that_truncates_to_zero():
    """Regression: SimClock(0.5) passed the check and truncated to a step of 0 us, a clock that never advanced.

    GIVEN a step of 0.5 us (not a whole positive number of microseconds)
    WHEN a SimClock is built
    THEN ValueError is raised."""
    with pytest.raises(ValueError):
        SimClock(0.5)


def test_quadrotor_clock_follows_its_rate():
    """GIVEN Quadrotors at 1 kHz and 400 Hz, and rates that do not divide a second into whole microseconds
    WHEN they are stepped / built
    THEN sim time advances by exactly one period per step; bad rates raise ValueError."""
    quad = Quadrotor(rate_hz=400.0)
    assert quad.clock.step_us == 2500 and quad.dt_s == 2.5e-3
    for _ in range(400):
        quad.step(0.0, (0.0, 0.0, 0.0))
    assert quad.clock.time_us == 1_000_000 and quad.time_s == 1.0
    for rate in (0.0, -1000.0, 3.0, 1e7):
        with pytest.raises(ValueError):
            Quadrotor(rate_hz=rate)
