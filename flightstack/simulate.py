"""Batch flights without MAVLink: one controller over a reference in an explicit fixed-step loop.

The loop (compiled per controller law) runs physics and control at the same rate: each tick it observes,
asks the law for a command, clips it to the actuator limits and advances RK4 by one step. It stops with a
named exit reason (ExitStatus), never by raising.
"""

from __future__ import annotations

import enum
import time
from dataclasses import dataclass

import numpy as np
from numba import njit

from flightstack.control import controller_module
from flightstack.reference.helix import Helix, helix_eval
from flightstack.reference.layout import R_POS, R_SIZE, R_YAW
from sitl.dynamics import (
    O_EULER,
    O_POS,
    O_SIZE,
    X_OMEGA,
    X_POS,
    X_SIZE,
    X_VEL,
    clip_command,
    initial_state,
    observe,
    rk4_step,
)
from sitl.params import QuadrotorParams
from sitl.wind import WindField

#: Leaving this box (m from the reference) or spinning faster than this (rad/s) ends a run as diverged.
ENVELOPE_POSITION_M = 100.0
ENVELOPE_RATE_RAD_S = 200.0


class ExitStatus(enum.IntEnum):
    """Why a batch run ended."""

    COMPLETE = 0
    NONFINITE = 1  # the controller or the physics produced NaN / inf
    DIVERGED = 2  # left the envelope around the reference


@dataclass
class SimResult:
    """Logged samples of one run (every tick, world z-up) and why it ended."""

    controller: str
    gains: str
    status: ExitStatus
    time_s: np.ndarray
    position_m: np.ndarray
    reference_m: np.ndarray
    euler_rad: np.ndarray
    yaw_reference_rad: np.ndarray
    command: np.ndarray  # u1 N, tau N m (as applied, after clipping)
    clipped: np.ndarray
    wall_seconds: float

    @property
    def sim_seconds(self) -> float:
        """Simulated time actually flown, s."""
        return float(self.time_s[-1]) if self.time_s.size else 0.0


_RUNNERS: dict[str, object] = {}


def _runner(module):
    """The compiled fixed-step loop for one controller module's law (built once per process)."""
    if module.NAME in _RUNNERS:
        return _RUNNERS[module.NAME]
    law = module.law

    @njit
    def run(x, gains, model, plant, mem, wind, hp, dt, n_steps, t_log, pos_log, ref_log, eul_log, yref_log,
            cmd_log, clip_log):
        obs = np.zeros(O_SIZE)
        ref = np.zeros(R_SIZE)
        out = np.zeros(4)
        applied = np.zeros(4)
        work = np.zeros((5, X_SIZE))
        for k in range(n_steps):
            t = k * dt
            observe(x, obs)
            helix_eval(hp, t, ref)
            law(obs, ref, gains, model, mem, dt, out)
            clipped = clip_command(out[0], out[1:4], plant, applied)
            t_log[k] = t
            for i in range(3):
                pos_log[k, i] = obs[O_POS + i]
                ref_log[k, i] = ref[R_POS + i]
                eul_log[k, i] = obs[O_EULER + i]
            yref_log[k] = ref[R_YAW]
            for i in range(4):
                cmd_log[k, i] = applied[i]
            clip_log[k] = clipped
            for i in range(4):
                if not np.isfinite(out[i]):
                    return k + 1, 1
            rk4_step(x, applied, t, dt, wind, plant, work)
            for i in range(X_SIZE):
                if not np.isfinite(x[i]):
                    return k + 1, 1
            for i in range(3):
                if abs(x[X_POS + i] - ref[R_POS + i]) > 100.0 or abs(x[X_OMEGA + i]) > 200.0:
                    return k + 1, 2
        return n_steps, 0

    _RUNNERS[module.NAME] = run
    return run


def simulate(controller: str, gains: str | dict[str, float] = "tuned", helix: Helix | None = None,
             wind: WindField | None = None, params: QuadrotorParams | None = None,
             rate_hz: float = 1000.0) -> SimResult:
    """Fly the helix from a hover at its start point with one controller; physics and control at rate_hz."""
    module = controller_module(controller)
    helix = helix or Helix()
    wind = wind or WindField.none()
    params = params or QuadrotorParams()
    if not rate_hz > 0:
        raise ValueError("rate must be positive")
    table = module.GAINS
    gain_name = gains if isinstance(gains, str) else "custom"
    packed_gains = table.pack(table.values(gains) if isinstance(gains, str) else gains)
    dt = 1.0 / rate_hz
    n = int(round(helix.duration_s * rate_hz)) + 1
    x = initial_state(position_m=helix.start_m())
    mem = np.zeros(module.MEMORY_SIZE)
    logs = dict(t=np.zeros(n), pos=np.zeros((n, 3)), ref=np.zeros((n, 3)), eul=np.zeros((n, 3)),
                yref=np.zeros(n), cmd=np.zeros((n, 4)), clip=np.zeros(n, dtype=np.bool_))
    run = _runner(module)
    start = time.perf_counter()
    steps, status = run(x, packed_gains, params.packed(), params.packed(), mem, wind.packed(), helix.packed(),
                        dt, n, logs["t"], logs["pos"], logs["ref"], logs["eul"], logs["yref"], logs["cmd"],
                        logs["clip"])
    wall = time.perf_counter() - start
    s = slice(0, steps)
    return SimResult(module.NAME, gain_name, ExitStatus(status), logs["t"][s], logs["pos"][s], logs["ref"][s],
                     logs["eul"][s], logs["yref"][s], logs["cmd"][s], logs["clip"][s], wall)


__all__ = ["ExitStatus", "SimResult", "simulate", "X_VEL"]
