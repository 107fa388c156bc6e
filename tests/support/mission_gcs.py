"""The ground-station side of the MAVLink mission protocol on top of `MavClient` (pymavlink, loopback UDP).

`MissionGcs` uploads and downloads plans in lock step the way MAVSDK and QGroundControl do, and exposes the
single steps (send one item, one request, an ACK) so a test can misbehave on purpose: stop answering, cancel,
answer out of order or twice, speak the float MISSION_ITEM / MISSION_REQUEST protocol.

pymavlink 2.4.50's `common` dialect lacks today's extension fields (MISSION_ACK.opaque_id,
MISSION_COUNT.opaque_id, MISSION_CURRENT.mission_state / mission_id / fence_id / rally_points_id): `ext()`
re-parses a received frame's own bytes with the project's generated dialect, which has them.

Every wait is bounded in wall time and synchronises on what the vehicle sends.
"""

from __future__ import annotations

import math
import struct
from dataclasses import astuple, dataclass

from flightstack import frames
from flightstack.mavlink import dialect as dialect_module

from .mavclient import HOME, VEHICLE_COMPID, VEHICLE_SYSID, MavClient

D = dialect_module.load()

# MAV_MISSION_TYPE
MISSION, FENCE, RALLY, ALL = 0, 1, 2, 255
# MAV_MISSION_RESULT
ACCEPTED, ERROR, UNSUPPORTED_FRAME, UNSUPPORTED, NO_SPACE = 0, 1, 2, 3, 4
INVALID_PARAM5_X, INVALID_PARAM6_Y, INVALID_PARAM7, INVALID_SEQUENCE, DENIED, CANCELLED = 10, 11, 12, 13, 14, 15
# MISSION_STATE
STATE_NO_MISSION, STATE_NOT_STARTED, STATE_ACTIVE, STATE_PAUSED, STATE_COMPLETE = 1, 2, 3, 4, 5
# MAV_CMD, MAV_FRAME
NAV_WAYPOINT, NAV_LOITER_TIME, NAV_LAND, NAV_TAKEOFF, DO_CHANGE_SPEED = 16, 19, 21, 22, 178
FENCE_POLYGON_INCLUSION, FENCE_CIRCLE_EXCLUSION, RALLY_POINT = 5001, 5004, 5100
FRAME_MISSION, FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_RELATIVE_ALT_INT = 2, 3, 6

PROJECTION = frames.LocalProjection(*HOME)
_REQUESTS = ("MISSION_REQUEST_INT", "MISSION_REQUEST")


def f32(x: float) -> float:
    """x rounded to float32, as it comes back from a float field on the wire."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


@dataclass(frozen=True)
class WireItem:
    """One MISSION_ITEM_INT as a ground station sends it (x, y: degE7 for global frames; z: m)."""

    frame: int
    command: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    autocontinue: int = 1

    def key(self) -> tuple:
        """Comparable form (NaN-safe, float fields rounded to float32 as on the wire)."""
        return tuple("nan" if isinstance(v, float) and math.isnan(v) else (f32(v) if isinstance(v, float) else v)
                     for v in astuple(self))


def waypoint(north_m: float, east_m: float, alt_m: float, hold_s: float = 0.0, yaw_deg: float = math.nan,
             command: int = NAV_WAYPOINT) -> WireItem:
    """A GLOBAL_RELATIVE_ALT_INT item at a local offset from HOME."""
    lat, lon, _ = PROJECTION.to_global_int(north_m, east_m, 0.0)
    return WireItem(FRAME_GLOBAL_RELATIVE_ALT_INT, command, hold_s, 0.0, 0.0, yaw_deg, lat, lon, alt_m)


def from_groundstation(items) -> list[WireItem]:
    """groundstation.mission.Item list -> WireItems."""
    return [WireItem(it.frame, it.command, it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z)
            for it in items]


def received_key(msg) -> tuple:
    """A received MISSION_ITEM_INT in WireItem.key() form."""
    return WireItem(msg.frame, msg.command, msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z,
                    msg.autocontinue).key()


def ext(msg):
    """A received message re-parsed with the project's dialect (with the mission extension fields)."""
    parser = D.MAVLink(None)
    parsed = parser.parse_buffer(bytes(msg.get_msgbuf())) or []
    parsed = [m for m in parsed if m.get_type() == msg.get_type()]
    assert parsed, f"could not re-parse {msg.get_type()} with the project's dialect"
    out = parsed[0]
    out.sim_ms = getattr(msg, "sim_ms", None)
    out.wall_s = getattr(msg, "wall_s", None)
    return out


@dataclass
class UploadResult:
    """How an upload went: the final MISSION_ACK (project dialect) and every request the vehicle sent."""

    ack: object
    requests: list[tuple[str, int]]


class MissionGcs:
    """Mission transfers for one `MavClient` (the vehicle is system 1, component 1)."""

    def __init__(self, client: MavClient) -> None:
        self.c = client

    # ----- single steps
    def send_count(self, count: int, mission_type: int = MISSION) -> None:
        self.c.mav.mission_count_send(VEHICLE_SYSID, VEHICLE_COMPID, count, mission_type)

    def send_item(self, seq: int, item: WireItem, mission_type: int = MISSION, current: int | None = None,
                  as_float: bool = False) -> None:
        """MISSION_ITEM_INT (or a float MISSION_ITEM in degrees) for `item` at `seq`."""
        cur = (1 if seq == 0 else 0) if current is None else current
        m = self.c.mav
        if as_float:
            x, y = item.x, item.y
            if item.frame in (5, 6):  # *_INT frames become their float twins, degrees
                frame = 0 if item.frame == 5 else FRAME_GLOBAL_RELATIVE_ALT
                x, y = item.x / 1e7, item.y / 1e7
            else:
                frame = item.frame
            m.mission_item_send(VEHICLE_SYSID, VEHICLE_COMPID, seq, frame, item.command, cur, item.autocontinue,
                                item.param1, item.param2, item.param3, item.param4, x, y, item.z, mission_type)
        else:
            m.mission_item_int_send(VEHICLE_SYSID, VEHICLE_COMPID, seq, item.frame, item.command, cur,
                                    item.autocontinue, item.param1, item.param2, item.param3, item.param4, item.x,
                                    item.y, item.z, mission_type)

    def send_ack(self, result: int, mission_type: int = MISSION) -> None:
        self.c.mav.mission_ack_send(VEHICLE_SYSID, VEHICLE_COMPID, result, mission_type)

    def wait_request_or_ack(self, timeout_s: float = 3.0):
        """The next MISSION_REQUEST_INT / MISSION_REQUEST / MISSION_ACK (MISSION_ACK re-parsed: opaque_id)."""
        msg = self.c.wait(lambda m: m.get_type() in (*_REQUESTS, "MISSION_ACK"), timeout_s,
                          "MISSION_REQUEST(_INT) or MISSION_ACK")
        return ext(msg) if msg.get_type() == "MISSION_ACK" else msg

    def wait_ack(self, timeout_s: float = 3.0):
        """The next MISSION_ACK (project dialect)."""
        return ext(self.c.wait("MISSION_ACK", timeout_s, "MISSION_ACK"))

    def mission_current(self, timeout_s: float = 5.0, pred=None):
        """The next MISSION_CURRENT (project dialect: mission_state, plan ids) satisfying pred."""
        for _ in range(10_000):
            msg = ext(self.c.wait("MISSION_CURRENT", timeout_s, "MISSION_CURRENT"))
            if pred is None or pred(msg):
                return msg
        raise AssertionError("no matching MISSION_CURRENT")

    # ----- whole transfers
    def upload(self, items: list[WireItem], mission_type: int = MISSION, as_float: bool = False,
               timeout_s: float = 30.0, per_message_s: float = 3.0) -> UploadResult:
        """A well-behaved lock-step upload: MISSION_COUNT, then answer every request until the MISSION_ACK."""
        self.c.drain()
        self.send_count(len(items), mission_type)
        return self.answer(items, mission_type, as_float, timeout_s=timeout_s, per_message_s=per_message_s)

    def answer(self, items: list[WireItem], mission_type: int = MISSION, as_float: bool = False,
               stop_after: int | None = None, timeout_s: float = 30.0, per_message_s: float = 3.0):
        """Answer requests with `items` until the MISSION_ACK (or, with stop_after, until that many answers)."""
        requests: list[tuple[str, int]] = []
        answered = 0
        for _ in range(20 * len(items) + 50):
            msg = self.wait_request_or_ack(per_message_s)
            if msg.get_type() == "MISSION_ACK":
                return UploadResult(msg, requests)
            requests.append((msg.get_type(), msg.seq))
            assert msg.mission_type == mission_type, f"request for plan type {msg.mission_type}"
            assert (msg.target_system, msg.target_component) == (self.c.sysid, self.c.compid), msg
            assert 0 <= msg.seq < len(items), f"vehicle asked for item {msg.seq} of {len(items)}"
            self.send_item(msg.seq, items[msg.seq], mission_type, as_float=as_float)
            answered += 1
            if stop_after is not None and answered >= stop_after:
                return UploadResult(None, requests)
        raise AssertionError(f"upload of {len(items)} items did not end; requests {requests[-10:]}")

    def request_list(self, mission_type: int = MISSION, timeout_s: float = 3.0):
        """MISSION_REQUEST_LIST; the MISSION_COUNT (project dialect: opaque_id)."""
        self.c.drain()
        self.c.mav.mission_request_list_send(VEHICLE_SYSID, VEHICLE_COMPID, mission_type)
        count = ext(self.c.wait(lambda m: m.get_type() == "MISSION_COUNT" and m.mission_type == mission_type,
                                timeout_s, "MISSION_COUNT"))
        return count

    def request(self, seq: int, mission_type: int = MISSION, use_int: bool = True, timeout_s: float = 3.0):
        """One MISSION_REQUEST_INT (or MISSION_REQUEST); the item (or the MISSION_ACK refusing it)."""
        m = self.c.mav
        (m.mission_request_int_send if use_int else m.mission_request_send)(VEHICLE_SYSID, VEHICLE_COMPID, seq,
                                                                            mission_type)
        kind = "MISSION_ITEM_INT" if use_int else "MISSION_ITEM"
        msg = self.c.wait(lambda m: (m.get_type() == kind and m.seq == seq and m.mission_type == mission_type)
                          or m.get_type() == "MISSION_ACK", timeout_s, f"{kind} {seq}")
        return ext(msg) if msg.get_type() == "MISSION_ACK" else msg

    def download(self, mission_type: int = MISSION, use_int: bool = True, timeout_s: float = 3.0):
        """(MISSION_COUNT, items): the whole plan in lock step, then the final MISSION_ACK the client sends."""
        count = self.request_list(mission_type, timeout_s)
        items = []
        for seq in range(count.count):
            item = self.request(seq, mission_type, use_int, timeout_s)
            assert item.get_type() != "MISSION_ACK", f"download of item {seq} refused: {item}"
            items.append(item)
        self.send_ack(ACCEPTED, mission_type)
        return count, items

    def keys(self, mission_type: int = MISSION) -> list[tuple]:
        """The vehicle's plan, downloaded, in WireItem.key() form."""
        return [received_key(m) for m in self.download(mission_type)[1]]


def keys(items: list[WireItem]) -> list[tuple]:
    """Items in WireItem.key() form."""
    return [it.key() for it in items]

