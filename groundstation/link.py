"""The ground station's MAVLink link: the vehicle-side socket layer (flightstack.mavlink.link.UdpLink, so the
same per-datagram parser, peer rules and signature checks) under pymavlink's generated classes, and clients that
retry as the MAVLink spec says (commands: 0.5 s, 5 retries with rising confirmation; missions: 1.5 s for
the count and the final ACK, 5 retries; 0.25 s per item, retried as PX4 does until 5 s without an answer),
so a lossy link slows them down but does not fail them.

With a signing key, everything sent is signed and only authenticated frames from the vehicle are used (an
unsigned HEARTBEAT is still seen, as PX4 accepts it, but never makes its sender the destination of commands).
All waits are bounded in wall time; `LinkLost` and `FlightError` carry a message for the user.
"""

from __future__ import annotations

import math
import select
import threading
import time
from collections import deque
from collections.abc import Callable

from flightstack.mavlink import dialect as dialect_module
from flightstack.mavlink import signing
from flightstack.mavlink.link import LinkUrlError, UdpLink
from groundstation.tlog import TlogWriter

COMMAND_TIMEOUT_S = 0.5
#: MAVSDK retries 3 times; over a link losing 10% each way that fails one command in ~750 (0.19 ** 4), and a
#: flight sends several, so 5 (the vehicle answers a retransmission without running the command twice).
COMMAND_RETRIES = 5
MISSION_FIRST_TIMEOUT_S = 1.5
MISSION_ITEM_TIMEOUT_S = 0.25
MISSION_RETRIES = 5
#: A mission item is asked for again every MISSION_ITEM_TIMEOUT_S until MISSION_PROTOCOL_TIMEOUT_S passed without
#: it (PX4's mission protocol timeout): the spec's 5 retries lose one 100-item download in ~200 over 10% loss.
MISSION_PROTOCOL_TIMEOUT_S = 5.0
MISSION_ITEM_RETRIES = round(MISSION_PROTOCOL_TIMEOUT_S / MISSION_ITEM_TIMEOUT_S) - 1
#: Nothing from the vehicle for this long (wall s) means the link is lost (QGroundControl: 3.5 s). Any message
#: counts, not only HEARTBEATs: at 1 Hz, a link losing 10% loses three of them in a row every ~1000 s.
LINK_LOSS_S = 3.5
#: GCS HEARTBEAT interval (QGroundControl and MAVSDK: 1 Hz), kept in the vehicle's time as well as in wall time,
#: so that at --speedup X the vehicle still sees 1 Hz of its own time (its link-loss failsafe, COM_DL_LOSS_T,
#: counts sim seconds).
GCS_HEARTBEAT_S = 1.0
#: Vehicles one shared socket answers at most (flightstack run --count's limit: MAVLink's system ids).
MAX_SWARM_VEHICLES = 250
#: Messages handled per pump at most (bounds one call's work).
MAX_MESSAGES_PER_PUMP = 2000


class Inbox:
    """The messages a shared socket's router thread received from one vehicle, for that vehicle's link."""

    def __init__(self) -> None:
        self._items: deque = deque()
        self._ready = threading.Condition()

    def put(self, item) -> None:
        """Add a (message, address) (the router thread)."""
        with self._ready:
            self._items.append(item)
            self._ready.notify()

    def take(self, limit: int) -> list:
        """Up to `limit` (message, address) in arrival order."""
        with self._ready:
            n = min(limit, len(self._items))
            return [self._items.popleft() for _ in range(n)]

    def wait(self, timeout_s: float) -> None:
        """Wait up to timeout_s (wall) for something to take."""
        with self._ready:
            if not self._items:
                self._ready.wait(max(0.0, timeout_s))


class SharedSocket:
    """One UDP socket many vehicles send to (a ground station's 14550): a thread parses what arrives (the same
    parser, peer rules and signature checks as one link's) and routes each message by its system id to the link
    of that vehicle; the HEARTBEATs of every vehicle it hears, for discovery."""

    def __init__(self, url: str, signing_key: bytes | None = None, system_id: int = 255,
                 component_id: int = 190) -> None:
        self.dialect = dialect_module.load()
        try:
            self.udp = UdpLink(url, self.dialect, system_id, component_id, profile="gcs")
        except LinkUrlError as exc:
            raise FlightError(str(exc)) from None
        self.udp.peer_timeout_s = LINK_LOSS_S * 3
        self.udp.max_peers = MAX_SWARM_VEHICLES
        self.checker = signing.SignatureChecker(signing_key, signing.unix_to_timestamp(time.time()))
        self.udp.set_signing(self.checker, 0)
        self._inboxes: dict[int, Inbox] = {}
        #: system id -> wall time (monotonic) of its latest trusted vehicle HEARTBEAT
        self.vehicles: dict[int, float] = {}
        self._heard = threading.Condition()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._route, name="groundstation-router", daemon=True)
        self._thread.start()

    def _route(self) -> None:
        d = self.dialect
        while not self._stop.is_set():
            select.select([self.udp.sock], [], [], 0.05)
            try:
                received = self.udp.poll(time.monotonic())
            except OSError:
                continue
            for msg, addr in received:
                src = msg.get_srcSystem()
                if (msg.get_type() == "HEARTBEAT" and msg.type != d.MAV_TYPE_GCS
                        and msg.autopilot != d.MAV_AUTOPILOT_INVALID
                        and (not self.checker.enabled or addr in self.udp.peers)):
                    with self._heard:
                        self.vehicles[src] = time.monotonic()
                        self._heard.notify_all()
                inbox = self._inboxes.get(src)
                if inbox is not None:
                    inbox.put((msg, addr))

    def discover(self, count: int | None, sysids: list[int] | None, timeout_s: float) -> list[int]:
        """The system ids of the vehicles heard within timeout_s (wall): as soon as `count` of them, or all of
        `sysids`, are heard; what was heard by then otherwise."""
        end = time.monotonic() + timeout_s
        with self._heard:
            while True:
                heard = sorted(self.vehicles)
                if sysids is not None:
                    if set(sysids) <= set(heard):
                        return sorted(sysids)
                elif count is not None and len(heard) >= count:
                    return heard[:count]
                remaining = end - time.monotonic()
                if remaining <= 0:
                    return [s for s in heard if sysids is None or s in sysids]
                self._heard.wait(min(remaining, 0.1))

    def subscribe(self, system_id: int) -> Inbox:
        """The inbox of vehicle `system_id`'s messages from now on."""
        inbox = self._inboxes[system_id] = Inbox()
        return inbox

    def unsubscribe(self, system_id: int) -> None:
        """Stop routing `system_id`'s messages."""
        self._inboxes.pop(system_id, None)

    def close(self) -> None:
        """Stop the router and close the socket."""
        self._stop.set()
        self._thread.join(timeout=2.0)
        try:
            self.udp.close()
        except OSError:
            pass


class FlightError(Exception):
    """A reason the flight cannot go on, for the user."""


class LinkLost(FlightError):
    """The vehicle stopped sending HEARTBEATs."""


class _ToVehicle:
    """The file-like sink of the link's pymavlink sender: each frame goes to the vehicle's address at once."""

    def __init__(self, owner: VehicleLink) -> None:
        self.owner = owner

    def write(self, buf: bytes) -> None:
        """Send one frame to the vehicle (before its first authenticated message: to the link's destinations)."""
        link = self.owner.udp
        dests = [self.owner.vehicle_addr] if self.owner.vehicle_addr else link.destinations()
        if self.owner.tlog is not None:
            self.owner.tlog.record(buf, time.time())
        for addr in dests:
            link.send_now(bytes(buf), addr)


class VehicleLink:
    """One connection to one vehicle; every received message also goes to `on_message` (the recorder)."""

    def __init__(self, url: str, on_message: Callable | None = None, system_id: int = 255,
                 component_id: int = 190, signing_key: bytes | None = None, tlog: TlogWriter | None = None,
                 shared: SharedSocket | None = None, target_system: int = 0) -> None:
        """A link of its own on `url`, or (with `shared`) one vehicle's view of a socket many vehicles send to
        (groundstation.swarm): its messages routed to this link by `target_system`, sent from the shared
        socket with a sequence of this link's own."""
        self.dialect = dialect_module.load()
        self.shared = shared
        self.inbox: Inbox | None = None
        if shared is None:
            try:
                self.udp = UdpLink(url, self.dialect, system_id, component_id, profile="gcs")
            except LinkUrlError as exc:
                raise FlightError(str(exc)) from None
            self.udp.peer_timeout_s = LINK_LOSS_S * 3
            self.checker = signing.SignatureChecker(signing_key, signing.unix_to_timestamp(time.time()))
            self.udp.set_signing(self.checker, 0)
            self.mav = self.udp.mav
        else:
            self.udp = shared.udp
            self.checker = shared.checker
            self.mav = self.dialect.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
            signing.configure_outgoing(self.mav, self.checker.key if self.checker.enabled else None, 0)
            self.inbox = shared.subscribe(target_system)
        self.mav.file = _ToVehicle(self)
        self.vehicle_addr: tuple[str, int] | None = None
        self.on_message = on_message
        #: where every frame received and sent goes with its wall-clock time (`groundstation fly`'s .tlog), or None
        self.tlog = tlog
        self.target_system = target_system
        self.target_component = 1
        self.last_heartbeat_wall = 0.0
        self.last_heard_wall = 0.0  # any message from the vehicle (after its first HEARTBEAT)
        self.last = {}  # latest message of each type
        self.sim_time_s = 0.0
        self._last_gcs_heartbeat = 0.0
        self._last_gcs_heartbeat_sim = -math.inf

    def close(self) -> None:
        """Close the socket and the .tlog."""
        if self.tlog is not None:
            self.tlog.close()
        if self.shared is not None:
            self.shared.unsubscribe(self.target_system)
            return
        try:
            self.udp.close()
        except OSError:
            pass

    # ----- receiving -----
    def pump(self, timeout_s: float = 0.05) -> list:
        """Receive what is there (waiting up to timeout_s for the first message); keep heartbeating."""
        now = time.monotonic()
        if self.checker.enabled:
            signing.lift_outgoing_timestamp(self.mav, signing.unix_to_timestamp(time.time()))
        if (now - self._last_gcs_heartbeat > GCS_HEARTBEAT_S
                or self.sim_time_s - self._last_gcs_heartbeat_sim >= GCS_HEARTBEAT_S):
            self.mav.heartbeat_send(self.dialect.MAV_TYPE_GCS, self.dialect.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            self._last_gcs_heartbeat = now
            self._last_gcs_heartbeat_sim = self.sim_time_s
        out = []
        deadline = now + max(0.0, timeout_s)
        inbox = self.inbox
        while len(out) < MAX_MESSAGES_PER_PUMP:
            received = self.udp.poll(time.monotonic()) if inbox is None else inbox.take(MAX_MESSAGES_PER_PUMP)
            for msg, addr in received:
                if self.tlog is not None:
                    self.tlog.record(msg.get_msgbuf(), time.time())
                if self._note(msg, addr):
                    out.append(msg)
            remaining = deadline - time.monotonic()
            if out or remaining <= 0:
                break
            if inbox is None:
                select.select([self.udp.sock], [], [], remaining)
            else:
                inbox.wait(remaining)
        return out

    def _note(self, msg, addr) -> bool:
        """Take in one accepted message; False for what the ground station ignores (its own kind, others)."""
        src = msg.get_srcSystem()
        kind = msg.get_type()
        trusted = addr in self.udp.peers  # it came in a datagram that passed the signature check
        if self.checker.enabled and not trusted:
            return False  # signed link: nothing unauthenticated from the vehicle is used, not even a HEARTBEAT
        if kind == "HEARTBEAT":
            if msg.type == self.dialect.MAV_TYPE_GCS or msg.autopilot == self.dialect.MAV_AUTOPILOT_INVALID:
                return False
            if self.target_system == 0 and trusted:
                self.target_system = src
                self.target_component = msg.get_srcComponent()
            if src == self.target_system and trusted:
                self.last_heartbeat_wall = time.monotonic()
                self.vehicle_addr = addr
        if not self.target_system or src != self.target_system:
            return False
        self.last_heard_wall = time.monotonic()
        stamp = getattr(msg, "time_boot_ms", None)
        if stamp is not None:
            self.sim_time_s = max(self.sim_time_s, stamp / 1000.0)
        self.last[kind] = msg
        if self.on_message is not None:
            self.on_message(msg)
        return True

    def check_link(self) -> None:
        """Raise LinkLost when the vehicle has been silent (no message at all) for LINK_LOSS_S."""
        if self.last_heard_wall and time.monotonic() - self.last_heard_wall > LINK_LOSS_S:
            raise LinkLost(f"link lost: nothing from the vehicle for {LINK_LOSS_S:g} s")

    def wait_for(self, predicate: Callable, timeout_s: float, what: str):
        """Pump until predicate(msg) holds for a received message; FlightError after timeout_s (wall)."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            for msg in self.pump(min(0.05, max(0.0, end - time.monotonic()))):
                if predicate(msg):
                    return msg
            self.check_link()
        raise FlightError(f"timed out after {timeout_s:g} s waiting for {what}")

    def wait_heartbeat(self, timeout_s: float):
        """The vehicle's first HEARTBEAT."""
        return self.wait_for(lambda m: m.get_type() == "HEARTBEAT" and self.target_system != 0
                             and m.get_srcSystem() == self.target_system, timeout_s, "a vehicle HEARTBEAT")

    # ----- commands -----
    def command(self, command: int, params, timeout_s: float = COMMAND_TIMEOUT_S,
                retries: int = COMMAND_RETRIES, use_int: bool = False, frame: int = 0) -> int:
        """Send a command until its COMMAND_ACK; the MAV_RESULT. FlightError when no ACK comes."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        for confirmation in range(retries + 1):
            if use_int:
                self.mav.command_int_send(self.target_system, self.target_component, frame, command, 0, 0,
                                          p[0], p[1], p[2], p[3], int(p[4]), int(p[5]), p[6])
            else:
                self.mav.command_long_send(self.target_system, self.target_component, command, confirmation, *p)
            end = time.monotonic() + timeout_s
            while time.monotonic() < end:
                for msg in self.pump(0.02):
                    if msg.get_type() == "COMMAND_ACK" and msg.command == command:
                        if msg.result == self.dialect.MAV_RESULT_IN_PROGRESS:
                            end = time.monotonic() + 3.0
                            continue
                        return msg.result
                self.check_link()
        raise FlightError(f"no COMMAND_ACK for command {command} after {retries + 1} tries")

    def param(self, name: str, timeout_s: float = 2.0):
        """Read one parameter (value as the vehicle holds it: INT32 decoded bit for bit)."""
        import struct

        for _ in range(MISSION_RETRIES):
            self.mav.param_request_read_send(self.target_system, self.target_component, name.encode(), -1)
            try:
                msg = self.wait_for(lambda m: m.get_type() == "PARAM_VALUE" and _param_id(m) == name, timeout_s / 4,
                                    f"parameter {name}")
            except FlightError:
                continue
            if msg.param_type == self.dialect.MAV_PARAM_TYPE_INT32:
                return struct.unpack("<i", struct.pack("<f", msg.param_value))[0]
            return msg.param_value
        raise FlightError(f"the vehicle did not answer for parameter {name}")

    # ----- missions -----
    def upload_mission(self, items, mission_type: int = 0) -> int:
        """Upload items (objects with frame, command, param1-4, x, y, z); the vehicle's opaque_id."""
        d = self.dialect
        n = len(items)
        sent_count_at = time.monotonic()
        self.mav.mission_count_send(self.target_system, self.target_component, n, mission_type)
        retries = 0
        last_sent = None  # (seq, as MISSION_ITEM_INT) of the furthest item sent
        while True:
            msgs = self.pump(0.02)
            for msg in msgs:
                kind = msg.get_type()
                if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST") and getattr(msg, "mission_type", 0) == \
                        mission_type:
                    if not 0 <= msg.seq < n:
                        continue
                    self._send_item(items, msg.seq, kind == "MISSION_REQUEST_INT", mission_type)
                    # the furthest item sent is the one to repeat on a timeout: a late duplicate of an older
                    # request must not make us repeat an older item, which a vehicle that is done ignores
                    if last_sent is None or msg.seq >= last_sent[0]:
                        last_sent = (msg.seq, kind == "MISSION_REQUEST_INT")
                    sent_count_at = time.monotonic()
                    retries = 0
                elif kind == "MISSION_ACK" and getattr(msg, "mission_type", 0) == mission_type:
                    if msg.type != d.MAV_MISSION_ACCEPTED:
                        raise FlightError(f"the vehicle rejected the mission: {_mission_result(d, msg.type)}")
                    return getattr(msg, "opaque_id", 0)
            self.check_link()
            if time.monotonic() - sent_count_at > MISSION_FIRST_TIMEOUT_S:
                retries += 1
                if retries > MISSION_RETRIES:
                    raise FlightError("mission upload timed out (the vehicle stopped requesting items)")
                if last_sent is None:  # no request came: the count was lost; say it again
                    self.mav.mission_count_send(self.target_system, self.target_component, n, mission_type)
                else:  # the vehicle re-requests lost items itself; this is the last one, whose ACK was lost
                    self._send_item(items, *last_sent, mission_type)
                sent_count_at = time.monotonic()

    def _send_item(self, items, seq: int, as_int: bool, mission_type: int) -> None:
        """Item seq as MISSION_ITEM_INT (or, for a vehicle asking with MISSION_REQUEST, a float MISSION_ITEM)."""
        it = items[seq]
        current = 1 if seq == 0 else 0
        if as_int:
            self.mav.mission_item_int_send(self.target_system, self.target_component, seq, it.frame, it.command,
                                           current, 1, it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z,
                                           mission_type)
        else:
            x, y = (it.x / 1e7, it.y / 1e7) if it.frame in (5, 6) else (float(it.x), float(it.y))
            frame = {5: 0, 6: 3}.get(it.frame, it.frame)
            self.mav.mission_item_send(self.target_system, self.target_component, seq, frame, it.command, current,
                                       1, it.param1, it.param2, it.param3, it.param4, x, y, it.z, mission_type)

    def download_mission(self, mission_type: int = 0) -> list:
        """The vehicle's mission as MISSION_ITEM_INT messages."""
        count = None
        for _ in range(MISSION_RETRIES + 1):
            self.mav.mission_request_list_send(self.target_system, self.target_component, mission_type)
            try:
                count = self.wait_for(lambda m: m.get_type() == "MISSION_COUNT"
                                      and getattr(m, "mission_type", 0) == mission_type, MISSION_FIRST_TIMEOUT_S,
                                      "MISSION_COUNT").count
                break
            except FlightError:
                continue
        if count is None:
            raise FlightError("mission download timed out (no MISSION_COUNT)")
        out = []
        for seq in range(count):
            for attempt in range(MISSION_ITEM_RETRIES + 1):
                self.mav.mission_request_int_send(self.target_system, self.target_component, seq, mission_type)
                try:
                    out.append(self.wait_for(lambda m, s=seq: m.get_type() == "MISSION_ITEM_INT" and m.seq == s
                                             and getattr(m, "mission_type", 0) == mission_type,
                                             MISSION_ITEM_TIMEOUT_S, f"mission item {seq}"))
                    break
                except FlightError:
                    if attempt == MISSION_ITEM_RETRIES:
                        raise FlightError(f"mission download timed out at item {seq}") from None
        self.mav.mission_ack_send(self.target_system, self.target_component, self.dialect.MAV_MISSION_ACCEPTED,
                                  mission_type)
        return out


def _param_id(msg) -> str:
    raw = msg.param_id
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.split("\x00", 1)[0].strip()


def _mission_result(dialect, code: int) -> str:
    for name in dir(dialect):
        if name.startswith("MAV_MISSION_") and getattr(dialect, name) == code and "TYPE" not in name:
            return name[len("MAV_MISSION_"):]
    return str(code)


def finite(x: float) -> bool:
    """True for a finite number."""
    return isinstance(x, (int, float)) and math.isfinite(x)
