"""Mission items as the vehicle stores them, their validation, and their position in the local z-up world.

Items are kept in MISSION_ITEM_INT form (lat/lon as degE7, or local metres x 1e4). A MISSION_ITEM (float)
from an older client is converted on arrival and converted back for such a client on download.
"""

from __future__ import annotations

import dataclasses
import math
import operator
import zlib
from dataclasses import dataclass, fields

import numpy as np

from flightstack import frames

# MAV_CMD
NAV_WAYPOINT = 16
NAV_LOITER_TIME = 19
NAV_RETURN_TO_LAUNCH = 20
NAV_LAND = 21
NAV_TAKEOFF = 22
DO_CHANGE_SPEED = 178
FENCE_POLYGON_INCLUSION = 5001
FENCE_POLYGON_EXCLUSION = 5002
FENCE_CIRCLE_INCLUSION = 5003
FENCE_CIRCLE_EXCLUSION = 5004
RALLY_POINT = 5100

# MAV_FRAME
FRAME_GLOBAL = 0
FRAME_LOCAL_NED = 1
FRAME_MISSION = 2
FRAME_GLOBAL_RELATIVE_ALT = 3
FRAME_GLOBAL_INT = 5
FRAME_GLOBAL_RELATIVE_ALT_INT = 6

# MAV_MISSION_TYPE
TYPE_MISSION = 0
TYPE_FENCE = 1
TYPE_RALLY = 2
TYPE_ALL = 255

# MAV_MISSION_RESULT
ACCEPTED = 0
ERROR = 1
UNSUPPORTED_FRAME = 2
UNSUPPORTED = 3
NO_SPACE = 4
INVALID = 5
INVALID_PARAM1 = 6
INVALID_PARAM2 = 7
INVALID_PARAM3 = 8
INVALID_PARAM4 = 9
INVALID_PARAM5_X = 10
INVALID_PARAM6_Y = 11
INVALID_PARAM7 = 12
INVALID_SEQUENCE = 13
DENIED = 14
OPERATION_CANCELLED = 15

COMMANDS = {
    TYPE_MISSION: {NAV_WAYPOINT, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH, NAV_LAND, NAV_TAKEOFF, DO_CHANGE_SPEED},
    TYPE_FENCE: {FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION, FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION},
    TYPE_RALLY: {RALLY_POINT},
}
#: Commands whose x, y, z are a position.
POSITIONAL = {NAV_WAYPOINT, NAV_LOITER_TIME, NAV_LAND, NAV_TAKEOFF, FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION,
              FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION, RALLY_POINT}
GLOBAL_FRAMES = {FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT_INT}
#: In MISSION_ITEM_INT, frames 0 and 3 mean the same as 5 and 6 (MAVLink: the _INT frames are superseded).
INT_SYNONYMS = {FRAME_GLOBAL: FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT: FRAME_GLOBAL_RELATIVE_ALT_INT}
#: Limits on how many items each mission type stores (NO_SPACE beyond).
CAPACITY = {TYPE_MISSION: 2000, TYPE_FENCE: 256, TYPE_RALLY: 32}
#: Altitudes (m) an item may ask for, relative to home or AMSL.
ALT_LIMIT_M = 10_000.0
#: How far (m) from home a local item may be.
LOCAL_LIMIT_M = 100_000.0


@dataclass(frozen=True)
class MissionItem:
    """One item in MISSION_ITEM_INT form (x, y: degE7, or local m * 1e4; z: m)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = TYPE_MISSION

    @classmethod
    def from_int_message(cls, msg) -> MissionItem:
        """From a MISSION_ITEM_INT (frames GLOBAL and GLOBAL_RELATIVE_ALT are the spec's synonyms of the _INT
        frames there, with degE7 coordinates; MAVProxy and QGroundControl send them)."""
        frame = INT_SYNONYMS.get(msg.frame, msg.frame)
        return cls(msg.seq, frame, msg.command, msg.current, msg.autocontinue, msg.param1, msg.param2, msg.param3,
                   msg.param4, int(msg.x), int(msg.y), msg.z, getattr(msg, "mission_type", TYPE_MISSION))

    @classmethod
    def from_float_message(cls, msg) -> MissionItem | None:
        """From a MISSION_ITEM (float lat/lon in degrees); None when x or y is not a finite number."""
        frame = msg.frame
        if not (math.isfinite(msg.x) and math.isfinite(msg.y)) or abs(msg.x) > 1e6 or abs(msg.y) > 1e6:
            return None
        if frame in (FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT):
            frame = FRAME_GLOBAL_INT if frame == FRAME_GLOBAL else FRAME_GLOBAL_RELATIVE_ALT_INT
            x, y = int(round(msg.x * 1e7)), int(round(msg.y * 1e7))
        elif frame == FRAME_LOCAL_NED:
            x, y = int(round(msg.x * 1e4)), int(round(msg.y * 1e4))
        else:
            x, y = int(round(msg.x)), int(round(msg.y))
        return cls(msg.seq, frame, msg.command, msg.current, msg.autocontinue, msg.param1, msg.param2, msg.param3,
                   msg.param4, x, y, msg.z, getattr(msg, "mission_type", TYPE_MISSION))

    def float_xy(self) -> tuple[int, float, float]:
        """(frame, x, y) for a float MISSION_ITEM: degrees for global frames, metres for local."""
        if self.frame == FRAME_GLOBAL_INT:
            return FRAME_GLOBAL, self.x / 1e7, self.y / 1e7
        if self.frame == FRAME_GLOBAL_RELATIVE_ALT_INT:
            return FRAME_GLOBAL_RELATIVE_ALT, self.x / 1e7, self.y / 1e7
        if self.frame == FRAME_LOCAL_NED:
            return FRAME_LOCAL_NED, self.x / 1e4, self.y / 1e4
        return self.frame, float(self.x), float(self.y)

    def with_seq(self, seq: int) -> MissionItem:
        """A copy with another sequence number."""
        return dataclasses.replace(self, seq=seq)

    def local_enu(self, projection: frames.LocalProjection) -> np.ndarray | None:
        """Position in the sim's z-up world relative to home (m), None for items without one."""
        if self.command not in POSITIONAL:
            return None
        if self.frame == FRAME_LOCAL_NED:
            return frames.ned_to_enu(np.array([self.x / 1e4, self.y / 1e4, self.z]))
        if self.frame == FRAME_GLOBAL_RELATIVE_ALT_INT:
            north, east, _ = projection.to_local(self.x / 1e7, self.y / 1e7, projection.home[2])
            return frames.ned_to_enu(np.array([north, east, -self.z]))
        if self.frame == FRAME_GLOBAL_INT:
            north, east, down = projection.to_local(self.x / 1e7, self.y / 1e7, self.z)
            return frames.ned_to_enu(np.array([north, east, down]))
        return None


def validate(item: MissionItem, mission_type: int) -> int:
    """MAV_MISSION_RESULT for an item: ACCEPTED, or why the vehicle cannot fly it."""
    if item.command not in COMMANDS.get(mission_type, set()):
        return UNSUPPORTED
    params = (item.param1, item.param2, item.param3, item.param4)
    for i, p in enumerate(params):
        if math.isinf(p) or (math.isnan(p) and not _nan_allowed(item.command, i)):
            return INVALID_PARAM1 + i
    if item.command == DO_CHANGE_SPEED:
        if not (item.param2 > 0 or item.param2 == -1) or item.param2 > 50:
            return INVALID_PARAM2
        return ACCEPTED
    if item.command == NAV_LOITER_TIME and not 0 <= item.param1 <= 86_400:
        return INVALID_PARAM1
    if item.command == NAV_RETURN_TO_LAUNCH:
        return ACCEPTED
    if item.frame not in (FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT_INT, FRAME_LOCAL_NED):
        return UNSUPPORTED_FRAME
    if not math.isfinite(item.z) or abs(item.z) > ALT_LIMIT_M:
        return INVALID_PARAM7
    if item.frame in GLOBAL_FRAMES:
        if item.command in (NAV_LAND, NAV_TAKEOFF) and item.x == 0 and item.y == 0:
            return ACCEPTED  # PX4: 0, 0 means "here"
        if not -900_000_000 <= item.x <= 900_000_000:
            return INVALID_PARAM5_X
        if not -1_800_000_000 <= item.y <= 1_800_000_000:
            return INVALID_PARAM6_Y
    else:
        if abs(item.x) > LOCAL_LIMIT_M * 1e4:
            return INVALID_PARAM5_X
        if abs(item.y) > LOCAL_LIMIT_M * 1e4:
            return INVALID_PARAM6_Y
    return ACCEPTED


def _nan_allowed(command: int, index: int) -> bool:
    # waypoint: hold, acceptance, pass radius, yaw may be NaN (PX4: "use the default"); takeoff/land yaw too
    if command in (NAV_WAYPOINT, NAV_LOITER_TIME, RALLY_POINT):
        return True
    if command in (NAV_TAKEOFF, NAV_LAND):
        return True
    return command == DO_CHANGE_SPEED and index in (0, 2, 3)


def validate_range(item: MissionItem, projection: frames.LocalProjection) -> int:
    """ACCEPTED unless a global item lies farther than LOCAL_LIMIT_M from home."""
    if item.frame in GLOBAL_FRAMES and item.x == 0 and item.y == 0 and item.command in (NAV_TAKEOFF, NAV_LAND):
        return ACCEPTED  # "here"
    pos = item.local_enu(projection) if item.command in POSITIONAL else None
    if pos is not None and float(np.hypot(pos[0], pos[1])) > LOCAL_LIMIT_M:
        return INVALID_PARAM5_X
    return ACCEPTED


#: A MissionItem's field values as a tuple in field order (what dataclasses.astuple gives, without its deep copy).
_ITEM_VALUES = operator.attrgetter(*(f.name for f in fields(MissionItem)))


def mission_id(items: list[MissionItem]) -> int:
    """A non-zero 32-bit id of a mission's content (changes whenever an item does)."""
    crc = 0
    for item in items:  # repr(_ITEM_VALUES(item)) == repr(astuple(item)) for these flat items, ~30x faster
        crc = zlib.crc32(repr(_ITEM_VALUES(item)).encode(), crc)
    return crc or 1

