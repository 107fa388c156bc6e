"""A stepped quadrotor: state, clock, wind and parameters around the compiled RK4 kernel."""

from __future__ import annotations

import numpy as np

from sitl.clock import SimClock
from sitl.dynamics import O_SIZE, X_OMEGA, X_POS, X_QUAT, X_SIZE, X_VEL, clip_command, observe, rk4_step, rk4_steps_held
from sitl.params import QuadrotorParams
from sitl.wind import WindField


class Quadrotor:
    """The seed's quadrotor advanced by fixed RK4 steps at `rate_hz` (default 1 kHz) on its own SimClock."""

    def __init__(self, params: QuadrotorParams | None = None, wind: WindField | None = None,
                 rate_hz: float = 1000.0, state: np.ndarray | None = None) -> None:
        if not rate_hz > 0 or 1e6 / rate_hz != int(1e6 / rate_hz):
            raise ValueError("physics rate must divide one second into whole microseconds")
        self.params = params or QuadrotorParams()
        self.wind = wind or WindField.none()
        self.clock = SimClock(int(1e6 / rate_hz))
        self._p = self.params.packed()
        self._w = self.wind.packed()
        self.x = np.zeros(X_SIZE) if state is None else np.array(state, dtype=float)
        if state is None:
            self.x[X_QUAT] = 1.0
        self._work = np.zeros((5, X_SIZE))
        self._cmd = np.zeros(4)
        self._obs = np.zeros(O_SIZE)
        self.last_clipped = False

    @property
    def dt_s(self) -> float:
        """Physics step, s."""
        return self.clock.step_s

    @property
    def time_s(self) -> float:
        """Sim time, s."""
        return self.clock.time_s

    @property
    def position_m(self) -> np.ndarray:
        """Position, world z-up, m."""
        return self.x[X_POS:X_POS + 3].copy()

    @property
    def velocity_m_s(self) -> np.ndarray:
        """Velocity, world z-up, m/s."""
        return self.x[X_VEL:X_VEL + 3].copy()

    @property
    def quaternion_wxyz(self) -> np.ndarray:
        """Attitude quaternion (w, x, y, z), body to world z-up."""
        return self.x[X_QUAT:X_QUAT + 4].copy()

    @property
    def omega_rad_s(self) -> np.ndarray:
        """Body angular velocity, rad/s."""
        return self.x[X_OMEGA:X_OMEGA + 3].copy()

    def observation(self) -> np.ndarray:
        """What a controller sees (layout sitl.dynamics.O_*)."""
        observe(self.x, self._obs)
        return self._obs.copy()

    @property
    def applied_thrust_n(self) -> float:
        """The collective thrust of the last step after the limits, N."""
        return float(self._cmd[0])

    def set_wind(self, wind: WindField) -> None:
        """Replace the wind field."""
        self.wind = wind
        self._w = wind.packed()

    def step(self, thrust_n: float, torque_n_m) -> bool:
        """Apply thrust (N) and body torques (N m), clipped to the limits, for one step; True if clipped."""
        tau = np.asarray(torque_n_m, dtype=float)
        self.last_clipped = clip_command(float(thrust_n), tau, self._p, self._cmd)
        rk4_step(self.x, self._cmd, self.clock.time_s, self.clock.step_s, self._w, self._p, self._work)
        self.clock.advance()
        return self.last_clipped

    def step_held(self, thrust_n: float, torque_n_m: np.ndarray, n: int) -> bool:
        """n steps under one command (thrust N, body torques N m, clipped to the limits) in one compiled call: n
        calls of `step` bit for bit; True if clipped."""
        clock = self.clock
        self.last_clipped = rk4_steps_held(self.x, float(thrust_n), torque_n_m, clock.ticks, clock.step_us, n,
                                           self._w, self._p, self._cmd, self._work)
        clock.ticks += n
        return self.last_clipped
