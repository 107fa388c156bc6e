"""AUTO.MISSION: the mission executor, one more flight mode.

Items are turned into legs as the mission goes: consecutive waypoints (without a hold time) become one
SplinePath flown at the speed of the last DO_CHANGE_SPEED (else MPC_XY_CRUISE), so a densely sampled helix
is flown as the helix; a takeoff climbs vertically, a loiter or a hold time stops and waits, a land item
flies over its point and lands there, a return item hands over to RTL. Leaving the mode pauses the mission;
coming back resumes it at the current item; MISSION_SET_CURRENT restarts it from any item.
"""

from __future__ import annotations

import math

import numpy as np

from flightstack.mission import items as mi
from flightstack.mission.path import SplinePath
from flightstack.modes import MAIN_AUTO, SUB_AUTO_MISSION, FlightMode, LandMode
from flightstack.trajectory import MinJerkSegment, hold_reference

# MISSION_STATE
STATE_NO_MISSION = 1
STATE_NOT_STARTED = 2
STATE_ACTIVE = 3
STATE_PAUSED = 4
STATE_COMPLETE = 5

#: A vehicle this close (m) to the first waypoint of a path starts the path on that waypoint.
ON_WAYPOINT_M = 0.05


class MissionMode(FlightMode):
    """Flies the accepted mission (see module docstring)."""

    name = "AUTO.MISSION"
    main_mode = MAIN_AUTO
    sub_mode = SUB_AUTO_MISSION
    flies_from_ground = True

    def __init__(self) -> None:
        super().__init__()
        self.items: list[mi.MissionItem] = []
        self.projection = None
        self.current_seq = 0
        self.state = STATE_NO_MISSION
        self.reached: list[int] = []  # seqs reached, for MISSION_ITEM_REACHED (drained by the server)
        self._leg = None
        self._index = 0
        self._speed: float | None = None
        self._yaw = 0.0
        self._land = LandMode()
        self.plan_ids = {mi.TYPE_MISSION: 0, mi.TYPE_FENCE: 0, mi.TYPE_RALLY: 0}
        self.active = False
        self._waiting_for_arming = False  # on_active ran disarmed: restart the legs from current_seq once armed

    def current_fields(self) -> tuple:
        """MISSION_CURRENT's (seq, total, mission_state, mission_mode, mission_id, fence_id, rally_points_id)."""
        total = len(self.items) if self.items else 65535
        return (self.current_seq, total, self.state, 1 if self.active else 2, self.plan_ids[mi.TYPE_MISSION],
                self.plan_ids[mi.TYPE_FENCE], self.plan_ids[mi.TYPE_RALLY])

    # ----- plan -----
    def set_mission(self, items: list[mi.MissionItem], projection, current_seq: int = 0,
                    plan_ids: dict[int, int] | None = None) -> None:
        """A new accepted mission (the executor starts it at current_seq the next time the mode is entered)."""
        if plan_ids is not None:
            self.plan_ids = dict(plan_ids)
        self.items = list(items)
        self.projection = projection
        self.current_seq = current_seq if items else 0
        self.state = STATE_NOT_STARTED if items else STATE_NO_MISSION
        self._leg = None

    def set_current(self, seq: int, ctx=None) -> bool:
        """Continue from item seq (restart from an item); rebuilds the legs if the mission is flying."""
        if not 0 <= seq < len(self.items):
            return False
        self.current_seq = seq
        if self.state == STATE_COMPLETE:
            self.state = STATE_PAUSED
        if ctx is not None and self.state == STATE_ACTIVE:
            self._start_from(ctx, seq)
        return True

    def can_activate(self, ctx) -> str | None:
        return None if self.items else "no mission uploaded"

    def on_activation(self, ctx) -> None:
        super().on_activation(ctx)
        self.active = True
        self._yaw = ctx.yaw_rad
        if self.state == STATE_COMPLETE:
            self.current_seq = 0
        self.state = STATE_ACTIVE
        self._start_from(ctx, self.current_seq)

    def on_deactivation(self) -> None:
        """Leaving the mode: a mission in progress is paused."""
        self.active = False
        if self.state == STATE_ACTIVE:
            self.state = STATE_PAUSED

    def _start_from(self, ctx, seq: int) -> None:
        self._index = seq
        self._speed = None
        for it in self.items[:seq]:  # the speed in force at seq
            if it.command == mi.DO_CHANGE_SPEED and it.param2 > 0:
                self._speed = float(it.param2)
        self._leg = None
        self._next_leg(ctx)

    def _reach(self, seq: int) -> None:
        self.reached.append(seq)
        self.current_seq = min(seq + 1, len(self.items) - 1)

    def _altitude(self, it: mi.MissionItem, ctx) -> float:
        pos = it.local_enu(self.projection)
        return float(pos[2]) if pos is not None else float(ctx.position_m[2])

    def _target(self, it: mi.MissionItem, ctx) -> np.ndarray:
        pos = it.local_enu(self.projection)
        if pos is None or (it.frame in mi.GLOBAL_FRAMES and it.x == 0 and it.y == 0):
            return np.array([ctx.position_m[0], ctx.position_m[1], ctx.position_m[2] if pos is None else pos[2]])
        return pos

    def _next_leg(self, ctx) -> None:
        """Build the leg that starts at item self._index (or finish the mission)."""
        while self._index < len(self.items):
            it = self.items[self._index]
            if it.command == mi.DO_CHANGE_SPEED:
                if it.param2 > 0:
                    self._speed = float(it.param2)
                self._reach(it.seq)
                self._index += 1
                continue
            if math.isfinite(it.param4) and it.command in (mi.NAV_WAYPOINT, mi.NAV_LOITER_TIME):
                self._yaw = float(np.pi / 2 - math.radians(it.param4))  # NED heading (deg) -> ZXY yaw
            if it.command == mi.NAV_TAKEOFF:
                alt = max(self._altitude(it, ctx), float(ctx.position_m[2]))
                target = np.array([ctx.position_m[0], ctx.position_m[1], alt])
                self._leg = ("segment", MinJerkSegment(ctx.position_m, target, ctx.now_s, ctx.param("MPC_TKO_SPEED"),
                                                       ctx.param("MPC_ACC_HOR"), self._yaw), [it.seq], None)
                self._index += 1
                return
            if it.command in (mi.NAV_WAYPOINT, mi.NAV_LOITER_TIME):
                self._path_leg(ctx)
                return
            if it.command == mi.NAV_LAND:
                target = self._target(it, ctx)
                target[2] = ctx.position_m[2]
                self._leg = ("land-approach", MinJerkSegment(ctx.position_m, target, ctx.now_s,
                                                             self._cruise(ctx), ctx.param("MPC_ACC_HOR"),
                                                             self._yaw), [it.seq], None)
                self._index += 1
                return
            if it.command == mi.NAV_RETURN_TO_LAUNCH:
                self._reach(it.seq)
                self._index += 1
                self.state = STATE_COMPLETE
                ctx.switch_mode("AUTO.RTL", "mission return item")
                self._leg = ("hold", None, [], None)
                return
            self._index += 1  # (validation keeps other commands out)
        self.state = STATE_COMPLETE
        self._leg = ("hold", None, [], None)
        self._hold_point = np.array(ctx.position_m, dtype=float)

    def _cruise(self, ctx) -> float:
        return self._speed if self._speed is not None else ctx.cruise_speed_m_s

    def _path_leg(self, ctx) -> None:
        points = [np.array(ctx.position_m, dtype=float)]
        seqs = []
        hold_s = 0.0
        while self._index < len(self.items):
            it = self.items[self._index]
            if it.command not in (mi.NAV_WAYPOINT, mi.NAV_LOITER_TIME):
                break
            points.append(self._target(it, ctx))
            seqs.append(it.seq)
            self._index += 1
            hold = it.param1 if it.command == mi.NAV_LOITER_TIME else (it.param1 if math.isfinite(it.param1) else 0)
            if hold > 0:
                hold_s = float(hold)
                break
        if len(points) > 1 and np.linalg.norm(points[1] - points[0]) <= ON_WAYPOINT_M:
            points[0] = points[1]  # already at the first waypoint: the curve starts on it
        path = SplinePath(points, ctx.now_s, self._cruise(ctx), ctx.param("MPC_ACC_HOR"), self._yaw)
        # each waypoint is reached when the path passes its knot (duplicates of the start: at once)
        times = {}
        for k, input_index in enumerate(path.kept):
            times[input_index] = path.t0 + path.knot_times[k]
        reach_times = []
        last = path.t0
        for j in range(1, len(points)):
            last = times.get(j, last)
            reach_times.append(last)
        self._leg = ("path", path, seqs, (reach_times, hold_s))

    # ----- flying -----
    def on_active(self, ctx, ref: np.ndarray) -> None:
        if not ctx.armed:
            # as PX4: a mission does not advance on a disarmed vehicle (no item is "reached" on the ground); once
            # armed it starts again from its current item (the legs built before are stale in time)
            self._waiting_for_arming = True
            hold_reference(ctx.position_m, self._yaw, ref)
            return
        if self._waiting_for_arming:
            self._waiting_for_arming = False
            self._start_from(ctx, self.current_seq)
        if self._leg is None:
            self._next_leg(ctx)
        kind, traj, seqs, extra = self._leg
        now = ctx.now_s
        if kind == "hold":
            hold_reference(getattr(self, "_hold_point", ctx.position_m), self._yaw, ref)
            return
        if kind == "landing":
            self._land.on_active(ctx, ref)
            if not ctx.landed and self.state != STATE_COMPLETE:
                return
            if ctx.landed and seqs:
                self._reach(seqs.pop())
                self.state = STATE_COMPLETE
            return
        traj.evaluate(now, ref)
        if kind == "path":
            reach_times, hold_s = extra
            while seqs and reach_times and now >= reach_times[0]:
                reach_times.pop(0)
                self._reach(seqs.pop(0))
            if traj.done(now) and not seqs:
                if hold_s > 0:
                    end = traj.points[-1]
                    self._leg = ("wait", MinJerkSegment(end, end, now, 1.0, 1.0, self._yaw), [], now + hold_s)
                else:
                    self._leg = None
                    self._next_leg(ctx)
            return
        if kind == "wait":
            if now >= extra:
                self._leg = None
                self._next_leg(ctx)
            return
        if traj.done(now):
            if kind == "segment":
                for s in seqs:
                    self._reach(s)
                self._leg = None
                self._next_leg(ctx)
            elif kind == "land-approach":
                self._land.on_activation(ctx)
                self._leg = ("landing", None, seqs, None)
