"""A roll step on the attitude path, offline (no MAVLink), and the step-response figures of a sampled response.

The offline flight: the plant hovering at rest, level, facing east, and from t = 0 the controller's
``attitude_law`` asked for a roll of ``roll_deg`` (NED/FRD, through ``flightstack.frames``) with the hover thrust,
exactly what an OFFBOARD SET_ATTITUDE_TARGET asks the vehicle for. `step_figures` reads rise time (10-90 %),
overshoot and settling time (within SETTLE_BAND of the step) from any sampled response, so the same figures come
from this simulation and from ATTITUDE telemetry (bench/bench_attitude_step.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flightstack import frames
from flightstack.control import make_controller
from flightstack.reference.layout import A_EULER, A_SIZE, A_THRUST
from sitl import Quadrotor, QuadrotorParams, WindField
from sitl.dynamics import initial_state

#: Settling band: the response stays within this fraction of the step after the settling time.
SETTLE_BAND = 0.05
#: Rise time between these fractions of the step.
RISE_FROM, RISE_TO = 0.1, 0.9
#: The ENU heading the vehicle boots with (east, NED yaw 90 deg).
BOOT_YAW_NED_RAD = math.pi / 2
#: Height of the offline hover the step starts from, m.
START_HEIGHT_M = 10.0


@dataclass(frozen=True)
class StepFigures:
    """Rise time (s, 10-90 %), overshoot (% of the step), settling time (s, SETTLE_BAND), final value (deg)."""

    rise_s: float
    overshoot_pct: float
    settling_s: float
    final_deg: float


def step_figures(t_s: np.ndarray, value_deg: np.ndarray, step_deg: float) -> StepFigures:
    """Figures of a response value_deg(t_s) to a step of step_deg at t = 0 (starting from 0)."""
    t = np.asarray(t_s, dtype=float)
    y = np.asarray(value_deg, dtype=float) / step_deg
    up = t >= 0.0
    t, y = t[up], y[up]
    lo = t[np.argmax(y >= RISE_FROM)] if np.any(y >= RISE_FROM) else math.nan
    hi = t[np.argmax(y >= RISE_TO)] if np.any(y >= RISE_TO) else math.nan
    outside = np.nonzero(np.abs(y - 1.0) > SETTLE_BAND)[0]
    if len(outside) == 0:
        settle = float(t[0])
    elif outside[-1] + 1 < len(t):
        settle = float(t[outside[-1] + 1])
    else:
        settle = math.nan
    return StepFigures(float(hi - lo), float(max(0.0, y.max() - 1.0) * 100.0), settle, float(y[-1] * step_deg))


def offline_roll_step(controller: str, gains: str, roll_deg: float = 10.0, duration_s: float = 2.0,
                      rate_hz: float = 1000.0, thrust_norm: float = 0.5, hover_norm: float = 0.5
                      ) -> tuple[np.ndarray, np.ndarray]:
    """(t s, NED roll deg) of the offline roll step on controller's attitude path with gain set gains."""
    plant = QuadrotorParams()
    quad = Quadrotor(plant, WindField.none(), rate_hz, initial_state(position_m=(0.0, 0.0, START_HEIGHT_M)))
    ctrl = make_controller(controller, gains, plant)
    aref = np.zeros(A_SIZE)
    aref[A_EULER:A_EULER + 3] = frames.euler_zxy_from_euler_ned(math.radians(roll_deg), 0.0, BOOT_YAW_NED_RAD)
    aref[A_THRUST] = thrust_norm * plant.hover_thrust_n / hover_norm
    n = int(round(duration_s * rate_hz))
    t = np.empty(n + 1)
    roll = np.empty(n + 1)
    for k in range(n + 1):
        t[k] = k / rate_hz
        q = frames.quat_enu_flu_to_ned_frd(quad.quaternion_wxyz)
        roll[k] = math.degrees(frames.euler_ned_from_quat(q)[0])
        if k == n:
            break
        cmd = ctrl.update_attitude(quad.observation(), aref, quad.dt_s)
        quad.step(cmd[0], cmd[1:])
    return t, roll
