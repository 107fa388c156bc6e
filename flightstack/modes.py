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
    R_POS,
    R_VEL,
    R_YAW,
    R_YAW_RATE,
)
from flightstack.trajectory import MinJerkSegment, QuinticSegment, hold_reference, stop_segment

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

#: Height (m) under which a descending vehicle in contact with the ground counts as landed.
LAND_CONTACT_M = 0.02


class ModeContext(Protocol):
    """What a mode may read and ask of the vehicle."""

    now_s: float
    position_m: np.ndarray  # world z-up, m, relative to home
    velocity_m_s: np.ndarray
    yaw_rad: float
    landed: bool
    cruise_speed_m_s: float
    home_set: bool  # home position valid (the GPS fix); Return needs it

    def param(self, name: str) -> float:
        """A parameter's value (SI)."""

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

    def on_activation(self, ctx: ModeContext) -> None:
        super().on_activation(ctx)
        self.segment = stop_segment(ctx.position_m, ctx.velocity_m_s, ctx.now_s, ctx.param("MPC_ACC_HOR"),
                                    ctx.yaw_rad)
        self.yaw = ctx.yaw_rad

    def hold_at(self, ctx: ModeContext, position_m, yaw_rad: float) -> None:
        """Fly smoothly to position_m (world z-up) and hold there (DO_REPOSITION)."""
        self.segment = MinJerkSegment(ctx.position_m, position_m, ctx.now_s, ctx.cruise_speed_m_s,
                                      ctx.param("MPC_ACC_HOR"), yaw_rad)
        self.yaw = yaw_rad

    def on_active(self, ctx: ModeContext, ref: np.ndarray) -> None:
        self.segment.evaluate(ctx.now_s, ref)


class PositionMode(HoldMode):
    """POSCTL without sticks: hold the position."""

    name = "POSCTL"
    main_mode = MAIN_POSCTL
    sub_mode = 0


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
        alt = max(pos[2], ctx.param("RTL_RETURN_ALT"))
        cruise = ctx.cruise_speed_m_s
        acc = ctx.param("MPC_ACC_HOR")
        up = np.array([pos[0], pos[1], alt])
        over_home = np.array([0.0, 0.0, alt])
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
        self._aref = np.zeros(A_SIZE)

    def can_activate(self, ctx: ModeContext) -> str | None:
        sp = self.setpoint
        if sp is None or ctx.now_s - sp.received_s > ctx.param("COM_OF_LOSS_T"):
            return "no offboard setpoints"
        return None

    def on_activation(self, ctx: ModeContext) -> None:
        super().on_activation(ctx)
        self._integrated = np.array(ctx.position_m, dtype=float)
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
            ref[R_POS:R_POS + 3] = pos
            ref[R_VEL:R_VEL + 3] = vel + acc * tau
        else:
            # velocity (or acceleration) only: the position reference follows the commanded motion
            self._integrated = self._integrated + vel * dt
            ref[R_POS:R_POS + 3] = self._integrated
            ref[R_VEL:R_VEL + 3] = vel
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

    modes = [HoldMode(), PositionMode(), TakeoffMode(), LandMode(), ReturnMode(), MissionMode(), OffboardMode()]
    return {m.name: m for m in modes}


def mode_for_custom(main_mode: int, sub_mode: int) -> str | None:
    """The mode name of a PX4 main/sub pair, None if we do not have it."""
    if main_mode == MAIN_AUTO and sub_mode == SUB_AUTO_READY:
        return HoldMode.name
    for mode in all_modes().values():
        if mode.main_mode == main_mode and (mode.sub_mode == sub_mode or main_mode != MAIN_AUTO):
            return mode.name
    return None
