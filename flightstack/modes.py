"""Flight modes as objects (PX4 navigator_mode style): `on_activation` once, `on_active` every tick.

A mode fills the reference (layout R_*, world z-up, relative to the local origin at home) and may ask the
vehicle for a transition (Takeoff -> Hold, Land -> disarm); failsafes live in `flightstack.failsafe`. Modes read the
vehicle only through the small `ModeContext` protocol, so they hold no sockets and no clock of their own.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from flightstack.reference.layout import (
    A_BODY_RATE,
    A_EULER,
    A_EULER_RATE,
    A_RATE_ONLY,
    A_SIZE,
    A_THRUST,
    R_ACC,
    R_JERK,
    R_POS,
    R_VEL,
    R_YAW,
    R_YAW_ACC,
    R_YAW_RATE,
)
from flightstack.trajectory import MinJerkSegment, QuinticSegment, hold_reference, stop_segment
from sitl.params import GRAVITY_M_S2

# PX4 custom_mode main and sub modes (px4_custom_mode.h).
MAIN_MANUAL = 1
MAIN_ALTCTL = 2
MAIN_POSCTL = 3
MAIN_AUTO = 4
MAIN_ACRO = 5
MAIN_OFFBOARD = 6
MAIN_STABILIZED = 7
SUB_AUTO_READY = 1
SUB_AUTO_TAKEOFF = 2
SUB_AUTO_LOITER = 3
SUB_AUTO_MISSION = 4
SUB_AUTO_RTL = 5
SUB_AUTO_LAND = 6
SUB_POSCTL_POSCTL = 0
SUB_POSCTL_ORBIT = 1  # PX4 reports its Orbit navigation state as POSCTL / POSCTL_ORBIT

# ORBIT_YAW_BEHAVIOUR (MAVLink common.xml)
YAW_FRONT_TO_CENTER = 0
YAW_HOLD_INITIAL_HEADING = 1
YAW_UNCONTROLLED = 2
YAW_FRONT_TANGENT = 3
YAW_RC_CONTROLLED = 4
YAW_UNCHANGED = 5
#: Orbit limits that PX4's FlightTaskOrbit keeps as constants (MC_ORBIT_RAD_MAX is a parameter).
ORBIT_RADIUS_MIN_M = 1.0
ORBIT_SPEED_MAX_M_S = 10.0
#: Largest centripetal acceleration of an orbit (m/s^2): the speed is limited to sqrt(a r), as PX4 does.
ORBIT_ACCEL_MAX_M_S2 = 2.0
#: Tangential speed (m/s) and radius (m) of an orbit entered by a mode switch, without a DO_ORBIT.
ORBIT_DEFAULT_SPEED_M_S = 1.0
#: Closer than this (m) to the circle the orbit starts where the vehicle is; farther, it first flies there.
ORBIT_ON_CIRCLE_M = 0.05
#: The orbit's speed ramps up (and its approach brakes) at this fraction of MPC_ACC_HOR.
ORBIT_RAMP_ACC_FRACTION = 0.5

#: Height (m) under which a descending vehicle in contact with the ground counts as landed.
LAND_CONTACT_M = 0.02
#: MANUAL_CONTROL's full stick deflection (x, y, r: -1000..1000; z throttle 0..1000), as PX4 reads it.
STICK_FULL = 1000
#: Normalised throttle at the stick centre (climb rate zero, hover thrust in Stabilized).
THROTTLE_CENTRE = 0.5


class ModeContext(Protocol):
    """What a mode may read and ask of the vehicle."""

    now_s: float
    position_m: np.ndarray  # world z-up, m, relative to home
    velocity_m_s: np.ndarray
    yaw_rad: float
    landed: bool
    cruise_speed_m_s: float
    home_set: bool  # home position valid (the GPS fix); Return needs it
    armed: bool  # motors armed
    home_position_m: np.ndarray  # world z-up, m, relative to the local origin (DO_SET_HOME moves it)

    manual: ManualInput | None  # the latest MANUAL_CONTROL, None before the first
    manual_fresh: bool  # a MANUAL_CONTROL came within COM_RC_LOSS_T

    def param(self, name: str) -> float:
        """A parameter's value (SI)."""

    def thrust_n_from_normalised(self, thrust: float) -> float:
        """Collective thrust (N) of a normalised thrust 0..1 (MPC_THR_HOVER hovers)."""

    def switch_mode(self, name: str, reason: str) -> None:
        """Ask for a mode change after this tick."""

    def disarm(self, reason: str) -> None:
        """Stop the motors."""

    def say(self, text: str, severity: int = 6) -> None:
        """Send a STATUSTEXT."""


class FlightMode:
    """Base class: a named PX4 mode that produces a reference."""

    name = "BASE"
    main_mode = 0
    sub_mode = 0
    #: Whether the motors may lift the vehicle in this mode when it sits on the ground.
    flies_from_ground = False
    #: A stick mode: arming in it needs a manual-control source (COM_RC_IN_MODE), MANUAL_CONTROL loss is a failsafe.
    needs_manual = False

    def __init__(self) -> None:
        self.entered_s = 0.0

    @property
    def custom_mode(self) -> int:
        """PX4's HEARTBEAT.custom_mode encoding: main << 16 | sub << 24."""
        return (self.main_mode << 16) | (self.sub_mode << 24)

    def can_activate(self, ctx: ModeContext) -> str | None:
        """None if the mode may start now, else the reason why not."""
        return None

    def on_activation(self, ctx: ModeContext) -> None:
        """Called once when the mode becomes active."""
        self.entered_s = ctx.now_s

    def on_active(self, ctx: ModeContext, ref: np.ndarray) -> None:
        """Called every tick: fill ref (R_*)."""
        raise NotImplementedError

    def on_deactivation(self) -> None:
        """Called once when another mode takes over."""

    def attitude_target(self, ctx: ModeContext) -> np.ndarray | None:
        """Called every tick after on_active: an attitude reference (A_*) when this tick flies the inner loop
        directly (bypassing the position loop), else None (the default: the position reference is flown)."""
        return None


class HoldMode(FlightMode):
    """AUTO.LOITER: brake smoothly, then hold the point where the vehicle stopped."""

    name = "AUTO.LOITER"
    main_mode = MAIN_AUTO
    sub_mode = SUB_AUTO_LOITER

    def __init__(self) -> None:
        super().__init__()
        self.segment: QuinticSegment | None = None
        self.target: np.ndarray | None = None
        self._later: tuple | None = None  # a reposition for the next activation

    def on_activation(self, ctx: ModeContext) -> None:
        super().on_activation(ctx)
        self.segment = stop_segment(ctx.position_m, ctx.velocity_m_s, ctx.now_s, ctx.param("MPC_ACC_HOR"),
                                    ctx.yaw_rad)
        self.yaw = ctx.yaw_rad
        later, self._later = self._later, None
        if later is not None:
            self.hold_at(ctx, *later)

    def reposition_later(self, position_m, yaw_rad: float, speed_m_s: float | None) -> None:
        """Fly to position_m (world z-up) at the next activation (a DO_REPOSITION without CHANGE_MODE, PX4)."""
        self._later = (np.array(position_m, dtype=float), yaw_rad, speed_m_s)

    def hold_at(self, ctx: ModeContext, position_m, yaw_rad: float, speed_m_s: float | None = None) -> None:
        """Fly smoothly to position_m (world z-up) at speed_m_s (m/s; None: the cruise speed) and hold there
        (DO_REPOSITION)."""
        speed = ctx.cruise_speed_m_s if speed_m_s is None else speed_m_s
        self.segment = MinJerkSegment(ctx.position_m, position_m, ctx.now_s, speed, ctx.param("MPC_ACC_HOR"),
                                      yaw_rad)
        self.yaw = yaw_rad

    def on_active(self, ctx: ModeContext, ref: np.ndarray) -> None:
        self.segment.evaluate(ctx.now_s, ref)


class ManualInput:
    """One MANUAL_CONTROL, normalised: pitch (x), roll (y), yaw (r) in -1..1, throttle (z) in 0..1; received_s sim s."""

    __slots__ = ("pitch", "roll", "yaw", "throttle", "received_s")

    def __init__(self, pitch: float, roll: float, yaw: float, throttle: float, received_s: float) -> None:
        self.pitch, self.roll, self.yaw, self.throttle, self.received_s = pitch, roll, yaw, throttle, received_s


def deadzone(value: float, width: float) -> float:
    """A stick value in -1..1 with a dead zone of `width` around the centre, rescaled to reach 1 at full stick."""
    if abs(value) <= width:
        return 0.0
    return math.copysign((abs(value) - width) / (1.0 - width), value) if width < 1.0 else 0.0


def climb_rate_from_throttle(ctx: ModeContext, throttle: float) -> float:
    """Climb rate (m/s, up) of the throttle stick 0..1: centred 0, full up MPC_Z_VEL_MAX_UP, full down
    MPC_Z_VEL_MAX_DN, with the MPC_HOLD_DZ dead zone."""
    t = deadzone(2.0 * (throttle - THROTTLE_CENTRE), ctx.param("MPC_HOLD_DZ"))
    return t * (ctx.param("MPC_Z_VEL_MAX_UP") if t > 0.0 else ctx.param("MPC_Z_VEL_MAX_DN"))


def yaw_rate_enu_from_stick(ctx: ModeContext, yaw_stick: float) -> float:
    """ENU yaw rate (rad/s) of the yaw stick -1..1 (right = clockwise): MPC_MAN_Y_MAX at full stick."""
    from flightstack import frames

    rate_ned = deadzone(yaw_stick, ctx.param("MPC_HOLD_DZ")) * math.radians(ctx.param("MPC_MAN_Y_MAX"))
    return frames.yaw_rate_ned_to_enu(rate_ned)


def _approach(value: float, target: float, step: float) -> float:
    """value moved towards target by at most step."""
    return target if abs(target - value) <= step else value + math.copysign(step, target - value)


class PositionMode(HoldMode):
    """POSCTL (PX4 Position): the pitch / roll sticks command the horizontal velocity along / across the heading
    (MPC_VEL_MANUAL at full stick), the throttle the climb rate, the yaw stick the yaw rate; the commanded velocity
    ramps at MPC_ACC_HOR_MAX (vertical MPC_ACC_UP_MAX / MPC_ACC_DOWN_MAX), so centred sticks brake and hold the
    position where the vehicle stops. Without any MANUAL_CONTROL yet it holds (the offboard-loss fallback)."""

    name = "POSCTL"
    main_mode = MAIN_POSCTL
    sub_mode = 0
    needs_manual = True

    def on_activation(self, ctx: ModeContext) -> None:
        super().on_activation(ctx)
        self.sticks = False
        self.pos = np.array(ctx.position_m, dtype=float)
        self.vel = np.array(ctx.velocity_m_s, dtype=float)
        self.acc = np.zeros(3)
        self.yaw = ctx.yaw_rad
        self.last_s = ctx.now_s

    @property
    def flies_from_ground(self) -> bool:  # type: ignore[override]
        """With sticks the throttle may lift the vehicle off."""
        return getattr(self, "sticks", False)

    def on_active(self, ctx: ModeContext, ref: np.ndarray) -> None:
        from flightstack import frames

        manual = getattr(ctx, "manual", None)
        if manual is None:  # never any sticks: PX4 SITL's Position without RC holds
            super().on_active(ctx, ref)
            return
        if not self.sticks:  # the first sticks: start from the hold reference now
            self.sticks = True
            super().on_active(ctx, ref)
            self.pos = np.array(ref[R_POS:R_POS + 3])
            self.vel = np.array(ref[R_VEL:R_VEL + 3])
            self.yaw = float(ref[R_YAW])
            self.last_s = ctx.now_s
        dt = ctx.now_s - self.last_s
        self.last_s = ctx.now_s
        fresh = getattr(ctx, "manual_fresh", True)
        dz = ctx.param("MPC_HOLD_DZ")
        v_max = ctx.param("MPC_VEL_MANUAL")
        fwd = deadzone(manual.pitch, dz) * v_max if fresh else 0.0
        right = deadzone(manual.roll, dz) * v_max if fresh else 0.0
        east, north = frames.sticks_to_world_xy(fwd, right, self.yaw)
        up = climb_rate_from_throttle(ctx, manual.throttle) if fresh else 0.0
        yaw_rate = yaw_rate_enu_from_stick(ctx, manual.yaw) if fresh else 0.0
        a_hor = ctx.param("MPC_ACC_HOR_MAX") * dt
        a_up = (ctx.param("MPC_ACC_UP_MAX") if up >= self.vel[2] else ctx.param("MPC_ACC_DOWN_MAX")) * dt
        new_vel = np.array([_approach(self.vel[0], east, a_hor), _approach(self.vel[1], north, a_hor),
                            _approach(self.vel[2], up, a_up)])
        self.acc = (new_vel - self.vel) / dt if dt > 0.0 else np.zeros(3)
        self.pos = self.pos + 0.5 * (self.vel + new_vel) * dt
        self.vel = new_vel
        self.yaw = math.remainder(self.yaw + yaw_rate * dt, 2.0 * math.pi)
        ref[:] = 0.0
        ref[R_POS:R_POS + 3] = self.pos
        ref[R_VEL:R_VEL + 3] = self.vel
        ref[R_VEL + 3:R_VEL + 6] = self.acc  # R_ACC follows R_VEL in the layout
        ref[R_YAW] = self.yaw
        ref[R_YAW_RATE] = yaw_rate


class StabilizedMode(FlightMode):
    """STABILIZED (PX4): the inner loop flown by hand. Roll / pitch sticks command the tilt (MPC_MAN_TILT_MAX at
    full stick), the yaw stick the yaw rate (MPC_MAN_Y_MAX), the throttle the collective thrust (MPC_MANTHR_MIN at
    zero, MPC_THR_HOVER centred, MPC_THR_MAX full, linear in between: PX4's MPC_THR_CURVE 0)."""

    name = "STABILIZED"
    main_mode = MAIN_STABILIZED
    sub_mode = 0
    flies_from_ground = True
    needs_manual = True

    def __init__(self) -> None:
        super().__init__()
        self._aref = np.zeros(A_SIZE)
        self.yaw_ned = 0.0
        self.last_s = 0.0

    def can_activate(self, ctx: ModeContext) -> str | None:
        """PX4: a stick mode needs manual control."""
        return None if getattr(ctx, "manual_fresh", False) else "no manual control input"

    def on_activation(self, ctx: ModeContext) -> None:
        from flightstack import frames

        super().on_activation(ctx)
        self.yaw_ned = float(frames.yaw_enu_to_ned(float(ctx.yaw_rad)))
        self.last_s = ctx.now_s
        self.hold_z_m = float(ctx.position_m[2])

    def on_active(self, ctx: ModeContext, ref: np.ndarray) -> None:
        hold_reference(ctx.position_m, ctx.yaw_rad, ref)  # the position path takes over smoothly afterwards

    def _attitude(self, ctx: ModeContext) -> tuple[float, float, float]:
        """Roll and pitch (rad, NED/FRD) from the sticks and the yaw rate (rad/s, ENU); advances the heading."""
        manual = ctx.manual
        fresh = ctx.manual_fresh and manual is not None
        dz = ctx.param("MPC_HOLD_DZ")
        tilt = math.radians(ctx.param("MPC_MAN_TILT_MAX"))
        roll = deadzone(manual.roll, dz) * tilt if fresh else 0.0
        pitch = -deadzone(manual.pitch, dz) * tilt if fresh else 0.0  # stick forward: nose down
        yaw_rate = yaw_rate_enu_from_stick(ctx, manual.yaw) if fresh else 0.0
        dt = ctx.now_s - self.last_s
        self.last_s = ctx.now_s
        self.yaw_ned = math.remainder(self.yaw_ned - yaw_rate * dt, 2.0 * math.pi)
        return roll, pitch, yaw_rate

    def _thrust_norm(self, ctx: ModeContext, roll: float, pitch: float) -> float:
        """Normalised collective thrust from the throttle stick (PX4's rescale to hover)."""
        manual = ctx.manual
        z = manual.throttle if (ctx.manual_fresh and manual is not None) else THROTTLE_CENTRE
        lo, hover, hi = ctx.param("MPC_MANTHR_MIN"), ctx.param("MPC_THR_HOVER"), ctx.param("MPC_THR_MAX")
        if z <= THROTTLE_CENTRE:
            return lo + (hover - lo) * z / THROTTLE_CENTRE
        return hover + (hi - hover) * (z - THROTTLE_CENTRE) / (1.0 - THROTTLE_CENTRE)

    def attitude_target(self, ctx: ModeContext) -> np.ndarray | None:
        from flightstack import frames

        roll, pitch, yaw_rate = self._attitude(ctx)
        aref = self._aref
        aref[:] = 0.0
        aref[A_EULER:A_EULER + 3] = frames.euler_zxy_from_euler_ned(roll, pitch, self.yaw_ned)
        aref[A_EULER_RATE + 2] = yaw_rate
        aref[A_THRUST] = ctx.thrust_n_from_normalised(self._thrust_norm(ctx, roll, pitch))
        aref[A_RATE_ONLY] = 0.0
        return aref


class AltitudeMode(StabilizedMode):
    """ALTCTL (PX4 Altitude): attitude and yaw rate from the sticks as STABILIZED; the throttle commands the climb
    rate (climb_rate_from_throttle) and centred it holds the altitude: PX4's cascade, climb rate = stick +
    MPC_Z_P (z_hold - z), acceleration = MPC_Z_VEL_P_ACC (climb rate - vz), thrust = m (g + a) / (cos roll cos
    pitch), limited to MPC_MANTHR_MIN .. MPC_THR_MAX."""

    name = "ALTCTL"
    main_mode = MAIN_ALTCTL
    sub_mode = 0
    flies_from_ground = True

    def _thrust_norm(self, ctx: ModeContext, roll: float, pitch: float) -> float:
        manual = ctx.manual
        z = manual.throttle if (ctx.manual_fresh and manual is not None) else THROTTLE_CENTRE
        dt = ctx.now_s - self._z_last_s
        self._z_last_s = ctx.now_s
        climb = climb_rate_from_throttle(ctx, z)
        self.hold_z_m += climb * dt
        vz_sp = climb + ctx.param("MPC_Z_P") * (self.hold_z_m - float(ctx.position_m[2]))
        acc = ctx.param("MPC_Z_VEL_P_ACC") * (vz_sp - float(ctx.velocity_m_s[2]))
        hover = ctx.param("MPC_THR_HOVER")
        tilt = max(math.cos(roll) * math.cos(pitch), math.cos(math.radians(ctx.param("MPC_MAN_TILT_MAX"))))
        thrust = hover * (1.0 + acc / GRAVITY_M_S2) / tilt  # normalised thrust is linear in N, hover at `hover`
        return min(max(thrust, ctx.param("MPC_MANTHR_MIN")), ctx.param("MPC_THR_MAX"))

    def on_activation(self, ctx: ModeContext) -> None:
        super().on_activation(ctx)
        self._z_last_s = ctx.now_s


class TakeoffMode(FlightMode):
    """AUTO.TAKEOFF: climb vertically to the takeoff altitude, then Hold."""

    name = "AUTO.TAKEOFF"
    main_mode = MAIN_AUTO
    sub_mode = SUB_AUTO_TAKEOFF
    flies_from_ground = True

    def __init__(self) -> None:
        super().__init__()
        self.altitude_m: float | None = None  # above home; None: MIS_TAKEOFF_ALT
        self.segment: MinJerkSegment | None = None

    def on_activation(self, ctx: ModeContext) -> None:
        super().on_activation(ctx)
        alt = self.altitude_m if self.altitude_m is not None else ctx.param("MIS_TAKEOFF_ALT")
        target = np.array([ctx.position_m[0], ctx.position_m[1], max(alt, ctx.position_m[2])])
        self.segment = MinJerkSegment(ctx.position_m, target, ctx.now_s, ctx.param("MPC_TKO_SPEED"),
                                      ctx.param("MPC_ACC_HOR"), ctx.yaw_rad)
        ctx.say(f"Takeoff to {target[2]:.1f} m")

    def on_active(self, ctx: ModeContext, ref: np.ndarray) -> None:
        self.segment.evaluate(ctx.now_s, ref)
        if self.segment.done(ctx.now_s) and abs(ctx.position_m[2] - self.segment.end[2]) < 0.1:
            ctx.switch_mode("AUTO.LOITER", "takeoff complete")


class LandMode(FlightMode):
    """AUTO.LAND: descend at MPC_LAND_SPEED over the current point; disarm COM_DISARM_LAND after touchdown."""

    name = "AUTO.LAND"
    main_mode = MAIN_AUTO
    sub_mode = SUB_AUTO_LAND

    def __init__(self) -> None:
        super().__init__()
        self.point = np.zeros(3)
        self.yaw = 0.0
        self.landed_since: float | None = None
        self.ramp_s = 1.0

    def on_activation(self, ctx: ModeContext) -> None:
        super().on_activation(ctx)
        self.point = np.array(ctx.position_m, dtype=float)
        self.yaw = ctx.yaw_rad
        self.landed_since = None

    def on_active(self, ctx: ModeContext, ref: np.ndarray) -> None:
        speed = ctx.param("MPC_LAND_SPEED")
        t = ctx.now_s - self.entered_s
        # smooth start: the descent speed ramps up over ramp_s (velocity C1)
        r = self.ramp_s
        if t < r:
            u = t / r
            dist = speed * r * (u ** 3 - 0.5 * u ** 4)
            vel = speed * (3 * u ** 2 - 2 * u ** 3)
        else:
            dist = speed * (0.5 * r + (t - r))
            vel = speed
        hold_reference(self.point, self.yaw, ref)
        ref[R_POS + 2] = self.point[2] - dist
        ref[R_VEL + 2] = -vel
        if ctx.landed:
            if self.landed_since is None:
                self.landed_since = ctx.now_s
                ctx.say("Landing detected")
            delay = ctx.param("COM_DISARM_LAND")
            if delay >= 0 and ctx.now_s - self.landed_since >= delay:
                ctx.disarm("landed")
        else:
            self.landed_since = None


class ReturnMode(FlightMode):
    """AUTO.RTL: climb to RTL_RETURN_ALT, fly home at MPC_XY_CRUISE, then land there."""

    name = "AUTO.RTL"
    main_mode = MAIN_AUTO
    sub_mode = SUB_AUTO_RTL

    def __init__(self) -> None:
        super().__init__()
        self.legs: list[MinJerkSegment] = []
        self.land = LandMode()
        self.landing = False

    def can_activate(self, ctx: ModeContext) -> str | None:
        """PX4 refuses Return without a home position (set at the GPS fix)."""
        return None if getattr(ctx, "home_set", True) else "no home position"

    def on_activation(self, ctx: ModeContext) -> None:
        super().on_activation(ctx)
        pos = np.array(ctx.position_m, dtype=float)
        cruise = ctx.cruise_speed_m_s
        acc = ctx.param("MPC_ACC_HOR")
        home = np.asarray(getattr(ctx, "home_position_m", np.zeros(3)), dtype=float)
        alt = max(pos[2], float(home[2]) + ctx.param("RTL_RETURN_ALT"))
        up = np.array([pos[0], pos[1], alt])
        over_home = np.array([home[0], home[1], alt])
        climb = MinJerkSegment(pos, up, ctx.now_s, ctx.param("MPC_Z_VEL_MAX_UP"), acc, ctx.yaw_rad)
        home = MinJerkSegment(up, over_home, climb.end_time_s, cruise, acc, ctx.yaw_rad)
        self.legs = [climb, home]
        self.landing = False
        ctx.say(f"RTL: climbing to {alt:.0f} m, then home")

    def on_active(self, ctx: ModeContext, ref: np.ndarray) -> None:
        if self.landing:
            self.land.on_active(ctx, ref)
            return
        leg = next((seg for seg in self.legs if not seg.done(ctx.now_s)), None)
        if leg is None:
            self.landing = True
            self.land.on_activation(ctx)
            self.land.on_active(ctx, ref)
            return
        leg.evaluate(ctx.now_s, ref)


class OffboardMode(FlightMode):
    """OFFBOARD: follow the latest SET_POSITION_TARGET_LOCAL_NED setpoint (loss: flightstack.failsafe.OffboardLoss)."""

    name = "OFFBOARD"
    main_mode = MAIN_OFFBOARD
    sub_mode = 0
    flies_from_ground = True

    #: Extrapolate a setpoint with its velocity / acceleration at most this long after it arrived, s.
    EXTRAPOLATE_MAX_S = 0.2

    def __init__(self) -> None:
        super().__init__()
        self.setpoint: OffboardSetpoint | AttitudeSetpoint | None = None
        self._integrated: np.ndarray | None = None
        self._integrated_vel: np.ndarray | None = None  # acceleration-only setpoints: their velocity's integral
        self._aref = np.zeros(A_SIZE)

    def can_activate(self, ctx: ModeContext) -> str | None:
        sp = self.setpoint
        if sp is None or ctx.now_s - sp.received_s > ctx.param("COM_OF_LOSS_T"):
            return "no offboard setpoints"
        return None

    def on_activation(self, ctx: ModeContext) -> None:
        super().on_activation(ctx)
        self._integrated = np.array(ctx.position_m, dtype=float)
        self._integrated_vel = None
        self._hold_yaw = ctx.yaw_rad

    def accept(self, sp: OffboardSetpoint | AttitudeSetpoint) -> None:
        """Take a new setpoint (already in the z-up world)."""
        self.setpoint = sp

    def attitude_target(self, ctx: ModeContext) -> np.ndarray | None:
        """The attitude / rate setpoint's reference (A_*) while the latest setpoint is one, else None."""
        sp = self.setpoint
        if not isinstance(sp, AttitudeSetpoint):
            return None
        sp.fill(self._aref)
        return self._aref

    def on_active(self, ctx: ModeContext, ref: np.ndarray) -> None:
        sp = self.setpoint
        if sp is None or isinstance(sp, AttitudeSetpoint):
            # no setpoint cannot happen (can_activate; the loss failsafe switches away); an attitude setpoint flies
            # the inner loop directly, and the position reference follows the vehicle for the next position one
            hold_reference(ctx.position_m, ctx.yaw_rad, ref)
            self._integrated = np.array(ctx.position_m, dtype=float)
            self._integrated_vel = None
            self._hold_yaw = ctx.yaw_rad
            self._last_s = ctx.now_s
            return
        tau = min(max(ctx.now_s - sp.valid_from_s, 0.0), self.EXTRAPOLATE_MAX_S)
        dt = ctx.now_s - getattr(self, "_last_s", ctx.now_s)
        self._last_s = ctx.now_s
        ref[:] = 0.0
        vel = sp.velocity_m_s if sp.velocity_m_s is not None else np.zeros(3)
        acc = sp.acceleration_m_s2 if sp.acceleration_m_s2 is not None else np.zeros(3)
        if sp.position_m is not None:
            pos = sp.position_m + vel * tau + 0.5 * acc * tau * tau
            self._integrated = np.array(pos)
            self._integrated_vel = None
            ref[R_POS:R_POS + 3] = pos
            ref[R_VEL:R_VEL + 3] = vel + acc * tau
        elif sp.velocity_m_s is not None:
            # velocity (and acceleration) only: the position reference follows the commanded motion
            self._integrated = self._integrated + vel * dt
            self._integrated_vel = None
            ref[R_POS:R_POS + 3] = self._integrated
            ref[R_VEL:R_VEL + 3] = vel
        else:
            # acceleration only (PX4 flies it with no position / velocity setpoint): the velocity reference is the
            # commanded acceleration integrated from the vehicle's velocity, the position reference that velocity's
            # integral, so the position loop follows the commanded motion instead of braking it
            if self._integrated_vel is None:
                self._integrated_vel = np.array(ctx.velocity_m_s, dtype=float)
                self._integrated = np.array(ctx.position_m, dtype=float)
            self._integrated = self._integrated + self._integrated_vel * dt + 0.5 * acc * dt * dt
            self._integrated_vel = self._integrated_vel + acc * dt
            ref[R_POS:R_POS + 3] = self._integrated
            ref[R_VEL:R_VEL + 3] = self._integrated_vel
        ref[R_VEL + 3:R_VEL + 6] = acc  # R_ACC follows R_VEL in the layout
        if sp.yaw_rad is not None:
            ref[R_YAW] = sp.yaw_rad
            self._hold_yaw = sp.yaw_rad
        elif sp.yaw_rate_rad_s is not None:
            self._hold_yaw = self._hold_yaw + sp.yaw_rate_rad_s * dt
            ref[R_YAW] = math.remainder(self._hold_yaw, 2 * math.pi)
            ref[R_YAW_RATE] = sp.yaw_rate_rad_s
        else:
            ref[R_YAW] = self._hold_yaw


class OrbitPlan:
    """One orbit: centre (world z-up, m, relative to the local origin; its z is the orbit's altitude), radius (m,
    > 0), direction (clockwise seen from above, MAVLink's positive radius), tangential speed (m/s) and yaw
    behaviour (ORBIT_YAW_BEHAVIOUR)."""

    __slots__ = ("centre_m", "radius_m", "clockwise", "speed_m_s", "yaw_behaviour")

    def __init__(self, centre_m, radius_m: float, clockwise: bool, speed_m_s: float, yaw_behaviour: int) -> None:
        self.centre_m = np.asarray(centre_m, dtype=float).copy()
        self.radius_m = float(radius_m)
        self.clockwise = bool(clockwise)
        self.speed_m_s = float(speed_m_s)
        self.yaw_behaviour = int(yaw_behaviour)

    @property
    def signed_radius_m(self) -> float:
        """MAVLink's radius: positive clockwise, negative counter-clockwise (m)."""
        return self.radius_m if self.clockwise else -self.radius_m


def orbit_speed_limit_m_s(radius_m: float) -> float:
    """The fastest tangential speed (m/s) of an orbit of radius_m (m): ORBIT_SPEED_MAX_M_S and the centripetal
    limit sqrt(ORBIT_ACCEL_MAX_M_S2 * r)."""
    return min(ORBIT_SPEED_MAX_M_S, math.sqrt(ORBIT_ACCEL_MAX_M_S2 * max(radius_m, 0.0)))


class OrbitMode(FlightMode):
    """Orbit (PX4's FlightTaskOrbit, reported as POSCTL / POSCTL_ORBIT): fly to the circle, then around its centre.

    A DO_ORBIT hands its plan to `configure`; a bare mode switch orbits the current position at the minimum radius
    and default speed. On the circle the angular speed ramps up smoothly, so the reference is continuous up to the
    acceleration; yaw follows the plan's ORBIT_YAW_BEHAVIOUR.
    """

    name = "ORBIT"
    main_mode = MAIN_POSCTL
    sub_mode = SUB_POSCTL_ORBIT

    def __init__(self) -> None:
        super().__init__()
        self.plan: OrbitPlan | None = None
        self._pending: OrbitPlan | None = None
        self._approach: QuinticSegment | None = None
        self._circle_t0_s = 0.0
        self._theta0_rad = 0.0
        self._initial_yaw_rad = 0.0
        self._ramp_s = 1.0

    def can_activate(self, ctx: ModeContext) -> str | None:
        return "orbit: landed" if ctx.landed else None

    def configure(self, ctx: ModeContext, plan: OrbitPlan) -> None:
        """Orbit `plan` from now on (when this mode is active) or from its next activation."""
        if plan.yaw_behaviour == YAW_UNCHANGED:
            plan.yaw_behaviour = self.plan.yaw_behaviour if self.plan is not None else int(
                ctx.param("MC_ORBIT_YAW_MOD"))
        self._pending = plan

    def on_activation(self, ctx: ModeContext) -> None:
        super().on_activation(ctx)
        self._initial_yaw_rad = ctx.yaw_rad
        if self._pending is None:
            self._pending = OrbitPlan(ctx.position_m, ORBIT_RADIUS_MIN_M, True, ORBIT_DEFAULT_SPEED_M_S,
                                      int(ctx.param("MC_ORBIT_YAW_MOD")))
        self._start(ctx)

    def on_deactivation(self) -> None:
        self.plan = None

    def _start(self, ctx: ModeContext) -> None:
        plan, self._pending = self._pending, None
        self.plan = plan
        pos = np.array(ctx.position_m, dtype=float)
        rel = pos[:2] - plan.centre_m[:2]
        dist = float(np.hypot(rel[0], rel[1]))
        self._theta0_rad = math.atan2(rel[1], rel[0]) if dist > 1e-6 else ctx.yaw_rad
        entry = self._circle_point(self._theta0_rad)
        acc = ctx.param("MPC_ACC_HOR") * ORBIT_RAMP_ACC_FRACTION
        self._ramp_s = max(plan.speed_m_s / acc, 0.5)
        yaw0 = self._yaw(self._theta0_rad)
        vel = np.array(ctx.velocity_m_s, dtype=float)
        if float(np.linalg.norm(entry - pos)) > ORBIT_ON_CIRCLE_M or float(np.linalg.norm(vel)) > ORBIT_ON_CIRCLE_M:
            # brake and fly to the circle's nearest point in one quintic, from the current motion to rest there
            rest = MinJerkSegment(pos, entry, ctx.now_s, ctx.cruise_speed_m_s, acc, yaw0)
            duration = rest.duration + float(np.linalg.norm(vel)) / acc
            self._approach = QuinticSegment(pos, vel, np.zeros(3), entry, np.zeros(3), np.zeros(3), ctx.now_s,
                                            max(duration, 0.5), yaw0)
            self._circle_t0_s = self._approach.end_time_s
        else:
            self._approach = None
            self._circle_t0_s = ctx.now_s

    def _circle_point(self, theta_rad: float) -> np.ndarray:
        plan = self.plan
        return np.array([plan.centre_m[0] + plan.radius_m * math.cos(theta_rad),
                         plan.centre_m[1] + plan.radius_m * math.sin(theta_rad), plan.centre_m[2]])

    def _yaw(self, theta_rad: float) -> float:
        """The heading (rad, world) at angle theta_rad on the circle, by the plan's yaw behaviour."""
        behaviour = self.plan.yaw_behaviour
        if behaviour == YAW_FRONT_TO_CENTER:
            return math.remainder(theta_rad + math.pi, 2 * math.pi)
        if behaviour == YAW_FRONT_TANGENT:
            turn = -0.5 * math.pi if self.plan.clockwise else 0.5 * math.pi
            return math.remainder(theta_rad + turn, 2 * math.pi)
        return self._initial_yaw_rad  # hold the initial heading (uncontrolled / RC: no sticks, so it stays)

    @property
    def status(self) -> tuple[float, np.ndarray] | None:
        """(signed radius m, centre world z-up m) while orbiting, else None (ORBIT_EXECUTION_STATUS)."""
        return None if self.plan is None else (self.plan.signed_radius_m, self.plan.centre_m)

    def on_active(self, ctx: ModeContext, ref: np.ndarray) -> None:
        if self._pending is not None:
            self._start(ctx)
        now = ctx.now_s
        if self._approach is not None and now < self._circle_t0_s:
            self._approach.evaluate(now, ref)
            return
        plan = self.plan
        r = plan.radius_m
        w = plan.speed_m_s / r
        ramp = self._ramp_s
        tau = now - self._circle_t0_s
        if tau < ramp:  # the angular speed ramps up with a smoothstep (continuous acceleration)
            u = tau / ramp
            phi = w * ramp * (u ** 3 - 0.5 * u ** 4)
            omega = w * (3 * u ** 2 - 2 * u ** 3)
            alpha = w * (6 * u - 6 * u ** 2) / ramp
        else:
            phi = w * (0.5 * ramp + tau - ramp)
            omega, alpha = w, 0.0
        sign = -1.0 if plan.clockwise else 1.0  # clockwise seen from above: the z-up angle decreases
        theta = self._theta0_rad + sign * phi
        omega *= sign
        alpha *= sign
        c, s = math.cos(theta), math.sin(theta)
        ref[:] = 0.0
        ref[R_POS:R_POS + 3] = (plan.centre_m[0] + r * c, plan.centre_m[1] + r * s, plan.centre_m[2])
        ref[R_VEL:R_VEL + 2] = (-r * omega * s, r * omega * c)
        ref[R_ACC:R_ACC + 2] = (-r * omega * omega * c - r * alpha * s, -r * omega * omega * s + r * alpha * c)
        ref[R_JERK:R_JERK + 2] = (r * omega ** 3 * s - 3 * r * omega * alpha * c,
                                  -r * omega ** 3 * c - 3 * r * omega * alpha * s)
        ref[R_YAW] = self._yaw(theta)
        if plan.yaw_behaviour in (YAW_FRONT_TO_CENTER, YAW_FRONT_TANGENT):
            ref[R_YAW_RATE] = omega
            ref[R_YAW_ACC] = alpha


class OffboardSetpoint:
    """One offboard setpoint in the z-up world (None for ignored fields) and when it is valid from."""

    __slots__ = ("position_m", "velocity_m_s", "acceleration_m_s2", "yaw_rad", "yaw_rate_rad_s", "received_s",
                 "valid_from_s")

    def __init__(self, position_m=None, velocity_m_s=None, acceleration_m_s2=None, yaw_rad=None,
                 yaw_rate_rad_s=None, received_s: float = 0.0, valid_from_s: float | None = None) -> None:
        self.position_m = position_m
        self.velocity_m_s = velocity_m_s
        self.acceleration_m_s2 = acceleration_m_s2
        self.yaw_rad = yaw_rad
        self.yaw_rate_rad_s = yaw_rate_rad_s
        self.received_s = received_s
        self.valid_from_s = received_s if valid_from_s is None else valid_from_s


class AttitudeSetpoint:
    """One attitude or body-rate setpoint (SET_ATTITUDE_TARGET) in the simulator's frames: ZXY angles (rad) with
    Euler-rate feed-forward (rad/s), or body rates (rad/s, FLU) when rate_only; collective thrust in N."""

    __slots__ = ("euler_zxy_rad", "euler_rate_rad_s", "body_rate_rad_s", "thrust_n", "rate_only", "received_s")

    def __init__(self, euler_zxy_rad=(0.0, 0.0, 0.0), euler_rate_rad_s=(0.0, 0.0, 0.0),
                 body_rate_rad_s=(0.0, 0.0, 0.0), thrust_n: float = 0.0, rate_only: bool = False,
                 received_s: float = 0.0) -> None:
        self.euler_zxy_rad = tuple(float(a) for a in euler_zxy_rad)
        self.euler_rate_rad_s = tuple(float(a) for a in euler_rate_rad_s)
        self.body_rate_rad_s = tuple(float(a) for a in body_rate_rad_s)
        self.thrust_n = float(thrust_n)
        self.rate_only = bool(rate_only)
        self.received_s = float(received_s)

    def fill(self, aref: np.ndarray) -> None:
        """Write this setpoint into an attitude reference (layout A_*; no angular-acceleration feed-forward)."""
        aref[:] = 0.0
        aref[A_EULER:A_EULER + 3] = self.euler_zxy_rad
        aref[A_EULER_RATE:A_EULER_RATE + 3] = self.euler_rate_rad_s
        aref[A_BODY_RATE:A_BODY_RATE + 3] = self.body_rate_rad_s
        aref[A_THRUST] = self.thrust_n
        aref[A_RATE_ONLY] = 1.0 if self.rate_only else 0.0


def all_modes() -> dict[str, FlightMode]:
    """One instance of every mode, by name (the mission executor lives in flightstack.mission)."""
    from flightstack.mission.executor import MissionMode

    modes = [HoldMode(), PositionMode(), AltitudeMode(), StabilizedMode(), TakeoffMode(), LandMode(), ReturnMode(),
             MissionMode(), OffboardMode(), OrbitMode()]
    return {m.name: m for m in modes}


def mode_for_custom(main_mode: int, sub_mode: int) -> str | None:
    """The mode name of a PX4 main/sub pair, None if we do not have it."""
    if main_mode == MAIN_AUTO and sub_mode == SUB_AUTO_READY:
        return HoldMode.name
    if main_mode == MAIN_POSCTL:  # PX4: POSCTL_ORBIT is Orbit, any other sub mode Position
        return OrbitMode.name if sub_mode == SUB_POSCTL_ORBIT else PositionMode.name
    for mode in all_modes().values():
        if mode.main_mode == main_mode and (mode.sub_mode == sub_mode or main_mode != MAIN_AUTO):
            return mode.name
    return None
