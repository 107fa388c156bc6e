"""ZXY Euler angles (eq. 1.2), quaternions and the Euler-rate map (eq. 1.6) of sitl.rotation.

Every test is written GIVEN / WHEN / THEN.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl.rotation import (
    body_acc_from_euler,
    body_from_euler_rates,
    euler_rates_from_body,
    euler_zxy_from_quat_array,
    euler_zxy_to_quat,
    euler_zxy_to_rotmat,
    quat_to_euler_zxy,
    quat_to_rotmat,
    rotmat_to_euler_zxy,
)

RNG_SEED = 20240611
PHI_LIMIT = math.radians(80.0)


def _angles(n: int = 200, seed: int = RNG_SEED) -> np.ndarray:
    """n random (phi, theta, psi) with |phi| < 80 deg and theta, psi in (-pi, pi)."""
    rng = np.random.default_rng(seed)
    return np.column_stack([
        rng.uniform(-PHI_LIMIT, PHI_LIMIT, n),
        rng.uniform(-math.pi, math.pi, n),
        rng.uniform(-math.pi, math.pi, n),
    ])


def _euler_rotmat(phi: float, theta: float, psi: float) -> np.ndarray:
    out = np.zeros((3, 3))
    euler_zxy_to_rotmat(phi, theta, psi, out)
    return out


def _quat_rotmat(q) -> np.ndarray:
    out = np.zeros((3, 3))
    quat_to_rotmat(*[float(c) for c in q], out)
    return out


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _seed_eq_1_2(phi: float, theta: float, psi: float) -> np.ndarray:
    """W_R_B exactly as printed in the seed's eq. 1.2."""
    cF, sF = math.cos(phi), math.sin(phi)
    cT, sT = math.cos(theta), math.sin(theta)
    cP, sP = math.cos(psi), math.sin(psi)
    return np.array([
        [cP * cT - sF * sP * sT, -cF * sP, cP * sT + cT * sF * sP],
        [sP * cT + sF * cP * sT, cF * cP, sP * sT - cP * cT * sF],
        [-cF * sT, sF, cF * cT],
    ])


def _seed_eq_1_6(phi: float, theta: float) -> np.ndarray:
    """T(phi, theta) of the seed's eq. 1.6 (erratum 1): [p q r]^T = T [phi' theta' psi']^T."""
    cF, sF = math.cos(phi), math.sin(phi)
    cT, sT = math.cos(theta), math.sin(theta)
    return np.array([[cT, 0.0, -cF * sT], [0.0, 1.0, sF], [sT, 0.0, cF * cT]])


def test_euler_rotmat_matches_seed_eq_1_2_and_zxy_product():
    """GIVEN random ZXY Euler angles
    WHEN euler_zxy_to_rotmat is evaluated
    THEN it equals the seed's eq. 1.2 entry by entry and the product Rz(psi) Rx(phi) Ry(theta), and it is a
    proper rotation."""
    for phi, theta, psi in _angles():
        rot = _euler_rotmat(phi, theta, psi)
        assert np.allclose(rot, _seed_eq_1_2(phi, theta, psi), rtol=0.0, atol=1e-15)
        assert np.allclose(rot, _rz(psi) @ _rx(phi) @ _ry(theta), rtol=0.0, atol=1e-14)
        assert np.allclose(rot.T @ rot, np.eye(3), atol=1e-14)
        assert np.linalg.det(rot) == pytest.approx(1.0, abs=1e-14)


def test_euler_rotmat_single_axis_rotations():
    """GIVEN a rotation about one axis only
    WHEN euler_zxy_to_rotmat is evaluated
    THEN roll turns body y towards world z, pitch turns body z towards world x and yaw turns body x towards
    world y."""
    a = 0.4
    assert np.allclose(_euler_rotmat(a, 0.0, 0.0) @ [0, 1, 0], [0, math.cos(a), math.sin(a)], atol=1e-15)
    assert np.allclose(_euler_rotmat(0.0, a, 0.0) @ [0, 0, 1], [math.sin(a), 0, math.cos(a)], atol=1e-15)
    assert np.allclose(_euler_rotmat(0.0, 0.0, a) @ [1, 0, 0], [math.cos(a), math.sin(a), 0], atol=1e-15)


def test_quaternion_rotmat_equals_euler_rotmat():
    """GIVEN random ZXY Euler angles
    WHEN they are turned into a quaternion and that into a rotation matrix
    THEN the quaternion has unit norm and the matrix equals euler_zxy_to_rotmat of the same angles."""
    for phi, theta, psi in _angles():
        q = euler_zxy_to_quat(phi, theta, psi)
        assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-15)
        assert np.allclose(_quat_rotmat(q), _euler_rotmat(phi, theta, psi), rtol=0.0, atol=1e-14)


def test_euler_quat_euler_round_trip():
    """GIVEN random ZXY Euler angles with |phi| < 80 deg
    WHEN they go to a quaternion and back (scalar and vectorised), and to a matrix and back
    THEN the same angles come out."""
    angles = _angles()
    quats = np.array([euler_zxy_to_quat(*a) for a in angles])
    for a, q in zip(angles, quats, strict=True):
        assert np.allclose(quat_to_euler_zxy(*q), a, rtol=0.0, atol=1e-12)
        assert np.allclose(rotmat_to_euler_zxy(_euler_rotmat(*a)), a, rtol=0.0, atol=1e-12)
    assert np.allclose(euler_zxy_from_quat_array(quats), angles, rtol=0.0, atol=1e-12)


def test_quat_to_euler_is_sign_invariant():
    """GIVEN a quaternion q and -q (the same rotation)
    WHEN both are turned into Euler angles
    THEN the angles agree."""
    for a in _angles(50):
        q = np.array(euler_zxy_to_quat(*a))
        assert np.allclose(quat_to_euler_zxy(*q), quat_to_euler_zxy(*(-q)), atol=1e-14)


def test_body_from_euler_rates_is_seed_eq_1_6():
    """GIVEN random angles and Euler rates
    WHEN body_from_euler_rates is evaluated
    THEN it equals T(phi, theta) W' with T = [[c th, 0, -c ph s th], [0, 1, s ph], [s th, 0, c ph c th]]."""
    rng = np.random.default_rng(RNG_SEED + 1)
    for phi, theta, _ in _angles():
        rates = rng.normal(size=3)
        assert np.allclose(body_from_euler_rates(phi, theta, *rates), _seed_eq_1_6(phi, theta) @ rates,
                           rtol=0.0, atol=1e-14)


def test_euler_rate_maps_are_inverses():
    """GIVEN random angles (|phi| < 80 deg) and body rates
    WHEN euler_rates_from_body and body_from_euler_rates are composed either way
    THEN the input comes back, and euler_rates_from_body equals T^-1 (the seed's inverse in eq. 1.6)."""
    rng = np.random.default_rng(RNG_SEED + 2)
    for phi, theta, _ in _angles():
        pqr = rng.normal(scale=2.0, size=3)
        euler_rates = euler_rates_from_body(phi, theta, *pqr)
        assert np.allclose(body_from_euler_rates(phi, theta, *euler_rates), pqr, rtol=0.0, atol=1e-12)
        inverse = np.linalg.solve(_seed_eq_1_6(phi, theta), pqr)
        assert np.allclose(euler_rates, inverse, rtol=1e-10, atol=1e-12)
        w_rates = rng.normal(size=3)
        back = euler_rates_from_body(phi, theta, *body_from_euler_rates(phi, theta, *w_rates))
        assert np.allclose(back, w_rates, rtol=0.0, atol=1e-12)


def test_body_rates_match_rotation_kinematics():
    """GIVEN a smooth Euler-angle trajectory W(t)
    WHEN the body angular velocity is read off the rotation as the skew part of R^T R'
    THEN it equals body_from_euler_rates(W, W') (eq. 1.6 describes the same kinematics as eq. 1.2)."""
    h = 1e-6
    for t in np.linspace(0.0, 3.0, 13):
        w, wd, _ = _trajectory(t)
        r_dot = (_euler_rotmat(*_trajectory(t + h)[0]) - _euler_rotmat(*_trajectory(t - h)[0])) / (2 * h)
        skew = _euler_rotmat(*w).T @ r_dot
        omega = np.array([skew[2, 1], skew[0, 2], skew[1, 0]])
        assert np.allclose(omega, body_from_euler_rates(w[0], w[1], *wd), rtol=0.0, atol=1e-8)


def _trajectory(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A smooth Euler trajectory (|phi| <= 0.6 rad) with its first and second time derivatives."""
    amp = np.array([0.6, 0.9, 1.5])
    freq = np.array([1.3, 0.7, 2.1])
    phase = np.array([0.2, -0.5, 1.0])
    arg = freq * t + phase
    return amp * np.sin(arg), amp * freq * np.cos(arg), -amp * freq * freq * np.sin(arg)


def test_body_acc_from_euler_is_time_derivative_of_body_rates():
    """GIVEN a smooth Euler trajectory W(t) with known W' and W''
    WHEN body rates T(W) W' are differentiated by central differences
    THEN the result equals body_acc_from_euler(W, W', W'') = T W'' + T' W', including the T' W' term."""
    h = 1e-5
    saw_coupling = False
    for t in np.linspace(0.0, 5.0, 41):
        w, wd, wdd = _trajectory(t)

        def rates(tt: float) -> np.ndarray:
            ww, wwd, _ = _trajectory(tt)
            return np.array(body_from_euler_rates(ww[0], ww[1], *wwd))

        numeric = (rates(t + h) - rates(t - h)) / (2.0 * h)
        analytic = np.array(body_acc_from_euler(w[0], w[1], *wd, *wdd))
        assert np.allclose(analytic, numeric, rtol=0.0, atol=1e-7)
        without_coupling = _seed_eq_1_6(w[0], w[1]) @ wdd
        saw_coupling |= bool(np.max(np.abs(analytic - without_coupling)) > 0.1)
    assert saw_coupling  # the T' W' term matters along this trajectory
