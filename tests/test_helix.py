"""The seed's helix reference (flightstack.reference.helix): defaults, start from rest, consistent
derivatives, nominal speed after the ramp, smoothness of the ramp and parameter validation.

Every test is written GIVEN / WHEN / THEN.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.reference.helix import Helix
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

HELIX = Helix()
DERIVATIVE_CHAIN = [(R_POS, R_VEL), (R_VEL, R_ACC), (R_ACC, R_JERK), (R_JERK, R_SNAP)]


def _block(ref: np.ndarray, start: int) -> np.ndarray:
    return ref[..., start:start + 3]


def test_default_helix_is_the_seeds():
    """GIVEN a Helix built with no arguments
    WHEN its fields are read
    THEN they are R = 2 m, period 20 s, climb 0.1 m/s, z0 = 1 m, duration 50 s, ramp 5 s, yaw 0."""
    assert HELIX.radius_m == 2.0
    assert HELIX.period_s == 20.0
    assert HELIX.climb_m_s == 0.1
    assert HELIX.z0_m == 1.0
    assert HELIX.duration_s == 50.0
    assert HELIX.ramp_s == 5.0
    assert HELIX.yaw_rad == 0.0
    assert HELIX.omega_rad_s == pytest.approx(2.0 * math.pi / 20.0)


def test_helix_starts_from_rest_at_its_start_point():
    """GIVEN the default helix
    WHEN it is evaluated at t = 0 (and before)
    THEN the position is (R, 0, z0) = start_m() and velocity, acceleration, jerk and snap are zero."""
    for t in (0.0, -1.0):
        ref = HELIX.evaluate(t)
        assert ref.shape == (R_SIZE,)
        assert np.allclose(_block(ref, R_POS), [2.0, 0.0, 1.0], rtol=0.0, atol=1e-15)
        assert np.array_equal(_block(ref, R_POS), HELIX.start_m())
        for start in (R_VEL, R_ACC, R_JERK, R_SNAP):
            assert np.all(_block(ref, start) == 0.0)


@pytest.mark.parametrize("helix", [HELIX, Helix(radius_m=1.5, period_s=7.0, climb_m_s=-0.3, z0_m=4.0,
                                                duration_s=30.0, ramp_s=3.0)])
def test_each_derivative_matches_finite_difference_of_previous(helix: Helix):
    """GIVEN a helix
    WHEN each of position, velocity, acceleration and jerk is differentiated by central differences at many
    times, inside the ramp, near its end and after it
    THEN the result equals the next block of the reference (velocity, acceleration, jerk, snap)."""
    h = 1e-5
    times = np.concatenate([np.linspace(0.05, helix.ramp_s - 0.05, 37),
                            np.linspace(helix.ramp_s + 0.05, helix.duration_s, 23)])
    here = helix.sample(times)
    plus = helix.sample(times + h)
    minus = helix.sample(times - h)
    for lower, upper in DERIVATIVE_CHAIN:
        numeric = (_block(plus, lower) - _block(minus, lower)) / (2.0 * h)
        analytic = _block(here, upper)
        scale = max(1.0, float(np.max(np.abs(analytic))))
        assert np.max(np.abs(numeric - analytic)) < 1e-6 * scale, (lower, upper)
    # the snap inside the ramp is not trivially zero (the check above would be vacuous otherwise)
    assert np.max(np.abs(_block(here[:37], R_SNAP))) > 1e-3


def test_after_ramp_speed_and_climb_are_nominal():
    """GIVEN the default helix
    WHEN it is evaluated after the ramp
    THEN the horizontal speed is R 2 pi / period, the climb rate is `climb`, the acceleration is the
    centripetal R omega^2 pointing at the axis, and jerk along z is zero."""
    times = np.linspace(HELIX.ramp_s, HELIX.duration_s, 101)
    ref = HELIX.sample(times)
    omega = 2.0 * math.pi / HELIX.period_s
    speed = np.hypot(ref[:, R_VEL], ref[:, R_VEL + 1])
    assert np.allclose(speed, HELIX.radius_m * omega, rtol=1e-12)
    assert np.allclose(ref[:, R_VEL + 2], HELIX.climb_m_s, rtol=1e-12)
    acc_h = ref[:, R_ACC:R_ACC + 2]
    pos_h = ref[:, R_POS:R_POS + 2]
    assert np.allclose(acc_h, -omega * omega * pos_h, rtol=1e-9, atol=1e-12)
    assert np.allclose(ref[:, R_ACC + 2], 0.0, atol=1e-15)
    # altitude: z0 + climb (t - ramp / 2) once the ramp is over
    z_expected = HELIX.z0_m + HELIX.climb_m_s * (times - HELIX.ramp_s / 2)
    assert np.allclose(ref[:, R_POS + 2], z_expected, rtol=1e-12)


def test_speed_ramps_up_monotonically():
    """GIVEN the default helix
    WHEN the speed is sampled inside the ramp
    THEN it rises monotonically from 0 to the nominal speed (no overshoot)."""
    times = np.linspace(0.0, HELIX.ramp_s, 201)
    ref = HELIX.sample(times)
    speed = np.linalg.norm(ref[:, R_VEL:R_VEL + 3], axis=1)
    nominal = math.hypot(HELIX.radius_m * HELIX.omega_rad_s, HELIX.climb_m_s)
    assert np.all(np.diff(speed) >= 0.0)
    assert speed[0] == 0.0 and speed[-1] == pytest.approx(nominal, rel=1e-12)


@pytest.mark.parametrize("edge", ["start", "end"])
def test_ramp_is_smooth_at_its_edges(edge: str):
    """GIVEN the default helix
    WHEN the reference is evaluated at t_edge -+ eps around an edge of the ramp (t = 0 and t = ramp_s)
    THEN position, velocity, acceleration and jerk differ across the edge by no more than 2 eps times the
    largest next derivative nearby (Lipschitz: left and right limits coincide, a jump would not shrink with
    eps), and snap by a vanishing amount too: the ramp is C2 or better."""
    t_edge = 0.0 if edge == "start" else HELIX.ramp_s
    near = HELIX.sample(np.linspace(t_edge - 0.01, t_edge + 0.01, 201))
    for eps in (1e-3, 1e-6):
        left = HELIX.evaluate(t_edge - eps)
        right = HELIX.evaluate(t_edge + eps)
        for lower, upper in DERIVATIVE_CHAIN:
            bound = 2.0 * eps * float(np.max(np.abs(_block(near, upper)))) * 1.01 + 1e-13
            jump = float(np.max(np.abs(_block(right, lower) - _block(left, lower))))
            assert jump <= bound, (edge, eps, lower, jump, bound)
        snap_jump = float(np.max(np.abs(_block(right, R_SNAP) - _block(left, R_SNAP))))
        assert snap_jump < 1e3 * eps, (edge, eps, snap_jump)


def test_ramp_snap_reaches_expected_size():
    """GIVEN the default helix
    WHEN the z snap is sampled inside the ramp
    THEN it follows climb * s'''(t) of the septic smoothstep and vanishes at both ends."""
    times = np.linspace(0.0, HELIX.ramp_s, 2001)
    snap_z = HELIX.sample(times)[:, R_SNAP + 2]
    u = times / HELIX.ramp_s
    s3 = (840 * u - 5040 * u**2 + 8400 * u**3 - 4200 * u**4) / HELIX.ramp_s**3
    assert np.allclose(snap_z, HELIX.climb_m_s * s3, rtol=1e-9, atol=1e-15)
    assert snap_z[0] == 0.0 and abs(snap_z[-1]) < 1e-15


def test_radius_is_constant():
    """GIVEN the default helix
    WHEN the path is sampled over (and beyond) its duration
    THEN sqrt(x^2 + y^2) = R everywhere, and the altitude never decreases for a positive climb."""
    times = np.linspace(-1.0, HELIX.duration_s + 10.0, 3001)
    ref = HELIX.sample(times)
    assert np.allclose(np.hypot(ref[:, R_POS], ref[:, R_POS + 1]), HELIX.radius_m, rtol=1e-14)
    assert np.all(np.diff(ref[:, R_POS + 2]) >= 0.0)
    curve = HELIX.curve(500)
    assert curve.shape == (500, 3)
    assert np.allclose(np.hypot(curve[:, 0], curve[:, 1]), HELIX.radius_m, rtol=1e-14)


def test_yaw_is_held_constant():
    """GIVEN a helix with yaw 0.3 rad
    WHEN it is evaluated at any time
    THEN yaw is 0.3 rad and yaw rate and yaw acceleration are zero."""
    ref = Helix(yaw_rad=0.3).sample(np.linspace(0.0, 50.0, 11))
    assert np.all(ref[:, R_YAW] == 0.3)
    assert np.all(ref[:, R_YAW_RATE] == 0.0) and np.all(ref[:, R_YAW_ACC] == 0.0)


@pytest.mark.parametrize("kwargs", [
    {"radius_m": -1.0},
    {"radius_m": 0.0},
    {"radius_m": math.nan},
    {"period_s": 0.0},
    {"period_s": -20.0},
    {"period_s": math.inf},
    {"climb_m_s": math.nan},
    {"z0_m": -0.5},
    {"duration_s": 0.0},
    {"ramp_s": 0.0},
    {"ramp_s": 60.0},
    {"yaw_rad": math.nan},
])
def test_invalid_helix_raises(kwargs):
    """GIVEN helix parameters that do not describe a flyable helix
    WHEN a Helix is built
    THEN ValueError is raised."""
    with pytest.raises(ValueError):
        Helix(**kwargs)


def test_ramp_equal_to_duration_is_allowed():
    """GIVEN a ramp as long as the duration (the boundary case)
    WHEN the Helix is built and evaluated at the end
    THEN it is accepted and reaches nominal speed exactly at the end."""
    helix = Helix(duration_s=10.0, ramp_s=10.0)
    ref = helix.evaluate(10.0)
    assert math.hypot(ref[R_VEL], ref[R_VEL + 1]) == pytest.approx(helix.radius_m * helix.omega_rad_s)
