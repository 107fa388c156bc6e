"""Failsafes, PX4 commander style: one small class per condition behind one interface, and the manager that turns
their verdicts into actions on the simulation clock.

Each failsafe is a `Failsafe` with `check(state, params, now_s) -> Verdict | None`: None while its condition is
fine, else what PX4 would do about it (the action, the STATUSTEXT, how it clears, whether the user may take
over). The `FailsafeManager` calls every check once per I/O tick (the end of `Vehicle.step`; one its parameters
turn off is skipped, `needs_check`: it could only answer None) with a `FailsafeState` of plain floats, and follows
PX4's failsafe framework (commander/failsafe/framework.cpp):

- An action is taken on the condition's rising edge (or when it gets worse: battery low -> critical ->
  emergency), never before; while several are active the most severe one wins (PX4's action order).
- Mode actions (Hold, Return, Land) whose takeover is "auto" first hold for COM_FAIL_ACT_T (PX4's "Failsafe
  activated, entering Hold for N seconds"), then act. Disarm and Terminate act at once.
- A mode change the user commands while a failsafe is active is a takeover: the failsafe no longer forces its
  mode (except Terminate / Disarm, which allow none).
- Clearing: WHEN_CONDITION_CLEARS ends the failsafe when the condition does; ON_MODE_CHANGE_OR_DISARM when the
  condition has cleared and the user changed mode (before or after) or the vehicle disarmed (PX4's Hold /
  Return / Land for GCS loss and the geofence: the vehicle stays in the failsafe mode after the link comes
  back); NEVER (Terminate) until a reboot. The vehicle stays in its mode when a failsafe ends (PX4 would return
  to the mode the user last chose for WHEN_CONDITION_CLEARS; see `BatteryLevel`).
- `vehicle.failsafe` (HEARTBEAT system_status CRITICAL while armed) is True while an action above a warning is
  in force; a termination shows as MAV_STATE_FLIGHT_TERMINATION until a reboot.

The numerical guard: a non-finite inner-loop output or physics state, or a state outside the named envelope
(ENVELOPE_*: body rate, speed, distance from home), terminates the flight (motors off, disarmed, arming refused
until a reboot; PX4's failure detector with flight termination enabled) with an EMERGENCY STATUSTEXT, instead
of raising; a tilt past 90 deg only warns, as PX4's failure detector does by default. Per tick everything here is plain
float comparisons on one `tolist()` of the state.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from flightstack.params import ParamStore

# MAV_SEVERITY
SEVERITY_EMERGENCY = 0
SEVERITY_CRITICAL = 2
SEVERITY_WARNING = 4
SEVERITY_INFO = 6

#: The numerical guard's envelope: beyond any of these the simulation is treated as diverged (terminate). They
#: are far outside anything a recovering flight reaches: today's tuned loops, given an offboard position step of
#: 10 m from the ground, flip over and spin at up to ~130 rad/s and ~33 m/s before they recover.
#: Magnitude of the body rates (rad/s), ~11,000 deg/s.
ENVELOPE_BODY_RATE_RAD_S = 200.0
#: Speed (m/s).
ENVELOPE_SPEED_M_S = 100.0
#: Distance from home (m).
ENVELOPE_DISTANCE_M = 20_000.0
#: Tilt of the thrust axis from vertical (rad) beyond which the guard warns "attitude failure" (PX4's failure
#: detector with its default CBRK_FLIGHTTERM: a warning, no termination).
ATTITUDE_FAILURE_TILT_RAD = math.radians(90.0)
#: COM_FAIL_ACT_T below this (s) means no delay (PX4: 0.1 s).
MIN_ACTION_DELAY_S = 0.1


class Action(enum.IntEnum):
    """What a failsafe does; a larger value takes precedence (PX4's FailsafeBase::Action order)."""

    NONE = 0
    WARN = 1
    FALLBACK = 2  # a mode fallback (offboard loss to Position)
    HOLD = 3
    RTL = 4
    LAND = 5
    DISARM = 6
    TERMINATE = 7


class Clear(enum.Enum):
    """When an active failsafe ends (PX4's ClearCondition)."""

    WHEN_CONDITION_CLEARS = "when the condition clears"
    ON_MODE_CHANGE_OR_DISARM = "when the condition has cleared and the mode changed or the vehicle disarmed"
    NEVER = "never (reboot)"


class Takeover(enum.Enum):
    """Whether a commanded mode change overrides the failsafe (PX4's UserTakeoverAllowed, no sticks here)."""

    MODE_SWITCH = "at once"
    AUTO = "at once; mode actions first hold for COM_FAIL_ACT_T"
    NEVER = "never"


#: The mode a mode action puts the vehicle in.
ACTION_MODES = {Action.FALLBACK: "POSCTL", Action.HOLD: "AUTO.LOITER", Action.RTL: "AUTO.RTL", Action.LAND: "AUTO.LAND"}
#: How STATUSTEXTs name the mode actions (as QGroundControl does).
ACTION_NAMES = {Action.FALLBACK: "Position", Action.HOLD: "Hold", Action.RTL: "Return", Action.LAND: "Land"}


@dataclass(frozen=True)
class Verdict:
    """What a failing check asks for: action, STATUSTEXT text and severity, clearing, takeover, the mode for a
    mode action (default ACTION_MODES[action]) and an escalation level (a higher level acts again)."""

    action: Action
    text: str
    severity: int = SEVERITY_CRITICAL
    clear: Clear = Clear.WHEN_CONDITION_CLEARS
    takeover: Takeover = Takeover.AUTO
    mode: str | None = None
    level: int = 0

    @property
    def target_mode(self) -> str | None:
        """The mode this verdict switches to, None for non-mode actions."""
        return self.mode or ACTION_MODES.get(self.action)


class FailsafeState:
    """What the failsafes read, refilled once per I/O tick: plain floats, world z-up relative to home, SI."""

    __slots__ = ("armed", "landed", "terminated", "mode", "x", "command", "battery_remaining", "gcs_heartbeat_s",
                 "offboard_setpoint_s", "fault", "manual_s", "needs_manual", "home_set", "estimate_ok")

    def __init__(self) -> None:
        self.armed = False
        self.landed = True
        self.terminated = False
        self.mode = "AUTO.LOITER"
        self.x: list[float] = [0.0] * 13  # the plant state, layout sitl.dynamics.X_*
        self.command: list[float] = [0.0] * 4  # [u1 N, tau N m body FLU]
        self.battery_remaining = 1.0  # 0..1
        self.gcs_heartbeat_s: float | None = None  # sim s of the last GCS HEARTBEAT, None before the first
        self.offboard_setpoint_s: float | None = None  # sim s the last offboard setpoint arrived
        self.fault: str | None = None  # what the step found not finite, None if nothing
        self.manual_s: float | None = None  # sim s of the last accepted MANUAL_CONTROL, None before the first
        self.needs_manual = False  # the mode is a stick mode (POSCTL, ALTCTL, STABILIZED)
        self.home_set = False  # home position valid (Return possible)
        self.estimate_ok = True  # the estimator's solution is valid (a realistic profile's EKF healthy)


class Failsafe(Protocol):
    """One failsafe condition (a stateless one may also define `enabled(params) -> bool`: see needs_check)."""

    name: str
    #: The parameters check() reads from its params mapping.
    params: tuple[str, ...]
    #: STATUSTEXT (INFO) when the condition clears after having failed; empty for none.
    recovered_text: str

    def check(self, state: FailsafeState, params: dict[str, float], now_s: float) -> Verdict | None:
        """None while the condition is fine, else the verdict (now_s: sim s)."""


def needs_check(failsafe: Failsafe, params: dict[str, float]) -> bool:
    """Whether the manager must call failsafe.check under these parameters: a stateless failsafe may define
    `enabled(params)`, False when its check returns None whatever the state and time (its action or its limits
    off), and is then skipped until a parameter change turns it on; every other failsafe is always called."""
    own = getattr(failsafe, "enabled", None)
    return True if own is None else bool(own(params))


#: A failsafe's bound check: (state, params, now_s) -> verdict or None.
CheckFn = Callable[[FailsafeState, dict[str, float], float], Verdict | None]


# ------------------------------------------------------------------------------------------ the failsafes

_DLL_VERDICTS = {
    1: Verdict(Action.HOLD, "GCS connection lost: failsafe Hold", clear=Clear.ON_MODE_CHANGE_OR_DISARM),
    2: Verdict(Action.RTL, "GCS connection lost: failsafe Return", clear=Clear.ON_MODE_CHANGE_OR_DISARM),
    3: Verdict(Action.LAND, "GCS connection lost: failsafe Land", clear=Clear.ON_MODE_CHANGE_OR_DISARM),
    5: Verdict(Action.TERMINATE, "GCS connection lost: flight termination", SEVERITY_EMERGENCY, Clear.NEVER,
               Takeover.NEVER),
    6: Verdict(Action.DISARM, "GCS connection lost: failsafe Disarm", SEVERITY_EMERGENCY,
               takeover=Takeover.NEVER),
}


class GcsLinkLoss:
    """NAV_DLL_ACT once no GCS HEARTBEAT came for COM_DL_LOSS_T; armed only once a GCS was seen, acts only when
    armed and flying and not in Land (PX4's COM_DLL_EXCEPT = 0)."""

    name = "gcs_link"
    params = ("NAV_DLL_ACT", "COM_DL_LOSS_T")
    recovered_text = "GCS connection regained"

    def enabled(self, params: dict[str, float]) -> bool:
        """NAV_DLL_ACT has an action (0: disabled, check() always None)."""
        return params["NAV_DLL_ACT"] in _DLL_VERDICTS

    def check(self, state: FailsafeState, params: dict[str, float], now_s: float) -> Verdict | None:
        verdict = _DLL_VERDICTS.get(params["NAV_DLL_ACT"])
        last = state.gcs_heartbeat_s
        if verdict is None or last is None or not state.armed or state.landed or state.mode == "AUTO.LAND":
            return None
        return verdict if now_s - last > params["COM_DL_LOSS_T"] else None


def _obl(action: Action, mode: str | None = None, severity: int = SEVERITY_WARNING) -> Verdict:
    target = mode or ACTION_MODES.get(action) or action.name.title()
    takeover = Takeover.NEVER if action >= Action.DISARM else Takeover.MODE_SWITCH
    return Verdict(action, f"Offboard setpoints lost: failsafe {target}", severity, takeover=takeover, mode=mode)


#: COM_OBL_RC_ACT: 0 Position, 1 Altitude, 2 Manual (both Position here: no stick modes), 3 Return, 4 Land,
#: 5 Hold, 6 Terminate, 7 Disarm.
_OBL_VERDICTS = {
    0: _obl(Action.FALLBACK), 1: _obl(Action.FALLBACK), 2: _obl(Action.FALLBACK), 3: _obl(Action.RTL),
    4: _obl(Action.LAND), 5: _obl(Action.HOLD), 6: _obl(Action.TERMINATE, severity=SEVERITY_EMERGENCY),
    7: _obl(Action.DISARM, severity=SEVERITY_EMERGENCY),
}


class OffboardLoss:
    """In OFFBOARD, COM_OBL_RC_ACT once no setpoint came for COM_OF_LOSS_T (a mode fallback: the user may switch
    at once, no COM_FAIL_ACT_T hold); ends when the vehicle leaves OFFBOARD (re-entering needs setpoints)."""

    name = "offboard"
    params = ("COM_OF_LOSS_T", "COM_OBL_RC_ACT")
    recovered_text = ""

    def check(self, state: FailsafeState, params: dict[str, float], now_s: float) -> Verdict | None:
        if state.mode != "OFFBOARD":
            return None
        last = state.offboard_setpoint_s
        if last is not None and now_s - last <= params["COM_OF_LOSS_T"]:
            return None
        return _OBL_VERDICTS.get(params["COM_OBL_RC_ACT"], _OBL_VERDICTS[0])


def _rcl(action: Action, mode: str | None = None, severity: int = SEVERITY_CRITICAL) -> Verdict:
    target = mode or ACTION_NAMES.get(action) or action.name.title()
    takeover = Takeover.NEVER if action >= Action.DISARM else Takeover.AUTO
    clear = Clear.NEVER if action is Action.TERMINATE else Clear.WHEN_CONDITION_CLEARS
    return Verdict(action, f"Manual control lost: failsafe {target}", severity, clear, takeover, mode)


#: NAV_RCL_ACT: 1 Hold, 2 Return (Land when home is not set, as PX4), 3 Land, 5 Terminate, 6 Disarm (0: off).
_RCL_VERDICTS = {
    1: _rcl(Action.HOLD), 2: _rcl(Action.RTL), 3: _rcl(Action.LAND),
    5: _rcl(Action.TERMINATE, severity=SEVERITY_EMERGENCY), 6: _rcl(Action.DISARM, severity=SEVERITY_EMERGENCY),
}
_RCL_NO_HOME = _rcl(Action.LAND)


class ManualControlLoss:
    """NAV_RCL_ACT once no MANUAL_CONTROL came for COM_RC_LOSS_T while armed, flying and in a stick mode that needs
    it (ALTCTL and STABILIZED always; POSCTL once it has had sticks, else it holds as before). Latched until sticks
    come back (or disarm), so the COM_FAIL_ACT_T hold in Hold does not clear it."""

    name = "manual_control"
    params = ("COM_RC_LOSS_T", "NAV_RCL_ACT")
    recovered_text = "Manual control regained"

    def __init__(self) -> None:
        self._lost = False

    def check(self, state: FailsafeState, params: dict[str, float], now_s: float) -> Verdict | None:
        verdict = _RCL_VERDICTS.get(params["NAV_RCL_ACT"])
        last = state.manual_s
        fresh = last is not None and now_s - last <= params["COM_RC_LOSS_T"]
        if verdict is None or not state.armed or fresh:
            self._lost = False
            return None
        if not self._lost and state.needs_manual and not state.landed:
            self._lost = last is not None or state.mode != "POSCTL"
        if not self._lost:
            return None
        if verdict.action is Action.RTL and not state.home_set:
            return _RCL_NO_HOME
        return verdict


_ESTIMATE_LOST = Verdict(Action.LAND, "Position estimate invalid: failsafe Land", takeover=Takeover.MODE_SWITCH)


class EstimateLoss:
    """The estimate invalid (a realistic profile's EKF not healthy: GPS withheld, a diverged filter) for
    COM_POS_FS_DELAY while armed and flying, not in Land: Land at once (PX4 descends when its local position goes
    invalid in a mode that needs it); ends when the estimate is good again (the vehicle stays in Land)."""

    name = "estimate"
    params = ("COM_POS_FS_DELAY",)
    recovered_text = "Position estimate valid again"

    def __init__(self) -> None:
        self._invalid_since_s: float | None = None

    def check(self, state: FailsafeState, params: dict[str, float], now_s: float) -> Verdict | None:
        if state.estimate_ok or not state.armed or state.landed or state.mode == "AUTO.LAND":
            self._invalid_since_s = None
            return None
        if self._invalid_since_s is None:
            self._invalid_since_s = now_s
        return _ESTIMATE_LOST if now_s - self._invalid_since_s >= params["COM_POS_FS_DELAY"] else None


_GF_VERDICTS = {
    1: Verdict(Action.WARN, "Geofence breached", SEVERITY_WARNING),
    2: Verdict(Action.HOLD, "Geofence breached: failsafe Hold", clear=Clear.ON_MODE_CHANGE_OR_DISARM,
               takeover=Takeover.MODE_SWITCH),
    3: Verdict(Action.RTL, "Geofence breached: failsafe Return", clear=Clear.ON_MODE_CHANGE_OR_DISARM),
    4: Verdict(Action.TERMINATE, "Geofence breached: flight termination", SEVERITY_EMERGENCY, Clear.NEVER,
               Takeover.NEVER),
    5: Verdict(Action.LAND, "Geofence breached: failsafe Land", clear=Clear.ON_MODE_CHANGE_OR_DISARM),
}


class Geofence:
    """GF_ACTION while farther than GF_MAX_HOR_DIST from home horizontally or higher than GF_MAX_VER_DIST above
    it (0 = that limit off); armed and flying only. PX4's GF_PREDICT (breach predicted from the braking
    distance) is not modelled: the current position is checked."""

    name = "geofence"
    params = ("GF_ACTION", "GF_MAX_HOR_DIST", "GF_MAX_VER_DIST")
    recovered_text = "Geofence: back inside"

    def enabled(self, params: dict[str, float]) -> bool:
        """GF_ACTION has an action and a limit is on (else check() is always None)."""
        return params["GF_ACTION"] in _GF_VERDICTS and (params["GF_MAX_HOR_DIST"] > 0.0
                                                        or params["GF_MAX_VER_DIST"] > 0.0)

    def check(self, state: FailsafeState, params: dict[str, float], now_s: float) -> Verdict | None:
        verdict = _GF_VERDICTS.get(params["GF_ACTION"])
        if verdict is None or not state.armed or state.landed:
            return None
        x = state.x
        hor = params["GF_MAX_HOR_DIST"]
        ver = params["GF_MAX_VER_DIST"]
        if (hor > 0.0 and x[0] * x[0] + x[1] * x[1] > hor * hor) or (ver > 0.0 and x[2] > ver):
            return verdict
        return None


class BatteryWarning(enum.IntEnum):
    """battery_status.warning (PX4)."""

    NONE = 0
    LOW = 1
    CRITICAL = 2
    EMERGENCY = 3


#: The members, looked up once (reading an Enum member off its class costs ~70 ns on Python 3.11; BatteryLevel reads
#: them every tick).
_BAT_NONE, _BAT_LOW, _BAT_CRITICAL, _BAT_EMERGENCY = (BatteryWarning.NONE, BatteryWarning.LOW, BatteryWarning.CRITICAL,
                                                      BatteryWarning.EMERGENCY)


def _bat(level: BatteryWarning, action: Action, text: str, severity: int) -> Verdict:
    return Verdict(action, text, severity, level=int(level))


#: (warning, COM_LOW_BAT_ACT) -> verdict, as PX4's fromBatteryWarningActParam: 0 Warning, 1 Return (at critical
#: and emergency), 2 Land, 3 Return at critical and Land at emergency.
_BAT_VERDICTS = {}
for _act in range(4):
    _BAT_VERDICTS[(BatteryWarning.LOW, _act)] = _bat(BatteryWarning.LOW, Action.WARN,
                                                     "Low battery level, return advised", SEVERITY_WARNING)
    _crit = {0: Action.WARN, 1: Action.RTL, 2: Action.LAND, 3: Action.RTL}[_act]
    _emerg = {0: Action.WARN, 1: Action.RTL, 2: Action.LAND, 3: Action.LAND}[_act]
    _BAT_VERDICTS[(BatteryWarning.CRITICAL, _act)] = _bat(
        BatteryWarning.CRITICAL, _crit,
        f"Critical battery: failsafe {ACTION_NAMES[_crit]}" if _crit > Action.WARN else "Critical battery, land now",
        SEVERITY_CRITICAL)
    _BAT_VERDICTS[(BatteryWarning.EMERGENCY, _act)] = _bat(
        BatteryWarning.EMERGENCY, _emerg,
        f"Emergency battery: failsafe {ACTION_NAMES[_emerg]}" if _emerg > Action.WARN
        else "Emergency battery, land immediately", SEVERITY_EMERGENCY)
del _act, _crit, _emerg


class BatteryLevel:
    """Battery warnings from the remaining charge (BAT_LOW_THR, BAT_CRIT_THR, BAT_EMERGEN_THR) and
    COM_LOW_BAT_ACT; armed only. As PX4, only a warning worse than the one at arming acts (else it warns), and
    the actions clear when the warning does (the charge only falls, so in flight they do not)."""

    name = "battery"
    params = ("BAT_LOW_THR", "BAT_CRIT_THR", "BAT_EMERGEN_THR", "COM_LOW_BAT_ACT")
    recovered_text = ""

    def __init__(self) -> None:
        self._was_armed = False
        self._at_arming = BatteryWarning.NONE

    @staticmethod
    def warning(remaining: float, params: dict[str, float]) -> BatteryWarning:
        """The warning level of a state of charge (0..1)."""
        if remaining < params["BAT_EMERGEN_THR"]:
            return _BAT_EMERGENCY
        if remaining < params["BAT_CRIT_THR"]:
            return _BAT_CRITICAL
        if remaining < params["BAT_LOW_THR"]:
            return _BAT_LOW
        return _BAT_NONE

    def check(self, state: FailsafeState, params: dict[str, float], now_s: float) -> Verdict | None:
        level = self.warning(state.battery_remaining, params)
        armed = state.armed
        if armed and not self._was_armed:
            self._at_arming = level
        self._was_armed = armed
        if level is _BAT_NONE or not armed:
            return None
        action = params["COM_LOW_BAT_ACT"] if level > self._at_arming else 0
        return _BAT_VERDICTS[(level, action if action in range(4) else 0)]


#: The envelope's limits squared (the guard compares squared norms).
_BODY_RATE2 = ENVELOPE_BODY_RATE_RAD_S ** 2
_SPEED2 = ENVELOPE_SPEED_M_S ** 2
_DISTANCE2 = ENVELOPE_DISTANCE_M ** 2


def _outside_envelope(x: list[float]) -> str | None:
    """Why the state x (layout sitl.dynamics.X_*) is outside the envelope (ENVELOPE_*), None while inside."""
    if x[10] * x[10] + x[11] * x[11] + x[12] * x[12] > _BODY_RATE2:
        return f"body rate over {ENVELOPE_BODY_RATE_RAD_S:g} rad/s"
    if x[3] * x[3] + x[4] * x[4] + x[5] * x[5] > _SPEED2:
        return f"speed over {ENVELOPE_SPEED_M_S:g} m/s"
    if x[0] * x[0] + x[1] * x[1] + x[2] * x[2] > _DISTANCE2:
        return f"over {ENVELOPE_DISTANCE_M / 1000:g} km from home"
    return None


_ATTITUDE_FAILURE = Verdict(Action.WARN, f"Attitude failure: tilt over {math.degrees(ATTITUDE_FAILURE_TILT_RAD):g} deg",
                            SEVERITY_CRITICAL)


class NumericalGuard:
    """Flight termination when the step found a non-finite inner-loop output or physics state, or the state is
    non-finite or outside the envelope (ENVELOPE_*) while armed; never clears (reboot), as PX4's termination.
    A tilt past ATTITUDE_FAILURE_TILT_RAD while armed is a warning (PX4's attitude failure detector)."""

    name = "numerical"
    params = ()
    recovered_text = ""

    _COS_TILT = math.cos(ATTITUDE_FAILURE_TILT_RAD)

    def check(self, state: FailsafeState, params: dict[str, float], now_s: float) -> Verdict | None:
        if state.terminated:
            return None
        why = state.fault
        x = state.x
        if why is None and not math.isfinite(sum(x) + sum(state.command)):
            why = "state not finite"
        if why is None and state.armed:
            why = _outside_envelope(x)
            if why is None:
                return _ATTITUDE_FAILURE if 1.0 - 2.0 * (x[7] * x[7] + x[8] * x[8]) < self._COS_TILT else None
        if why is None:
            return None
        return Verdict(Action.TERMINATE, f"Numerical guard: {why}: flight terminated"[:50], SEVERITY_EMERGENCY,
                       Clear.NEVER, Takeover.NEVER)



def all_failsafes() -> list[Failsafe]:
    """One instance of every failsafe, most severe first."""
    return [NumericalGuard(), EstimateLoss(), GcsLinkLoss(), ManualControlLoss(), Geofence(), BatteryLevel(),
            OffboardLoss()]


# ------------------------------------------------------------------------------------------ the manager


class FailsafeVehicle(Protocol):
    """What the manager reads and commands (flightstack.vehicle.Vehicle)."""

    armed: bool
    terminated: bool
    failsafe: bool
    fault: str | None
    mode_requests: int
    last_gcs_heartbeat_s: float | None

    def say(self, text: str, severity: int = SEVERITY_INFO) -> None:
        """Queue a STATUSTEXT."""

    def set_mode(self, name: str, reason: str = "commanded") -> str | None:
        """Change mode; None on success."""

    def disarm(self, reason: str = "", force: bool = False) -> str | None:
        """Disarm."""

    def terminate(self, reason: str) -> None:
        """Motors off for good (until a reboot)."""


@dataclass
class ActiveFailsafe:
    """One failsafe in force: its verdict, since when (sim s), whether its condition still fails, whether the
    user took over, and when a delayed action is due (sim s, None if none)."""

    verdict: Verdict
    since_s: float
    failing: bool = True
    taken_over: bool = False
    due_s: float | None = None


class FailsafeManager:
    """Evaluates every failsafe once per I/O tick and acts as PX4's failsafe framework does (module docstring)."""

    def __init__(self, vehicle: FailsafeVehicle, params: ParamStore, landed_speed_m_s: float,
                 ground_m: float, failsafes: list[Failsafe] | None = None) -> None:
        self.vehicle = vehicle
        self.failsafes = failsafes if failsafes is not None else all_failsafes()
        #: (name, bound check or None when not enabled under the parameters, recovered_text) of each failsafe in
        #: order, for the per-tick loop (refreshed with the parameters)
        self._checks: tuple[tuple[str, CheckFn | None, str], ...] = ()
        self.state = FailsafeState()
        self.active: dict[str, ActiveFailsafe] = {}
        self._landed_speed2 = landed_speed_m_s * landed_speed_m_s
        self._ground_m = ground_m
        self._names = tuple(sorted({"COM_FAIL_ACT_T", *(n for f in self.failsafes for n in f.params)}))
        self._params: dict[str, float] = {}
        self._refresh(params, frozenset(self._names))
        self._unsubscribe = params.subscribe(self._refresh)
        self._was_armed = vehicle.armed
        self._mode_requests = vehicle.mode_requests

    def close(self) -> None:
        """Stop following the parameters (the vehicle is being replaced: a reboot)."""
        self._unsubscribe()

    def _refresh(self, store: ParamStore, changed: frozenset[str]) -> None:
        if not changed.isdisjoint(self._names):
            self._params = params = {name: store.get(name) for name in self._names}
            self._checks = tuple((fs.name, fs.check if needs_check(fs, params) else None, fs.recovered_text)
                                 for fs in self.failsafes)

    def _fill(self, vehicle, now_s: float) -> FailsafeState:
        s = self.state
        # what the autopilot believes (the estimate on a realistic profile); touching the ground is the truth's contact
        truth = vehicle.quad.x
        x = getattr(vehicle, "state_x", truth).tolist()
        s.x = x
        s.command = vehicle.command.tolist()
        s.armed = vehicle.armed
        s.terminated = vehicle.terminated
        s.landed = (truth.item(2) <= self._ground_m
                    and x[3] * x[3] + x[4] * x[4] + x[5] * x[5] < self._landed_speed2)
        mode = vehicle.mode
        s.mode = mode.name
        s.battery_remaining = vehicle.battery.remaining
        s.gcs_heartbeat_s = vehicle.last_gcs_heartbeat_s
        sp = vehicle.offboard.setpoint
        s.offboard_setpoint_s = None if sp is None else sp.received_s
        s.fault = vehicle.fault
        manual = getattr(vehicle, "manual", None)
        s.manual_s = None if manual is None else manual.received_s
        s.needs_manual = getattr(mode, "needs_manual", False)
        s.home_set = getattr(vehicle, "home_set", True)
        s.estimate_ok = getattr(vehicle, "estimator_healthy", True)
        return s

    def update(self, now_s: float) -> None:
        """Evaluate every failsafe at sim time now_s and act on what changed."""
        v = self.vehicle
        state = self._fill(v, now_s)
        active = self.active
        if v.armed != self._was_armed:  # arming or disarming clears what waits for a disarm, and any takeover
            self._was_armed = v.armed
            for name, a in list(active.items()):
                a.taken_over = False
                if not a.failing and a.verdict.clear is Clear.ON_MODE_CHANGE_OR_DISARM:
                    del active[name]
        if v.mode_requests != self._mode_requests:  # the user chose a mode: takeover, where allowed
            self._mode_requests = v.mode_requests
            for name, a in list(active.items()):
                if a.verdict.takeover is not Takeover.NEVER:
                    a.taken_over = True
                    a.due_s = None
                if not a.failing and a.verdict.clear is Clear.ON_MODE_CHANGE_OR_DISARM:
                    del active[name]
        triggered: list[tuple[str, ActiveFailsafe]] = []
        params = self._params
        for name, check, recovered_text in self._checks:
            verdict = None if check is None else check(state, params, now_s)
            if verdict is not None:
                current = active.get(name)
                if current is None or verdict.action > current.verdict.action or verdict.level > current.verdict.level:
                    entry = ActiveFailsafe(verdict, now_s)
                    active[name] = entry
                    triggered.append((name, entry))
                elif not current.failing:
                    current.failing = True
            elif active:  # nearly every tick nothing is in force: no entry to look up
                current = active.get(name)
                if current is not None and current.failing:
                    current.failing = False
                    if recovered_text:
                        v.say(recovered_text, SEVERITY_INFO)
                    if current.verdict.clear is Clear.WHEN_CONDITION_CLEARS or (
                            current.taken_over and current.verdict.clear is Clear.ON_MODE_CHANGE_OR_DISARM):
                        del active[name]
        if triggered:
            self._trigger(triggered, now_s)
        if not active:  # nearly every tick: nothing in force
            v.failsafe = v.terminated
        else:
            for a in active.values():
                if a.due_s is not None and now_s >= a.due_s:
                    a.due_s = None
                    if not a.taken_over:
                        self._act(a.verdict)
            v.failsafe = v.terminated or (v.armed and any(a.verdict.action > Action.WARN and not a.taken_over
                                                          for a in active.values()))
        if v.fault is not None and v.terminated:
            v.fault = None

    def _trigger(self, triggered: list[tuple[str, ActiveFailsafe]], now_s: float) -> None:
        v = self.vehicle
        names = {name for name, _ in triggered}
        # the most severe action in force wins: a new, milder failsafe only says so
        in_force = max((a.verdict.action for n, a in self.active.items() if n not in names and not a.taken_over),
                       default=Action.NONE)
        _, entry = max(triggered, key=lambda t: t[1].verdict.action)
        for _, other in triggered:
            if other is not entry:
                v.say(other.verdict.text, other.verdict.severity)
        verdict = entry.verdict
        if verdict.action <= Action.WARN or verdict.action < in_force:
            v.say(verdict.text, verdict.severity)
            return
        if verdict.action >= Action.HOLD:  # a new failsafe ends any takeover (PX4: actions from Hold up)
            for other in self.active.values():
                other.taken_over = False
        delay = float(self._params["COM_FAIL_ACT_T"])
        if (verdict.takeover is Takeover.AUTO and delay >= MIN_ACTION_DELAY_S
                and verdict.action in (Action.HOLD, Action.RTL, Action.LAND)):
            v.say(f"{verdict.text} in {delay:g} s (Hold)"[:50], verdict.severity)
            self._hold(v)
            if verdict.action != Action.HOLD:
                entry.due_s = now_s + delay
            return
        v.say(verdict.text, verdict.severity)
        self._act(verdict)

    def _act(self, verdict: Verdict) -> None:
        v = self.vehicle
        if verdict.action is Action.TERMINATE:
            v.terminate(verdict.text)
        elif verdict.action is Action.DISARM:
            v.disarm("failsafe", force=True)
        elif verdict.action is Action.HOLD:
            self._hold(v)
        else:
            mode = verdict.target_mode
            if mode is not None and v.mode.name != mode and v.set_mode(mode, "failsafe") is not None:
                self._hold(v)

    @staticmethod
    def _hold(v) -> None:
        """Hold here: switch to AUTO.LOITER, or brake again if already in it (a reposition is cancelled)."""
        if v.mode.name == "AUTO.LOITER":
            v.mode.on_activation(v)
        else:
            v.set_mode("AUTO.LOITER", "failsafe")
