"""Every vehicle parameter, declared once (PX4 ``*_params.yaml`` style), and the store the MAVLink parameter
protocol serves.

- :func:`declarations` is the table: PX4's own parameters with PX4 v1.15 names, types and defaults (what
  MAVSDK, QGroundControl and MAVProxy read and write), our own (``CTRL_TYPE``, ``SIM_DRAG``), and one REAL32
  parameter per controller gain, generated from every module :func:`flightstack.control.controller_modules`
  finds (``PD_KP_X`` is gain ``kp_x`` of ``pd``), so a new controller brings its parameters with it. The
  table is sorted by name; a parameter's MAVLink index is its position in it.
- :func:`encode_param_value` / :func:`decode_param_value`: PX4 sends an INT32 parameter bit for bit in the
  float field of PARAM_VALUE / PARAM_SET (the int's 4 bytes read as a little-endian float32).
- :class:`ParamStore`: the values, with range and type checks on every set, and the single "parameters
  updated" hook (:meth:`ParamStore.subscribe`) through which components get their values.

Values are SI (the unit is in each declaration). A REAL32 value is held as the Python float it was set to
(so the defaults equal the declared numbers exactly); it becomes float32 only on the wire.
"""

from __future__ import annotations

import enum
import functools
import math
import numbers
import operator
import re
import struct
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass

PARAM_ID_LEN = 16  # MAVLink param_id is char[16], NUL-terminated only when shorter
_NAME_RE = re.compile(r"^[A-Z][A-Z0-9_]*$")
_INT32_MIN = -(2**31)
_INT32_MAX = 2**31 - 1


class ParamType(enum.IntEnum):
    """The MAV_PARAM_TYPE of a parameter (the two PX4 uses)."""

    INT32 = 6
    REAL32 = 9


@dataclass(frozen=True)
class ParamDef:
    """One parameter: name (<= 16 chars, upper case), type, default, allowed range [minimum, maximum] (SI,
    inclusive), unit and meaning. INT32 default and bounds are ints; REAL32 ones are stored as floats."""

    name: str
    type: ParamType
    default: int | float
    minimum: int | float
    maximum: int | float
    unit: str = ""
    description: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not _NAME_RE.match(self.name) or len(self.name) > PARAM_ID_LEN:
            raise ValueError(f"parameter name {self.name!r}: need 1..{PARAM_ID_LEN} chars of A-Z, 0-9, _ "
                             "starting with a letter")
        try:
            ptype = ParamType(self.type)
        except ValueError:
            raise ValueError(f"{self.name}: unknown parameter type {self.type!r}") from None
        object.__setattr__(self, "type", ptype)
        fields = {"default": self.default, "minimum": self.minimum, "maximum": self.maximum}
        for field, v in fields.items():
            if isinstance(v, bool) or not isinstance(v, numbers.Real):
                raise ValueError(f"{self.name}: {field} {v!r} is not a number")
            if ptype is ParamType.INT32:
                if not isinstance(v, numbers.Integral):
                    raise ValueError(f"{self.name}: INT32 {field} {v!r} is not an int")
                if not _INT32_MIN <= int(v) <= _INT32_MAX:
                    raise ValueError(f"{self.name}: {field} {v} does not fit in int32")
                object.__setattr__(self, field, int(v))
            else:
                if not math.isfinite(float(v)):
                    raise ValueError(f"{self.name}: {field} {v!r} is not finite")
                object.__setattr__(self, field, float(v))
        if not self.minimum <= self.default <= self.maximum:
            raise ValueError(f"{self.name}: default {self.default} outside [{self.minimum}, {self.maximum}]")
        if not isinstance(self.unit, str) or not isinstance(self.description, str):
            raise ValueError(f"{self.name}: unit and description must be strings")


def _i(name, default, lo, hi, unit, description) -> ParamDef:
    return ParamDef(name, ParamType.INT32, default, lo, hi, unit, description)


def _f(name, default, lo, hi, unit, description) -> ParamDef:
    return ParamDef(name, ParamType.REAL32, default, lo, hi, unit, description)


#: PX4's parameters we implement, with PX4 v1.15 names, types, defaults and ranges.
#: Where PX4 gives no maximum (MPC_LAND_SPEED) the bound is ours and says so.
PX4_PARAMS: tuple[ParamDef, ...] = (
    # mission / navigator
    _f("MIS_TAKEOFF_ALT", 2.5, 0.0, 80.0, "m", "Take-off altitude (above home), used when a takeoff gives none"),
    _f("NAV_ACC_RAD", 2.0, 0.05, 200.0, "m", "Default waypoint acceptance radius (multicopter default)"),
    # multicopter position control
    _f("MPC_XY_CRUISE", 5.0, 3.0, 20.0, "m/s", "Default horizontal velocity in autonomous modes"),
    _f("MPC_XY_VEL_MAX", 12.0, 0.0, 20.0, "m/s", "Maximum horizontal velocity"),
    _f("MPC_Z_VEL_MAX_UP", 3.0, 0.5, 8.0, "m/s", "Maximum ascent velocity"),
    _f("MPC_Z_VEL_MAX_DN", 1.5, 0.5, 4.0, "m/s", "Maximum descent velocity"),
    _f("MPC_TKO_SPEED", 1.5, 1.0, 5.0, "m/s", "Takeoff climb rate"),
    _f("MPC_LAND_SPEED", 0.7, 0.6, 4.0, "m/s",
       "Landing descend rate (PX4 sets no maximum; ours is MPC_Z_VEL_MAX_DN's)"),
    _f("MPC_ACC_HOR", 3.0, 2.0, 15.0, "m/s^2", "Horizontal acceleration for autonomous modes"),
    _f("MPC_ACC_HOR_MAX", 5.0, 2.0, 15.0, "m/s^2", "Maximum horizontal acceleration (Position mode's stick ramp)"),
    _f("MPC_ACC_UP_MAX", 4.0, 2.0, 15.0, "m/s^2", "Maximum upwards acceleration in climb rate controlled modes"),
    _f("MPC_ACC_DOWN_MAX", 3.0, 2.0, 15.0, "m/s^2", "Maximum downwards acceleration in climb rate controlled modes"),
    _f("MPC_THR_HOVER", 0.5, 0.1, 0.8, "norm",
       "Vertical thrust required to hover: the normalised thrust (SET_ATTITUDE_TARGET, sticks) that balances the "
       "weight; thrust scales linearly from it"),
    _f("MPC_THR_MAX", 1.0, 0.0, 1.0, "norm", "Maximum collective thrust in climb rate controlled and stick modes"),
    _f("MPC_MANTHR_MIN", 0.08, 0.0, 1.0, "norm", "Minimum collective thrust in Stabilized mode"),
    _f("MPC_VEL_MANUAL", 10.0, 3.0, 20.0, "m/s", "Maximum horizontal velocity setpoint in Position mode (full stick)"),
    _f("MPC_MAN_TILT_MAX", 35.0, 0.0, 90.0, "deg", "Maximal tilt angle in Stabilized or Altitude mode (full stick)"),
    _f("MPC_MAN_Y_MAX", 150.0, 0.0, 400.0, "deg/s", "Max manual yaw rate (full stick) in the stick modes"),
    _f("MPC_HOLD_DZ", 0.1, 0.0, 1.0, "norm", "Deadzone of the sticks (fraction of full deflection) in the stick modes"),
    _f("MPC_Z_P", 1.0, 0.0, 1.5, "1/s", "Proportional gain for the vertical position error (Altitude mode)"),
    _f("MPC_Z_VEL_P_ACC", 4.0, 2.0, 15.0, "1/s", "Proportional gain for the vertical velocity error (Altitude mode)"),
    # orbit mode (FlightTaskOrbit; its minimum radius, speed and acceleration limits are constants there, and here
    # in flightstack.modes)
    _f("MC_ORBIT_RAD_MAX", 1000.0, 1.0, 10000.0, "m", "Maximum radius of orbit"),
    _i("MC_ORBIT_YAW_MOD", 0, 0, 4, "",
       "Orbit yaw behaviour when the command gives none: 0 front to centre, 1 hold initial heading, "
       "2 uncontrolled, 3 front tangent to circle, 4 RC controlled"),
    # return mode
    _f("RTL_RETURN_ALT", 60.0, 0.0, 150.0, "m", "Return mode return altitude (above home)"),
    _f("RTL_DESCEND_ALT", 30.0, 2.0, 100.0, "m", "Return mode loiter altitude (above home) before landing"),
    _f("RTL_LAND_DELAY", 0.0, -1.0, 300.0, "s", "Return mode delay before landing (-1 = loiter, do not land)"),
    # commander: failsafes, auto-disarm
    _f("COM_OF_LOSS_T", 1.0, 0.0, 60.0, "s", "Offboard setpoint loss timeout"),
    _i("COM_OBL_RC_ACT", 0, 0, 7, "",
       "Offboard loss action: 0 Position, 1 Altitude, 2 Manual, 3 Return, 4 Land, 5 Hold, 6 Terminate, 7 Disarm"),
    _i("COM_DL_LOSS_T", 10, 5, 300, "s", "Datalink (GCS heartbeat) loss timeout"),
    _f("COM_RC_LOSS_T", 0.5, 0.0, 35.0, "s", "Manual control (RC / MANUAL_CONTROL) loss timeout"),
    _i("COM_POS_FS_DELAY", 1, 1, 100, "s", "Loss of position estimate delay: how long the estimate must be invalid "
       "before the failsafe acts"),
    _i("NAV_RCL_ACT", 2, 0, 6, "",
       "Manual control loss action: 0 Disabled, 1 Hold, 2 Return (Land without home), 3 Land, 5 Terminate, 6 Disarm"),
    _i("COM_RC_IN_MODE", 3, 0, 4, "",
       "Manual control input source: 0 RC only, 1 MAVLink only, 2 RC or MAVLink with fallback, 3 RC or MAVLink "
       "keep first, 4 disabled (no manual modes)"),
    _i("NAV_DLL_ACT", 0, 0, 6, "", "Datalink loss action: 0 Disabled, 1 Hold, 2 Return, 3 Land, 5 Terminate, 6 Disarm"),
    _f("COM_FAIL_ACT_T", 5.0, 0.0, 25.0, "s",
       "Failsafe action delay: hold this long before a Return / Land failsafe acts (0 = at once)"),
    _f("COM_DISARM_LAND", 2.0, -1.0, 20.0, "s", "Auto-disarm delay after landing (-1 = off)"),
    _f("COM_DISARM_PRFLT", 10.0, -1.0, 20.0, "s", "Auto-disarm delay when armed but not taking off (-1 = off)"),
    _i("COM_LOW_BAT_ACT", 0, 0, 3, "",
       "Low battery action: 0 Warning, 2 Land at critical, 3 Return at critical, land at emergency"),
    # battery thresholds (remaining fraction)
    _f("BAT1_CAPACITY", 1500.0, 1.0, 100000.0, "mAh",
       "Battery capacity (PX4's default -1 = unknown; the simulated battery needs one)"),
    _f("BAT_LOW_THR", 0.15, 0.12, 0.5, "norm", "Low battery threshold (remaining capacity)"),
    _f("BAT_CRIT_THR", 0.07, 0.05, 0.5, "norm", "Critical battery threshold (remaining capacity)"),
    _f("BAT_EMERGEN_THR", 0.05, 0.03, 0.5, "norm", "Emergency battery threshold (remaining capacity)"),
    # geofence
    _i("GF_ACTION", 2, 0, 5, "", "Geofence breach action: 0 None, 1 Warning, 2 Hold, 3 Return, 4 Terminate, 5 Land"),
    _f("GF_MAX_HOR_DIST", 0.0, 0.0, 10000.0, "m", "Maximum horizontal distance from home (0 = off)"),
    _f("GF_MAX_VER_DIST", 0.0, 0.0, 10000.0, "m", "Maximum vertical distance above home (0 = off)"),
    # system
    _i("MAV_SYS_ID", 1, 1, 250, "", "MAVLink system ID"),
    _i("MAV_COMP_ID", 1, 1, 250, "", "MAVLink component ID"),
    _i("SYS_AUTOSTART", 10016, 0, 9999999, "",
       "Autostart airframe (10016 = SITL iris quadrotor); QGroundControl requires it non-zero"),
    _i("SYS_HITL", 0, -1, 2, "", "Hardware-in-the-loop: -1 external HITL, 0 off, 1 HITL, 2 SIH"),
    # sensor set-up (readiness): PX4 SITL's simulated sensors' device ids (ROMFS init.d-posix/rcS); QGroundControl
    # counts a sensor as calibrated when its CAL_*0_ID is non-zero, and its Sensors page reads SENS_BOARD_ROT
    _i("CAL_ACC0_ID", 1310988, -2147483648, 2147483647, "",
       "Accelerometer 0 device id (1310988: DRV_IMU_DEVTYPE_SIM, bus 1, address 1, simulation)"),
    _i("CAL_GYRO0_ID", 1310988, -2147483648, 2147483647, "",
       "Gyroscope 0 device id (1310988: DRV_IMU_DEVTYPE_SIM, bus 1, address 1, simulation)"),
    _i("CAL_MAG0_ID", 197388, -2147483648, 2147483647, "",
       "Magnetometer 0 device id (197388: DRV_MAG_DEVTYPE_MAGSIM, bus 3, address 1, simulation)"),
    _i("SENS_BOARD_ROT", 0, -1, 40, "", "Board rotation of the autopilot (PX4 rotation enum, 0 = none)"),
)

#: Our own parameters (no PX4 counterpart).
OWN_PARAMS: tuple[ParamDef, ...] = (
    _f("SIM_DRAG", 0.05, 0.0, 10.0, "N s/m", "translational drag coefficient of the simulated plant"),
    _f("SIM_GPS_FIX_T", 3.0, 0.0, 300.0, "s",
       "sim time after boot when the simulated GPS gets its 3D fix and home is set (arming refused before)"),
    _i("SIM_GPS_BLOCK", 0, 0, 1, "",
       "1: withhold the simulated GPS receiver's data (PX4 SITL's failure injection of the same name; profiles "
       "with a GPS only): the estimator dead-reckons and GPS_RAW_INT reports no fix"),
)


def gain_param_name(controller: str, gain: str) -> str:
    """The parameter holding gain ``gain`` of controller ``controller``: ``PD_KP_X`` for (pd, kp_x)."""
    return f"{controller.upper()}_{gain.upper()}"


def _controller_modules():
    from flightstack.control import controller_modules

    return controller_modules()


def _ctrl_type(modules) -> ParamDef:
    names = list(modules)
    choices = ", ".join(f"{i} = {modules[n].TITLE.split(' (')[0]} ({n})" for i, n in enumerate(names))
    return _i("CTRL_TYPE", 0, 0, max(len(names) - 1, 0), "", f"inner loop: {choices}")


def _gain_defs(modules, gain_set: str) -> list[ParamDef]:
    defs = []
    for module in modules.values():
        values = module.GAINS.values(gain_set)
        for gain in module.GAINS.gains:
            name = gain_param_name(module.NAME, gain.name)
            if len(name) > PARAM_ID_LEN:
                raise ValueError(f"controller {module.NAME!r}: gain {gain.name!r} gives parameter {name!r}, "
                                 f"longer than {PARAM_ID_LEN} chars; shorten the gain name")
            defs.append(_f(name, values[gain.name], gain.minimum, gain.maximum, gain.unit,
                           gain.description))
    return defs


@functools.cache
def declarations(gain_set: str = "tuned") -> tuple[ParamDef, ...]:
    """The whole parameter table, sorted by name (a parameter's MAVLink index is its position here).

    gain_set (``seed``, ``tuned`` or ``robust``) chooses the defaults of the controller-gain parameters.
    """
    from flightstack.control import GAIN_SETS

    if gain_set not in GAIN_SETS:
        raise ValueError(f"unknown gain set {gain_set!r} (choose from {', '.join(GAIN_SETS)})")
    modules = _controller_modules()
    defs = [*PX4_PARAMS, *OWN_PARAMS, _ctrl_type(modules), *_gain_defs(modules, gain_set)]
    return _sorted_unique(defs)


def _sorted_unique(defs: Iterable[ParamDef]) -> tuple[ParamDef, ...]:
    out = tuple(sorted(defs, key=lambda d: d.name))
    for a, b in zip(out, out[1:], strict=False):
        if a.name == b.name:
            raise ValueError(f"parameter {a.name} declared twice")
    return out


# ------------------------------------------------------------------------------------------------ wire


def _f32(x: float) -> float:
    """x rounded to float32 (beyond the float32 range: +-inf, as a C cast gives)."""
    try:
        return struct.unpack("<f", struct.pack("<f", x))[0]
    except OverflowError:
        return math.copysign(math.inf, x)


def _f32_bits(x: float) -> int:
    """The float32 bit pattern (uint32) of x, keeping a NaN's payload (signalling included)."""
    if math.isnan(x):
        # float32 -> double widening would set the quiet bit; read the payload from the double's bits instead.
        (d,) = struct.unpack("<Q", struct.pack("<d", x))
        mantissa = (d >> 29) & 0x7FFFFF
        return ((d >> 63) << 31) | 0x7F800000 | (mantissa or 0x400000)
    return struct.unpack("<I", struct.pack("<f", _f32(x)))[0]


def _float_from_f32_bits(bits: int) -> float:
    """The float whose float32 bit pattern is bits (uint32); a NaN keeps its payload."""
    if bits & 0x7F800000 == 0x7F800000 and bits & 0x7FFFFF:
        # Build the double directly: unpacking '<f' would quiet a signalling NaN and lose one payload bit.
        d = ((bits >> 31) << 63) | (0x7FF << 52) | ((bits & 0x7FFFFF) << 29)
        return struct.unpack("<d", struct.pack("<Q", d))[0]
    return struct.unpack("<f", struct.pack("<I", bits))[0]


def _as_int32(value) -> int:
    try:
        v = operator.index(value)
    except TypeError:
        f = float(value)
        if not f.is_integer():
            raise ValueError(f"{value!r} is not an integer") from None
        v = int(f)
    if not _INT32_MIN <= v <= _INT32_MAX:
        raise ValueError(f"{v} does not fit in int32")
    return v


def encode_param_value(pdef: ParamDef, value: int | float) -> float:
    """The float of PARAM_VALUE.param_value: INT32 bit for bit (struct '<i' read as '<f'), REAL32 rounded to
    float32. ValueError if an INT32 value is not an int32."""
    if pdef.type is ParamType.INT32:
        (bits,) = struct.unpack("<I", struct.pack("<i", _as_int32(value)))
        return _float_from_f32_bits(bits)
    return _f32(float(value))


def decode_param_value(pdef: ParamDef, wire_float: float) -> int | float:
    """The value carried by a PARAM_SET / PARAM_VALUE float for parameter pdef (inverse of encode)."""
    if pdef.type is ParamType.INT32:
        return struct.unpack("<i", struct.pack("<I", _f32_bits(float(wire_float))))[0]
    return _f32(float(wire_float))


def normalize_param_id(raw: str | bytes) -> str:
    """A MAVLink param_id as a name: bytes decoded as ASCII (errors replaced), cut at the first NUL, surrounding
    whitespace stripped. ValueError if longer than 16 chars. No case folding (PX4 names are case-sensitive)."""
    if isinstance(raw, bytes | bytearray | memoryview):
        text = bytes(raw).decode("ascii", errors="replace")
    elif isinstance(raw, str):
        text = raw
    else:
        raise TypeError(f"param id must be str or bytes, not {type(raw).__name__}")
    text = text.split("\x00", 1)[0].strip()
    if len(text) > PARAM_ID_LEN:
        raise ValueError(f"param id {text!r} is longer than {PARAM_ID_LEN} chars")
    return text


# ------------------------------------------------------------------------------------------------ store


@dataclass(frozen=True)
class SetResult:
    """The outcome of a set: accepted, the value now held (None for an unknown name) and why it was refused
    (empty when accepted)."""

    accepted: bool
    value: int | float | None
    reason: str = ""


Subscriber = Callable[["ParamStore", frozenset[str]], None]


class ParamStore:
    """The vehicle's parameter values, served by index (sorted by name) or by name.

    Every accepted change calls each subscriber once, after the change, with the store and the frozenset of
    changed names; refused sets, and sets to the value already held, call nobody.
    """

    def __init__(self, gain_set: str = "tuned", definitions: Iterable[ParamDef] | None = None) -> None:
        self._defs = declarations(gain_set) if definitions is None else _sorted_unique(definitions)
        self._index = {d.name: i for i, d in enumerate(self._defs)}
        self._values: dict[str, int | float] = {d.name: d.default for d in self._defs}
        self._subscribers: list[Subscriber] = []
        self.gain_set = gain_set

    # ---- reading

    def __len__(self) -> int:
        return len(self._defs)

    def __contains__(self, name: object) -> bool:
        return name in self._index

    def names(self) -> tuple[str, ...]:
        """Every name, in index order."""
        return tuple(d.name for d in self._defs)

    def index_of(self, name: str) -> int:
        """The MAVLink param_index of name; KeyError if unknown."""
        try:
            return self._index[name]
        except KeyError:
            raise KeyError(f"unknown parameter {name!r}") from None

    def def_by_index(self, index: int) -> ParamDef:
        """The declaration at param_index index; IndexError if outside [0, len)."""
        if not 0 <= index < len(self._defs):
            raise IndexError(f"parameter index {index} outside [0, {len(self._defs)})")
        return self._defs[index]

    def definition(self, name: str) -> ParamDef:
        """The declaration of name; KeyError if unknown."""
        return self._defs[self.index_of(name)]

    def get(self, name: str) -> int | float:
        """The value held (int for INT32, float for REAL32); KeyError if unknown."""
        self.index_of(name)
        return self._values[name]

    def values(self) -> dict[str, int | float]:
        """Every value by name, in index order."""
        return {d.name: self._values[d.name] for d in self._defs}

    def wire_value(self, name: str) -> tuple[float, ParamType]:
        """(param_value, param_type) of a PARAM_VALUE for name."""
        pdef = self.definition(name)
        return encode_param_value(pdef, self._values[name]), pdef.type

    def seconds(self, name: str) -> float:
        """A duration parameter (unit s, INT32 or REAL32) as float seconds."""
        pdef = self.definition(name)
        if pdef.unit != "s":
            raise ValueError(f"{name} is in {pdef.unit or 'no unit'}, not s")
        return float(self._values[name])

    def gains_for(self, controller_name: str) -> dict[str, float]:
        """The named gains (keys = Gain.name) of controller controller_name from the parameters, ready for
        ``Controller.set_gains`` / ``make_controller``. ValueError for an unknown controller."""
        modules = _controller_modules()
        if controller_name not in modules:
            raise ValueError(f"unknown controller {controller_name!r} (choose from {', '.join(modules)})")
        return {g.name: float(self.get(gain_param_name(controller_name, g.name)))
                for g in modules[controller_name].GAINS.gains}

    def active_controller(self) -> str:
        """The controller name CTRL_TYPE selects (its position in controller_modules())."""
        names = list(_controller_modules())
        return names[int(self.get("CTRL_TYPE"))]

    # ---- writing

    def _check(self, name: str, value) -> tuple[int | float | None, str]:
        """(the value to hold, "") or (None, reason)."""
        if name not in self._index:
            return None, f"unknown parameter {name!r}"
        pdef = self._defs[self._index[name]]
        if not isinstance(value, numbers.Real):
            return None, f"{name}: {value!r} is not a number"
        f = float(value)
        if not math.isfinite(f):
            return None, f"{name}: {value!r} is not finite"
        if pdef.type is ParamType.INT32:
            try:
                v: int | float = _as_int32(value)
            except ValueError as exc:
                return None, f"{name} is INT32: {exc}"
        else:
            v = f
            # A bound that float32 cannot hold arrives from the wire as its nearest float32: take it as the bound.
            if v < pdef.minimum and _f32(v) == _f32(pdef.minimum):
                v = pdef.minimum
            elif v > pdef.maximum and _f32(v) == _f32(pdef.maximum):
                v = pdef.maximum
        if not pdef.minimum <= v <= pdef.maximum:
            return None, f"{name}: {v} outside [{pdef.minimum}, {pdef.maximum}]"
        return v, ""

    def set(self, name: str, value: int | float) -> SetResult:
        """Set one parameter; refused (value unchanged) if the name is unknown, the value not finite, outside
        [minimum, maximum] or, for INT32, not an integer. REAL32 accepts ints."""
        return self.update({name: value})[name]

    def update(self, values: Mapping[str, int | float]) -> dict[str, SetResult]:
        """Set several parameters at once, all or none: if any is refused nothing changes (the others report
        "not applied"). Subscribers are called once with every name whose value changed."""
        checked = {name: self._check(name, value) for name, value in values.items()}
        if any(reason for _, reason in checked.values()):
            return {name: SetResult(False, self._values.get(name),
                                    reason or "not applied: another parameter of the same update was refused")
                    for name, (_, reason) in checked.items()}
        changed = []
        for name, (v, _) in checked.items():
            if self._values[name] != v:
                self._values[name] = v
                changed.append(name)
        if changed:
            self._notify(frozenset(changed))
        return {name: SetResult(True, self._values[name]) for name in checked}

    def set_from_wire(self, name: str | bytes, wire_float: float, wire_type: int) -> SetResult:
        """Apply a PARAM_SET: name (normalised), the float as sent, its MAV_PARAM_TYPE. A type other than the
        declared one is refused, as PX4 does."""
        try:
            name = normalize_param_id(name)
        except (TypeError, ValueError) as exc:
            return SetResult(False, None, str(exc))
        if name not in self._index:
            return SetResult(False, None, f"unknown parameter {name!r}")
        pdef = self.definition(name)
        if int(wire_type) != pdef.type:
            try:
                got = ParamType(int(wire_type)).name
            except ValueError:
                got = str(int(wire_type))
            return SetResult(False, self._values[name], f"{name} is {pdef.type.name}, PARAM_SET sent type {got}")
        return self.set(name, decode_param_value(pdef, wire_float))

    def reset(self, names: Iterable[str] | None = None) -> None:
        """Back to the declared defaults (every parameter, or the given names); subscribers told as usual."""
        chosen = self.names() if names is None else tuple(names)
        self.update({name: self.definition(name).default for name in chosen})

    # ---- the "parameters updated" hook

    def subscribe(self, callback: Subscriber) -> Callable[[], None]:
        """Call callback(store, changed_names) after every accepted change; returns the unsubscribe function."""
        self._subscribers.append(callback)

        def unsubscribe() -> None:
            if callback in self._subscribers:
                self._subscribers.remove(callback)

        return unsubscribe

    def _notify(self, changed: frozenset[str]) -> None:
        for callback in tuple(self._subscribers):
            callback(self, changed)
