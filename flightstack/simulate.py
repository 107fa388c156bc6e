"""Batch flights without MAVLink: one controller over a reference in an explicit fixed-step loop.

The loop (flightstack/_batch_loop.py, compiled per controller law) runs physics and control at the same
rate: each tick it observes, asks the law for a command, clips it to the actuator limits and advances RK4 by
one step. It stops with a named exit reason (ExitStatus), never by raising.
"""

from __future__ import annotations

import enum
import time
from dataclasses import dataclass

import numpy as np

from flightstack.control import controller_module
from flightstack.reference.helix import Helix
from sitl.dynamics import (
    initial_state,
)
from sitl.params import QuadrotorParams
from sitl.wind import WindField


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


def _runner(module):
    """The compiled batch loop for one controller module (a cached specialisation of _batch_loop)."""
    from flightstack import _batch_loop
    from flightstack.control.specialize import specialized

    return specialized(_batch_loop, module).run


def simulate(controller: str, gains: str | dict[str, float] = "tuned", helix: Helix | None = None,
             wind: WindField | None = None, params: QuadrotorParams | None = None,
             rate_hz: float = 1000.0, gains_label: str | None = None) -> SimResult:
    """Fly the helix from a hover at its start point with one controller; physics and control at rate_hz (the
    result's `gains` is the set's name, gains_label, or "custom" for explicit values)."""
    module = controller_module(controller)
    helix = helix or Helix()
    wind = wind or WindField.none()
    params = params or QuadrotorParams()
    if not rate_hz > 0:
        raise ValueError("rate must be positive")
    table = module.GAINS
    gain_name = gains_label or (gains if isinstance(gains, str) else "custom")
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


#: The helix of load_kernel()'s flight: three ticks at 1 kHz (any valid helix compiles the same loop).
_LOAD_HELIX = Helix(duration_s=0.002, ramp_s=0.001)


def load_kernel(controller: str) -> None:
    """Compile the controller's batch loop, or load it from numba's on-disk cache, by flying it for three ticks:
    numba does that at the first call in a process, so without this the first simulate() of each controller
    would carry the one-time load (seconds when the cache is cold) in its wall_seconds. The arguments have the
    types simulate() passes, so the loop loaded is the one simulate() then runs."""
    simulate(controller, "tuned", helix=_LOAD_HELIX)


__all__ = ["ExitStatus", "SimResult", "load_kernel", "simulate"]
