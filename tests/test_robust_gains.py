"""The robust gain set (issue 11): tuned across the lab and field profiles on training seeds 1001.., judged here on
held-out seeds (never a training seed) against the issue's goals; the full 20-seed figures are in the README
(`flightstack compare --profile lab|field --gains robust --seeds 20`)."""

from __future__ import annotations

import numpy as np
import pytest

from flightstack.compare import estimator_errors
from flightstack.profiles import draw_case, profile
from flightstack.simulate import ExitStatus, simulate_case
from sitl.wind import WindField

#: Held-out case seeds: the robust sets were searched on 1001-1010, compare reports 1.. by default.
HELD_OUT = (41, 42)


def _error(result) -> np.ndarray:
    return np.linalg.norm(result.reference_m - result.position_m, axis=1)


@pytest.mark.parametrize("name", ["pd", "smc", "bsc"])
def test_robust_set_meets_the_lab_goals_on_held_out_seeds(name):
    """GIVEN the lab profile (30 ms rotor lag, mocap + IMU EKF, mass / inertia off by up to 20 / 30 %)
    WHEN the robust set flies the default helix calm and with the seed's wind step on held-out seeds
    THEN nothing diverges; max error to the truth <= 0.03 m calm and <= 0.10 m with the wind step."""
    for seed in HELD_OUT:
        for wind, bound in ((WindField.none(), 0.03), (WindField.seed_step(), 0.10)):
            result = simulate_case(name, "robust", draw_case(profile("lab"), seed), wind=wind)
            assert result.status == ExitStatus.COMPLETE, (seed, wind)
            assert _error(result).max() <= bound, (seed, wind, _error(result).max())


@pytest.mark.parametrize("name", ["pd", "smc", "bsc"])
def test_robust_set_meets_the_field_goals_on_held_out_seeds(name):
    """GIVEN the field profile (50 ms lag, GPS + baro + mag + IMU EKF, light turbulence, model error)
    WHEN the robust set flies the helix with the seed's wind step on held-out seeds
    THEN nothing diverges; RMS error to the truth <= 0.3 m, max <= 1.0 m; the estimate's RMS error <= 0.3 m and
    its largest attitude error <= 2 deg (regression: with EKF2's 0.2 m/s^2 initial accelerometer-bias uncertainty
    the tilt/bias mode, a rotation about the field vector, left 2.1-2.9 deg on these seeds)."""
    for seed in HELD_OUT:
        result = simulate_case(name, "robust", draw_case(profile("field"), seed), wind=WindField.seed_step())
        assert result.status == ExitStatus.COMPLETE, seed
        err = _error(result)
        assert np.sqrt(np.mean(err ** 2)) <= 0.3 and err.max() <= 1.0, (seed, err.max())
        est = np.linalg.norm(result.estimate_m - result.position_m, axis=1)
        assert np.sqrt(np.mean(est ** 2)) <= 0.3, seed
        assert estimator_errors(result)[1] <= 2.0, (seed, estimator_errors(result)[1])


def test_the_ideal_model_optimum_is_reported_honestly_under_lab():
    """GIVEN the tuned sets (the ideal model's optimum, attitude loops at 80-100 rad/s) WHEN they fly the lab
    profile THEN at least one controller does not hold the helix: the robust set exists for a reason."""
    failures = 0
    for name in ("pd", "smc", "bsc"):
        result = simulate_case(name, "tuned", draw_case(profile("lab"), HELD_OUT[0]))
        failures += result.status != ExitStatus.COMPLETE or _error(result).max() > 0.10
    assert failures >= 1
