"""Batch flights without MAVLink: one controller over a reference in an explicit fixed-step loop.

The loop (flightstack/_batch_loop.py, compiled per controller law) runs physics and control at the same
rate: each tick it observes, asks the law for a command, clips it to the actuator limits and advances RK4 by
one step. It stops with a named exit reason (ExitStatus), never by raising.
"""

from __future__ import annotations

import dataclasses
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
    CRASHED = 3  # touched the ground during the flight (realistic profiles' loop)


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
             rate_hz: float = 1000.0, gains_label: str | None = None,
             model: QuadrotorParams | None = None) -> SimResult:
    """Fly the helix from a hover at its start point with one controller; physics and control at rate_hz (the
    result's `gains` is the set's name, gains_label, or "custom" for explicit values). params is the plant, model
    the controller's nominal model of it (default: the plant itself, the seed's assumption)."""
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
    steps, status = run(x, packed_gains, (model or params).packed(), params.packed(), mem, wind.packed(),
                        helix.packed(), dt, n, logs["t"], logs["pos"], logs["ref"], logs["eul"], logs["yref"],
                        logs["cmd"], logs["clip"])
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


@dataclass
class ProfileResult(SimResult):
    """A realistic-profile run: SimResult's logs (position and attitude are the truth) plus what the controller
    read (the estimate), the estimator's horizontal accuracy, and the case."""

    estimate_m: np.ndarray = None  # type: ignore[assignment]  (n, 3) world z-up
    estimate_euler_rad: np.ndarray = None  # type: ignore[assignment]  (n, 3) ZXY
    estimate_eph_m: np.ndarray = None  # type: ignore[assignment]  (n,) ESTIMATOR_STATUS pos_horiz_accuracy
    profile: str = "seed"
    seed: int = 0
    mass_scale: float = 1.0
    inertia_scale: float = 1.0


def _profile_runner(module):
    """The compiled realistic loop for one controller module (a cached specialisation of _profile_loop)."""
    from flightstack import _profile_loop
    from flightstack.control.specialize import specialized

    return specialized(_profile_loop, module).run


#: Initial estimate errors the EKF starts from (1 sigma, drawn per case): position m (mocap, gps), yaw rad.
INITIAL_ESTIMATE_SIGMA = {"mocap": (0.01, 0.02), "gps": (1.0, 0.1)}


def simulate_case(controller: str, gains: str | dict[str, float], case, helix: Helix | None = None,
                  wind: WindField | None = None, rate_hz: float = 1000.0,
                  gains_label: str | None = None) -> SimResult:
    """Fly the helix with one controller on a case of a profile (flightstack.profiles.draw_case); the seed profile
    is simulate() exactly. Physics, control and the IMU at rate_hz; the other sensors at their own rates."""
    from flightstack import _profile_loop as loop
    from flightstack.estimation import ST_SIZE, ekf_arrays, ekf_init
    from flightstack.profiles import SENSING_MOCAP, SENSING_TRUTH
    from sitl.rotation import euler_zxy_to_quat, quat_to_euler_zxy
    from sitl.sensors import SensorSuite

    prof = case.profile
    helix = helix or Helix()
    wind = wind or WindField.none()
    if not prof.realistic:
        return simulate(controller, gains, helix=helix, wind=wind, params=case.plant, rate_hz=rate_hz,
                        gains_label=gains_label, model=case.nominal)
    module = controller_module(controller)
    if not rate_hz > 0:
        raise ValueError("rate must be positive")
    table = module.GAINS
    gain_name = gains_label or (gains if isinstance(gains, str) else "custom")
    packed_gains = table.pack(table.values(gains) if isinstance(gains, str) else gains)
    dt = 1.0 / rate_hz
    n = int(round(helix.duration_s * rate_hz)) + 1
    n_pre = int(round(prof.preflight_s * rate_hz))
    x = initial_state(position_m=helix.start_m())
    mem = np.zeros(module.MEMORY_SIZE)
    plant = case.plant
    af = prof.airframe.packed()
    rotor_f = np.full(4, plant.hover_thrust_n / 4.0)
    sensors = prof.sensors or SensorSuite(imu=None, mag=None, baro=None, gps=None, mocap=None)
    sens = sensors.arrays(case.sensor_seed)
    turb_spec, turb_state, turb_rng = case.turbulence.arrays()
    ekf_x, ekf_p, ekf_work = ekf_arrays()
    ekf_spec = prof.ekf.packed() if prof.ekf is not None else np.zeros(1)
    options = 0
    if prof.sensing != SENSING_TRUTH:
        options |= loop.OPT_ESTIMATOR
        pos_sigma, yaw_sigma = INITIAL_ESTIMATE_SIGMA[prof.sensing]
        rng = np.random.default_rng([case.seed, 0x12])  # stream 0x12: the estimate's initial error
        start = np.asarray(helix.start_m()) + rng.normal(0.0, pos_sigma, 3)
        phi, theta, psi = quat_to_euler_zxy(*x[6:10])
        quat = np.array(euler_zxy_to_quat(phi, theta, psi + float(rng.normal(0.0, yaw_sigma))))
        ekf_init(ekf_x, ekf_p, ekf_spec, start, np.zeros(3), quat)
    if prof.sensing == SENSING_MOCAP:
        options |= loop.OPT_MOCAP
    if prof.turbulence != "none":
        options |= loop.OPT_TURBULENCE
    logs = dict(t=np.zeros(n), pos=np.zeros((n, 3)), est=np.zeros((n, 3)), ref=np.zeros((n, 3)),
                eul=np.zeros((n, 3)), est_eul=np.zeros((n, 3)), yref=np.zeros(n), cmd=np.zeros((n, 4)),
                sat=np.zeros(n, dtype=np.bool_), eph=np.zeros(n))
    run = _profile_runner(module)
    wall_start = time.perf_counter()
    steps, status = run(x, packed_gains, case.nominal.packed(), plant.packed(),
                        mem, wind.packed(), helix.packed(), dt, n_pre, n, af, rotor_f, options, sens.spec,
                        sens.state, sens.rng, sens.out, sens.rot, turb_spec, turb_state, turb_rng, ekf_x, ekf_p,
                        ekf_spec, ekf_work, np.zeros(ST_SIZE), logs["t"], logs["pos"], logs["est"], logs["ref"],
                        logs["eul"], logs["est_eul"], logs["yref"], logs["cmd"], logs["sat"], logs["eph"])
    wall = time.perf_counter() - wall_start
    s = slice(0, steps)
    return ProfileResult(module.NAME, gain_name, ExitStatus(status), logs["t"][s], logs["pos"][s], logs["ref"][s],
                         logs["eul"][s], logs["yref"][s], logs["cmd"][s], logs["sat"][s], wall,
                         estimate_m=logs["est"][s], estimate_euler_rad=logs["est_eul"][s],
                         estimate_eph_m=logs["eph"][s], profile=prof.name, seed=case.seed,
                         mass_scale=case.mass_scale, inertia_scale=case.inertia_scale)


def load_profile_kernel(controller: str, profile_name: str) -> None:
    """Compile or load a controller's realistic loop (as load_kernel does for the seed's) by flying three ticks."""
    from flightstack.profiles import draw_case, profile

    prof = profile(profile_name)
    if prof.realistic:
        quick = dataclasses.replace(prof, preflight_s=0.002)
        simulate_case(controller, "tuned", draw_case(quick, 0), helix=_LOAD_HELIX)


__all__ = ["ExitStatus", "ProfileResult", "SimResult", "load_kernel", "load_profile_kernel", "simulate",
           "simulate_case"]
