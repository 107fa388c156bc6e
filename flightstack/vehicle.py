"""The emulated vehicle: plant, inner loops, arming and modes, stepped on the simulation clock.

No sockets and no wall clock: the MAVLink server reads and commands it, the app loop paces it. Everything
here is in the sim's z-up world, positions relative to the home point (the local origin).
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque

import numpy as np

from flightstack.chunk import (
    attitude_chunk_runner,
    chunk_runner,
    compile_all,
    realistic_attitude_chunk_runner,
    realistic_chunk_runner,
    taylor_reference,
)
from flightstack.control import Controller, controller_module, controller_modules
from flightstack.control.common import M_COMMON, record_applied_thrust
from flightstack.estimation.ekf import ST_HEALTHY
from flightstack.failsafe import FailsafeManager
from flightstack.modes import FlightMode, ManualInput, OffboardMode, all_modes
from flightstack.params import ParamStore
from flightstack.reference.layout import R_SIZE
from sitl import Quadrotor, QuadrotorParams, WindField
from sitl.dynamics import O_EULER, O_SIZE, X_POS, X_VEL, initial_state, observe
from sitl.sensors import GO_FIX_TYPE, GPS_FIX_TYPE_3D_FIX, OUT_GPS

CONTROLLER_ORDER = ("pd", "smc", "bsc")  # CTRL_TYPE 0, 1, 2
#: A controller switch crossfades the commands over this long (sim s), so the command does not jump.
CONTROLLER_BLEND_S = 0.5
#: Touching the ground and slower than this (m/s) counts as landed.
LANDED_SPEED_M_S = 0.2
#: At or below this height (m) the vehicle touches the ground.
ON_GROUND_M = 1e-6

# MAV_LANDED_STATE
LANDED_UNDEFINED, LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = range(5)
#: Why arming is refused before the simulated GPS fix (STATUSTEXT, < 50 chars; the ACK says TEMPORARILY_REJECTED,
#: as PX4 answers an arming its health checks refuse).
ARM_DENIED_NOT_READY = "Arming denied: no GPS fix, home not set"
#: Why arming is refused while the estimator is not healthy (realistic profiles; EKF ST_HEALTHY clear).
ARM_DENIED_EKF = "Arming denied: estimator not healthy"
#: Why arming in a stick mode is refused without a manual-control source, by COM_RC_IN_MODE (STATUSTEXT < 50 chars):
#: 0 RC only (this vehicle has no RC, MANUAL_CONTROL is ignored), 4 manual control disabled, else none came.
ARM_DENIED_NO_MANUAL = {
    0: "Arming denied: RC only (COM_RC_IN_MODE 0), no RC",
    4: "Arming denied: manual control disabled",
}
ARM_DENIED_NO_MANUAL_INPUT = "Arming denied: no manual control input"
#: COM_RC_IN_MODE values under which MAVLink MANUAL_CONTROL is a manual-control source (1 MAVLink only, 2 and 3 RC
#: or MAVLink); 0 (RC only) and 4 (disabled) ignore it.
RC_IN_MODES_WITH_MAVLINK = (1, 2, 3)

# MAV_SEVERITY
SEVERITY_CRITICAL = 2
SEVERITY_WARNING = 4
SEVERITY_NOTICE = 5
SEVERITY_INFO = 6


def all_finite(values: list[float]) -> bool:
    """Every value is finite: their sum is (a NaN or an infinity makes it not finite), else (the sum of finite values
    may overflow) each one is: `all(map(math.isfinite, values))` at under half its cost."""
    return math.isfinite(sum(values)) or all(map(math.isfinite, values))


class ControllerBank:
    """All inner loops with their gains from the parameters; switching crossfades old into new."""

    def __init__(self, params: ParamStore, model: QuadrotorParams) -> None:
        self.controllers: dict[str, Controller] = {
            name: Controller(module, params.gains_for(name), model) for name, module in controller_modules().items()
        }
        self.active = CONTROLLER_ORDER[int(params.get("CTRL_TYPE"))]
        self.previous: str | None = None
        self.blend_left_s = 0.0
        self.command = np.zeros(4)

    def select(self, name: str) -> None:
        """Switch to controller `name` (a crossfade of CONTROLLER_BLEND_S; memory handed over)."""
        if name == self.active:
            return
        controller_module(name)  # raises on an unknown name
        new = self.controllers[name]
        new.mem[:M_COMMON] = self.controllers[self.active].mem[:M_COMMON]
        self.previous = self.active
        self.active = name
        self.blend_left_s = CONTROLLER_BLEND_S

    def reset(self) -> None:
        """Forget every controller's integrators and observer (the vehicle is on the ground)."""
        for c in self.controllers.values():
            c.reset()

    def update(self, obs: np.ndarray, ref: np.ndarray, dt_s: float) -> np.ndarray:
        """The command [u1 N, tau N m body FLU] of the active loop (blended during a switch)."""
        cmd = self.controllers[self.active].update(obs, ref, dt_s)
        if self.blend_left_s > 0.0 and self.previous is not None:
            old = self.controllers[self.previous].update(obs, ref, dt_s)
            w = self.blend_left_s / CONTROLLER_BLEND_S
            cmd = w * old + (1.0 - w) * cmd
            self.blend_left_s = max(0.0, self.blend_left_s - dt_s)
        self.command = cmd
        return cmd

    def record_applied_thrust(self, u1_applied_n: float) -> None:
        """Feed the thrust actually applied (N, after the limits) to the loops that produced the last command."""
        for name in (self.active, self.previous):
            if name is not None:
                record_applied_thrust(self.controllers[name].mem, u1_applied_n)

    def update_attitude(self, obs: np.ndarray, aref: np.ndarray, dt_s: float) -> np.ndarray:
        """The command of the active loop's attitude path for attitude reference aref (A_*), blended as update."""
        cmd = self.controllers[self.active].update_attitude(obs, aref, dt_s)
        if self.blend_left_s > 0.0 and self.previous is not None:
            old = self.controllers[self.previous].update_attitude(obs, aref, dt_s)
            w = self.blend_left_s / CONTROLLER_BLEND_S
            cmd = w * old + (1.0 - w) * cmd
            self.blend_left_s = max(0.0, self.blend_left_s - dt_s)
        self.command = cmd
        return cmd


class Battery:
    """A simple battery of capacity_mah (BAT1_CAPACITY): current from the thrust, voltage sagging with charge and
    load."""

    CELLS = 1
    IDLE_A = 0.2
    HOVER_A = 3.0

    def __init__(self, hover_thrust_n: float, capacity_mah: float) -> None:
        self.hover_thrust_n = hover_thrust_n
        self.capacity_mah = capacity_mah
        self.used_mah = 0.0
        self.current_a = 0.0

    @property
    def remaining(self) -> float:
        """State of charge, 0..1."""
        charge = 1.0 - self.used_mah / self.capacity_mah
        return charge if charge > 0.0 else 0.0  # max(0.0, charge) without the call (the failsafes read it per tick)

    @property
    def voltage_v(self) -> float:
        """Terminal voltage, V (never below 0: a momentary huge thrust command must not make it negative, which
        SYS_STATUS / BATTERY_STATUS cannot carry)."""
        return max(0.0, self.CELLS * (3.5 + 0.7 * self.remaining) - 0.02 * self.current_a)

    def step(self, thrust_n: float, armed: bool, dt_s: float) -> None:
        """Draw current for dt_s seconds."""
        load = (thrust_n if not thrust_n < 0.0 else 0.0) / self.hover_thrust_n  # max(thrust_n, 0.0), NaN kept
        self.current_a = (self.IDLE_A + self.HOVER_A * load ** 1.5) if armed else 0.05
        self.used_mah += self.current_a * dt_s / 3.6


@dataclasses.dataclass
class StatusText:
    """A message for the ground (STATUSTEXT)."""

    text: str
    severity: int


class Vehicle:
    """The simulated quadrotor with its autopilot state; `step()` advances one physics tick."""

    def __init__(self, params: ParamStore, wind: WindField | None = None, rate_hz: float = 1000.0,
                 plant: QuadrotorParams | None = None, profile: str = "seed", seed: int = 1) -> None:
        """profile (flightstack.profiles: seed, lab, field) and seed pick the case: with a realistic profile the
        plant is drawn with the profile's model error around the nominal model (plant, or SIM_DRAG's), which the
        controllers keep, and the realistic plant (rotors, sensors, turbulence, EKF) runs every tick."""
        from flightstack.profiles import draw_case
        from flightstack.profiles import profile as profile_named

        self.params = params
        nominal = plant or QuadrotorParams(drag_n_s_per_m=float(params.get("SIM_DRAG")))
        prof = profile_named(profile)
        if prof.sensors is not None and prof.sensors.gps is not None:
            prof = prof.with_gps_fix_after(float(params.get("SIM_GPS_FIX_T")))  # one fix time: the receiver's
        self.profile = prof
        self.case = draw_case(prof, seed, nominal=nominal) if prof.realistic else None
        self.plant = self.case.plant if self.case is not None else nominal
        self.quad = Quadrotor(self.plant, wind or WindField.none(), rate_hz, initial_state())
        self._dt_s = self.quad.dt_s  # the physics tick, s (fixed at boot: rate_hz)
        self.bank = ControllerBank(params, nominal)
        #: the realistic plant's arrays (None for the seed profile: the exact state, instant actuators)
        self.realistic = None
        self._estimate_ticks = self._status_ticks = -1  # the tick state_x / estimator_status were last refilled
        self._estimate_x: np.ndarray | None = None
        if self.case is not None:
            from flightstack.realistic import RealisticPlant

            self.realistic = RealisticPlant(self.case, self.quad.x)
        self.modes: dict[str, FlightMode] = all_modes()
        self.mode: FlightMode = self.modes["AUTO.LOITER"]
        self.armed = False
        self.armed_at_s = 0.0
        self.took_off = False
        self.failsafe = False  # a failsafe action is in force (HEARTBEAT system_status CRITICAL)
        self.terminated = False  # flight terminated: motors off, no arming until a reboot
        self.fault: str | None = None  # what this step found not finite (read by the numerical guard)
        self.mode_requests = 0  # mode changes the user commanded (a failsafe takeover)
        self.last_gcs_heartbeat_s: float | None = None  # sim s of the last GCS HEARTBEAT (MavlinkServer)
        #: The simulated GPS has its 3D fix and home is set (at the local origin, where the vehicle boots): from
        #: SIM_GPS_FIX_T of sim time after boot on, latched. Before it arming is refused (readiness, as PX4 SITL).
        self.gps_fixed = False
        self.battery = Battery(self.plant.hover_thrust_n, float(params.get("BAT1_CAPACITY")))
        self.statustexts: deque[StatusText] = deque(maxlen=64)
        self.ref = np.zeros(R_SIZE)
        #: the attitude reference (A_*) the inner loop flies directly this tick, None on the position path
        self.active_aref: np.ndarray | None = None
        self.obs = np.zeros(O_SIZE)
        self.command = np.zeros(4)
        self._pending_mode: tuple[str, str] | None = None
        self._zero3 = np.zeros(3)
        self._ref_k = np.zeros(R_SIZE)
        self._out = np.zeros(4)
        self.mode_changes = 0
        self.cruise_speed_override_m_s: float | None = None  # DO_CHANGE_SPEED
        self.manual: ManualInput | None = None  # the latest accepted MANUAL_CONTROL
        #: The home position (world z-up, m, relative to the local origin): where the vehicle boots until a
        #: DO_SET_HOME moves it; Return flies there. home_changes counts the moves (HOME_POSITION sent at once).
        self.home_position_m = np.zeros(3)
        self.home_changes = 0
        if self.realistic is None:
            observe(self.quad.x, self.obs)
        else:
            self.realistic.sense(self.quad.x, 0.0, self.quad._w, self.quad._p, True, self.obs)
        self.mode.on_activation(self)
        self._unsubscribe_params = params.subscribe(self._on_params)
        self._update_gps()  # SIM_GPS_FIX_T 0: fixed at boot
        self.failsafes = FailsafeManager(self, params, LANDED_SPEED_M_S, ON_GROUND_M)
        compile_all(m.module for m in self.bank.controllers.values())
        #: each controller's compiled n-tick loop, looked up once (chunk_runner costs imports per call)
        self._runners = {name: chunk_runner(c.module) for name, c in self.bank.controllers.items()}
        self._attitude_runners = {name: attitude_chunk_runner(c.module) for name, c in self.bank.controllers.items()}
        self._realistic_runners = {}
        self._realistic_attitude_runners = {}
        if self.realistic is not None:
            for name, c in self.bank.controllers.items():
                self._realistic_runners[name] = realistic_chunk_runner(c.module)
                self._realistic_attitude_runners[name] = realistic_attitude_chunk_runner(c.module)

    # ----- ModeContext -----
    @property
    def now_s(self) -> float:
        """Sim time, s."""
        clock = self.quad.clock
        return clock.ticks * clock.step_us * 1e-6  # SimClock.time_s without its two property calls (same value)

    @property
    def position_m(self) -> np.ndarray:
        """Position, world z-up, m, relative to home: the estimate (the truth for the seed profile)."""
        if self.realistic is not None:
            return self.realistic.ekf_x[X_POS:X_POS + 3]
        return self.quad.x[X_POS:X_POS + 3]

    @property
    def velocity_m_s(self) -> np.ndarray:
        """Velocity, world z-up, m/s: the estimate (the truth for the seed profile)."""
        if self.realistic is not None:
            return self.realistic.ekf_x[X_VEL:X_VEL + 3]
        return self.quad.x[X_VEL:X_VEL + 3]

    @property
    def state_x(self) -> np.ndarray:
        """The state the autopilot believes, layout sitl.dynamics X_*: position m and velocity m/s (world z-up,
        relative to the local origin), quaternion (w, x, y, z) body FLU to world, body rates rad/s (gyro - bias).
        The EKF's estimate on a realistic profile; `quad.x` itself (the truth) for the seed profile."""
        rp = self.realistic
        if rp is None:
            return self.quad.x
        ticks = self.quad.clock.ticks
        if ticks != self._estimate_ticks:  # refilled once per tick: the streams and failsafes read it often
            self._estimate_ticks = ticks
            self._estimate_x = rp.estimated_x(self.obs)
        return self._estimate_x

    @property
    def truth_x(self) -> np.ndarray:
        """The simulated truth, layout X_* (the plant's state; HIL_STATE_QUATERNION)."""
        return self.quad.x

    @property
    def has_gps(self) -> bool:
        """The vehicle carries a simulated GPS receiver (the seed profile's idealised one counts)."""
        return self.realistic is None or self.realistic.sensors.gps is not None

    @property
    def sensor_readings(self) -> tuple | None:
        """(SensorSuite, latest readings in the sitl.sensors OUT_* layout: body FLU, world z-up, SI) of a realistic
        profile; None on the seed profile (no sensors: the telemetry derives them from the state)."""
        if self.realistic is None:
            return None
        return self.realistic.sensors, self.realistic.sensor_out

    @property
    def gps_blocked(self) -> bool:
        """SIM_GPS_BLOCK is set on a profile with a GPS receiver: its data is withheld."""
        return self.realistic is not None and bool(self.param("SIM_GPS_BLOCK"))

    def estimator_status(self) -> np.ndarray | None:
        """The EKF's status (flightstack.estimation ST_* layout) now; None on the seed profile (no estimator)."""
        rp = self.realistic
        if rp is None:
            return None
        ticks = self.quad.clock.ticks
        if ticks != self._status_ticks:  # computed once per tick
            self._status_ticks = ticks
            rp.estimator_status()
        return rp.status

    @property
    def estimator_healthy(self) -> bool:
        """The EKF's ST_HEALTHY flag (always True for the seed profile, which has no estimator)."""
        return self.realistic is None or self.estimator_status().item(ST_HEALTHY) > 0.5

    @property
    def yaw_rad(self) -> float:
        """ZXY yaw psi, rad."""
        return float(self.obs[O_EULER + 2])

    @property
    def on_ground(self) -> bool:
        """Touching the ground plane (the truth's contact: the land detector's stand-in on every profile)."""
        return self.quad.x.item(X_POS + 2) <= ON_GROUND_M

    @property
    def landed(self) -> bool:
        """On the ground and (nearly) still."""
        return self.on_ground and float(np.linalg.norm(self.velocity_m_s)) < LANDED_SPEED_M_S

    def param(self, name: str) -> float:
        """A parameter value."""
        return float(self.params.get(name))

    @property
    def cruise_speed_m_s(self) -> float:
        """Horizontal cruise speed: the last DO_CHANGE_SPEED, else MPC_XY_CRUISE (m/s)."""
        if self.cruise_speed_override_m_s is not None:
            return self.cruise_speed_override_m_s
        return self.param("MPC_XY_CRUISE")

    @property
    def manual_fresh(self) -> bool:
        """A MANUAL_CONTROL came within COM_RC_LOSS_T (sim s)."""
        m = self.manual
        return m is not None and self.now_s - m.received_s <= self.param("COM_RC_LOSS_T")

    def accept_manual(self, pitch: float, roll: float, yaw: float, throttle: float) -> bool:
        """Take normalised sticks (-1..1, throttle 0..1) from MANUAL_CONTROL; False when COM_RC_IN_MODE ignores
        MAVLink manual control."""
        if int(self.param("COM_RC_IN_MODE")) not in RC_IN_MODES_WITH_MAVLINK:
            return False
        self.manual = ManualInput(pitch, roll, yaw, throttle, self.now_s)
        return True

    def say(self, text: str, severity: int = SEVERITY_INFO) -> None:
        """Queue a STATUSTEXT."""
        self.statustexts.append(StatusText(text, severity))

    def switch_mode(self, name: str, reason: str) -> None:
        """Ask for a mode change at the end of this tick."""
        self._pending_mode = (name, reason)

    @property
    def home_set(self) -> bool:
        """Home is set (HOME_POSITION valid): at the simulated GPS fix."""
        return self.gps_fixed

    def set_home(self, position_m) -> None:
        """Move the home position to position_m (world z-up, m, relative to the local origin): DO_SET_HOME."""
        self.home_position_m = np.array(position_m, dtype=float)
        self.home_changes += 1
        self.say("Home position set")

    def close(self) -> None:
        """Detach from the parameters (a reboot replaces this vehicle; the store lives on)."""
        self._unsubscribe_params()
        self.failsafes.close()

    @property
    def ready_to_arm(self) -> bool:
        """The pre-arm checks pass (SYS_STATUS MAV_SYS_STATUS_PREARM_CHECK): GPS fix and home set."""
        return self.gps_fixed and not self.terminated and self.estimator_healthy

    def _update_gps(self) -> None:
        """Latch the GPS fix: when the receiver first reports a 3D fix (a profile with a GPS, its fix time
        SIM_GPS_FIX_T), else once the sim time reaches SIM_GPS_FIX_T (s)."""
        readings = self.sensor_readings
        if readings is not None and readings[0].gps is not None:
            if readings[1][OUT_GPS + GO_FIX_TYPE] >= GPS_FIX_TYPE_3D_FIX and not self.gps_blocked:
                self.gps_fixed = True
        elif self.now_s >= self.param("SIM_GPS_FIX_T"):
            self.gps_fixed = True

    # ----- commands -----
    @property
    def landed_state(self) -> int:
        """MAV_LANDED_STATE."""
        if self.landed:
            return LANDED_ON_GROUND
        if self.mode.name == "AUTO.TAKEOFF":
            return LANDED_TAKEOFF
        if self.mode.name == "AUTO.LAND" or (self.mode.name == "AUTO.RTL" and getattr(self.mode, "landing", False)):
            return LANDED_LANDING
        return LANDED_IN_AIR

    def arm(self, force: bool = False) -> str | None:
        """Arm; None on success, else the reason it was refused."""
        if self.armed:
            return None
        if self.terminated:
            return "arming denied: flight terminated, reboot"
        if not force and not self.landed:
            return "arming denied: not landed"
        if not force and self.battery.remaining < self.param("BAT_CRIT_THR"):
            return "arming denied: battery critical"
        if not force and not self.gps_fixed:
            return ARM_DENIED_NOT_READY
        if not force and not self.estimator_healthy:
            return ARM_DENIED_EKF
        if not force and self.mode.needs_manual and not self.manual_fresh:
            return ARM_DENIED_NO_MANUAL.get(int(self.param("COM_RC_IN_MODE")), ARM_DENIED_NO_MANUAL_INPUT)
        self.armed = True
        self.armed_at_s = self.now_s
        self.took_off = False
        self.bank.reset()
        self.say("Armed")
        return None

    def disarm(self, reason: str = "", force: bool = False) -> str | None:
        """Disarm; refused in the air unless forced. None on success, else the reason."""
        if not self.armed:
            return None
        if not force and not self.landed:
            return "disarming denied: not landed"
        self.armed = False
        self.say("Disarmed" + (f" ({reason})" if reason else ""))
        if self.mode.name != "AUTO.LOITER":
            self._activate(self.modes["AUTO.LOITER"])
        return None

    def set_mode(self, name: str, reason: str = "commanded") -> str | None:
        """Change mode now; None on success, else the reason."""
        mode = self.modes.get(name)
        if mode is None:
            return f"mode {name} not supported"
        why = mode.can_activate(self)
        if why is not None:
            return why
        if name == "AUTO.TAKEOFF" and not self.armed:
            return "takeoff denied: disarmed"
        if mode is not self.mode or name in ("AUTO.TAKEOFF", "AUTO.LAND", "AUTO.RTL"):
            self._activate(mode)
            if reason != "commanded":
                self.say(f"{name}: {reason}", SEVERITY_NOTICE)
        if reason == "commanded":
            self.mode_requests += 1
        return None

    def terminate(self, reason: str) -> None:
        """Flight termination: motors off and disarmed at once, arming refused until a reboot."""
        self.command[:] = 0.0
        self.terminated = True
        self.failsafe = True
        self.disarm(reason[:40], force=True)

    def _activate(self, mode: FlightMode) -> None:
        if mode is not self.mode:
            self.mode.on_deactivation()
        self.mode = mode
        self.mode_changes += 1
        mode.on_activation(self)

    @property
    def mission(self):
        """The mission executor mode object."""
        return self.modes["AUTO.MISSION"]

    @property
    def offboard(self) -> OffboardMode:
        """The offboard mode object (setpoints go there)."""
        return self.modes["OFFBOARD"]  # type: ignore[return-value]

    # ----- parameters -----
    def _on_params(self, store: ParamStore, changed: frozenset[str]) -> None:
        for name, ctrl in self.bank.controllers.items():
            prefix = name.upper() + "_"
            if any(c.startswith(prefix) for c in changed):
                ctrl.set_gains(store.gains_for(name))
        if "CTRL_TYPE" in changed:
            self.bank.select(CONTROLLER_ORDER[int(store.get("CTRL_TYPE"))])
        if "BAT1_CAPACITY" in changed:
            self.battery.capacity_mah = float(store.get("BAT1_CAPACITY"))
        if "SIM_GPS_BLOCK" in changed and self.realistic is not None:
            self.realistic.block_gps(bool(store.get("SIM_GPS_BLOCK")))
        if "SIM_DRAG" in changed:
            self.plant = dataclasses.replace(self.plant, drag_n_s_per_m=float(store.get("SIM_DRAG")))
            self.quad.params = self.plant
            self.quad._p[:] = self.plant.packed()

    # ----- the tick -----
    def step(self, n: int = 1) -> None:
        """Advance n physics ticks: the mode's reference once, then n ticks of inner loop and RK4."""
        dt = self._dt_s
        rp = self.realistic
        if rp is None:
            observe(self.quad.x, self.obs)
        self.mode.on_active(self, self.ref)
        aref = self.mode.attitude_target(self)
        self.active_aref = aref
        idle = (not self.armed) or (self.landed and not self.mode.flies_from_ground)
        thrust_sum = 0.0
        if rp is not None:
            thrust_sum = self._step_realistic(idle, aref, n, dt)
        elif idle:
            self.bank.reset()
            self.command[:] = 0.0
            self.quad.step_held(0.0, self._zero3, n)
        elif aref is not None:
            thrust_sum = self._step_attitude(aref, n, dt)
        elif self.bank.blend_left_s > 0.0:
            for k in range(n):
                if k:
                    observe(self.quad.x, self.obs)
                    taylor_reference(self.ref, k * dt, self._ref_k)
                else:
                    self._ref_k[:] = self.ref
                self.command[:] = self.bank.update(self.obs, self._ref_k, dt)
                if not np.all(np.isfinite(self.command)):
                    self._nonfinite()
                    break
                self.quad.step(self.command[0], self.command[1:4])
                self.bank.record_applied_thrust(self.quad.applied_thrust_n)
                thrust_sum += self.quad.applied_thrust_n
        else:
            active = self.bank.active
            ctrl = self.bank.controllers[active]
            run = self._runners[active]
            q = self.quad
            done, _clipped, thrust_sum, ok = run(q.x, self.ref, n, q.time_s, dt, ctrl.gains, ctrl.model, q._p,
                                                 ctrl.mem, q._w, self.obs, self._out, self.command, q._work)
            q.clock.ticks += done
            if not ok:
                self._nonfinite()
        if not self.took_off and not idle and not self.on_ground:
            self.took_off = True
        self.battery.step(thrust_sum / n if n else 0.0, self.armed, dt * n)
        if self._pending_mode is not None:
            name, reason = self._pending_mode
            self._pending_mode = None
            if self.set_mode(name, reason) is not None:
                self._activate(self.modes["AUTO.LOITER"])
        if self.armed and not self.took_off:
            delay = self.param("COM_DISARM_PRFLT")
            if delay > 0 and self.now_s - self.armed_at_s > delay and self.landed:
                self.disarm("no takeoff")
        if rp is None:
            truth_finite, estimate_finite = all_finite(self.quad.x.tolist()), True
        else:
            truth_finite, estimate_finite = self._realistic_finite()
        if not truth_finite:
            # the telemetry must stay finite: put the vehicle back on the ground where it was (the guard terminates)
            x, y = (float(c) if math.isfinite(c) else 0.0 for c in self.quad.x[:2])
            self.quad.x[:] = initial_state(position_m=(x, y, 0.0))
            self.fault = self.fault or "physics not finite"
        if not estimate_finite:
            # the same for the estimate the telemetry carries: restart the EKF at the truth (the guard terminates)
            rp.reset(self.quad.x, self.obs)
            self._estimate_ticks = self._status_ticks = -1
            self.fault = self.fault or "estimate not finite"
        if not self.gps_fixed:
            self._update_gps()
        self.failsafes.update(self.now_s)

    def _realistic_finite(self) -> tuple[bool, bool]:
        """(the truth is finite: each value of quad.x, the estimate is: the sum of state_x's values plus the sum of
        obs's) on a realistic profile. After the physics of a tick (neither state_x nor estimator_status refilled
        yet) one compiled call tells both and refills the estimate and, only when it is finite, the status, as the
        failsafes would next (the EKF is restarted first when not); else as all_finite and the sums would tell."""
        ticks = self.quad.clock.ticks
        if ticks != self._estimate_ticks and ticks != self._status_ticks:
            self._estimate_ticks = ticks
            truth_finite, self._estimate_x, finite = self.realistic.finite_and_estimate(self.quad.x, self.obs)
            if finite:
                self._status_ticks = ticks
            return truth_finite, finite
        return (all_finite(self.quad.x.tolist()),
                math.isfinite(sum(self.state_x.tolist()) + sum(self.obs.tolist())))

    def _step_realistic(self, idle: bool, aref: np.ndarray | None, n: int, dt: float) -> float:
        """n ticks on the realistic plant (flightstack.realistic): idle with the motors off, a compiled chunk on the
        steady position or attitude path, else per tick (a crossfade); the sum of allocated u1 (N)."""
        rp = self.realistic
        q = self.quad
        if idle:
            self.bank.reset()
            self.command[:] = 0.0
            rp.idle(q.x, n, q.time_s, dt, q._w, q._p, not self.armed and self.on_ground, self.obs)
            q.clock.ticks += n
            return 0.0
        if self.bank.blend_left_s <= 0.0:
            active = self.bank.active
            ctrl = self.bank.controllers[active]
            run, target = ((self._realistic_runners[active], self.ref) if aref is None
                           else (self._realistic_attitude_runners[active], aref))
            done, thrust_sum, ok = run(q.x, target, n, self.now_s, dt, ctrl.gains, ctrl.model, q._p, ctrl.mem, q._w,
                                       self.obs, self._out, self.command, rp.arrays, rp.options)
            q.clock.ticks += done
            if not ok:
                self._nonfinite()
            return thrust_sum
        thrust_sum = 0.0
        for k in range(n):
            if aref is not None:
                cmd = self.bank.update_attitude(self.obs, aref, dt)
            else:
                taylor_reference(self.ref, k * dt, self._ref_k)
                cmd = self.bank.update(self.obs, self._ref_k, dt)
            if not np.all(np.isfinite(cmd)):
                self._nonfinite()
                break
            u1 = rp.tick(q.x, cmd, q.time_s, dt, q._w, q._p, True, False, self.obs)
            q.clock.ticks += 1
            self.command[:] = rp.allocated
            self.bank.record_applied_thrust(u1)
            thrust_sum += u1
        return thrust_sum

    def _step_attitude(self, aref: np.ndarray, n: int, dt: float) -> float:
        """n ticks of the active loop's attitude path on aref (A_*, held over the chunk); the sum of u1 (N)."""
        thrust_sum = 0.0
        if self.bank.blend_left_s > 0.0:
            for k in range(n):
                if k:
                    observe(self.quad.x, self.obs)
                self.command[:] = self.bank.update_attitude(self.obs, aref, dt)
                if not np.all(np.isfinite(self.command)):
                    self._nonfinite()
                    break
                self.quad.step(self.command[0], self.command[1:4])
                self.bank.record_applied_thrust(self.quad.applied_thrust_n)
                thrust_sum += self.quad.applied_thrust_n
            return thrust_sum
        active = self.bank.active
        ctrl = self.bank.controllers[active]
        q = self.quad
        done, _clipped, thrust_sum, ok = self._attitude_runners[active](
            q.x, aref, n, q.time_s, dt, ctrl.gains, ctrl.model, q._p, ctrl.mem, q._w, self.obs, self._out,
            self.command, q._work)
        q.clock.ticks += done
        if not ok:
            self._nonfinite()
        return thrust_sum

    def thrust_n_from_normalised(self, thrust: float) -> float:
        """Collective thrust (N) of a normalised thrust 0..1 as PX4 reads it: MPC_THR_HOVER hovers (linear)."""
        return float(thrust) * self.plant.hover_thrust_n / self.param("MPC_THR_HOVER")

    def _nonfinite(self) -> None:
        """The inner loop produced NaN / inf: motors off now; the numerical guard terminates at the end of the step."""
        self.command[:] = 0.0
        self.fault = "inner loop output not finite"

    @property
    def tilt_rad(self) -> float:
        """Tilt of the thrust axis from vertical, rad."""
        return float(math.acos(max(-1.0, min(1.0, math.cos(self.obs[O_EULER]) * math.cos(self.obs[O_EULER + 1])))))
