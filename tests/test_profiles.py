"""Vehicle profiles end to end in batch: the seed profile is the seed's model exactly, a realistic case is seeded
and deterministic, the estimator and the rotors are in the loop (flightstack.profiles, flightstack._profile_loop)."""

from __future__ import annotations

import numpy as np
import pytest

from flightstack.compare import CompareConfig, compare, estimator_errors
from flightstack.profiles import PROFILES, draw_case, profile
from flightstack.reference.helix import Helix
from flightstack.simulate import ExitStatus, simulate, simulate_case
from sitl.params import QuadrotorParams
from sitl.wind import WindField

SHORT = Helix(duration_s=12.0, ramp_s=4.0)


def test_the_seed_profile_flies_the_seed_model_bit_for_bit():
    """GIVEN the seed profile WHEN a case of it is flown THEN every log equals simulate()'s, the plant is nominal."""
    case = draw_case(profile("seed"), 7)
    assert case.plant == QuadrotorParams() and case.mass_scale == 1.0
    a = simulate_case("bsc", "tuned", case, helix=SHORT, wind=WindField.seed_step())
    b = simulate("bsc", "tuned", helix=SHORT, wind=WindField.seed_step())
    for name in ("time_s", "position_m", "reference_m", "euler_rad", "command", "clipped"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


@pytest.mark.parametrize("name", ["lab", "field"])
def test_model_error_is_drawn_per_seed_inside_the_profile_bounds(name):
    prof = profile(name)
    cases = [draw_case(prof, s) for s in range(200)]
    masses = np.array([c.mass_scale for c in cases])
    inertias = np.array([c.inertia_scale for c in cases])
    assert np.all(np.abs(masses - 1) <= prof.mass_error) and np.all(np.abs(inertias - 1) <= prof.inertia_error)
    assert masses.std() > prof.mass_error / 3  # drawn, not constant (uniform: error / sqrt(3))
    assert draw_case(prof, 5) == cases[5]  # case k is the same whatever was drawn before
    assert cases[5].plant.mass_kg == pytest.approx(0.18 * cases[5].mass_scale)


@pytest.mark.parametrize("name", ["lab", "field"])
def test_the_same_seed_gives_the_same_flight_and_another_seed_another(name):
    prof = profile(name)
    a = simulate_case("pd", "seed", draw_case(prof, 3), helix=SHORT)
    b = simulate_case("pd", "seed", draw_case(prof, 3), helix=SHORT)
    c = simulate_case("pd", "seed", draw_case(prof, 4), helix=SHORT)
    assert a.status == ExitStatus.COMPLETE
    assert np.array_equal(a.position_m, b.position_m) and np.array_equal(a.estimate_m, b.estimate_m)
    assert not np.array_equal(a.position_m, c.position_m)


def test_field_estimate_is_the_controllers_input_and_close_to_the_truth():
    """GIVEN the field profile (GPS 0.2 m, baro, mag, IMU) WHEN seed PD flies the helix THEN the estimate the
    controller read differs from the truth (noise) but its RMS error is well under the issue's 0.3 m, the vehicle
    tracks within 1 m, and the attitude error stays under the issue's 2 deg (2.6 deg on this seed while the EKF
    started from EKF2's 0.2 m/s^2 accelerometer-bias uncertainty instead of the calibrated IMU's 5 mg)."""
    r = simulate_case("pd", "seed", draw_case(profile("field"), 11), helix=SHORT)
    assert r.status == ExitStatus.COMPLETE
    rms, att_deg = estimator_errors(r)
    assert 0.01 < rms < 0.3 and att_deg < 2.0
    assert np.abs(r.reference_m - r.position_m).max() < 1.0
    assert np.all(r.estimate_eph_m > 0) and r.estimate_eph_m[-1] < 1.0


def test_rotor_lag_breaks_the_ideal_model_optimum_honestly():
    """GIVEN the lab profile's 30 ms rotor lag WHEN the tuned PD (attitude 80 rad/s, tuned on the ideal model) flies
    THEN it does not hold the helix (the issue's outside check), while the seed PD (25 rad/s) does, within 10 cm."""
    tuned = simulate_case("pd", "tuned", draw_case(profile("lab"), 2), helix=SHORT)
    seed = simulate_case("pd", "seed", draw_case(profile("lab"), 2), helix=SHORT)
    assert tuned.status != ExitStatus.COMPLETE or np.abs(tuned.reference_m - tuned.position_m).max() > 0.5
    assert seed.status == ExitStatus.COMPLETE and np.abs(seed.reference_m - seed.position_m).max() < 0.1


def test_compare_reports_a_realistic_profile_worst_over_its_seeds():
    config = CompareConfig(controllers=("pd",), gain_sets=("seed",), helix=SHORT, profile="lab", seeds=(1, 2))
    rows = compare(config).rows
    assert [(r["wind"], r["profile"], r["seeds"]) for r in rows] == [(False, "lab", [1, 2]), (True, "lab", [1, 2])]
    for r in rows:
        assert r["diverged"] == 0 and r["status"] == "complete"
        assert 0 < r["estimator_rms_error_m"] < 0.01 and r["estimator_max_attitude_error_deg"] < 1.0
        wind = config.wind if r["wind"] else WindField.none()
        runs = [simulate_case("pd", "seed", draw_case(profile("lab"), s), helix=SHORT, wind=wind) for s in (1, 2)]
        worst = max(np.abs(run.reference_m - run.position_m).max() for run in runs)
        assert max(r["max_abs_error_m"]) == pytest.approx(worst)


def test_every_profile_is_listed_with_its_figures():
    assert set(PROFILES) == {"seed", "lab", "field"}
    assert PROFILES["lab"].airframe.time_constant_s == 0.03 and PROFILES["field"].airframe.time_constant_s == 0.05
    assert PROFILES["seed"].airframe is None and not PROFILES["seed"].realistic


def test_the_estimators_accelerometer_bias_prior_is_the_calibrated_imus():
    """GIVEN the realistic profiles WHEN their EKF specs are built from their sensors THEN the initial
    accelerometer-bias uncertainty is the IMU's calibrated turn-on bias sigma (5 mg), not EKF2_ABIAS_INIT's 0.2 m/s^2:
    at rest a horizontal bias is a tilt, and in the field a tilt is a rotation about the magnetic field (the
    heading fusion cannot see it), so a 4x wider prior left 3-4 deg of heading error (regression)."""
    from flightstack.profiles import CALIBRATED_ACCEL_BIAS_SIGMA_M_S2

    for name in ("lab", "field"):
        prof = profile(name)
        assert prof.sensors.imu.accel_initial_bias_sigma_m_s2 == CALIBRATED_ACCEL_BIAS_SIGMA_M_S2
        assert prof.ekf.init_accel_bias_std_m_s2 == CALIBRATED_ACCEL_BIAS_SIGMA_M_S2
