"""Contract and behaviour tests for every inner loop found in flightstack.control.

The contract part runs on each module that `controller_modules()` discovers, so a new controller file is
checked without editing this test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.control import GAIN_SETS, controller_module, controller_modules, make_controller
from flightstack.control.common import M_COMMON, attitude_reference, tilt_from_acceleration
from flightstack.metrics import run_metrics
from flightstack.reference.helix import Helix
from flightstack.reference.layout import R_POS, R_SIZE, R_YAW
from flightstack.simulate import ExitStatus, simulate
from sitl import Quadrotor, QuadrotorParams, WindField
from sitl.dynamics import O_EULER, O_EULER_RATE, O_OMEGA, O_POS, O_SIZE, initial_state
from sitl.params import GRAVITY_M_S2

MODULES = controller_modules()
CASES = [(name, gains) for name in MODULES for gains in GAIN_SETS]


def hover_reference(position=(0.0, 0.0, 1.0), yaw=0.0) -> np.ndarray:
    ref = np.zeros(R_SIZE)
    ref[R_POS:R_POS + 3] = position
    ref[R_YAW] = yaw
    return ref


def fly_to(name: str, gains: str, start, target, seconds: float, wind: WindField | None = None):
    """Closed loop through the Python wrappers (Controller.update + Quadrotor.step) to a fixed setpoint."""
    quad = Quadrotor(wind=wind, state=initial_state(position_m=start))
    ctrl = make_controller(name, gains)
    ref = hover_reference(target)
    errors = []
    for _ in range(int(seconds / quad.dt_s)):
        cmd = ctrl.update(quad.observation(), ref, quad.dt_s)
        quad.step(cmd[0], cmd[1:])
        errors.append(np.linalg.norm(quad.position_m - np.asarray(target)))
    return quad, np.array(errors)


def test_the_three_seed_controllers_are_found_by_name():
    assert list(MODULES) == ["pd", "smc", "bsc"]
    with pytest.raises(ValueError, match="unknown controller"):
        controller_module("lqr")


@pytest.mark.parametrize("name", list(MODULES))
def test_contract_module_declares_interface(name):
    module = MODULES[name]
    assert module.NAME == name and module.TITLE
    assert module.MEMORY_SIZE >= M_COMMON
    for gain_set in GAIN_SETS:
        values = module.GAINS.values(gain_set)
        packed = module.GAINS.pack(values)
        assert packed.shape == (len(module.GAINS),) and np.all(np.isfinite(packed))
    for g in module.GAINS.gains:
        assert g.unit and g.description and g.minimum <= g.seed <= g.maximum and g.minimum <= g.tuned <= g.maximum


@pytest.mark.parametrize("name", list(MODULES))
def test_contract_rejects_bad_gains(name):
    table = MODULES[name].GAINS
    values = table.values("seed")
    first = table.gains[0].name
    with pytest.raises(ValueError):
        table.pack({**values, first: math.nan})
    with pytest.raises(ValueError):
        table.pack({k: v for k, v in values.items() if k != first})
    with pytest.raises(ValueError):
        table.values("best")


@pytest.mark.parametrize("name,gains", CASES)
def test_contract_hover_command_is_weight_and_no_torque(name, gains):
    # GIVEN the vehicle level and at rest exactly at a hover setpoint
    ctrl = make_controller(name, gains)
    quad = Quadrotor(state=initial_state(position_m=(0.0, 0.0, 1.0)))
    # WHEN the law is asked for a command
    cmd = ctrl.update(quad.observation(), hover_reference(), 1e-3)
    # THEN it asks for the weight and no torque
    assert cmd[0] == pytest.approx(0.18 * GRAVITY_M_S2, rel=1e-9)
    assert np.allclose(cmd[1:], 0.0, atol=1e-12)


@pytest.mark.parametrize("name,gains", CASES)
def test_contract_every_controller_hovers_and_recovers_an_offset(name, gains):
    # GIVEN a vehicle 0.3 m beside and 0.2 m below its setpoint
    start, target = (0.3, -0.3, 0.8), (0.0, 0.0, 1.0)
    # WHEN it flies 15 s with the controller
    quad, errors = fly_to(name, gains, start, target, 15.0)
    # THEN it converges and then holds the setpoint
    assert errors[-1] < 0.02
    assert errors[-2000:].max() < 0.02
    assert np.all(np.isfinite(quad.x))


@pytest.mark.parametrize("name,gains", CASES)
def test_contract_output_is_finite_for_tilted_spinning_state(name, gains):
    ctrl = make_controller(name, gains)
    obs = Quadrotor(state=initial_state(position_m=(1.0, 2.0, 3.0), velocity_m_s=(1.0, -1.0, 0.5),
                                        euler_zxy_rad=(0.4, -0.3, 2.0), omega_rad_s=(1.0, -2.0, 0.5))
                    ).observation()
    for _ in range(5):
        cmd = ctrl.update(obs, hover_reference(), 1e-3)
    assert np.all(np.isfinite(cmd))


@pytest.fixture(scope="module")
def helix_runs():
    """Every controller x gain set x {calm, seed wind} over the default helix (12 batch runs)."""
    runs = {}
    for name, gains in CASES:
        for windy in (False, True):
            wind = WindField.seed_step() if windy else None
            result = simulate(name, gains, wind=wind)
            runs[(name, gains, windy)] = (result, run_metrics(result, 25.0 if windy else None))
    return runs


@pytest.mark.parametrize("name", list(MODULES))
def test_tuned_tracks_default_helix_without_wind_within_5_mm(helix_runs, name):
    result, m = helix_runs[(name, "tuned", False)]
    assert result.status is ExitStatus.COMPLETE
    assert max(m.max_abs_error_m) <= 0.005
    assert m.max_abs_yaw_error_rad <= 0.005


@pytest.mark.parametrize("name", list(MODULES))
def test_tuned_holds_helix_under_seed_wind_step(helix_runs, name):
    result, m = helix_runs[(name, "tuned", True)]
    assert result.status is ExitStatus.COMPLETE
    assert max(m.max_abs_error_m) <= 0.05
    assert m.max_abs_yaw_error_rad <= 0.05
    assert m.settle_from_s == 30.0
    assert max(m.max_abs_error_after_settle_m) <= 0.01


@pytest.mark.parametrize("name", list(MODULES))
def test_seed_gains_fly_the_helix_and_wind_makes_them_worse(helix_runs, name):
    calm, m_calm = helix_runs[(name, "seed", False)]
    windy, m_wind = helix_runs[(name, "seed", True)]
    assert calm.status is ExitStatus.COMPLETE
    assert max(m_calm.max_abs_error_m) < 0.1  # the thesis reports 0.01 - 0.075 m
    assert max(m_wind.max_abs_error_after_settle_m) > 10 * max(m_calm.max_abs_error_after_settle_m)


def test_seed_smc_chatters_and_boundary_layer_removes_it(helix_runs):
    # GIVEN the seed SMC (sign switching) and the same law with a boundary layer
    _, seed = helix_runs[("smc", "seed", False)]
    table = controller_module("smc").GAINS
    smooth = run_metrics(simulate("smc", {**table.values("seed"), "boundary": 2.0}), None)
    # THEN the boundary layer cuts the torque's total variation by orders of magnitude
    assert seed.torque_variation_n_m_per_s > 100 * smooth.torque_variation_n_m_per_s


def test_wind_step_regression_tuned_smc_reaching_speed():
    """Regression: tuned SMC with k = 55 and a 0.5 rad/s layer reached too slowly and diverged in the wind."""
    table = controller_module("smc").GAINS
    slow = {**table.values("tuned"), "k_phi": 55.0, "k_theta": 55.0, "k_psi": 55.0, "boundary": 0.5}
    slow_metrics = run_metrics(simulate("smc", slow, wind=WindField.seed_step()), 25.0)
    assert slow_metrics.status != "complete" or max(slow_metrics.max_abs_error_m) > 0.05
    tuned = table.values("tuned")
    # reaching speed K / lambda above 1 rad/s
    assert min(tuned["k_phi"], tuned["k_theta"]) / tuned["lambda_phi"] > 1.0


def test_pd_seed_law_is_eq_2_6():
    # GIVEN a tilted, rotating vehicle and the seed PD gains (hover approximations)
    ctrl = make_controller("pd", "seed")
    obs = Quadrotor(state=initial_state(position_m=(0.1, 0.2, 1.0), euler_zxy_rad=(0.05, -0.04, 0.1),
                                        omega_rad_s=(0.2, -0.1, 0.3))).observation()
    ref = hover_reference((0.0, 0.0, 1.0))
    # WHEN the law runs
    cmd = ctrl.update(obs, ref, 1e-3)
    # THEN u1 = m (g + z''_c) and u2 = I [kp (W_c - W) + kd (w_c - w)] with W_c from eq. 2.4
    g = ctrl.gain_values
    acc = np.array([g["kp_x"] * (0 - 0.1) + g["kd_x"] * 0, g["kp_y"] * (0 - 0.2), g["kp_z"] * (1.0 - 1.0)])
    phi_c, theta_c = tilt_from_acceleration(acc[0], acc[1], acc[2], 0.0, GRAVITY_M_S2, False)
    assert phi_c == pytest.approx(-acc[1] / GRAVITY_M_S2) and theta_c == pytest.approx(acc[0] / GRAVITY_M_S2)
    e = np.array([phi_c, theta_c, 0.0]) - obs[O_EULER:O_EULER + 3]
    v = 625.0 * e + 50.0 * (0.0 - obs[O_OMEGA:O_OMEGA + 3])
    assert cmd[0] == pytest.approx(0.18 * (GRAVITY_M_S2 + acc[2]))
    assert np.allclose(cmd[1:], QuadrotorParams().inertia @ v, rtol=1e-9, atol=1e-15)


def test_smc_seed_reaching_condition_s_times_sdot_negative():
    # GIVEN the seed SMC on the roll axis with a diagonal-inertia plant (the law's model), off the surface
    params = QuadrotorParams(inertia_kg_m2=((2.5e-4, 0, 0), (0, 2.32e-4, 0), (0, 0, 3.738e-4)))
    ctrl = make_controller("smc", "seed", model=params)
    lam = ctrl.gain_values["lambda_phi"]
    for phi, p in ((0.1, 0.0), (-0.05, 0.3), (0.02, -1.0)):
        obs = np.zeros(O_SIZE)
        obs[O_POS + 2] = 1.0
        obs[O_EULER] = phi
        obs[O_EULER_RATE] = p
        obs[O_OMEGA] = p
        ctrl.reset()
        # WHEN the law computes the torque (reference: hover, so W_c = 0)
        cmd = ctrl.update(obs, hover_reference(), 1e-3)
        pdot = cmd[1] / 2.5e-4
        s = p + lam * phi
        sdot = pdot + lam * p
        # THEN s' = -K sign(s): the state moves towards the surface
        assert s * sdot < 0
        assert sdot == pytest.approx(-ctrl.gain_values["k_phi"] * np.sign(s), rel=1e-9)


@pytest.mark.parametrize("gains", GAIN_SETS)
def test_backstepping_lyapunov_derivative_is_negative_definite(gains):
    # GIVEN the roll subsystem at a set of errors, with the law's own (diagonal) inertia model
    params = QuadrotorParams(inertia_kg_m2=((2.5e-4, 0, 0), (0, 2.32e-4, 0), (0, 0, 3.738e-4)))
    ctrl = make_controller("bsc", gains, model=params)
    c1, c2 = ctrl.gain_values["c1"], ctrl.gain_values["c2"]
    rng = np.random.default_rng(1)
    for _ in range(20):
        phi, phid = rng.uniform(-0.2, 0.2), rng.uniform(-1.0, 1.0)
        obs = np.zeros(O_SIZE)
        obs[O_POS + 2] = 1.0
        obs[O_EULER] = phi
        obs[O_EULER_RATE] = phid
        obs[O_OMEGA] = phid  # theta = psi' = 0: the body roll rate is the Euler roll rate
        ctrl.reset()
        # WHEN the law computes the roll torque and the plant responds
        cmd = ctrl.update(obs, hover_reference(), 1e-3)
        phidd = cmd[1] / 2.5e-4
        # THEN with z1 = x1c - x1, z2 = x2 - x1c' - c1 z1 (x1c = 0): V' = -c1 z1^2 - c2 z2^2
        z1 = -phi
        z2 = phid - c1 * z1
        z1d = -phid
        z2d = phidd - c1 * z1d
        vdot = z1 * z1d + z2 * z2d
        assert vdot == pytest.approx(-c1 * z1 ** 2 - c2 * z2 ** 2, rel=1e-7, abs=1e-12)
        assert vdot < 0


def test_attitude_reference_derivatives_match_finite_differences_along_helix():
    # GIVEN the helix feed-forward acceleration and its jerk and snap
    helix = Helix()
    out_m, out_0, out_p = np.zeros(9), np.zeros(9), np.zeros(9)
    h = 1e-4
    for t in (2.0, 4.0, 12.0, 33.0):
        for exact in (False, True):
            refs = [helix.evaluate(t + d) for d in (-h, 0.0, h)]
            for ref, out in zip(refs, (out_m, out_0, out_p), strict=True):
                attitude_reference(ref[6:9].copy(), ref, GRAVITY_M_S2, exact, out)
            # THEN the rates and accelerations are the time derivatives of the commanded angles
            assert np.allclose(out_0[3:5], (out_p[0:2] - out_m[0:2]) / (2 * h), atol=1e-7)
            assert np.allclose(out_0[6:8], (out_p[3:5] - out_m[3:5]) / (2 * h), atol=1e-6)


def test_exact_tilt_points_thrust_along_commanded_acceleration():
    from sitl.rotation import euler_zxy_to_rotmat

    rot = np.zeros((3, 3))
    for acc, psi in (((1.0, -2.0, 0.5), 0.3), ((-3.0, 0.4, -1.0), -2.0), ((0.0, 0.0, 0.0), 1.0)):
        phi, theta = tilt_from_acceleration(*acc, psi, GRAVITY_M_S2, True)
        euler_zxy_to_rotmat(phi, theta, psi, rot)
        f = np.array(acc) + [0, 0, GRAVITY_M_S2]
        assert np.allclose(rot[:, 2], f / np.linalg.norm(f), atol=1e-12)


@pytest.mark.parametrize("name", ["pd", "smc", "bsc"])
def test_regression_observer_fed_applied_thrust_not_command_under_saturation(name):
    """Regression (issue 11, outside read): the disturbance observer was fed the thrust commanded before clipping,
    so under saturation it blamed the missing thrust on the wind.
    GIVEN a calm plant whose thrust limit is just above its weight and a reference climbing at 5 m/s^2
    WHEN the tuned loop (observer on) flies it for 1 s in the compiled chunk loop and the thrust saturates
    THEN the observer's vertical disturbance estimate stays near zero (it is calm), not near the clipped-away part
    of the command (about (m (g + 5) - limit) / m = 4.3 m/s^2)."""
    from flightstack.chunk import chunk_runner
    from flightstack.control.common import M_DHAT
    from flightstack.reference.layout import R_ACC, R_JERK, R_SNAP

    module = controller_module(name)
    plant = QuadrotorParams(thrust_max_n=1.05 * 0.18 * GRAVITY_M_S2)
    ctrl = make_controller(name, "tuned", QuadrotorParams())
    x = initial_state(position_m=(0.0, 0.0, 1.0))
    base = np.zeros(R_SIZE)
    base[R_POS + 2] = 1.0
    base[R_ACC + 2] = 5.0
    base[R_JERK:R_JERK + 3] = 0.0
    base[R_SNAP:R_SNAP + 3] = 0.0
    obs = np.zeros(O_SIZE)
    out = np.zeros(4)
    applied = np.zeros(4)
    work = np.zeros((5, x.size))
    done, clipped, _thrust, ok = chunk_runner(module)(
        x, base, 1000, 0.0, 1e-3, ctrl.gains, ctrl.model, plant.packed(), ctrl.mem, WindField.none().packed(), obs,
        out, applied, work)
    assert ok and done == 1000 and clipped
    assert abs(ctrl.mem[M_DHAT + 2]) < 0.5
