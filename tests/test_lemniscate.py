"""The figure-eight reference (flightstack.reference.lemniscate): from rest at its crossing point, derivatives that
match finite differences, the figure's shape, and the compiled loops' one evaluator dispatching on the shape."""

from __future__ import annotations

import numpy as np
import pytest

from flightstack.reference.helix import H_SHAPE, H_SIZE, Helix, helix_eval
from flightstack.reference.layout import R_ACC, R_JERK, R_POS, R_SIZE, R_SNAP, R_VEL
from flightstack.reference.lemniscate import L_PACKED, L_SHAPE, Lemniscate

DEFAULT = Lemniscate()
CHAIN = [(R_POS, R_VEL), (R_VEL, R_ACC), (R_ACC, R_JERK), (R_JERK, R_SNAP)]


def _block(ref: np.ndarray, start: int) -> np.ndarray:
    return ref[..., start:start + 3]


def test_it_starts_from_rest_at_its_crossing_point():
    """GIVEN the default figure eight WHEN evaluated at t = 0 and before THEN it is at (0, 0, z0) = start_m() with
    velocity, acceleration, jerk and snap zero."""
    for t in (0.0, -1.0):
        ref = DEFAULT.evaluate(t)
        assert np.array_equal(_block(ref, R_POS), DEFAULT.start_m()) and DEFAULT.start_m()[2] == DEFAULT.z0_m
        for start in (R_VEL, R_ACC, R_JERK, R_SNAP):
            assert np.all(_block(ref, start) == 0.0)


@pytest.mark.parametrize("shape", [DEFAULT, Lemniscate(half_width_m=1.3, period_s=9.0, climb_m_s=-0.2, z0_m=3.0,
                                                       duration_s=25.0, ramp_s=2.5)])
def test_each_derivative_matches_finite_difference_of_previous(shape: Lemniscate):
    """GIVEN a figure eight WHEN position .. jerk are differentiated by central differences inside the ramp and
    after it THEN each equals the next block (velocity .. snap), and the snap is not trivially zero."""
    h = 1e-5
    times = np.concatenate([np.linspace(0.05, shape.ramp_s - 0.05, 37),
                            np.linspace(shape.ramp_s + 0.05, shape.duration_s, 23)])
    here, plus, minus = shape.sample(times), shape.sample(times + h), shape.sample(times - h)
    for lower, upper in CHAIN:
        numeric = (_block(plus, lower) - _block(minus, lower)) / (2.0 * h)
        analytic = _block(here, upper)
        scale = max(1.0, float(np.max(np.abs(analytic))))
        assert np.max(np.abs(numeric - analytic)) < 1e-6 * scale, (lower, upper)
    assert np.max(np.abs(_block(here, R_SNAP)[:, :2])) > 1e-3


def test_it_is_a_figure_eight_of_its_size():
    """GIVEN the default figure eight WHEN sampled over a whole period after the ramp THEN x spans [-A, A], y spans
    [-A/2, A/2], x changes sign twice per period, and every point lies on Gerono's lemniscate
    A^2 y^2 = x^2 (A^2 - x^2)."""
    a = DEFAULT.half_width_m
    t = np.linspace(DEFAULT.ramp_s, DEFAULT.ramp_s + DEFAULT.period_s, 4001)
    xy = DEFAULT.sample(t)[:, R_POS:R_POS + 2]
    assert xy[:, 0].max() == pytest.approx(a, rel=1e-5) and xy[:, 0].min() == pytest.approx(-a, rel=1e-5)
    assert xy[:, 1].max() == pytest.approx(a / 2, rel=1e-5) and xy[:, 1].min() == pytest.approx(-a / 2, rel=1e-5)
    np.testing.assert_allclose(xy[:, 1] ** 2 * a * a, xy[:, 0] ** 2 * (a * a - xy[:, 0] ** 2), atol=1e-9)
    crossings = np.sum(np.diff(np.sign(xy[:, 0])) != 0)
    assert crossings == 2


def test_the_loops_one_evaluator_gives_the_helix_or_the_figure_eight_by_shape():
    """GIVEN a helix and a figure eight packed in one layout WHEN the compiled loops' evaluator (helix_eval) reads
    them THEN it gives each one's own reference (and a packed helix without the shape entry stays a helix)."""
    assert H_SIZE == L_PACKED and H_SHAPE == L_SHAPE
    helix = Helix()
    for shape in (helix, DEFAULT):
        out = np.zeros(R_SIZE)
        helix_eval(shape.packed(), 7.3, out)
        assert np.array_equal(out, shape.evaluate(7.3))
    out = np.zeros(R_SIZE)
    helix_eval(helix.packed()[:H_SHAPE], 7.3, out)
    assert np.array_equal(out, helix.evaluate(7.3))
    assert not np.allclose(helix.evaluate(7.3), DEFAULT.evaluate(7.3))


@pytest.mark.parametrize("kwargs", [{"half_width_m": 0.0}, {"period_s": -1.0}, {"duration_s": 0.0},
                                    {"ramp_s": 60.0}, {"z0_m": -1.0}, {"climb_m_s": float("nan")}])
def test_invalid_figure_eight_raises(kwargs):
    with pytest.raises(ValueError, match="lemniscate"):
        Lemniscate(**kwargs)
