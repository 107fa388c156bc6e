"""Contract tests of every inner loop's attitude-reference path (``attitude_law``, issue 15), offline.

Like the contract part of tests/test_controllers.py, these run on each module `controller_modules()` finds (and
on the template), so a new controller is checked without editing this file.
"""

from __future__ import annotations

import importlib
import math

import numpy as np
import pytest

from flightstack.attitude_step import offline_roll_step, step_figures
from flightstack.control import GAIN_SETS, Controller, controller_modules, make_controller
from flightstack.reference.layout import A_BODY_RATE, A_EULER, A_RATE_ONLY, A_SIZE, A_THRUST
from sitl import Quadrotor, QuadrotorParams
from sitl.dynamics import O_SIZE, initial_state

MODULES = controller_modules()
CASES = [(name, gains) for name in MODULES for gains in GAIN_SETS]
#: The commanded roll step (deg) and the band it must be held in 1 s later (deg), as the issue asks.
ROLL_STEP_DEG = 10.0
ROLL_BAND_DEG = 1.5


def test_every_controller_module_and_the_template_declare_the_attitude_path():
    """GIVEN every controller module found and the template WHEN their interface is read THEN each has
    attitude_law, attitude_torques and rate_torques beside law (a module without them fails here)."""
    modules = dict(MODULES, template=importlib.import_module("flightstack.control.template"))
    assert set(MODULES) == {"pd", "smc", "bsc"}
    for name, module in modules.items():
        for fn in ("law", "attitude_law", "attitude_torques", "rate_torques"):
            assert callable(getattr(module, fn, None)), f"{name} lacks {fn}"


@pytest.mark.parametrize("name", [*MODULES, "template"])
def test_level_attitude_with_hover_thrust_commands_weight_and_no_torque(name):
    """GIVEN a level vehicle at rest WHEN the attitude path is asked for level attitude and the hover thrust
    THEN it commands exactly that thrust (N) and no torque."""
    module = importlib.import_module("flightstack.control.template") if name == "template" else MODULES[name]
    ctrl = Controller(module, "seed")
    aref = np.zeros(A_SIZE)
    aref[A_THRUST] = QuadrotorParams().hover_thrust_n
    cmd = ctrl.update_attitude(np.zeros(O_SIZE), aref, 1e-3)
    assert cmd[0] == pytest.approx(QuadrotorParams().hover_thrust_n)
    assert np.allclose(cmd[1:], 0.0, atol=1e-12)


@pytest.mark.parametrize("name,gains", CASES)
def test_attitude_path_holds_a_10_deg_roll_after_1_s(name, gains):
    """GIVEN a hovering vehicle WHEN its attitude path is asked for 10 deg of roll (NED/FRD) THEN 1 s later and
    until 2 s the roll is within 1.5 deg of it, and the step settles (within 5 %) before 1 s."""
    t, roll_deg = offline_roll_step(name, gains, ROLL_STEP_DEG, duration_s=2.0)
    after = t >= 1.0
    assert np.all(np.abs(roll_deg[after] - ROLL_STEP_DEG) <= ROLL_BAND_DEG), roll_deg[after].min()
    figures = step_figures(t, roll_deg, ROLL_STEP_DEG)
    assert figures.settling_s < 1.0, figures


@pytest.mark.parametrize("name,gains", CASES)
def test_rate_path_holds_the_commanded_body_rate(name, gains):
    """GIVEN a hovering vehicle WHEN the rate path (A_RATE_ONLY) is asked for body rates (0, 0, 1) rad/s (a
    yaw turn, FLU) THEN from 0.5 s to 1.5 s the yaw rate is within 5 % of 1 rad/s and roll / pitch rates stay
    under 0.05 rad/s."""
    quad = Quadrotor(state=initial_state(position_m=(0.0, 0.0, 10.0)))
    ctrl = make_controller(name, gains)
    aref = np.zeros(A_SIZE)
    aref[A_RATE_ONLY] = 1.0
    aref[A_BODY_RATE:A_BODY_RATE + 3] = (0.0, 0.0, 1.0)
    aref[A_THRUST] = QuadrotorParams().hover_thrust_n
    rates = []
    for k in range(1500):
        cmd = ctrl.update_attitude(quad.observation(), aref, quad.dt_s)
        quad.step(cmd[0], cmd[1:])
        if k >= 500:
            rates.append(np.array(quad.omega_rad_s))
    rates = np.array(rates)
    assert np.all(np.abs(rates[:, 2] - 1.0) < 0.05), (rates[:, 2].min(), rates[:, 2].max())
    assert np.all(np.abs(rates[:, :2]) < 0.05)


@pytest.mark.parametrize("name", list(MODULES))
def test_attitude_path_uses_the_controllers_own_gains(name):
    """GIVEN the same tilted state WHEN the seed and the tuned gains' attitude paths are asked for level attitude
    THEN the torques differ (each law reads its own gain vector, nothing shared or hard-coded)."""
    obs = np.zeros(O_SIZE)
    obs[6] = math.radians(5.0)  # O_EULER: phi
    aref = np.zeros(A_SIZE)
    aref[A_EULER + 2] = 0.0
    seed = make_controller(name, "seed").update_attitude(obs, aref, 1e-3)
    tuned = make_controller(name, "tuned").update_attitude(obs, aref, 1e-3)
    assert seed[1] < 0 and tuned[1] < 0  # both roll back towards level
    if name != "bsc":  # bsc's seed and tuned attitude gains c1..c6 are the same (100)
        assert seed[1] != pytest.approx(tuned[1])
