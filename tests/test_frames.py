"""ENU/FLU (simulator) <-> NED/FRD (MAVLink) conversions and the PX4 local projection of flightstack.frames.

Every test is written GIVEN / WHEN / THEN.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack import frames
from flightstack.frames import (
    CONSTANTS_RADIUS_OF_EARTH,
    LocalProjection,
    enu_to_ned,
    enu_to_ned_xyz,
    euler_ned_from_quat,
    euler_ned_from_quat_wxyz,
    flu_to_frd,
    flu_to_frd_xyz,
    frd_to_flu,
    ned_to_enu,
    quat_enu_flu_to_ned_frd,
    quat_enu_flu_to_ned_frd_wxyz,
    quat_from_euler_ned,
    quat_ned_frd_to_enu_flu,
    wrap_pi,
    yaw_enu_to_ned,
    yaw_ned_to_enu,
)
from sitl.rotation import euler_zxy_to_quat, quat_to_rotmat

RNG_SEED = 20240612
HOME = (47.397742, 8.545594, 488.0)  # PX4 SITL default home (Zurich)


def _rotmat(q) -> np.ndarray:
    """Body-to-world rotation matrix of a (w, x, y, z) quaternion, via sitl.rotation."""
    out = np.zeros((3, 3))
    quat_to_rotmat(*[float(c) for c in q], out)
    return out


def _random_unit_quats(n: int, seed: int = RNG_SEED) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _same_rotation(a, b, atol: float = 1e-12) -> bool:
    """True when quaternions a and b are the same rotation (q and -q are)."""
    return abs(abs(float(np.dot(a, b))) - 1.0) < atol


# ---------------------------------------------------------------------------------------------------------------
# World and body vectors
# ---------------------------------------------------------------------------------------------------------------


def test_enu_to_ned_explicit_axes():
    """GIVEN unit ENU vectors east, north and up
    WHEN converted to NED
    THEN east is NED (0, 1, 0), north is (1, 0, 0) and up is down = -1."""
    assert np.array_equal(enu_to_ned([1.0, 0.0, 0.0]), [0.0, 1.0, 0.0])
    assert np.array_equal(enu_to_ned([0.0, 1.0, 0.0]), [1.0, 0.0, 0.0])
    assert np.array_equal(enu_to_ned([0.0, 0.0, 1.0]), [0.0, 0.0, -1.0])
    assert np.array_equal(ned_to_enu([0.0, 0.0, 1.0]), [0.0, 0.0, -1.0])
    assert np.array_equal(ned_to_enu([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])


def test_enu_ned_round_trip_and_batch_shapes():
    """GIVEN N random ENU vectors as an (N, 3) array
    WHEN converted to NED and back, and row by row
    THEN the round trip is exact, shapes are kept and the batch equals the per-row result."""
    v = np.random.default_rng(RNG_SEED).normal(size=(50, 3))
    ned = enu_to_ned(v)
    assert ned.shape == (50, 3)
    assert np.array_equal(ned_to_enu(ned), v)
    assert np.array_equal(ned, np.array([enu_to_ned(row) for row in v]))
    assert enu_to_ned(v[0]).shape == (3,)


def test_flu_frd_explicit_and_round_trip():
    """GIVEN body vectors in FLU (forward, left, up)
    WHEN converted to FRD and back
    THEN forward is kept, left becomes -right, up becomes -down, and the round trip is exact."""
    assert np.array_equal(flu_to_frd([1.0, 2.0, 3.0]), [1.0, -2.0, -3.0])
    assert np.array_equal(frd_to_flu([1.0, 2.0, 3.0]), [1.0, -2.0, -3.0])
    v = np.random.default_rng(RNG_SEED + 1).normal(size=(20, 3))
    assert np.array_equal(frd_to_flu(flu_to_frd(v)), v)


def test_vector_functions_reject_wrong_shape():
    """GIVEN arrays whose last axis is not 3
    WHEN passed to a vector conversion
    THEN ValueError is raised rather than silently shuffling components."""
    for fn in (enu_to_ned, ned_to_enu, flu_to_frd, frd_to_flu):
        with pytest.raises(ValueError):
            fn(np.zeros(4))
        with pytest.raises(ValueError):
            fn(np.zeros((3, 2)))


def test_vector_inputs_are_not_modified():
    """GIVEN an input array
    WHEN converted
    THEN the input is untouched (a new array is returned)."""
    v = np.array([1.0, 2.0, 3.0])
    out = enu_to_ned(v)
    out[0] = 99.0
    assert np.array_equal(v, [1.0, 2.0, 3.0])


# ---------------------------------------------------------------------------------------------------------------
# Attitude
# ---------------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("psi", [0.0, 0.3, math.pi / 2, 2.0, -1.0, -math.pi / 2, math.pi - 1e-9])
def test_level_vehicle_yaw_converts_to_pi_half_minus_psi(psi):
    """GIVEN a level simulator vehicle with ZXY yaw psi (body x heading psi counter-clockwise from east)
    WHEN its quaternion is converted to NED/FRD and to MAVLink Euler angles
    THEN roll = pitch = 0 and yaw = pi/2 - psi (wrapped), the same as yaw_enu_to_ned(psi)."""
    q = quat_enu_flu_to_ned_frd(euler_zxy_to_quat(0.0, 0.0, psi))
    roll, pitch, yaw = euler_ned_from_quat(q)
    assert roll == pytest.approx(0.0, abs=1e-12)
    assert pitch == pytest.approx(0.0, abs=1e-12)
    assert wrap_pi(yaw - (math.pi / 2 - psi)) == pytest.approx(0.0, abs=1e-12)
    assert wrap_pi(yaw - yaw_enu_to_ned(psi)) == pytest.approx(0.0, abs=1e-12)


def test_enu_yaw_is_heading_of_body_x_equal_to_zxy_psi_when_level():
    """GIVEN a level vehicle with ZXY psi
    WHEN the body x axis is rotated into ENU
    THEN its heading counter-clockwise from east equals psi (the ENU yaw of yaw_enu_to_ned)."""
    for psi in np.linspace(-3.0, 3.0, 13):
        fwd = _rotmat(euler_zxy_to_quat(0.0, 0.0, psi)) @ [1.0, 0.0, 0.0]
        assert math.atan2(fwd[1], fwd[0]) == pytest.approx(psi, abs=1e-12)


def test_north_and_east_headings():
    """GIVEN a level vehicle facing north (ENU yaw pi/2), and one facing east (ENU yaw 0)
    WHEN converted
    THEN MAVLink yaw is 0 for north and +pi/2 for east (clockwise from north)."""
    assert euler_ned_from_quat(quat_enu_flu_to_ned_frd(euler_zxy_to_quat(0.0, 0.0, math.pi / 2)))[2] == pytest.approx(
        0.0, abs=1e-12
    )
    assert euler_ned_from_quat(quat_enu_flu_to_ned_frd(euler_zxy_to_quat(0.0, 0.0, 0.0)))[2] == pytest.approx(
        math.pi / 2, abs=1e-12
    )


def test_rolled_right_in_frd_terms():
    """GIVEN a MAVLink attitude facing north, rolled right by 0.4 rad (roll > 0 in FRD)
    WHEN converted to the simulator's ENU/FLU quaternion
    THEN the right wing (FLU -y) points east and down, and ZXY phi = +0.4 with psi = pi/2."""
    roll = 0.4
    q_enu = quat_ned_frd_to_enu_flu(quat_from_euler_ned(roll, 0.0, 0.0))
    right_wing = _rotmat(q_enu) @ [0.0, -1.0, 0.0]
    assert right_wing == pytest.approx([math.cos(roll), 0.0, -math.sin(roll)], abs=1e-12)
    assert _same_rotation(q_enu, euler_zxy_to_quat(roll, 0.0, math.pi / 2))


def test_pitched_nose_up():
    """GIVEN a MAVLink attitude facing north, pitched nose up by 0.25 rad (pitch > 0)
    WHEN converted to ENU/FLU
    THEN the nose (FLU +x) points north and up, which is ZXY theta = -0.25 (the simulator's theta > 0 is nose down)."""
    pitch = 0.25
    q_enu = quat_ned_frd_to_enu_flu(quat_from_euler_ned(0.0, pitch, 0.0))
    nose = _rotmat(q_enu) @ [1.0, 0.0, 0.0]
    assert nose == pytest.approx([0.0, math.cos(pitch), math.sin(pitch)], abs=1e-12)
    assert _same_rotation(q_enu, euler_zxy_to_quat(0.0, -pitch, math.pi / 2))


@pytest.mark.parametrize(
    ("phi", "theta", "psi"), [(0.3, 0.0, 1.1), (-0.5, 0.0, -2.5), (0.0, 0.4, 0.7), (0.0, -0.6, 3.0)]
)
def test_single_tilt_axis_maps_to_mavlink_euler(phi, theta, psi):
    """GIVEN a ZXY attitude tilted about one body axis only (where ZXY and ZYX orders coincide)
    WHEN converted to MAVLink Euler angles
    THEN roll = phi, pitch = -theta and yaw = pi/2 - psi."""
    roll, pitch, yaw = euler_ned_from_quat(quat_enu_flu_to_ned_frd(euler_zxy_to_quat(phi, theta, psi)))
    assert roll == pytest.approx(phi, abs=1e-12)
    assert pitch == pytest.approx(-theta, abs=1e-12)
    assert wrap_pi(yaw - yaw_enu_to_ned(psi)) == pytest.approx(0.0, abs=1e-12)


def test_zxy_psi_is_not_the_ned_yaw_when_rolled_and_pitched():
    """GIVEN a ZXY attitude with both roll and pitch
    WHEN converted to MAVLink Euler angles
    THEN yaw is the heading of the body x axis, which differs from pi/2 - psi (a reason to convert quaternions)."""
    phi, theta, psi = 0.5, 0.5, 0.2
    q_enu = euler_zxy_to_quat(phi, theta, psi)
    yaw = euler_ned_from_quat(quat_enu_flu_to_ned_frd(q_enu))[2]
    fwd_enu = _rotmat(q_enu) @ [1.0, 0.0, 0.0]
    assert yaw == pytest.approx(yaw_enu_to_ned(math.atan2(fwd_enu[1], fwd_enu[0])), abs=1e-12)
    assert abs(wrap_pi(yaw - yaw_enu_to_ned(psi))) > 0.05


def test_thrust_up_maps_to_ned_minus_z_for_level_vehicle():
    """GIVEN a level vehicle at any heading and the thrust along body FLU +z
    WHEN the thrust is expressed in FRD and rotated by the NED/FRD quaternion
    THEN it points along NED -z (up), the same physical direction as ENU +z."""
    for psi in (0.0, 1.0, -2.0):
        q_enu = euler_zxy_to_quat(0.0, 0.0, psi)
        thrust_frd = flu_to_frd([0.0, 0.0, 1.0])
        assert np.array_equal(thrust_frd, [0.0, 0.0, -1.0])
        thrust_ned = _rotmat(quat_enu_flu_to_ned_frd(q_enu)) @ thrust_frd
        assert thrust_ned == pytest.approx([0.0, 0.0, -1.0], abs=1e-12)
        assert ned_to_enu(thrust_ned) == pytest.approx(_rotmat(q_enu) @ [0.0, 0.0, 1.0], abs=1e-12)


def test_quaternions_rotate_body_vectors_to_same_physical_direction():
    """GIVEN random simulator attitudes and random FLU body vectors
    WHEN rotated by q_enu_flu, versus converted to FRD, rotated by q_ned_frd and converted back to ENU
    THEN both give the same world vector, i.e. R_ned_frd = M R_enu_flu F."""
    rng = np.random.default_rng(RNG_SEED + 2)
    for q_enu in _random_unit_quats(100):
        v_flu = rng.normal(size=3)
        world_enu = _rotmat(q_enu) @ v_flu
        world_ned = _rotmat(quat_enu_flu_to_ned_frd(q_enu)) @ flu_to_frd(v_flu)
        assert ned_to_enu(world_ned) == pytest.approx(world_enu, abs=1e-12)


def test_quaternion_round_trips_and_canonical_sign():
    """GIVEN random unit quaternions (some with w < 0)
    WHEN converted ENU/FLU -> NED/FRD -> ENU/FLU, singly and as an (N, 4) batch
    THEN the same rotation comes back, every output is unit with w >= 0, and batch equals per-row."""
    qs = _random_unit_quats(200)
    ned = quat_enu_flu_to_ned_frd(qs)
    back = quat_ned_frd_to_enu_flu(ned)
    assert ned.shape == back.shape == (200, 4)
    assert np.all(ned[:, 0] >= 0.0) and np.all(back[:, 0] >= 0.0)
    assert np.allclose(np.linalg.norm(ned, axis=1), 1.0)
    sign = np.where(qs[:, :1] < 0.0, -1.0, 1.0)
    assert np.allclose(back, qs * sign, atol=1e-12)
    for i in range(0, 200, 37):
        assert np.allclose(quat_enu_flu_to_ned_frd(qs[i]), ned[i], atol=1e-15)


def test_plain_float_helpers_equal_the_array_functions():
    """GIVEN random vectors, unit quaternions and yaws
    WHEN converted by the plain-float helpers the telemetry uses and by the array functions (one at a time and
    as a batch)
    THEN the results are the same floats, bit for bit (the telemetry must not depend on which path ran)."""
    rng = np.random.default_rng(RNG_SEED + 7)
    vecs = rng.normal(size=(50, 3))
    qs = _random_unit_quats(50, RNG_SEED + 8)
    ned_batch = quat_enu_flu_to_ned_frd(qs)
    for v in vecs:
        assert enu_to_ned_xyz(*v.tolist()) == tuple(enu_to_ned(v).tolist())
        assert flu_to_frd_xyz(*v.tolist()) == tuple(flu_to_frd(v).tolist())
    for q, batch_row in zip(qs, ned_batch, strict=True):
        q_ned = quat_enu_flu_to_ned_frd_wxyz(*q.tolist())
        assert q_ned == tuple(quat_enu_flu_to_ned_frd(q).tolist())
        assert np.allclose(q_ned, batch_row, rtol=0.0, atol=1e-15)
        assert euler_ned_from_quat_wxyz(*q_ned) == euler_ned_from_quat(np.array(q_ned))
    for yaw in rng.uniform(-10.0, 10.0, 50).tolist():
        assert yaw_enu_to_ned(yaw) == float(yaw_enu_to_ned(np.array([yaw]))[0])


def test_quaternion_output_is_normalised():
    """GIVEN a non-unit quaternion (scaled by 3)
    WHEN converted
    THEN the output is normalised; a zero quaternion raises ValueError."""
    q = 3.0 * np.asarray(euler_zxy_to_quat(0.1, 0.2, 0.3))
    assert np.linalg.norm(quat_enu_flu_to_ned_frd(q)) == pytest.approx(1.0)
    with pytest.raises(ValueError):
        quat_enu_flu_to_ned_frd(np.zeros(4))


def test_euler_ned_round_trip():
    """GIVEN random aerospace (roll, pitch, yaw) away from gimbal lock
    WHEN turned into a quaternion and back, singly and as arrays
    THEN the same angles come back."""
    rng = np.random.default_rng(RNG_SEED + 3)
    n = 200
    roll = rng.uniform(-math.pi + 1e-6, math.pi - 1e-6, n)
    pitch = rng.uniform(-1.5, 1.5, n)
    yaw = rng.uniform(-math.pi, math.pi - 1e-6, n)
    r2, p2, y2 = euler_ned_from_quat(quat_from_euler_ned(roll, pitch, yaw))
    assert np.allclose(r2, roll, atol=1e-9)
    assert np.allclose(p2, pitch, atol=1e-9)
    assert np.allclose(y2, yaw, atol=1e-9)
    single = euler_ned_from_quat(quat_from_euler_ned(0.1, -0.2, 3.0))
    assert all(isinstance(a, float) for a in single)
    assert single == pytest.approx((0.1, -0.2, 3.0), abs=1e-12)


def test_quat_from_euler_ned_matches_zyx_matrix():
    """GIVEN aerospace angles
    WHEN turned into a quaternion
    THEN its rotation matrix is Rz(yaw) Ry(pitch) Rx(roll)."""
    roll, pitch, yaw = 0.3, -0.4, 2.2

    def rx(a):
        return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])

    def ry(a):
        return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])

    def rz(a):
        return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])

    q = quat_from_euler_ned(roll, pitch, yaw)
    assert q[0] >= 0.0
    assert np.allclose(_rotmat(q), rz(yaw) @ ry(pitch) @ rx(roll), atol=1e-12)


def test_euler_at_gimbal_lock_is_finite_and_consistent():
    """GIVEN nose straight up (pitch = +90 deg) with some roll and yaw
    WHEN converted to Euler angles
    THEN pitch is +pi/2, roll is 0 (PX4's convention) and the angles rebuild the same rotation."""
    q = quat_from_euler_ned(0.3, math.pi / 2, 0.5)
    roll, pitch, yaw = euler_ned_from_quat(q)
    assert pitch == pytest.approx(math.pi / 2, abs=1e-6)
    assert roll == 0.0
    assert _same_rotation(quat_from_euler_ned(roll, pitch, yaw), q, atol=1e-9)


# ---------------------------------------------------------------------------------------------------------------
# Heading
# ---------------------------------------------------------------------------------------------------------------


def test_yaw_conversions_explicit_and_wrapped():
    """GIVEN ENU headings east, north, west and south
    WHEN converted to NED yaw
    THEN they are +pi/2, 0, -pi/2 and -pi (wrapped to [-pi, pi)), and back again."""
    assert yaw_enu_to_ned(0.0) == pytest.approx(math.pi / 2)
    assert yaw_enu_to_ned(math.pi / 2) == pytest.approx(0.0)
    assert yaw_enu_to_ned(math.pi) == pytest.approx(-math.pi / 2)
    assert yaw_enu_to_ned(-math.pi / 2) == -math.pi
    assert yaw_ned_to_enu(0.0) == pytest.approx(math.pi / 2)
    assert yaw_ned_to_enu(math.pi / 2) == pytest.approx(0.0)


def test_yaw_round_trip_and_range():
    """GIVEN headings over several turns
    WHEN converted ENU -> NED -> ENU
    THEN each result is in [-pi, pi) and equal to the input modulo 2 pi."""
    yaw = np.linspace(-10.0, 10.0, 401)
    ned = yaw_enu_to_ned(yaw)
    back = yaw_ned_to_enu(ned)
    for arr in (ned, back):
        assert np.all(arr >= -math.pi) and np.all(arr < math.pi)
    assert np.allclose(np.sin(back), np.sin(yaw)) and np.allclose(np.cos(back), np.cos(yaw))
    assert wrap_pi(math.pi) == -math.pi
    assert wrap_pi(-1e-300) < math.pi


# ---------------------------------------------------------------------------------------------------------------
# LocalProjection
# ---------------------------------------------------------------------------------------------------------------


def test_origin_maps_to_home():
    """GIVEN a projection around the PX4 SITL home
    WHEN (0, 0, 0) NED is converted to global, and home to local
    THEN home comes back exactly, and home is (0, 0, 0)."""
    proj = LocalProjection(*HOME)
    assert proj.to_global(0.0, 0.0, 0.0) == HOME
    assert proj.to_local(*HOME) == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
    assert proj.home == HOME


def test_one_degree_latitude_is_111195_m_north():
    """GIVEN a projection at latitude 47 deg
    WHEN a point 1 deg further north at the same longitude is projected
    THEN it is ~111195 m north (R pi / 180), 0 east."""
    proj = LocalProjection(47.0, 8.0, 400.0)
    north, east, down = proj.to_local(48.0, 8.0, 400.0)
    assert north == pytest.approx(CONSTANTS_RADIUS_OF_EARTH * math.pi / 180.0, abs=1e-6)
    assert north == pytest.approx(111195.0, abs=0.5)
    assert east == pytest.approx(0.0, abs=1e-9)
    assert down == 0.0


def test_east_offset_shrinks_with_cos_latitude():
    """GIVEN projections at the equator and at latitude 47 deg
    WHEN a small longitude step (1e-4 deg) is projected
    THEN the east distance at 47 deg is cos(47 deg) times the equatorial one, and north stays ~0."""
    dlon = 1e-4
    east_eq = LocalProjection(0.0, 8.0, 0.0).to_local(0.0, 8.0 + dlon, 0.0)[1]
    north_47, east_47, _ = LocalProjection(47.0, 8.0, 0.0).to_local(47.0, 8.0 + dlon, 0.0)
    assert east_eq == pytest.approx(CONSTANTS_RADIUS_OF_EARTH * math.radians(dlon), rel=1e-9)
    assert east_47 == pytest.approx(east_eq * math.cos(math.radians(47.0)), rel=1e-7)
    assert abs(north_47) < 1e-3


def test_altitude_is_amsl_and_down_is_home_minus_alt():
    """GIVEN home at 488 m AMSL
    WHEN a point 10 m above home is projected, and down = -10 m reprojected
    THEN down = -10 m and alt = 498 m AMSL."""
    proj = LocalProjection(*HOME)
    assert proj.to_local(HOME[0], HOME[1], HOME[2] + 10.0)[2] == pytest.approx(-10.0)
    assert proj.to_global(0.0, 0.0, -10.0)[2] == pytest.approx(HOME[2] + 10.0)


@pytest.mark.parametrize(
    "home", [HOME, (0.0, 0.0, 0.0), (-33.9, 151.2, 5.0), (89.0, 179.99, 100.0), (-60.0, -180.0, 0.0)]
)
def test_projection_round_trip_below_one_mm_over_10_km(home):
    """GIVEN random NED offsets within 10 km of several homes (including near the pole and the date line)
    WHEN converted to global and back
    THEN the offsets come back within 1 mm, and longitudes stay in [-180, 180)."""
    proj = LocalProjection(*home)
    rng = np.random.default_rng(RNG_SEED + 4)
    for _ in range(200):
        r = rng.uniform(0.0, 10_000.0)
        bearing = rng.uniform(-math.pi, math.pi)
        ned = (r * math.cos(bearing), r * math.sin(bearing), rng.uniform(-500.0, 50.0))
        lat, lon, alt = proj.to_global(*ned)
        assert -180.0 <= lon < 180.0
        assert proj.to_local(lat, lon, alt) == pytest.approx(ned, abs=1e-3)


def test_projection_is_equidistant():
    """GIVEN a point 5 km from home on a 30 deg bearing
    WHEN reprojected to global
    THEN its great-circle (haversine) distance from home is 5 km: the projection keeps distances from home."""
    proj = LocalProjection(*HOME)
    lat, lon, _ = proj.to_global(5000.0 * math.cos(math.radians(30)), 5000.0 * math.sin(math.radians(30)), 0.0)
    p1, p2 = math.radians(HOME[0]), math.radians(lat)
    dp, dl = p2 - p1, math.radians(lon - HOME[1])
    a = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    assert 2 * CONSTANTS_RADIUS_OF_EARTH * math.asin(math.sqrt(a)) == pytest.approx(5000.0, abs=1e-6)


def test_projection_accepts_arrays():
    """GIVEN arrays of NED offsets
    WHEN converted to global and back
    THEN arrays come back and match the scalar results."""
    proj = LocalProjection(*HOME)
    n = np.array([0.0, 100.0, -2500.0])
    e = np.array([0.0, -40.0, 7000.0])
    d = np.array([0.0, -10.0, 3.0])
    lat, lon, alt = proj.to_global(n, e, d)
    assert lat.shape == (3,)
    assert (lat[2], lon[2], alt[2]) == pytest.approx(proj.to_global(-2500.0, 7000.0, 3.0), abs=1e-12)
    n2, e2, d2 = proj.to_local(lat, lon, alt)
    assert np.allclose(n2, n, atol=1e-6) and np.allclose(e2, e, atol=1e-6) and np.allclose(d2, d)


def test_int_helpers_round_to_nearest():
    """GIVEN a projection and a local point
    WHEN converted with to_global_int
    THEN the ints are the float results times 1e7 / 1e3 rounded to nearest, and to_local_int inverts within 2 cm."""
    proj = LocalProjection(*HOME)
    ned = (123.456, -789.012, -34.5678)
    lat, lon, alt = proj.to_global(*ned)
    lat_e7, lon_e7, alt_mm = proj.to_global_int(*ned)
    assert all(isinstance(x, int) for x in (lat_e7, lon_e7, alt_mm))
    assert abs(lat_e7 - lat * 1e7) <= 0.5 and abs(lon_e7 - lon * 1e7) <= 0.5
    assert alt_mm == 522568  # 488 + 34.5678 m = 522.5678 m -> 522568 mm (not truncated to 522567)
    assert proj.to_global_int(0.0, 0.0, 0.0) == (473977420, 85455940, 488000)
    # 1e-7 deg of latitude is ~1.1 cm, so quantisation costs at most ~1 cm per axis
    assert proj.to_local_int(lat_e7, lon_e7, alt_mm) == pytest.approx(ned, abs=0.02)


def test_int_helpers_round_halves_away_from_zero():
    """GIVEN a home at altitude 0 and points whose altitudes are exact half millimetres (+-2.5 mm)
    WHEN converted with to_global_int
    THEN halves round away from zero (3 and -3), not to even as Python's round() would (2 and -2)."""
    proj = LocalProjection(0.0, 0.0, 0.0)
    assert proj.to_global_int(0.0, 0.0, -0.0025)[2] == 3
    assert proj.to_global_int(0.0, 0.0, 0.0025)[2] == -3
    assert proj.to_global_int(0.0, 0.0, 0.0014)[2] == -1
    # south-west of (0, 0): negative lat/lon ints round to nearest too
    lat_e7, lon_e7, _ = proj.to_global_int(-1000.0, -1000.0, 0.0)
    lat, lon, _ = proj.to_global(-1000.0, -1000.0, 0.0)
    assert lat_e7 < 0 and lon_e7 < 0
    assert abs(lat_e7 - lat * 1e7) <= 0.5 and abs(lon_e7 - lon * 1e7) <= 0.5


@pytest.mark.parametrize(
    "home",
    [
        (90.0001, 0.0, 0.0),
        (-91.0, 0.0, 0.0),
        (0.0, 180.5, 0.0),
        (0.0, -181.0, 0.0),
        (math.nan, 0.0, 0.0),
        (0.0, math.inf, 0.0),
        (0.0, 0.0, math.nan),
    ],
)
def test_invalid_home_raises(home):
    """GIVEN a home that is non-finite or outside |lat| <= 90, |lon| <= 180
    WHEN a LocalProjection is constructed
    THEN ValueError is raised."""
    with pytest.raises(ValueError):
        LocalProjection(*home)


def test_boundary_homes_are_valid():
    """GIVEN homes exactly on the limits (lat +-90, lon +-180)
    WHEN constructed
    THEN no error, and the origin maps back to home."""
    for home in ((90.0, 0.0, 0.0), (-90.0, 180.0, 0.0), (0.0, -180.0, 0.0)):
        proj = LocalProjection(*home)
        assert proj.to_global(0.0, 0.0, 0.0)[0] == home[0]


# ---------------------------------------------------------------------------------------------------------------
# Global targets of commands and setpoints (issue 15)
# ---------------------------------------------------------------------------------------------------------------

_ZURICH = frames.LocalProjection(47.397742, 8.545594, 488.0)


@pytest.mark.parametrize("frame", [frames.MAV_FRAME_GLOBAL, frames.MAV_FRAME_GLOBAL_INT,
                                   frames.MAV_FRAME_GLOBAL_RELATIVE_ALT, frames.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT])
def test_global_command_round_trips_through_every_global_frame(frame):
    """GIVEN a world z-up point and a home 3 m up WHEN it goes to (lat_e7, lon_e7, alt) and back through
    global_command_to_enu in frame (alt AMSL, or above home in the relative frames) THEN it comes back within the
    1e-7 deg rounding (~1 cm) horizontally and exactly vertically."""
    point_enu_m = np.array([-12.5, 30.25, 7.5])
    home_enu_m = np.array([1.0, 2.0, 3.0])
    lat_e7, lon_e7, alt_amsl_m = frames.global_position_of_enu(_ZURICH, point_enu_m)
    relative = frames.global_frame_altitude(frame) == frames.ALT_RELATIVE
    alt_m = alt_amsl_m - (_ZURICH.alt0_m + home_enu_m[2]) if relative else alt_amsl_m
    back = frames.global_command_to_enu(_ZURICH, frame, lat_e7, lon_e7, alt_m, np.zeros(3), home_enu_m)
    assert np.allclose(back[:2], point_enu_m[:2], atol=0.012)
    assert back[2] == pytest.approx(point_enu_m[2], abs=1e-9)


def test_global_command_unset_fields_keep_the_current_position():
    """GIVEN the vehicle at a world point WHEN lat / lon are INT32_MAX (or NaN) and the altitude NaN THEN the target
    is the vehicle's position; with only the altitude given, only z changes."""
    here = np.array([3.0, -4.0, 6.0])
    for unset in (frames.INT32_UNSET, math.nan):
        same = frames.global_command_to_enu(_ZURICH, frames.MAV_FRAME_GLOBAL_INT, unset, unset, math.nan, here,
                                            np.zeros(3))
        assert np.array_equal(same, here)
    up = frames.global_command_to_enu(_ZURICH, frames.MAV_FRAME_GLOBAL_RELATIVE_ALT, frames.INT32_UNSET,
                                      frames.INT32_UNSET, 9.0, here, np.zeros(3))
    assert np.array_equal(up, [3.0, -4.0, 9.0])


@pytest.mark.parametrize("frame, lat_e7, lon_e7, alt_m", [
    (frames.MAV_FRAME_GLOBAL_TERRAIN_ALT, 473977420, 85455940, 5.0),
    (frames.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT, 473977420, 85455940, 5.0),
    (1, 473977420, 85455940, 5.0),  # MAV_FRAME_LOCAL_NED: not global
    (frames.MAV_FRAME_GLOBAL, 950_000_000, 85455940, 5.0),
    (frames.MAV_FRAME_GLOBAL, 473977420, -1_900_000_000, 5.0),
    (frames.MAV_FRAME_GLOBAL, 473977420, frames.INT32_UNSET, 5.0),
    (frames.MAV_FRAME_GLOBAL, 473977420, 85455940, math.inf),
])
def test_global_command_refuses_unusable_targets(frame, lat_e7, lon_e7, alt_m):
    """GIVEN a terrain or non-global frame, a latitude / longitude out of range, half a position or an infinite
    altitude WHEN converted THEN GlobalTargetError."""
    with pytest.raises(frames.GlobalTargetError):
        frames.global_command_to_enu(_ZURICH, frame, lat_e7, lon_e7, alt_m, np.zeros(3), np.zeros(3))
