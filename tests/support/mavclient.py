"""A small pymavlink ground-station client for loopback tests against a real `flightstack run` process.

Every wait is bounded in wall time (generously: the bounds only keep a dead vehicle from hanging a test; a
reply normally takes milliseconds, and what the tests assert is measured in the vehicle's time) and in the
number of messages read, and synchronises on something the vehicle sends (a message, a mode in HEARTBEAT, its
own time stamps), never on a sleep. The client sends a GCS HEARTBEAT first and then keeps sending one every
`keepalive_s` wall seconds from inside its receive loop, so the vehicle (which forgets a silent peer after 10
s) keeps it as a peer at any speedup.
"""

from __future__ import annotations

import contextlib
import math
import os
import socket
import struct
import time
from collections.abc import Callable, Iterable, Iterator

os.environ["MAVLINK20"] = "1"  # before pymavlink is imported: send MAVLink 2

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from .vehicle import VehicleProcess, free_udp_port  # noqa: E402

VEHICLE_SYSID = 1
VEHICLE_COMPID = 1
GCS_SYSID = 255
GCS_COMPID = 190
#: PX4 stores INT32 parameters bit for bit in the float field.
PARAM_INT32 = mavlink.MAV_PARAM_TYPE_INT32
PARAM_REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
#: The home of `flightstack run` without --home (PX4 SITL's Zurich default).
HOME = (47.397742, 8.545594, 488.0)
PROTOCOL_VERSION_ID = 300
#: SYS_STATUS sensor bits of readiness (MAV_SYS_STATUS_SENSOR).
SENSOR_GPS = mavlink.MAV_SYS_STATUS_SENSOR_GPS
SENSOR_PREARM_CHECK = mavlink.MAV_SYS_STATUS_PREARM_CHECK
#: Messages whose `time_usec` is the vehicle's boot time (not Unix time).
_TIME_USEC_BOOT = {"GPS_RAW_INT", "ALTITUDE", "HIGHRES_IMU", "ACTUATOR_CONTROL_TARGET", "HOME_POSITION",
                   "GPS_GLOBAL_ORIGIN"}


def custom_mode(main: int, sub: int = 0) -> int:
    """PX4's HEARTBEAT.custom_mode: main << 16 | sub << 24."""
    return (main << 16) | (sub << 24)


MODES = {
    "POSCTL": custom_mode(3),
    "AUTO.TAKEOFF": custom_mode(4, 2),
    "AUTO.LOITER": custom_mode(4, 3),
    "AUTO.MISSION": custom_mode(4, 4),
    "AUTO.RTL": custom_mode(4, 5),
    "AUTO.LAND": custom_mode(4, 6),
    "OFFBOARD": custom_mode(6),
    "ALTCTL": custom_mode(2),
    "STABILIZED": custom_mode(7),
}
MODE_NAMES = {v: k for k, v in MODES.items()}


def mode_name(custom: int) -> str:
    """A readable name of a custom_mode (for assertion messages)."""
    return MODE_NAMES.get(custom, f"main {(custom >> 16) & 0xFF} sub {(custom >> 24) & 0xFF}")


def int32_to_wire(value: int) -> float:
    """An int32 as PX4 puts it in PARAM_SET / PARAM_VALUE.param_value (its 4 bytes read as a float32)."""
    return struct.unpack("<f", struct.pack("<i", value))[0]


def wire_to_int32(value: float) -> int:
    """The int32 carried bit for bit in a param_value float."""
    return struct.unpack("<i", struct.pack("<f", value))[0]


def raw_msgid(msg) -> int | None:
    """The message id from a frame's own bytes (works for messages pymavlink does not know, e.g. 300)."""
    buf = bytes(msg.get_msgbuf())
    if len(buf) >= 10 and buf[0] == 0xFD:
        return buf[7] | buf[8] << 8 | buf[9] << 16
    if len(buf) >= 6 and buf[0] == 0xFE:
        return buf[5]
    return None


def raw_source(msg) -> tuple[int, int]:
    """(sysid, compid) from a frame's own bytes (pymavlink leaves them 0 for messages it does not know)."""
    buf = bytes(msg.get_msgbuf())
    if len(buf) >= 10 and buf[0] == 0xFD:
        return buf[5], buf[6]
    if len(buf) >= 6 and buf[0] == 0xFE:
        return buf[3], buf[4]
    return msg.get_srcSystem(), msg.get_srcComponent()


def source(msg) -> tuple[int, int]:
    """(sysid, compid) of any received message, known to pymavlink or not."""
    if msg.get_msgId() < 0:
        return raw_source(msg)
    return msg.get_srcSystem(), msg.get_srcComponent()


def raw_payload(msg) -> bytes:
    """The payload bytes of a MAVLink 2 frame (trailing zeros restored by the caller if needed)."""
    buf = bytes(msg.get_msgbuf())
    return buf[10:10 + buf[1]]


class MavClient:
    """One GCS-like MAVLink endpoint (`udpout` to the vehicle's `udpin` port)."""

    def __init__(self, port: int, source_system: int = GCS_SYSID, source_component: int = GCS_COMPID,
                 host: str = "127.0.0.1", keepalive_s: float = 0.1) -> None:
        self.addr = (host, port)
        self.m = mavutil.mavlink_connection(f"udpout:{host}:{port}", source_system=source_system,
                                            source_component=source_component, dialect="common")
        with contextlib.suppress(OSError):
            self.m.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.mav = self.m.mav
        self.sysid = source_system
        self.compid = source_component
        self.keepalive_s = keepalive_s
        self.sim_ms: int | None = None  # the newest vehicle time stamp seen (time_boot_ms)
        self.hooks: list[Callable[[MavClient], None]] = []  # called after every received message
        self.received = 0
        self._hb_wall = -math.inf
        self.heartbeat()

    def enable_signing(self, key: bytes, link_id: int = 0) -> None:
        """Sign everything sent from now on with `key` and accept only frames signed with it (pymavlink's own
        signing; its receive-path weaknesses do not matter for a test client talking to our vehicle)."""
        self.m.setup_signing(key, sign_outgoing=True, link_id=link_id)

    # ----- sending
    def heartbeat(self) -> None:
        """Send a GCS HEARTBEAT."""
        self.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE)
        self._hb_wall = time.monotonic()

    def send_raw(self, data: bytes) -> None:
        """Send bytes as one datagram from this client's own socket."""
        self.m.port.sendto(data, self.addr)

    def frame(self, msg) -> bytes:
        """A message packed as a MAVLink 2 frame with this client's ids (consumes a sequence number)."""
        return msg.pack(self.mav)

    def command_long(self, command: int, *params: float, confirmation: int = 0, target_system: int = VEHICLE_SYSID,
                     target_component: int = VEHICLE_COMPID) -> None:
        """Send COMMAND_LONG; missing params are 0."""
        p = list(params) + [0.0] * (7 - len(params))
        self.mav.command_long_send(target_system, target_component, command, confirmation, *p)

    def command_int(self, command: int, frame: int, p1: float, p2: float, p3: float, p4: float, x: int, y: int,
                    z: float, target_system: int = VEHICLE_SYSID, target_component: int = VEHICLE_COMPID) -> None:
        """Send COMMAND_INT."""
        self.mav.command_int_send(target_system, target_component, frame, command, 0, 0, p1, p2, p3, p4, x, y, z)

    # ----- receiving
    def recv(self, timeout_s: float = 0.05):
        """The next message from the vehicle (sysid 1), or None after timeout_s wall seconds."""
        deadline = time.monotonic() + timeout_s
        for _ in range(100_000):  # bounded even if something floods us with messages from other systems
            if time.monotonic() - self._hb_wall >= self.keepalive_s:
                self.heartbeat()
            msg = self.m.recv_msg()
            if msg is not None and source(msg)[0] == VEHICLE_SYSID:
                self._stamp(msg)
                self.received += 1
                for hook in list(self.hooks):
                    hook(self)
                return msg
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            if msg is None:
                self.m.select(min(0.01, left))
        return None

    def drain(self, max_datagrams: int = 1_000_000) -> int:
        """Throw away what is queued in the socket and in pymavlink's parser (stale telemetry); datagrams
        dropped. Afterwards `sim_ms` is unknown until the next time-stamped message."""
        dropped = 0
        for _ in range(max_datagrams):
            try:
                self.m.port.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            dropped += 1
        p = self.mav
        p.buf = bytearray()
        p.buf_index = 0
        p.expected_length = mavlink.HEADER_LEN_V1 + 2
        p.have_prefix_error = False
        self.sim_ms = None
        return dropped

    def _stamp(self, msg) -> None:
        kind = msg.get_type()
        stamp = None
        if hasattr(msg, "time_boot_ms"):
            stamp = msg.time_boot_ms
        elif kind in _TIME_USEC_BOOT:
            stamp = msg.time_usec // 1000
        if stamp is not None:
            self.sim_ms = stamp
        msg.sim_ms = self.sim_ms  # untimestamped messages get the newest stamp seen before them
        msg.wall_s = time.monotonic()

    def messages(self, timeout_s: float, max_messages: int = 200_000) -> Iterator:
        """Every vehicle message for timeout_s wall seconds (at most max_messages)."""
        deadline = time.monotonic() + timeout_s
        for _ in range(max_messages):
            left = deadline - time.monotonic()
            if left <= 0:
                return
            msg = self.recv(min(left, 0.05))
            if msg is not None:
                yield msg

    def wait(self, match: str | Iterable[str] | Callable[[object], bool], timeout_s: float = 10.0,
             what: str = "", max_messages: int = 200_000):
        """The first message matching a type name, a set of names or a predicate; AssertionError on timeout."""
        if isinstance(match, str):
            names = {match}
            pred = lambda m: m.get_type() in names  # noqa: E731
        elif callable(match):
            pred = match
        else:
            names = set(match)
            pred = lambda m: m.get_type() in names  # noqa: E731
        for msg in self.messages(timeout_s, max_messages):
            if pred(msg):
                return msg
        raise AssertionError(f"no {what or match} from the vehicle within {timeout_s} s wall")

    def wait_sim(self, seconds: float, timeout_s: float = 10.0) -> int:
        """Read until the vehicle's clock has advanced `seconds` of sim time; the new time_boot_ms."""
        start = self.wait(lambda m: m.sim_ms is not None, timeout_s, "time-stamped message").sim_ms
        end = start + int(round(seconds * 1000))
        return self.wait(lambda m: m.sim_ms is not None and m.sim_ms >= end, timeout_s,
                         f"sim time {end} ms").sim_ms

    def collect(self, types: Iterable[str] | None, sim_s: float, timeout_s: float = 10.0, drain: bool = True,
                head: bool = False) -> dict[str, list]:
        """Messages of the given types (None: all) stamped in the next sim_s seconds of vehicle time
        [start, start + sim_s), by type; start is the first time stamp read. With drain, stale queued
        telemetry is dropped first, so the window starts at a fresh message; with head, messages read before
        that first time stamp (e.g. an ACK right after a request) are included too."""
        if drain:
            self.drain()
        wanted = None if types is None else set(types)
        out: dict[str, list] = {t: [] for t in wanted or ()}
        start = end = None
        for msg in self.messages(timeout_s):
            if start is None and msg.sim_ms is not None:
                start = msg.sim_ms
                end = start + int(round(sim_s * 1000))
            if end is not None and msg.sim_ms >= end:
                return out
            if (start is not None or head) and (wanted is None or msg.get_type() in wanted):
                out.setdefault(msg.get_type(), []).append(msg)
        raise AssertionError(f"vehicle clock did not advance {sim_s} s within {timeout_s} s wall")

    def connect(self, timeout_s: float = 10.0):
        """Wait for the vehicle's first HEARTBEAT (it answers us once it has our heartbeat)."""
        return self.wait("HEARTBEAT", timeout_s, "HEARTBEAT (is the vehicle talking to us?)")

    # ----- requests
    def ack(self, command: int, timeout_s: float = 10.0):
        """The next COMMAND_ACK for `command`."""
        return self.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == command, timeout_s,
                         f"COMMAND_ACK for command {command}")

    def command(self, command: int, *params: float, confirmation: int = 0, timeout_s: float = 10.0):
        """COMMAND_LONG and its COMMAND_ACK (queued input is dropped first, so a stale ACK cannot match)."""
        self.drain()
        self.command_long(command, *params, confirmation=confirmation)
        return self.ack(command, timeout_s)

    def heartbeat_msg(self, timeout_s: float = 10.0):
        """The next vehicle HEARTBEAT."""
        return self.wait("HEARTBEAT", timeout_s, "HEARTBEAT")

    def wait_ready(self, timeout_s: float = 10.0):
        """The first SYS_STATUS saying the vehicle is ready to arm (MAV_SYS_STATUS_PREARM_CHECK and GPS healthy: its
        simulated GPS fix, home set), as a ground station waits before arming."""
        want = SENSOR_PREARM_CHECK | SENSOR_GPS
        return self.wait(lambda m: m.get_type() == "SYS_STATUS" and m.onboard_control_sensors_health & want == want,
                         timeout_s, "SYS_STATUS ready to arm (pre-arm checks, GPS fix)")

    def wait_mode(self, mode: str, timeout_s: float = 10.0):
        """The first HEARTBEAT showing PX4 mode `mode` (name in MODES)."""
        want = MODES[mode]
        return self.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == want, timeout_s,
                         f"HEARTBEAT in {mode}")

    def wait_armed(self, armed: bool, timeout_s: float = 10.0):
        """The first HEARTBEAT with SAFETY_ARMED set (armed=True) or clear."""
        flag = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        return self.wait(lambda m: m.get_type() == "HEARTBEAT" and bool(m.base_mode & flag) == armed, timeout_s,
                         "armed HEARTBEAT" if armed else "disarmed HEARTBEAT")

    def param_read(self, name: str | None = None, index: int = -1, timeout_s: float = 10.0):
        """PARAM_REQUEST_READ by name (index -1) or by index; the PARAM_VALUE answering it."""
        pid = (name or "").encode()
        self.drain()
        self.mav.param_request_read_send(VEHICLE_SYSID, VEHICLE_COMPID, pid, index)
        if name is not None:
            pred = lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name  # noqa: E731
        else:
            pred = lambda m: m.get_type() == "PARAM_VALUE" and m.param_index == index  # noqa: E731
        return self.wait(pred, timeout_s, f"PARAM_VALUE for {name or index}")

    def param_set(self, name: str, value: float, ptype: int, timeout_s: float = 10.0):
        """PARAM_SET (value already in wire form) and the PARAM_VALUE echo for that name."""
        self.drain()
        self.mav.param_set_send(VEHICLE_SYSID, VEHICLE_COMPID, name.encode(), value, ptype)
        return self.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, timeout_s,
                         f"PARAM_VALUE echo for {name}")

    def set_param_real(self, name: str, value: float) -> None:
        """Set a REAL32 parameter and check it was taken."""
        echo = self.param_set(name, value, PARAM_REAL32)
        assert echo.param_type == PARAM_REAL32 and math.isclose(echo.param_value, value, rel_tol=1e-6), echo

    def set_param_int(self, name: str, value: int) -> None:
        """Set an INT32 parameter (bit for bit) and check it was taken."""
        echo = self.param_set(name, int32_to_wire(value), PARAM_INT32)
        assert echo.param_type == PARAM_INT32 and wire_to_int32(echo.param_value) == value, echo

    def close(self) -> None:
        """Close the socket."""
        self.m.close()


@contextlib.contextmanager
def running_vehicle(*extra: str, speedup: float = 10.0) -> Iterator[tuple[VehicleProcess, int]]:
    """A `flightstack run` on a free loopback udpin port at `speedup`; (process, port); always stopped."""
    port = free_udp_port()
    proc = VehicleProcess("--mavlink", f"udpin:127.0.0.1:{port}", "--speedup", f"{speedup:g}", *extra)
    try:
        yield proc, port
    finally:
        proc.stop()


@contextlib.contextmanager
def vehicle_and_client(*extra: str, speedup: float = 10.0) -> Iterator[tuple[VehicleProcess, MavClient]]:
    """A vehicle and a connected GCS client; both closed afterwards."""
    with running_vehicle(*extra, speedup=speedup) as (proc, port):
        client = MavClient(port)
        try:
            client.connect()
            yield proc, client
        finally:
            client.close()


def wait_still(client: MavClient, still_s: float = 0.5, speed_m_s: float = 0.05, timeout_s: float = 10.0):
    """The LOCAL_POSITION_NED that ends still_s of sim time during which the speed stayed below speed_m_s."""
    since = None
    for msg in client.messages(timeout_s):
        if msg.get_type() != "LOCAL_POSITION_NED":
            continue
        if math.hypot(msg.vx, msg.vy, msg.vz) >= speed_m_s:
            since = None
        elif since is None:
            since = msg.time_boot_ms
        elif msg.time_boot_ms - since >= still_s * 1000:
            return msg
    raise AssertionError(f"the vehicle did not come to rest (< {speed_m_s} m/s for {still_s} s) in {timeout_s} s")


def takeoff(client: MavClient, timeout_s: float = 20.0) -> None:
    """Arm, NAV_TAKEOFF with NaN params (MIS_TAKEOFF_ALT), wait for Hold after the climb and for the vehicle to
    be at rest (so a later test measures its own manoeuvre, not the end of the takeoff). Waits for the vehicle
    to be ready to arm first (its GPS fix)."""
    client.wait_ready()
    ack = client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED, f"arm: {ack}"
    nan = math.nan
    ack = client.command(mavlink.MAV_CMD_NAV_TAKEOFF, nan, nan, nan, nan, nan, nan, nan)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED, f"takeoff: {ack}"
    client.wait_mode("AUTO.TAKEOFF", 5.0)
    client.wait_mode("AUTO.LOITER", timeout_s)
    wait_still(client)


EARTH_RADIUS_M = 6_371_000.0  # PX4's CONSTANTS_RADIUS_OF_EARTH


def offset_e7(north_m: float, east_m: float, origin: tuple[float, float] = HOME[:2]) -> tuple[int, int]:
    """(lat * 1e7, lon * 1e7) of a point north_m / east_m from origin (small offsets, spherical Earth)."""
    lat = origin[0] + math.degrees(north_m / EARTH_RADIUS_M)
    lon = origin[1] + math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(origin[0]))))
    return round(lat * 1e7), round(lon * 1e7)


def set_interval(client: MavClient, msg_id: int, interval_us: float) -> None:
    """SET_MESSAGE_INTERVAL on the client's link; must be ACCEPTED."""
    ack = client.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval_us)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED, f"SET_MESSAGE_INTERVAL {msg_id} {interval_us}: {ack}"


def reposition(client: MavClient, north_m: float, east_m: float, rel_alt_m: float, yaw_rad: float = math.nan,
               frame: int = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
    """DO_REPOSITION by COMMAND_INT to a point relative to home (alt above home, or AMSL for GLOBAL_INT);
    the ACK."""
    lat, lon = offset_e7(north_m, east_m)
    alt = rel_alt_m if frame == mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT else HOME[2] + rel_alt_m
    client.drain()
    client.command_int(mavlink.MAV_CMD_DO_REPOSITION, frame, -1, mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0,
                       yaw_rad, lat, lon, alt)
    return client.ack(mavlink.MAV_CMD_DO_REPOSITION)


#: SET_POSITION_TARGET_LOCAL_NED type_mask values MAVSDK uses.
MASK_POSITION = 0x9F8  # position + yaw
MASK_VELOCITY = 0x9C7  # velocity + yaw
MASK_VELOCITY_YAW_RATE = 0x5C7  # velocity + yaw rate


class SetpointStreamer:
    """Sends SET_POSITION_TARGET_LOCAL_NED every `period_s` of the vehicle's sim time (20 Hz, as MAVSDK does in
    wall time) from the client's receive loop while started; `set()` changes what is sent."""

    def __init__(self, client: MavClient, period_s: float = 0.05) -> None:
        self.client = client
        self.period_ms = int(period_s * 1000)
        self.fields: dict[str, float] = {}
        self.mask = MASK_POSITION
        self.frame = mavlink.MAV_FRAME_LOCAL_NED
        self.last_sent_ms: int | None = None
        self.sent = 0

    def set(self, mask: int = MASK_POSITION, frame: int = mavlink.MAV_FRAME_LOCAL_NED, **fields: float) -> None:
        """What to send from now on (unnamed fields are 0)."""
        self.mask, self.frame, self.fields = mask, frame, fields

    def send_now(self) -> None:
        f = {k: 0.0 for k in ("x", "y", "z", "vx", "vy", "vz", "afx", "afy", "afz", "yaw", "yaw_rate")}
        f.update(self.fields)
        c = self.client
        c.mav.set_position_target_local_ned_send(c.sim_ms or 0, VEHICLE_SYSID, VEHICLE_COMPID, self.frame, self.mask,
                                                 f["x"], f["y"], f["z"], f["vx"], f["vy"], f["vz"], f["afx"],
                                                 f["afy"], f["afz"], f["yaw"], f["yaw_rate"])
        self.last_sent_ms = c.sim_ms
        self.sent += 1

    def _hook(self, client: MavClient) -> None:
        if client.sim_ms is None:
            return
        if self.last_sent_ms is None or client.sim_ms - self.last_sent_ms >= self.period_ms \
                or client.sim_ms < self.last_sent_ms:
            self.send_now()

    def start(self) -> None:
        if self._hook not in self.client.hooks:
            self.client.hooks.append(self._hook)

    def stop(self) -> None:
        if self._hook in self.client.hooks:
            self.client.hooks.remove(self._hook)


#: SET_ATTITUDE_TARGET type masks: attitude + thrust (rates ignored), body rates + thrust (attitude ignored).
MASK_ATTITUDE = 0b00000111
MASK_RATES = 0b10000000


class AttitudeTargetStreamer(SetpointStreamer):
    """Sends SET_ATTITUDE_TARGET every `period_s` of the vehicle's sim time while started; `set_attitude()`
    changes what is sent (quaternion FRD-to-NED w, x, y, z; body rates FRD rad/s; thrust 0..1)."""

    def __init__(self, client: MavClient, period_s: float = 0.05) -> None:
        super().__init__(client, period_s)
        self.set_attitude(MASK_ATTITUDE, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.5)

    def set_attitude(self, mask: int, q, rates_frd_rad_s, thrust: float) -> None:
        """What to send from now on."""
        self.att_mask, self.q, self.rates, self.thrust = mask, list(q), tuple(rates_frd_rad_s), thrust

    def send_now(self) -> None:
        c = self.client
        c.mav.set_attitude_target_send(c.sim_ms or 0, VEHICLE_SYSID, VEHICLE_COMPID, self.att_mask, self.q,
                                       *self.rates, self.thrust)
        self.last_sent_ms = c.sim_ms
        self.sent += 1


class ManualControlStreamer(SetpointStreamer):
    """Sends MANUAL_CONTROL (x pitch, y roll, r yaw -1000..1000; z throttle 0..1000, as PX4 / MAVSDK) every
    `period_s` of sim time while started; `sticks()` changes what is sent."""

    def __init__(self, client: MavClient, period_s: float = 0.05) -> None:
        super().__init__(client, period_s)
        self.sticks()

    def sticks(self, x: int = 0, y: int = 0, z: int = 500, r: int = 0) -> None:
        """The stick values from now on (centred by default: throttle 500)."""
        self.values = (x, y, z, r)

    def send_now(self) -> None:
        c = self.client
        c.mav.manual_control_send(VEHICLE_SYSID, *self.values, 0)
        self.last_sent_ms = c.sim_ms
        self.sent += 1
