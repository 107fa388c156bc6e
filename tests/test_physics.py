"""Physical behaviour of the simulated quadrotor (sitl.dynamics, sitl.quadrotor): equilibria, conservation
laws, the RK4 order, ground contact, actuator limits and drag against the wind.

Every test is written GIVEN / WHEN / THEN and asserts a physical quantity, so it fails if the physics breaks.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from sitl import Quadrotor, QuadrotorParams, WindField
from sitl.dynamics import (
    O_EULER,
    O_EULER_RATE,
    O_OMEGA,
    X_OMEGA,
    X_POS,
    X_QUAT,
    X_SIZE,
    X_VEL,
    clip_command,
    derivative,
    initial_state,
    rk4_step,
)
from sitl.rotation import euler_rates_from_body, quat_to_euler_zxy, quat_to_rotmat

PARAMS = QuadrotorParams()
M = PARAMS.mass_kg
G = PARAMS.gravity_m_s2
K_DRAG = PARAMS.drag_n_s_per_m
INERTIA = PARAMS.inertia
INERTIA_INV = np.linalg.inv(INERTIA)
ZERO_TORQUE = (0.0, 0.0, 0.0)


def _rotmat(quat_wxyz: np.ndarray) -> np.ndarray:
    out = np.zeros((3, 3))
    quat_to_rotmat(*[float(c) for c in quat_wxyz], out)
    return out


def _deriv(x: np.ndarray, cmd, t: float = 0.0, params: QuadrotorParams = PARAMS,
           wind: WindField | None = None) -> np.ndarray:
    dx = np.zeros(X_SIZE)
    w = (wind or WindField.none()).packed()
    derivative(np.asarray(x, dtype=float), np.asarray(cmd, dtype=float), t, w, params.packed(), dx)
    return dx


def _tumbler(omega=(0.3, -0.2, 2.0), euler=(0.2, 0.3, 0.1), params: QuadrotorParams = PARAMS) -> Quadrotor:
    """A vehicle far above the ground (angular dynamics do not feel gravity), spinning torque-free."""
    state = initial_state(position_m=(0.0, 0.0, 1.0e5), euler_zxy_rad=euler, omega_rad_s=omega)
    return Quadrotor(params=params, state=state)


# ----------------------------------------------------------------------------------------------- 1. hover


def test_hover_equilibrium_holds_for_ten_seconds():
    """GIVEN the vehicle level and at rest at z = 1 m, drag on, no wind
    WHEN u1 = m g and u2 = 0 are applied for 10 s at 1 kHz
    THEN the position stays within 1e-9 m of the start and the vehicle stays at rest and level."""
    quad = Quadrotor(state=initial_state(position_m=(0.0, 0.0, 1.0)))
    start = quad.position_m
    max_dev = 0.0
    for _ in range(10_000):
        quad.step(PARAMS.hover_thrust_n, ZERO_TORQUE)
        max_dev = max(max_dev, float(np.max(np.abs(quad.position_m - start))))
    assert quad.time_s == pytest.approx(10.0)
    assert max_dev < 1e-9
    assert np.max(np.abs(quad.velocity_m_s)) < 1e-9
    assert np.allclose(quad.quaternion_wxyz, [1.0, 0.0, 0.0, 0.0], atol=1e-15)
    assert np.all(quad.omega_rad_s == 0.0)


# ------------------------------------------------------------------------------------------- 2. free fall


def test_free_fall_without_drag_follows_parabola():
    """GIVEN drag off, the vehicle level and at rest at z = 100 m
    WHEN u1 = 0 for 3 s at 1 kHz
    THEN z(t) = 100 - g t^2 / 2 and v_z(t) = -g t at every step, with no horizontal motion."""
    params = QuadrotorParams(drag_n_s_per_m=0.0)
    quad = Quadrotor(params=params, state=initial_state(position_m=(0.0, 0.0, 100.0)))
    for _ in range(3000):
        quad.step(0.0, ZERO_TORQUE)
        t = quad.time_s
        z_expected = 100.0 - 0.5 * G * t * t
        assert quad.position_m[2] == pytest.approx(z_expected, rel=1e-9)
        assert quad.velocity_m_s[2] == pytest.approx(-G * t, rel=1e-9)
    assert quad.time_s == pytest.approx(3.0)
    assert quad.position_m[2] == pytest.approx(100.0 - 0.5 * G * 9.0, rel=1e-9)
    assert np.all(quad.position_m[:2] == 0.0) and np.all(quad.velocity_m_s[:2] == 0.0)


# ------------------------------------------------------------------------ 3. torque through full inertia


def test_body_x_torque_accelerates_body_z_through_ixz():
    """GIVEN the vehicle at rest (so the gyroscopic term vanishes)
    WHEN a pure body-x torque tau_x is applied
    THEN the angular acceleration is I^-1 (tau_x, 0, 0): its body-z component is (I^-1)[2,0] tau_x, which is
    nonzero and of opposite sign to tau_x because Ixz > 0, and the body-y component is zero."""
    tau_x = 0.01
    x = initial_state(position_m=(0.0, 0.0, 10.0))
    dx = _deriv(x, (0.0, tau_x, 0.0, 0.0))
    alpha = dx[X_OMEGA:X_OMEGA + 3]
    expected = INERTIA_INV @ np.array([tau_x, 0.0, 0.0])
    assert np.allclose(alpha, expected, rtol=1e-12, atol=0.0)
    # the Ixz coupling: alpha_z = -Ixz / (Ixx Izz - Ixz^2) tau_x, about 2.7 % of alpha_x here
    ixx, ixz, izz = INERTIA[0, 0], INERTIA[0, 2], INERTIA[2, 2]
    alpha_z = -ixz / (ixx * izz - ixz * ixz) * tau_x
    assert alpha[2] == pytest.approx(alpha_z, rel=1e-12)
    assert alpha[2] < 0.0 < alpha[0]
    assert abs(alpha[2]) > 1e-3 * abs(alpha[0])
    assert alpha[1] == 0.0
    # a diagonal-inertia model would predict tau_x / Ixx: the coupling also changes the x response
    assert alpha[0] != pytest.approx(tau_x / ixx, rel=1e-6)


def test_body_x_torque_short_step_gives_inverse_inertia_times_torque_dt():
    """GIVEN the vehicle at rest high in the air
    WHEN a pure body-x torque is held for one 1 ms step
    THEN the body rates are I^-1 tau dt (the gyroscopic correction is O(dt^3)), including the body-z rate."""
    tau = np.array([0.02, 0.0, 0.0])
    quad = Quadrotor(state=initial_state(position_m=(0.0, 0.0, 10.0)))
    quad.step(PARAMS.hover_thrust_n, tau)
    expected = INERTIA_INV @ tau * quad.dt_s
    omega = quad.omega_rad_s
    # the gyroscopic term only enters at O(dt^3): a relative 1e-6 of the rate
    assert np.allclose(omega, expected, rtol=1e-6, atol=1e-6 * float(np.linalg.norm(expected)))
    assert omega[2] < 0.0 and omega[2] == pytest.approx(INERTIA_INV[2, 0] * tau[0] * quad.dt_s, rel=1e-6)


# ------------------------------------------------------------------------- 4. angular momentum, energy


def test_torque_free_tumble_conserves_world_angular_momentum_and_energy():
    """GIVEN the vehicle spinning at body rates (0.3, -0.2, 2.0) rad/s, far above the ground, u1 = 0
    WHEN it tumbles torque-free for 10 s at 1 kHz
    THEN the world-frame angular momentum R I w and the rotational kinetic energy w.I w / 2 stay constant to
    1e-9 relative, while the body rates themselves change (the motion is a genuine tumble)."""
    quad = _tumbler()

    def momentum_energy(q: Quadrotor) -> tuple[np.ndarray, float]:
        w = q.omega_rad_s
        return _rotmat(q.quaternion_wxyz) @ INERTIA @ w, 0.5 * float(w @ INERTIA @ w)

    l0, e0 = momentum_energy(quad)
    w0 = quad.omega_rad_s
    worst_l = worst_e = 0.0
    for _ in range(10_000):
        quad.step(0.0, ZERO_TORQUE)
        l_now, e_now = momentum_energy(quad)
        worst_l = max(worst_l, float(np.linalg.norm(l_now - l0) / np.linalg.norm(l0)))
        worst_e = max(worst_e, abs(e_now - e0) / e0)
    assert worst_l < 1e-9
    assert worst_e < 1e-9
    assert np.linalg.norm(quad.omega_rad_s - w0) > 1e-2  # body rates precess: not a trivial steady spin


# ------------------------------------------------------------------------------------- 5. orthonormality


def test_rotation_stays_orthonormal_after_long_tumble():
    """GIVEN a fast asymmetric tumble at (3, -2, 5) rad/s
    WHEN it is integrated for 60 s at 1 kHz
    THEN the quaternion has unit norm and its rotation matrix satisfies R^T R = I and det R = 1 to 1e-12."""
    quad = _tumbler(omega=(3.0, -2.0, 5.0))
    for _ in range(60_000):
        quad.step(0.0, ZERO_TORQUE)
    q = quad.quaternion_wxyz
    rot = _rotmat(q)
    assert abs(np.linalg.norm(q) - 1.0) < 1e-12
    assert np.max(np.abs(rot.T @ rot - np.eye(3))) < 1e-12
    assert abs(np.linalg.det(rot) - 1.0) < 1e-12
    assert not np.allclose(rot, np.eye(3), atol=1e-2)  # it did rotate


# --------------------------------------------------------------------------------- 6. Euler-rate map


def test_euler_rate_map_matches_finite_differences_of_attitude():
    """GIVEN a torque-free tumble from Euler angles (0.2, 0.3, 0.1) rad at body rates (0.3, -0.2, 2.0) rad/s
    (|phi| stays below ~32 deg, far from the ZXY gimbal lock)
    WHEN the ZXY Euler angles are sampled every h = 1 ms
    THEN their central differences equal euler_rates_from_body(phi, theta, p, q, r) at the middle sample,
    and the observation reports the same rates."""
    quad = _tumbler()
    h = quad.dt_s
    n = 5000
    euler = np.zeros((n, 3))
    rates = np.zeros((n, 3))
    observed = np.zeros((n, 3))
    for i in range(n):
        obs = quad.observation()
        euler[i] = quat_to_euler_zxy(*[float(c) for c in quad.quaternion_wxyz])
        phi, theta = euler[i, 0], euler[i, 1]
        p, q, r = obs[O_OMEGA:O_OMEGA + 3]
        rates[i] = euler_rates_from_body(phi, theta, p, q, r)
        observed[i] = obs[O_EULER_RATE:O_EULER_RATE + 3]
        assert np.allclose(obs[O_EULER:O_EULER + 3], euler[i])
        quad.step(0.0, ZERO_TORQUE)
    assert np.max(np.abs(euler[:, 0])) < math.radians(45.0)
    unwrapped = np.unwrap(euler, axis=0)
    central = (unwrapped[2:] - unwrapped[:-2]) / (2.0 * h)
    assert np.max(np.abs(central - rates[1:-1])) < 1e-5
    assert np.max(np.abs(rates)) > 1.0  # the check is not vacuous
    assert np.allclose(observed, rates, rtol=0.0, atol=1e-14)


# ----------------------------------------------------------------------------------------- 7. RK4 order


def _rk4_error_ratio(x0: np.ndarray, cmd: np.ndarray, t_end: float, dt: float, params: QuadrotorParams,
                     wind: WindField) -> tuple[float, float]:
    p = params.packed()
    w = wind.packed()

    def f(t, x):
        dx = np.zeros(X_SIZE)
        derivative(x, cmd, t, w, p, dx)
        return dx

    ref = solve_ivp(f, (0.0, t_end), x0, method="DOP853", rtol=1e-13, atol=1e-13).y[:, -1]

    def run(step: float) -> np.ndarray:
        x = x0.copy()
        work = np.zeros((5, X_SIZE))
        for k in range(int(round(t_end / step))):
            rk4_step(x, cmd, k * step, step, w, p, work)
        return x

    e_coarse = float(np.linalg.norm(run(dt) - ref))
    e_fine = float(np.linalg.norm(run(dt / 2) - ref))
    return e_coarse, e_fine


def test_halving_the_step_cuts_rk4_error_sixteenfold_rotational_and_translational():
    """GIVEN a nonlinear tumble at (3, -2, 5) rad/s with hover thrust, drag on and an initial velocity, so
    the translational motion is coupled to the attitude through R e3 u1, far above the ground
    WHEN it is integrated for 2 s by RK4 at dt = 10 ms and dt = 5 ms and compared with a tight DOP853
    solution of the same derivative kernel
    THEN the error ratio is about 2^4 = 16 (between 12 and 20): the integrator is fourth order."""
    x0 = initial_state((0.0, 0.0, 1000.0), (1.0, -0.5, 0.2), (0.3, -0.2, 0.5), (3.0, -2.0, 5.0))
    cmd = np.array([PARAMS.hover_thrust_n, 0.0, 0.0, 0.0])
    e_coarse, e_fine = _rk4_error_ratio(x0, cmd, 2.0, 0.01, PARAMS, WindField.none())
    assert e_fine > 1e-11  # well above the reference's own error and round-off
    assert 12.0 < e_coarse / e_fine < 20.0


def test_halving_the_step_cuts_rk4_error_sixteenfold_drag_in_wind():
    """GIVEN a tilted vehicle with constant thrust and torques, drag against a constant wind
    WHEN it is integrated for 2 s at dt = 20 ms and 10 ms and compared with a tight DOP853 solution
    THEN the error ratio is between 12 and 20."""
    x0 = initial_state((0.0, 0.0, 1000.0), (0.0, 0.0, 0.0), (0.1, -0.2, 0.3), (0.5, 0.4, -1.0))
    cmd = np.array([1.3 * PARAMS.hover_thrust_n, 2e-4, -1e-4, 3e-5])
    e_coarse, e_fine = _rk4_error_ratio(x0, cmd, 2.0, 0.02, PARAMS, WindField.constant((4.0, -3.0, 1.0)))
    assert e_fine > 1e-11
    assert 12.0 < e_coarse / e_fine < 20.0


# ------------------------------------------------------------------------------------------- 8. ground


def test_dropped_vehicle_never_goes_below_ground_and_comes_to_rest():
    """GIVEN the vehicle tilted (20, -15, 40 deg) and spinning at (1, -2, 0.5) rad/s at z = 2 m, u1 = 0
    WHEN it falls for 3 s at 1 kHz
    THEN z >= 0 at every step, it touches down when the drag-damped fall z(t) = 2 - g tau (t - tau (1 -
    exp(-t / tau))), tau = m / k, reaches 0, and then it rests at z = 0 with zero velocity and zero body
    rates, level, and stays there."""
    state = initial_state(position_m=(0.3, -0.4, 2.0),
                          euler_zxy_rad=(math.radians(20), math.radians(-15), math.radians(40)),
                          omega_rad_s=(1.0, -2.0, 0.5))
    quad = Quadrotor(state=state)
    touchdown_s = None
    for _ in range(3000):
        quad.step(0.0, ZERO_TORQUE)
        z = quad.position_m[2]
        assert z >= 0.0
        if touchdown_s is None and z == 0.0:
            touchdown_s = quad.time_s
    assert touchdown_s is not None
    tau = M / K_DRAG
    t_hit = brentq(lambda t: 2.0 - G * tau * (t - tau * (1.0 - math.exp(-t / tau))), 0.1, 2.0)
    assert t_hit > math.sqrt(2.0 * 2.0 / G)  # drag slows the fall
    assert touchdown_s == pytest.approx(t_hit, abs=1.5e-3)  # within one or two 1 ms steps
    assert quad.position_m[2] == 0.0
    assert np.all(quad.velocity_m_s == 0.0)
    assert np.all(quad.omega_rad_s == 0.0)
    phi, theta, _ = quat_to_euler_zxy(*[float(c) for c in quad.quaternion_wxyz])
    assert abs(phi) < 1e-12 and abs(theta) < 1e-12
    rest = quad.position_m
    for _ in range(500):
        quad.step(0.0, ZERO_TORQUE)
    assert np.array_equal(quad.position_m, rest)


def test_thrust_below_weight_on_ground_stays_put():
    """GIVEN the vehicle at rest on the ground, no wind
    WHEN a thrust of half its weight is applied for 2 s
    THEN it does not move at all."""
    quad = Quadrotor()
    for _ in range(2000):
        quad.step(0.5 * PARAMS.hover_thrust_n, ZERO_TORQUE)
        assert quad.position_m[2] >= 0.0
    assert np.all(quad.position_m == 0.0)
    assert np.all(quad.velocity_m_s == 0.0)


def test_thrust_above_weight_on_ground_lifts_off_as_predicted():
    """GIVEN the vehicle at rest on the ground, level, no wind, drag on
    WHEN a thrust of 1.2 m g is applied for 1 s
    THEN it climbs along m z'' = 0.2 m g - k z': z(t) = a tau (t - tau (1 - exp(-t / tau))), tau = m / k."""
    quad = Quadrotor()
    for _ in range(1000):
        quad.step(1.2 * PARAMS.hover_thrust_n, ZERO_TORQUE)
    a = 0.2 * G
    tau = M / K_DRAG
    t = quad.time_s
    z_expected = a * tau * (t - tau * (1.0 - math.exp(-t / tau)))
    vz_expected = a * tau * (1.0 - math.exp(-t / tau))
    assert quad.position_m[2] == pytest.approx(z_expected, rel=1e-6)
    assert quad.velocity_m_s[2] == pytest.approx(vz_expected, rel=1e-6)
    assert quad.position_m[2] > 0.85


# Regression (found against commit 26371d7, where apply_ground ran only after a full RK4 step, so the position
# and yaw increments of that step survived while the velocities were zeroed): a vehicle resting on the ground
# crept downwind at ~0.7 mm/s in a 5 m/s wind and turned at ~0.07 rad/s under a 0.05 N m yaw torque.
def test_vehicle_resting_on_ground_does_not_slide_in_wind():
    """GIVEN the vehicle at rest on the ground, motors off, in a constant 5 m/s horizontal wind
    WHEN 1 s is simulated
    THEN it stays where it is (resting on the landing gear: no sliding)."""
    quad = Quadrotor(wind=WindField.constant((5.0, 5.0, 0.0)))
    for _ in range(1000):
        quad.step(0.0, ZERO_TORQUE)
    assert np.all(quad.velocity_m_s == 0.0)
    assert np.max(np.abs(quad.position_m)) < 1e-9


def test_vehicle_resting_on_ground_does_not_yaw_under_torque():
    """GIVEN the vehicle at rest on the ground with zero thrust
    WHEN a yaw torque of 0.05 N m is applied for 1 s
    THEN its yaw does not change (resting on the landing gear: no rotation)."""
    quad = Quadrotor()
    for _ in range(1000):
        quad.step(0.0, (0.0, 0.0, 0.05))
    _, _, psi = quat_to_euler_zxy(*[float(c) for c in quad.quaternion_wxyz])
    assert np.all(quad.omega_rad_s == 0.0)
    assert abs(psi) < 1e-9


# ----------------------------------------------------------------------------------- 9. actuator limits


def _clip(u1: float, tau, params: QuadrotorParams = PARAMS) -> tuple[bool, np.ndarray]:
    applied = np.full(4, -123.0)
    clipped = clip_command(float(u1), np.asarray(tau, dtype=float), params.packed(), applied)
    return bool(clipped), applied


def test_clip_command_passes_commands_within_limits_unchanged():
    """GIVEN a thrust and torques inside the actuator envelope
    WHEN clip_command is applied
    THEN they pass unchanged and nothing is reported as clipped."""
    clipped, applied = _clip(1.5, (0.05, -0.099, 0.0))
    assert not clipped
    assert np.array_equal(applied, [1.5, 0.05, -0.099, 0.0])
    clipped, applied = _clip(PARAMS.thrust_max_n, (0.1, -0.1, 0.1))
    assert not clipped  # the limits themselves are allowed
    assert np.array_equal(applied, [PARAMS.thrust_max_n, 0.1, -0.1, 0.1])


@pytest.mark.parametrize(("u1", "expected"), [
    (100.0, PARAMS.thrust_max_n),
    (-1.0, PARAMS.thrust_min_n),
    (math.inf, PARAMS.thrust_max_n),
    (-math.inf, PARAMS.thrust_min_n),
])
def test_clip_command_limits_thrust(u1, expected):
    """GIVEN a thrust outside [thrust_min, thrust_max]
    WHEN clip_command is applied
    THEN the applied thrust is the nearest limit and clipping is reported."""
    clipped, applied = _clip(u1, ZERO_TORQUE)
    assert clipped
    assert applied[0] == expected
    assert np.array_equal(applied[1:], [0.0, 0.0, 0.0])


def test_clip_command_limits_each_torque_axis():
    """GIVEN torques beyond +-torque_max on each axis
    WHEN clip_command is applied
    THEN each is clipped to its own limit with its sign kept, and clipping is reported."""
    params = QuadrotorParams(torque_max_n_m=(0.1, 0.2, 0.05))
    clipped, applied = _clip(1.0, (0.5, -0.3, 0.06), params)
    assert clipped
    assert np.array_equal(applied, [1.0, 0.1, -0.2, 0.05])
    clipped, applied = _clip(1.0, (0.0, 0.0, -1.0), params)
    assert clipped
    assert np.array_equal(applied, [1.0, 0.0, 0.0, -0.05])


def test_clip_command_replaces_nan_with_safe_values():
    """GIVEN a NaN thrust or NaN torques
    WHEN clip_command is applied
    THEN NaN thrust becomes thrust_min and NaN torques become 0, clipping is reported, and no NaN is applied;
    a Quadrotor stepped with NaNs keeps a finite state."""
    params = QuadrotorParams(thrust_min_n=0.3)
    clipped, applied = _clip(math.nan, (0.01, 0.0, 0.0), params)
    assert clipped
    assert np.array_equal(applied, [0.3, 0.01, 0.0, 0.0])
    clipped, applied = _clip(1.0, (math.nan, 0.02, math.nan), params)
    assert clipped
    assert np.array_equal(applied, [1.0, 0.0, 0.02, 0.0])

    quad = Quadrotor(state=initial_state(position_m=(0.0, 0.0, 5.0)))
    assert quad.step(math.nan, (math.nan, math.nan, math.nan)) is True
    assert quad.last_clipped
    assert np.all(np.isfinite(quad.x))
    assert np.all(quad.omega_rad_s == 0.0)
    assert quad.velocity_m_s[2] == pytest.approx(-G * quad.dt_s, rel=1e-3)  # thrust 0: it falls
    assert quad.step(PARAMS.hover_thrust_n, ZERO_TORQUE) is False
    assert not quad.last_clipped


def test_quadrotor_applies_clipped_torque_not_commanded_torque():
    """GIVEN the vehicle at rest in the air
    WHEN a torque 10x beyond the limit is commanded for one step
    THEN the body rates correspond to the limit torque, I^-1 tau_max dt, not to the commanded torque."""
    quad = Quadrotor(state=initial_state(position_m=(0.0, 0.0, 5.0)))
    assert quad.step(PARAMS.hover_thrust_n, (0.0, 1.0, 0.0)) is True
    expected = INERTIA_INV @ np.array([0.0, PARAMS.torque_max_n_m[1], 0.0]) * quad.dt_s
    assert np.allclose(quad.omega_rad_s, expected, rtol=1e-6, atol=1e-6 * float(np.linalg.norm(expected)))


# --------------------------------------------------------------------------------------- 10. drag, wind


def test_drag_acts_against_air_relative_velocity():
    """GIVEN the vehicle level and at rest at hover thrust in a constant wind V_w = (3, -2, 0.5) m/s
    WHEN the derivative is evaluated, and when the vehicle is stepped
    THEN the initial acceleration is k_drag V_w / m (in every axis: thrust cancels gravity); moving with
    the wind gives no drag; and after many time constants m / k_drag the velocity equals the wind."""
    wind_v = np.array([3.0, -2.0, 0.5])
    wind = WindField.constant(tuple(wind_v))
    x0 = initial_state(position_m=(0.0, 0.0, 10.0))
    cmd = (PARAMS.hover_thrust_n, 0.0, 0.0, 0.0)
    acc = _deriv(x0, cmd, wind=wind)[X_VEL:X_VEL + 3]
    assert np.allclose(acc, K_DRAG * wind_v / M, rtol=1e-12, atol=1e-12)
    assert acc[0] > 0 and acc[1] < 0  # pushed downwind

    x_drift = initial_state(position_m=(0.0, 0.0, 10.0), velocity_m_s=tuple(wind_v))
    assert np.allclose(_deriv(x_drift, cmd, wind=wind)[X_VEL:X_VEL + 3], 0.0, atol=1e-12)

    quad = Quadrotor(wind=wind, state=x0)
    tau = M / K_DRAG
    steps_per_tau = round(tau / quad.dt_s)
    for _ in range(steps_per_tau):
        quad.step(PARAMS.hover_thrust_n, ZERO_TORQUE)
    # first-order lag v = V_w (1 - exp(-t / tau))
    assert np.allclose(quad.velocity_m_s, wind_v * (1.0 - math.exp(-quad.time_s / tau)), rtol=1e-9, atol=0)
    for _ in range(60_000 - steps_per_tau):
        quad.step(PARAMS.hover_thrust_n, ZERO_TORQUE)
    assert np.allclose(quad.velocity_m_s[:2], wind_v[:2], rtol=0.0, atol=1e-5)
    assert quad.velocity_m_s[2] == pytest.approx(wind_v[2], abs=1e-5)
    assert np.allclose(quad.quaternion_wxyz, [1.0, 0.0, 0.0, 0.0])  # drag at the CoM: no torque


def test_wind_step_changes_drag_at_step_time():
    """GIVEN the vehicle hovering in the seed's wind step ((5, 5, 5) m/s at 25 s)
    WHEN the derivative is evaluated just before and at the step time
    THEN there is no drag before and k V_w / m after."""
    x0 = initial_state(position_m=(0.0, 0.0, 10.0))
    cmd = (PARAMS.hover_thrust_n, 0.0, 0.0, 0.0)
    wind = WindField.seed_step()
    before = _deriv(x0, cmd, t=24.999, wind=wind)[X_VEL:X_VEL + 3]
    after = _deriv(x0, cmd, t=25.0, wind=wind)[X_VEL:X_VEL + 3]
    assert np.allclose(before, 0.0, atol=1e-12)
    assert np.allclose(after, K_DRAG * 5.0 / M, rtol=1e-12)


def test_derivative_position_rate_is_velocity_and_thrust_along_body_z():
    """GIVEN a state with velocity and a roll of 30 deg, drag off
    WHEN the derivative is evaluated with thrust u1
    THEN r' = v and m r'' = R e3 u1 - m g e3 with R from the quaternion."""
    params = QuadrotorParams(drag_n_s_per_m=0.0)
    x = initial_state((0.0, 0.0, 5.0), (1.0, 2.0, -0.5), (math.radians(30), 0.1, -0.4), (0.1, 0.2, 0.3))
    u1 = 2.0
    dx = _deriv(x, (u1, 0.0, 0.0, 0.0), params=params)
    assert np.array_equal(dx[X_POS:X_POS + 3], x[X_VEL:X_VEL + 3])
    rot = _rotmat(x[X_QUAT:X_QUAT + 4])
    expected = rot[:, 2] * u1 / M - np.array([0.0, 0.0, G])
    assert np.allclose(dx[X_VEL:X_VEL + 3], expected, rtol=1e-12, atol=1e-12)


def test_vehicle_resting_in_wind_lifts_off_and_drifts_downwind():
    """GIVEN the vehicle resting on the ground for 0.5 s in a constant (3, -2, 0) m/s wind
    WHEN the thrust is raised to 1.2 m g for 1 s
    THEN it leaves the ground and starts drifting downwind: the ground hold releases once thrust exceeds
    the weight."""
    quad = Quadrotor(wind=WindField.constant((3.0, -2.0, 0.0)))
    for _ in range(500):
        quad.step(0.0, ZERO_TORQUE)
    assert np.all(quad.position_m == 0.0)
    for _ in range(1000):
        quad.step(1.2 * PARAMS.hover_thrust_n, ZERO_TORQUE)
    v = quad.velocity_m_s
    assert quad.position_m[2] > 0.85
    assert v[0] > 0.0 > v[1]
    tau = M / K_DRAG
    assert v[0] == pytest.approx(3.0 * (1.0 - math.exp(-1.0 / tau)), rel=1e-3)


@pytest.mark.parametrize("start", ["on the ground", "falling from 3 m, tumbling", "on the ground in a wind step"])
def test_n_held_steps_in_one_compiled_call_are_n_single_steps_bit_for_bit(start):
    # GIVEN two identical quadrotors (an idle vehicle's chunk is Quadrotor.step_held)
    from sitl.dynamics import initial_state

    wind = WindField.step((4.0, -2.0, 0.0), 0.0105) if "wind" in start else WindField.none()
    x0 = (initial_state(position_m=(1.0, 2.0, 3.0), euler_zxy_rad=(0.2, -0.1, 0.5), omega_rad_s=(1.0, 0.5, -2.0))
          if "falling" in start else initial_state())
    a, b = Quadrotor(wind=wind, state=x0), Quadrotor(wind=wind, state=x0)
    torque = np.array([1e-4, -2e-4, 0.0])
    # WHEN one steps 10 ticks at a time, three times, and the other one tick at a time
    for _ in range(3):
        a.step_held(0.5, torque, 10)
        for _ in range(10):
            b.step(0.5, torque)
    # THEN the same state, clock and applied command, to the last bit
    assert a.x.tobytes() == b.x.tobytes()
    assert a.clock.ticks == b.clock.ticks == 30
    assert a.applied_thrust_n == b.applied_thrust_n
