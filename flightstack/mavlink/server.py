"""The vehicle's MAVLink endpoint: links, streams, and the protocol handlers (PX4 behaviour).

`io()` is called by the app loop at the I/O rate (sim time): it drains every link, hands each valid message to
its handler, and sends what the stream schedule says is due. Between I/O ticks the loop waits in `wait()`, which
answers protocol traffic the moment it arrives. Handlers validate every field; a bad value is
answered with the protocol's own refusal and changes nothing.
"""

from __future__ import annotations

import dataclasses
import heapq
import math
import select
import struct
from collections import deque
from dataclasses import dataclass

import numpy as np

from flightstack import frames
from flightstack.mavlink import dialect as dialect_module
from flightstack.mavlink import ftp, signing
from flightstack.mavlink.compiled import CompiledTelemetry
from flightstack.mavlink.link import UdpLink
from flightstack.mavlink.streams import (
    STREAM_CLASSES,
    TRUTH_STREAM_CLASSES,
    CompiledStream,
    Snapshot,
    default_interval_us,
    set_values,
    streams_for,
    take_snapshot,
)
from flightstack.mission.protocol import MissionProtocol
from flightstack.modes import (
    MAIN_AUTO,
    ORBIT_RADIUS_MIN_M,
    ORBIT_SPEED_MAX_M_S,
    STICK_FULL,
    YAW_UNCHANGED,
    AttitudeSetpoint,
    OffboardSetpoint,
    OrbitPlan,
    mode_for_custom,
    orbit_speed_limit_m_s,
)
from flightstack.param_metadata import GENERAL_PATH, metadata_fs, mftp_uri, param_hash
from flightstack.params import ParamStore, normalize_param_id
from flightstack.vehicle import ARM_DENIED_EKF, ARM_DENIED_NOT_READY, SEVERITY_CRITICAL, Vehicle
from sitl.rotation import euler_rates_from_body

FLIGHT_SW_VERSION = 0x010F00FF  # 1.15.0 release, PX4's encoding
#: MAVLink commands retransmitted (same sender and command, higher confirmation) within this window run once.
RETRANSMIT_WINDOW_S = 5.0
#: PARAM_VALUE messages sent per I/O tick while answering PARAM_REQUEST_LIST.
PARAMS_PER_TICK = 30
FORCE_ARM_MAGIC = (21196, 2989)
#: Farthest a commanded target (reposition, orbit centre, home) may be from the vehicle (m): PX4's navigator
#: refuses a reposition beyond its maximum distance to the next waypoint; ours is the numerical guard's margin.
MAX_TARGET_DISTANCE_M = 10_000.0
#: Highest commanded target above the local origin's ground (m).
MAX_TARGET_ALTITUDE_M = 1000.0
#: MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN param1 values (autopilot).
POWER_KEEP, POWER_REBOOT, POWER_SHUTDOWN, POWER_BOOTLOADER = 0, 1, 2, 3
#: PX4's parameter hash: PARAM_VALUE "_HASH_CHECK", type UINT32, param_index -1 (65535 on the wire), sent first
#: in a PARAM_REQUEST_LIST answer (mavlink_parameters.cpp); its param_queue entry uses this index.
HASH_CHECK_NAME = "_HASH_CHECK"
HASH_CHECK_INDEX = -1
#: SET_ATTITUDE_TARGET type_mask bits (ATTITUDE_TARGET_TYPEMASK; THRUST_BODY_SET is newer than our dialect).
ATT_ROLL_RATE_IGNORE = 1
ATT_PITCH_RATE_IGNORE = 2
ATT_YAW_RATE_IGNORE = 4
ATT_THRUST_BODY_SET = 32
ATT_THRUST_IGNORE = 64
ATT_ATTITUDE_IGNORE = 128
#: A SET_ATTITUDE_TARGET quaternion whose norm is farther than this from 1 is refused (float32 rounding is ~1e-7).
QUAT_UNIT_TOLERANCE = 1e-3
#: Body-rate setpoints beyond this magnitude (rad/s, ~2000 deg/s, far past PX4's MC_*RATE_MAX) are refused.
RATE_SETPOINT_MAX_RAD_S = math.radians(2000.0)


#: MAVLink message name -> the MavlinkServer method that handles it (every message the vehicle reads; the rest is
#: counted as unhandled). The support table (`flightstack.mavlink.support`) is read from it.
MESSAGE_HANDLERS: dict[str, str] = {
    "HEARTBEAT": "on_heartbeat",
    "PARAM_REQUEST_LIST": "on_param_request_list",
    "PARAM_REQUEST_READ": "on_param_request_read",
    "PARAM_SET": "on_param_set",
    "COMMAND_LONG": "on_command_long",
    "COMMAND_INT": "on_command_int",
    "SET_MODE": "on_set_mode",
    "SET_POSITION_TARGET_LOCAL_NED": "on_set_position_target_local_ned",
    "SET_ATTITUDE_TARGET": "on_set_attitude_target",
    "MANUAL_CONTROL": "on_manual_control",
    "SET_POSITION_TARGET_GLOBAL_INT": "on_set_position_target_global_int",
    "TIMESYNC": "on_timesync",
    "MISSION_REQUEST_LIST": "on_mission_request_list",
    "MISSION_REQUEST_INT": "on_mission_request_int",
    "MISSION_REQUEST": "on_mission_request",
    "MISSION_CLEAR_ALL": "on_mission_clear_all",
    "MISSION_COUNT": "on_mission_count",
    "MISSION_ITEM_INT": "on_mission_item_int",
    "MISSION_ITEM": "on_mission_item",
    "MISSION_ACK": "on_mission_ack",
    "MISSION_SET_CURRENT": "on_mission_set_current",
    "SYSTEM_TIME": "on_system_time",
    "SETUP_SIGNING": "on_setup_signing",
    "FILE_TRANSFER_PROTOCOL": "on_file_transfer_protocol",
}

#: MAV_CMD name -> the MavlinkServer method (ls, addr, params, frame) -> MAV_RESULT that runs it, by COMMAND_LONG
#: or COMMAND_INT; every other command is answered UNSUPPORTED. The support table is read from it.
COMMAND_HANDLERS: dict[str, str] = {
    "MAV_CMD_COMPONENT_ARM_DISARM": "_cmd_arm_disarm",
    "MAV_CMD_NAV_TAKEOFF": "_cmd_takeoff",
    "MAV_CMD_NAV_LAND": "_cmd_land",
    "MAV_CMD_NAV_RETURN_TO_LAUNCH": "_cmd_return",
    "MAV_CMD_DO_SET_MODE": "_cmd_set_mode",
    "MAV_CMD_MISSION_START": "_cmd_mission_start",
    "MAV_CMD_DO_SET_MISSION_CURRENT": "_cmd_set_mission_current",
    "MAV_CMD_DO_REPOSITION": "_cmd_reposition",
    "MAV_CMD_DO_ORBIT": "_cmd_orbit",
    "MAV_CMD_DO_SET_HOME": "_cmd_set_home",
    "MAV_CMD_DO_FLIGHTTERMINATION": "_cmd_flight_termination",
    "MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN": "_cmd_power",
    "MAV_CMD_DO_CHANGE_SPEED": "_cmd_change_speed",
    "MAV_CMD_REQUEST_MESSAGE": "_cmd_request_message",
    "MAV_CMD_SET_MESSAGE_INTERVAL": "_cmd_set_interval",
    "MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES": "_cmd_autopilot_capabilities",
    "MAV_CMD_REQUEST_PROTOCOL_VERSION": "_cmd_protocol_version",
}


@dataclass
class ServerStats:
    """What the endpoint refused or ignored, by kind."""

    wrong_target: int = 0
    bad_fields: int = 0
    unhandled: int = 0
    handler_errors: int = 0
    signing_refused: int = 0  # SETUP_SIGNING refused (armed, bad key)
    manual_ignored: int = 0  # valid MANUAL_CONTROL ignored: COM_RC_IN_MODE 0 (RC only) or 4 (disabled)


class LinkState:
    """Per-link state: the link, its streams and pending parameter list transfer."""

    def __init__(self, link: UdpLink) -> None:
        self.link = link
        self.streams = streams_for(link.profile)
        self.param_queue: deque[tuple[int, tuple[str, int]]] = deque()
        self.reschedule()

    def reschedule(self) -> None:
        """Rebuild the send schedule: a heap of (next send time us, order, stream) of the streams filled in Python
        that are on (the compiled ones keep theirs in the server's CompiledTelemetry)."""
        self.schedule = [(st.next_us, i, st) for i, st in enumerate(self.streams.values())
                         if st.interval_us > 0 and not isinstance(st, CompiledStream)]
        heapq.heapify(self.schedule)


class MavlinkServer:
    """All links of one vehicle and the handlers of every message we understand."""

    def __init__(self, vehicle: Vehicle, params: ParamStore, links: list[UdpLink],
                 projection: frames.LocalProjection, system_id: int = 1, component_id: int = 1,
                 time_scale: float = 1.0, signing_key: bytes | None = None, boot_unix_s: float = 0.0,
                 on_signing_key=None) -> None:
        self.vehicle = vehicle
        self.params = params
        self.links = [LinkState(link) for link in links]
        # one poll object for every socket (cheaper per I/O tick than building select()'s lists each time)
        self._poller = select.poll()
        #: whether the last wait() or io() answered a request (an exchange, not a stream, junk or a parameter list)
        self.answered = False
        for link in links:
            self._poller.register(link.sock, select.POLLIN)
        self._fds = [link.sock.fileno() for link in links]
        self.projection = projection
        self.system_id = system_id
        self.component_id = component_id
        self.stats = ServerStats()
        self.dialect = links[0].dialect if links else None
        # (sysid, compid, command) -> (time, confirmation, result, parameters)
        self._acks: dict[tuple[int, int, int], tuple[float, int, int, tuple]] = {}
        self.time_scale = max(1.0, float(time_scale))
        self._snap: Snapshot | None = None
        #: the high-rate streams of every link, filled and framed in one compiled call per I/O tick
        self.telemetry = CompiledTelemetry(self.links, projection, self.dialect or dialect_module.load())
        self.missions = MissionProtocol(projection, time_scale, self._mission_changed)
        self._mission_current_sent: tuple | None = None
        self._home_sent = False  # HOME_POSITION sent once at the moment home was set (then at its stream rate)
        self._home_changes_sent = 0  # vehicle.home_changes when HOME_POSITION was last sent at once
        #: a reboot or shutdown the last PREFLIGHT_REBOOT_SHUTDOWN asked for (POWER_*), done by the app after the ACK
        self.power_request: int | None = None
        #: signing timestamp (10 us since 2015) of boot; the vehicle's outgoing timestamps are that + its sim time
        self.signing_boot_timestamp = signing.unix_to_timestamp(boot_unix_s)
        self.set_boot_time(boot_unix_s)
        self.signing = signing.SignatureChecker(None, self.signing_boot_timestamp)
        self._on_signing_key = on_signing_key
        self.set_signing_key(signing_key)
        defs = tuple(params.def_by_index(i) for i in range(len(params)))
        fs, general = metadata_fs(component_id=component_id, defs=defs)
        #: MAVLink FTP over the metadata files; sessions close after 10 s of the client's (wall) time
        self.ftp = ftp.FtpServer(fs, session_timeout_s=10.0 * self.time_scale)
        self._general_metadata = (ftp.crc32_px4(general), mftp_uri(GENERAL_PATH, component_id))
        self._handlers = {name: getattr(self, method) for name, method in MESSAGE_HANDLERS.items()}
        d = self.dialect
        self._commands = {} if d is None else {getattr(d, name): getattr(self, method)
                                               for name, method in COMMAND_HANDLERS.items()}

    def set_boot_time(self, boot_unix_s: float) -> None:
        """The Unix time of the vehicle's boot (s), which SYSTEM_TIME adds to its sim time on every link."""
        for ls in self.links:
            ls.streams["SYSTEM_TIME"].boot_unix_us = int(boot_unix_s * 1e6)

    @property
    def fds(self) -> list[int]:
        """The file descriptors of the links' sockets (for a poll shared by many vehicles: flightstack.fleet)."""
        return list(self._fds)

    def set_signing_key(self, key: bytes | None) -> None:
        """Enforce signing with `key` on every link (None or all zeros: off); outgoing frames are signed with it."""
        self.signing.set_key(key)
        for link_id, ls in enumerate(self.links):
            ls.link.set_signing(self.signing, link_id)
        self._lift_signing_timestamps()

    def _lift_signing_timestamps(self) -> None:
        if self.signing.enabled:
            stamp = max(self.signing.local_timestamp, self.signing_boot_timestamp
                        + self.vehicle.quad.clock.time_us * signing.TIMESTAMP_UNITS_PER_S // 1_000_000)
            for ls in self.links:
                signing.lift_outgoing_timestamp(ls.link.mav, stamp)

    # ----- loop -----
    def io(self, flush_telemetry: bool = True) -> None:
        """Drain the links, handle what arrived, send due telemetry and queued STATUSTEXTs. Replies always go out
        at once (`answered` says whether there were any); with flush_telemetry False the telemetry frames wait to
        share a datagram with the next ones."""
        now_s = self.vehicle.now_s
        self._snap = None
        if self.signing.enabled:
            self._lift_signing_timestamps()
        self._receive(self._poller.poll(0), now_s)
        self.answered = any(ls.link.has_replies() for ls in self.links)
        self.missions.tick(now_s)
        vehicle = self.vehicle
        executor = vehicle.mission
        reached = executor.reached
        if reached:
            reached = list(reached)
            executor.reached.clear()
        texts = vehicle.statustexts
        if texts:
            texts = list(texts)
            vehicle.statustexts.clear()
        current = self.mission_current_fields()
        changed = current != self._mission_current_sent
        self._mission_current_sent = current
        now_us = vehicle.quad.clock.time_us
        # PX4 publishes HOME_POSITION when home is set and whenever it moves (DO_SET_HOME), on every link
        home_now = vehicle.home_set and (not self._home_sent or vehicle.home_changes != self._home_changes_sent)
        if home_now:
            self._home_sent = True
            self._home_changes_sent = vehicle.home_changes
        for ls in self.links:
            if texts or reached or changed:
                link, mav = ls.link, ls.link.mav
                for text in texts:
                    link.send(mav.statustext_encode(text.severity, text.text.encode()[:50]))
                for seq in reached:
                    link.send(mav.mission_item_reached_encode(seq))
                if changed:
                    link.send(mav.mission_current_encode(*current))
            heap = ls.schedule
            if heap and heap[0][0] <= now_us:
                self._send_due(ls, heap, now_us)
        # the compiled streams after the Python ones (a client sees this tick's HEARTBEAT before its positions, as
        # before), numbered from each link's sequence as it is now
        telemetry = self.telemetry
        compiled_due = telemetry.run(vehicle, now_us)
        for link_index, ls in enumerate(self.links):
            if compiled_due:
                telemetry.emit(link_index, ls, set_values)
            if home_now:  # after this tick's GPS_RAW_INT with the fix
                self._send_stream(ls, ls.streams["HOME_POSITION"])
            if ls.param_queue:
                for _ in range(min(PARAMS_PER_TICK, len(ls.param_queue))):
                    index, addr = ls.param_queue.popleft()
                    self._send_param(ls, index, addr)
            ls.link.flush(flush_telemetry)

    def wait(self, timeout_s: float) -> bool:
        """Wait up to timeout_s (wall s) for a datagram on any link and answer what arrived at once (replies sent,
        telemetry queued before them sent first); True if anything arrived (`answered` says whether a reply went
        out). What a message changes in the vehicle's motion takes effect at its next physics tick, stamped in sim
        time."""
        self.answered = False
        ready = self._poller.poll(max(0.0, timeout_s) * 1000.0)
        if not ready:
            return False
        self.answer(ready)
        return True

    def answer(self, ready: list[tuple[int, int]]) -> None:
        """Drain the links a poll found readable (fd, event), answer at once and set `answered` (wait's second
        half: a fleet polls the sockets of all its vehicles at once and hands each server its own)."""
        self._snap = None
        if self.signing.enabled:
            self._lift_signing_timestamps()
        self._receive(ready, self.vehicle.now_s)
        answered = False
        for ls in self.links:
            answered |= ls.link.flush()
        self.answered = answered

    def _receive(self, ready: list, now_s: float) -> None:
        """Drain the readable links and dispatch what they parsed; expire silent peers of the others."""
        readable = {fd for fd, _ in ready} if ready else ()
        for ls, fd in zip(self.links, self._fds, strict=True):
            if fd in readable:
                # what was queued before this request goes out before its reply: no reordering across a request
                ls.link.flush_telemetry()
                for msg, addr in ls.link.poll(now_s):
                    self.dispatch(ls, msg, addr)
            elif ls.link.peers:
                ls.link.expire_peers(now_s)

    def counters(self) -> dict:
        """Every drop/refusal counter: per link (by name), the server's, the mission protocol's and the FTP server's."""
        return {"links": {ls.link.name: dataclasses.asdict(ls.link.stats) for ls in self.links},
                "server": dataclasses.asdict(self.stats),
                "mission": dataclasses.asdict(self.missions.stats),
                "ftp": dataclasses.asdict(self.ftp.stats)}

    def snapshot(self) -> Snapshot:
        """The vehicle in MAVLink frames at this I/O tick."""
        if self._snap is None:
            self._snap = take_snapshot(self.vehicle, self.projection)
        return self._snap

    def _send_due(self, ls: LinkState, heap: list, now_us: int) -> None:
        """Send every stream of the link's schedule that is due at now_us (in schedule order) and reschedule it; a
        message another link filled from this I/O tick's snapshot is sent as it is (Snapshot.filled)."""
        snap = self.snapshot()
        vehicle = self.vehicle
        mav = ls.link.mav
        due = []  # the filled messages, sent in this order
        filled = snap.filled
        heapreplace = heapq.heapreplace
        while heap and heap[0][0] <= now_us:
            _, order, stream = heap[0]
            interval = stream.interval_us
            if interval <= 0:
                heapq.heappop(heap)
                continue
            # Stream.due() and Stream.build() inlined (the path of every telemetry frame): keep the phase, skip
            # missed slots rather than bursting after a pause; refill the stream's own message object
            next_us = stream.next_us
            if now_us >= next_us:
                next_us += interval
                if next_us <= now_us:
                    next_us = now_us + interval
                stream.next_us = next_us
                name = stream.message
                if name in filled:  # another link sent it this I/O tick: the same fields
                    msg = filled[name]
                else:
                    msg = stream._msg
                    if msg is None:
                        msg = stream.build(mav, vehicle, snap)
                    elif stream.fill(msg, vehicle, snap) is False:
                        msg = None
                    filled[name] = msg
                if msg is not None:  # None: nothing to send now (HOME_POSITION before home is set)
                    due.append(msg)
            heapreplace(heap, (next_us, order, stream))
        if due:
            ls.link.send_all(due)

    def _send_stream(self, ls: LinkState, stream, addr=None) -> bool:
        msg = stream.build(ls.link.mav, self.vehicle, self.snapshot())
        if msg is None:
            return False
        if addr is None:
            ls.link.send(msg)
        else:
            ls.link.send_to(msg, addr)
        return True

    def dispatch(self, ls: LinkState, msg, addr) -> None:
        """Hand one message to its handler; nothing it contains can raise out of here."""
        handler = self._handlers.get(msg.get_type())
        if handler is None:
            self.stats.unhandled += 1
            return
        target = getattr(msg, "target_system", None)
        if target is not None and target not in (0, self.system_id):
            self.stats.wrong_target += 1
            return
        comp = getattr(msg, "target_component", None)
        if comp is not None and comp not in (0, self.component_id) and msg.get_type() != "PARAM_REQUEST_LIST":
            self.stats.wrong_target += 1
            return
        try:
            handler(ls, msg, addr)
        except Exception:  # a handler bug must not stop the vehicle; count it
            self.stats.handler_errors += 1

    def replace_vehicle(self, vehicle: Vehicle) -> None:
        """A reboot: serve `vehicle` (booted, its clock at 0) from now on; streams restart their schedule, the
        mission executor gets the stored plans, HOME_POSITION waits for the new GPS fix."""
        self.vehicle = vehicle
        self._snap = None
        self._acks.clear()
        self._home_sent = False
        self._home_changes_sent = 0
        self._mission_current_sent = None
        self.power_request = None
        for ls in self.links:
            for stream in ls.streams.values():
                stream.next_us = 0
            ls.reschedule()
        self.telemetry.next_due_us = 0
        if self.missions.mission:
            self._mission_changed(0)
        vehicle.mission.plan_ids = dict(self.missions.ids)

    # ----- signing -----
    def on_setup_signing(self, ls, msg, addr) -> None:
        """PX4: refused while armed; with a key set only a frame signed with it gets here (the link checks)."""
        if msg.target_system != self.system_id:  # PX4 wants it addressed to this system, not broadcast
            self.stats.signing_refused += 1
            return
        if self.vehicle.armed:
            self.stats.signing_refused += 1
            self.vehicle.say("signing: key change refused while armed", 4)
            return
        key = bytes(msg.secret_key)
        if len(key) != signing.KEY_BYTES or not 0 <= msg.initial_timestamp <= signing.MAX_TIMESTAMP:
            self.stats.signing_refused += 1  # regression (fuzz): a 64-bit initial_timestamp overflowed the signer
            return
        self.set_signing_key(key)
        self.signing.advance(int(msg.initial_timestamp))
        if self._on_signing_key is not None:
            self._on_signing_key(self.signing.key)
        self.vehicle.say("signing: key updated" if self.signing.enabled else "signing: disabled", 5)

    # ----- heartbeat, time -----
    @property
    def last_gcs_heartbeat_s(self) -> float | None:
        """Sim time (s) of the last GCS HEARTBEAT, None before the first (the GCS link-loss failsafe reads it)."""
        return self.vehicle.last_gcs_heartbeat_s

    def on_heartbeat(self, ls, msg, addr) -> None:
        d = self.dialect
        if msg.type == d.MAV_TYPE_GCS or msg.get_srcComponent() in (d.MAV_COMP_ID_MISSIONPLANNER, 190):
            self.vehicle.last_gcs_heartbeat_s = self.vehicle.now_s

    def on_timesync(self, ls, msg, addr) -> None:
        if msg.tc1 == 0:
            ls.link.send_to(ls.link.mav.timesync_encode(self.vehicle.quad.clock.time_us * 1000, msg.ts1), addr)

    # ----- MAVLink FTP -----
    def on_file_transfer_protocol(self, ls, msg, addr) -> None:
        """MAVLink FTP (ftp.py); replies go to the sender, addressed to its sysid/compid (PX4)."""
        if msg.target_network != 0:
            self.ftp.stats.wrong_network += 1
            return
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        mav = ls.link.mav
        for reply in self.ftp.handle(msg.payload, (ls.link.name, addr, sysid, compid), self.vehicle.now_s):
            ls.link.send_to(mav.file_transfer_protocol_encode(0, sysid, compid, reply), addr)

    # ----- parameters -----
    def _send_param(self, ls: LinkState, index: int, addr) -> None:
        if index == HASH_CHECK_INDEX:
            self._send_hash_check(ls, addr)
            return
        pdef = self.params.def_by_index(index)
        value, ptype = self.params.wire_value(pdef.name)
        msg = ls.link.mav.param_value_encode(pdef.name.encode(), value, int(ptype), len(self.params), index)
        ls.link.send_to(msg, addr)

    def on_param_request_list(self, ls, msg, addr) -> None:
        if msg.target_component not in (0, self.component_id):
            self.stats.wrong_target += 1
            return
        # PX4: the hash first (QGC loads its cache if it matches); a restart while sending skips it
        first = [] if ls.param_queue else [(HASH_CHECK_INDEX, addr)]
        ls.param_queue = deque([*first, *((i, addr) for i in range(len(self.params)))])

    def _send_hash_check(self, ls: LinkState, addr) -> None:
        """PARAM_VALUE _HASH_CHECK: PX4's param_hash_check() of the values now, its uint32 bits in the float."""
        crc = param_hash(self.params)
        (value,) = struct.unpack("<f", struct.pack("<I", crc))
        if struct.unpack("<I", struct.pack("<f", value))[0] != crc:
            return  # a signalling-NaN pattern would be quieted on the way out: never send a hash that is not one
        msg = ls.link.mav.param_value_encode(HASH_CHECK_NAME.encode(), value, self.dialect.MAV_PARAM_TYPE_UINT32,
                                             len(self.params), 0xFFFF)
        ls.link.send_to(msg, addr)

    def on_param_request_read(self, ls, msg, addr) -> None:
        if msg.param_index >= 0:
            if msg.param_index < len(self.params):
                self._send_param(ls, msg.param_index, addr)
            return
        try:
            name = normalize_param_id(msg.param_id)
        except (ValueError, TypeError):
            self.stats.bad_fields += 1
            return
        if name in self.params:
            self._send_param(ls, self.params.index_of(name), addr)
        elif name == HASH_CHECK_NAME:  # PX4 answers it by name
            self._send_hash_check(ls, addr)

    def on_param_set(self, ls, msg, addr) -> None:
        try:
            name = normalize_param_id(msg.param_id)
        except (ValueError, TypeError):
            self.stats.bad_fields += 1
            return
        if name == HASH_CHECK_NAME:  # PX4: the GCS's cache matched the hash, stop sending it the list
            ls.param_queue = deque(e for e in ls.param_queue if e[1] != addr)
            return
        if name not in self.params:
            self.stats.bad_fields += 1
            return
        result = self.params.set_from_wire(name, msg.param_value, msg.param_type)
        if not result.accepted:
            self.stats.bad_fields += 1
            self.vehicle.say(f"param {name}: {result.reason}"[:50], 4)
        # echo the value now held (the old one when refused) to everyone, as PX4 does
        index = self.params.index_of(name)
        value, ptype = self.params.wire_value(name)
        echo = ls.link.mav.param_value_encode(name.encode(), value, int(ptype), len(self.params), index)
        for other in self.links:
            other.link.send(echo)
        if addr not in ls.link.destinations():
            ls.link.send_to(echo, addr)

    # ----- commands -----
    def _ack(self, ls, msg, addr, command: int, result: int) -> None:
        ack = ls.link.mav.command_ack_encode(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        ls.link.send_to(ack, addr)

    def on_command_long(self, ls, msg, addr) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._command(ls, msg, addr, msg.command, params, msg.confirmation, None)

    def on_command_int(self, ls, msg, addr) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z)
        self._command(ls, msg, addr, msg.command, params, 0, msg.frame)

    def _command(self, ls, msg, addr, command: int, p, confirmation: int, frame: int | None) -> None:
        key = (msg.get_srcSystem(), msg.get_srcComponent(), command)
        now = self.vehicle.now_s
        previous = self._acks.get(key)
        signature = tuple(x if x == x else "nan" for x in p)  # NaN-safe comparison of the parameters
        if (previous is not None and confirmation > previous[1] and previous[3] == signature
                and now - previous[0] < RETRANSMIT_WINDOW_S * self.time_scale):
            # a retransmission (same command and parameters, higher confirmation): answer again, do not run twice
            self._acks[key] = (now, confirmation, previous[2], signature)
            self._ack(ls, msg, addr, command, previous[2])
            return
        result = self.run_command(ls, addr, command, p, frame)
        self._acks[key] = (now, confirmation, result, signature)
        if len(self._acks) > 256:
            self._acks = {k: v for k, v in self._acks.items() if now - v[0] < RETRANSMIT_WINDOW_S * self.time_scale}
        self._ack(ls, msg, addr, command, result)

    def run_command(self, ls, addr, command: int, p, frame: int | None) -> int:
        """Execute one command; the MAV_RESULT (UNSUPPORTED for a command not in the command table)."""
        handler = self._commands.get(command)
        if handler is None:
            return self.dialect.MAV_RESULT_UNSUPPORTED
        return handler(ls, addr, p, frame)

    def _mode_result(self, name: str) -> int:
        d = self.dialect
        return d.MAV_RESULT_ACCEPTED if self.vehicle.set_mode(name) is None else d.MAV_RESULT_DENIED

    def _cmd_land(self, ls, addr, p, frame: int | None) -> int:
        return self._mode_result("AUTO.LAND")

    def _cmd_return(self, ls, addr, p, frame: int | None) -> int:
        return self._mode_result("AUTO.RTL")

    def _cmd_reposition(self, ls, addr, p, frame: int | None) -> int:
        return self._reposition(p, frame)

    def _cmd_orbit(self, ls, addr, p, frame: int | None) -> int:
        return self._orbit(p, frame)

    def _cmd_set_home(self, ls, addr, p, frame: int | None) -> int:
        return self._set_home(p, frame)

    def _cmd_power(self, ls, addr, p, frame: int | None) -> int:
        return self._power(p)

    def _cmd_set_interval(self, ls, addr, p, frame: int | None) -> int:
        return self._set_interval(ls, p)

    def _cmd_arm_disarm(self, ls, addr, p, frame: int | None) -> int:
        d, v = self.dialect, self.vehicle
        if not math.isfinite(p[0]) or p[0] not in (0.0, 1.0):
            return d.MAV_RESULT_DENIED
        force = int(p[1]) in FORCE_ARM_MAGIC if math.isfinite(p[1]) else False
        why = v.arm(force) if p[0] == 1.0 else v.disarm("commanded", force)
        if why in (ARM_DENIED_NOT_READY, ARM_DENIED_EKF):  # PX4: health checks failing, CRITICAL, TEMPORARILY_REJECTED
            v.say(why, SEVERITY_CRITICAL)
            return d.MAV_RESULT_TEMPORARILY_REJECTED
        if why:
            v.say(why, 4)
            return d.MAV_RESULT_DENIED
        return d.MAV_RESULT_ACCEPTED

    def _cmd_takeoff(self, ls, addr, p, frame: int | None) -> int:
        v = self.vehicle
        if not v.armed:
            v.say("takeoff denied: disarmed", 4)
            return self.dialect.MAV_RESULT_DENIED
        takeoff = v.modes["AUTO.TAKEOFF"]
        alt = p[6]
        if math.isfinite(alt):
            # AMSL, as PX4; below the vehicle it is accepted and the takeoff ends at once ("already higher")
            takeoff.altitude_m = alt - self.projection.home[2]
        else:
            takeoff.altitude_m = None
        return self._mode_result("AUTO.TAKEOFF")

    def _cmd_set_mode(self, ls, addr, p, frame: int | None) -> int:
        if not all(math.isfinite(x) for x in p[:3]) or not (int(p[0]) & 1):
            return self.dialect.MAV_RESULT_DENIED
        return self._set_custom_mode(int(p[1]), int(p[2]))

    def _cmd_mission_start(self, ls, addr, p, frame: int | None) -> int:
        v = self.vehicle
        if not v.armed:
            return self.dialect.MAV_RESULT_DENIED
        first = p[0]
        if math.isfinite(first) and first > 0:
            if not self.missions.set_current(int(first)):
                return self.dialect.MAV_RESULT_DENIED
            v.mission.set_current(int(first))
        return self._mode_result("AUTO.MISSION")

    def _cmd_set_mission_current(self, ls, addr, p, frame: int | None) -> int:
        if not math.isfinite(p[0]) or not self.missions.set_current(int(p[0])):
            return self.dialect.MAV_RESULT_DENIED
        self.vehicle.mission.set_current(int(p[0]), self.vehicle)
        return self.dialect.MAV_RESULT_ACCEPTED

    def _cmd_flight_termination(self, ls, addr, p, frame: int | None) -> int:
        if not math.isfinite(p[0]):
            return self.dialect.MAV_RESULT_DENIED
        if p[0] > 0.5:  # PX4: > 0.5 terminates (motors off at once, the vehicle falls), until a reboot
            self.vehicle.say("Flight termination commanded", SEVERITY_CRITICAL)
            self.vehicle.terminate("flight termination")
        return self.dialect.MAV_RESULT_ACCEPTED

    def _cmd_change_speed(self, ls, addr, p, frame: int | None) -> int:
        v = self.vehicle
        if not math.isfinite(p[1]) or (p[1] <= 0 and p[1] != -1) or p[1] > v.param("MPC_XY_VEL_MAX"):
            return self.dialect.MAV_RESULT_DENIED
        if p[1] > 0:
            v.cruise_speed_override_m_s = float(p[1])
        return self.dialect.MAV_RESULT_ACCEPTED

    def _cmd_request_message(self, ls, addr, p, frame: int | None) -> int:
        if not math.isfinite(p[0]):
            return self.dialect.MAV_RESULT_DENIED
        return self._send_requested(ls, addr, int(p[0]))

    def _cmd_autopilot_capabilities(self, ls, addr, p, frame: int | None) -> int:
        self._send_autopilot_version(ls, addr)
        return self.dialect.MAV_RESULT_ACCEPTED

    def _cmd_protocol_version(self, ls, addr, p, frame: int | None) -> int:
        self._send_protocol_version(ls, addr)
        return self.dialect.MAV_RESULT_ACCEPTED

    def _set_custom_mode(self, main: int, sub: int) -> int:
        d = self.dialect
        name = mode_for_custom(main, sub)
        if name is None:
            return d.MAV_RESULT_DENIED if main in (1, 2, 5, 7) else d.MAV_RESULT_UNSUPPORTED
        if main == MAIN_AUTO and name == "AUTO.TAKEOFF":
            self.vehicle.modes[name].altitude_m = None
        why = self.vehicle.set_mode(name)
        if why:
            self.vehicle.say(f"{name}: {why}"[:50], 4)
            return d.MAV_RESULT_DENIED
        return d.MAV_RESULT_ACCEPTED

    def _global_target(self, frame: int, lat_e7: float, lon_e7: float, alt_m: float) -> np.ndarray | None:
        """A command's global target in the world frame (unset fields: the vehicle's position), None if unusable
        (out of range, not finite, below the ground, too high or too far)."""
        v = self.vehicle
        try:
            target = frames.global_command_to_enu(self.projection, frame, lat_e7, lon_e7, alt_m, v.position_m,
                                                  v.home_position_m)
        except frames.GlobalTargetError:
            return None
        if not 0.0 <= target[2] <= MAX_TARGET_ALTITUDE_M:
            return None
        if float(np.linalg.norm(target - v.position_m)) > MAX_TARGET_DISTANCE_M:
            return None
        return target

    @staticmethod
    def _lat_lon_e7(p, frame: int | None) -> tuple[float, float]:
        """A command's latitude and longitude in degrees * 1e7: COMMAND_INT carries them so, COMMAND_LONG in
        degrees (NaN: unset)."""
        if frame is None:
            return p[4] * 1e7, p[5] * 1e7
        return p[4], p[5]

    def _reposition(self, p, frame: int | None) -> int:
        """DO_REPOSITION (PX4): param1 ground speed (m/s, <= 0 or NaN: default), param2 MAV_DO_REPOSITION_FLAGS
        (CHANGE_MODE: switch to Hold), param4 yaw (rad, NaN: keep), x/y lat/lon (degrees * 1e7; INT32_MAX, or both 0,
        keep), z altitude by frame (NaN: keep). COMMAND_LONG cannot carry a precise position: UNSUPPORTED."""
        d = self.dialect
        v = self.vehicle
        kind = None if frame is None else frames.global_frame_altitude(frame)
        if kind is None:
            return d.MAV_RESULT_UNSUPPORTED
        if kind == frames.ALT_TERRAIN:
            v.say("Reposition: terrain altitude not supported", 4)
            return d.MAV_RESULT_UNSUPPORTED
        speed, flags, yaw_ned = p[0], p[1], p[3]
        if math.isinf(speed) or math.isinf(yaw_ned) or not (math.isnan(flags) or math.isfinite(flags)):
            return d.MAV_RESULT_DENIED
        lat_e7, lon_e7 = p[4], p[5]
        if lat_e7 == 0 and lon_e7 == 0:
            lat_e7 = lon_e7 = math.nan  # both 0: keep the position (as before; PX4 clients send INT32_MAX)
        target = self._global_target(frame, lat_e7, lon_e7, p[6])
        if target is None:
            return d.MAV_RESULT_DENIED
        if not v.armed or v.landed:
            return d.MAV_RESULT_DENIED
        speed_m_s = min(float(speed), v.param("MPC_XY_VEL_MAX")) if speed > 0 else None
        yaw = v.yaw_rad if math.isnan(yaw_ned) else float(frames.yaw_ned_to_enu(float(yaw_ned)))  # rad
        change_mode = math.isfinite(flags) and int(flags) & d.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
        hold = v.modes["AUTO.LOITER"]
        if not change_mode and v.mode is not hold:
            hold.reposition_later(target, yaw, speed_m_s)  # PX4: the navigator keeps it for the next Hold
            return d.MAV_RESULT_ACCEPTED
        if v.set_mode("AUTO.LOITER") is not None:
            return d.MAV_RESULT_DENIED
        hold.hold_at(v, target, yaw, speed_m_s)
        return d.MAV_RESULT_ACCEPTED

    def _orbit(self, p, frame: int | None) -> int:
        """DO_ORBIT (PX4's Orbit): param1 radius (m, sign: clockwise > 0), param2 tangential speed (m/s), param3
        ORBIT_YAW_BEHAVIOUR, x/y centre lat/lon, z centre altitude m AMSL (PX4 reads it so in every frame); NaN: the
        current orbit's value, else the vehicle's position / altitude, PX4's defaults."""
        d = self.dialect
        v = self.vehicle
        orbit = v.modes["ORBIT"]
        current = orbit.plan if v.mode is orbit else None
        radius, speed, yaw_mode = p[0], p[1], p[2]
        if math.isnan(radius):
            radius = current.signed_radius_m if current is not None else ORBIT_RADIUS_MIN_M
        if not math.isfinite(radius) or not ORBIT_RADIUS_MIN_M <= abs(radius) <= v.param("MC_ORBIT_RAD_MAX"):
            v.say("Orbit: radius out of range", 4)
            return d.MAV_RESULT_DENIED
        if math.isnan(speed):
            speed = current.speed_m_s if current is not None else 1.0
        if not math.isfinite(speed) or abs(speed) > ORBIT_SPEED_MAX_M_S:
            v.say("Orbit: velocity out of range", 4)
            return d.MAV_RESULT_DENIED
        if math.isnan(yaw_mode):
            yaw_mode = YAW_UNCHANGED if current is not None else v.param("MC_ORBIT_YAW_MOD")
        if not math.isfinite(yaw_mode) or yaw_mode != int(yaw_mode) or not 0 <= yaw_mode <= YAW_UNCHANGED:
            return d.MAV_RESULT_DENIED
        lat_e7, lon_e7 = self._lat_lon_e7(p, frame)
        centre = self._global_target(frames.MAV_FRAME_GLOBAL, lat_e7, lon_e7, p[6])
        if centre is None:
            v.say("Orbit: centre out of range", 4)
            return d.MAV_RESULT_DENIED
        if current is not None:  # unset fields keep the current orbit's centre
            lat_unset = math.isnan(lat_e7) or lat_e7 == frames.INT32_UNSET
            if lat_unset:
                centre[:2] = current.centre_m[:2]
            if math.isnan(p[6]):
                centre[2] = current.centre_m[2]
        if not v.armed or v.landed:
            return d.MAV_RESULT_DENIED
        radius_m = abs(float(radius))
        speed_m_s = min(abs(float(speed)), orbit_speed_limit_m_s(radius_m))
        plan = OrbitPlan(centre, radius_m, radius > 0, speed_m_s, int(yaw_mode))
        why = orbit.can_activate(v)
        if why is not None:
            return d.MAV_RESULT_DENIED
        orbit.configure(v, plan)
        if v.set_mode("ORBIT") is not None:
            return d.MAV_RESULT_DENIED
        return d.MAV_RESULT_ACCEPTED

    def _set_home(self, p, frame: int | None) -> int:
        """DO_SET_HOME: param1 1 = the vehicle's position, else x/y lat/lon and z altitude (AMSL; COMMAND_INT in a
        relative frame: above the current home), all three needed. Refused before home exists (the GPS fix)."""
        d = self.dialect
        v = self.vehicle
        if not v.home_set or math.isinf(p[0]):
            return d.MAV_RESULT_DENIED
        if p[0] == 1.0:
            v.set_home(v.position_m)
            return d.MAV_RESULT_ACCEPTED
        lat_e7, lon_e7 = self._lat_lon_e7(p, frame)
        frame = frames.MAV_FRAME_GLOBAL if frame is None else frame
        kind = frames.global_frame_altitude(frame)
        if kind is None or kind == frames.ALT_TERRAIN:
            return d.MAV_RESULT_UNSUPPORTED
        if not all(math.isfinite(x) for x in (lat_e7, lon_e7, p[6])) or lat_e7 == frames.INT32_UNSET:
            return d.MAV_RESULT_DENIED
        try:
            home = frames.global_command_to_enu(self.projection, frame, lat_e7, lon_e7, p[6], v.position_m,
                                                v.home_position_m)
        except frames.GlobalTargetError:
            return d.MAV_RESULT_DENIED
        if float(np.linalg.norm(home - v.position_m)) > MAX_TARGET_DISTANCE_M or abs(home[2]) > MAX_TARGET_ALTITUDE_M:
            return d.MAV_RESULT_DENIED
        v.set_home(home)
        return d.MAV_RESULT_ACCEPTED

    def _power(self, p) -> int:
        """PREFLIGHT_REBOOT_SHUTDOWN for the autopilot (param1): 0 nothing, 1 reboot, 2 shutdown (PX4 SITL ends its
        process), 3 bootloader (no bootloader in SITL: UNSUPPORTED); refused while armed, as PX4. The app does it
        after this ACK went out."""
        d = self.dialect
        v = self.vehicle
        if not math.isfinite(p[0]) or p[0] != int(p[0]):
            return d.MAV_RESULT_DENIED
        action = int(p[0])
        if action == POWER_KEEP:
            return d.MAV_RESULT_ACCEPTED
        if action not in (POWER_REBOOT, POWER_SHUTDOWN):
            v.say("Reboot: no bootloader in SITL" if action == POWER_BOOTLOADER else "Reboot: unknown action", 4)
            return d.MAV_RESULT_UNSUPPORTED
        if v.armed:
            v.say("Reboot denied: vehicle armed", 4)
            return d.MAV_RESULT_DENIED
        self.power_request = action
        v.say("Rebooting" if action == POWER_REBOOT else "Shutting down", 5)
        return d.MAV_RESULT_ACCEPTED

    def _send_requested(self, ls, addr, msg_id: int) -> int:
        d = self.dialect
        if msg_id == d.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self._send_autopilot_version(ls, addr)
        elif msg_id == d.MAVLINK_MSG_ID_PROTOCOL_VERSION:
            self._send_protocol_version(ls, addr)
        elif msg_id == d.MAVLINK_MSG_ID_COMPONENT_METADATA:
            crc, uri = self._general_metadata
            ls.link.send_to(ls.link.mav.component_metadata_encode(self.vehicle.quad.clock.time_us // 1000, crc,
                                                                  uri.encode()), addr)
        elif msg_id == d.MAVLINK_MSG_ID_COMPONENT_INFORMATION:
            crc, uri = self._general_metadata
            ls.link.send_to(ls.link.mav.component_information_encode(self.vehicle.quad.clock.time_us // 1000, crc,
                                                                     uri.encode(), 0, b""), addr)
        else:
            name = _message_name(d, msg_id)
            if not self._streamable(name):
                return d.MAV_RESULT_UNSUPPORTED
            stream = ls.streams[name]
            if not self._send_stream(ls, stream, addr):
                return d.MAV_RESULT_DENIED  # nothing to send yet (HOME_POSITION before home is set), as PX4
        return d.MAV_RESULT_ACCEPTED

    def _streamable(self, name: str) -> bool:
        """A stream of that message exists here: every STREAM_CLASSES one, the truth's (HIL_STATE_QUATERNION) only
        on a realistic profile."""
        if name in TRUTH_STREAM_CLASSES:
            return getattr(self.vehicle, "realistic", None) is not None
        return name in STREAM_CLASSES

    def _set_interval(self, ls, p) -> int:
        d = self.dialect
        if not math.isfinite(p[0]) or not math.isfinite(p[1]):
            return d.MAV_RESULT_DENIED
        name = _message_name(d, int(p[0]))
        if not self._streamable(name):
            return d.MAV_RESULT_UNSUPPORTED
        interval = int(p[1])
        if interval == 0:
            interval = default_interval_us(ls.link.profile, name)
        elif interval == -1:
            interval = 0
        elif interval < 0 or interval < 1000:
            return d.MAV_RESULT_DENIED  # faster than 1 kHz or a meaningless negative
        ls.streams[name].set_interval(interval, self.vehicle.quad.clock.time_us)
        ls.reschedule()
        self.telemetry.next_due_us = 0
        return d.MAV_RESULT_ACCEPTED

    def _send_autopilot_version(self, ls, addr) -> None:
        d = self.dialect
        caps = (d.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | d.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | d.MAV_PROTOCOL_CAPABILITY_MISSION_INT | d.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | d.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | d.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT | d.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
        msg = ls.link.mav.autopilot_version_encode(caps, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                                   0, 0, 0x50583446 + self.system_id)
        ls.link.send_to(msg, addr)

    def _send_protocol_version(self, ls, addr) -> None:
        msg = ls.link.mav.protocol_version_encode(200, 100, 200, [0] * 8, [0] * 8)
        ls.link.send_to(msg, addr)

    def on_set_mode(self, ls, msg, addr) -> None:
        if not msg.base_mode & self.dialect.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self.stats.bad_fields += 1
            return
        main = (msg.custom_mode >> 16) & 0xFF
        sub = (msg.custom_mode >> 24) & 0xFF
        self._set_custom_mode(main, sub)

    # ----- offboard -----
    @staticmethod
    def _mask_fields(msg, mask: int, position: tuple) -> tuple[bool, bool, bool, bool, bool, list[float]]:
        """(use position, velocity, acceleration, yaw, yaw rate, the used fields) of a SET_POSITION_TARGET_* type_mask
        (bits 0-2 position, 3-5 velocity, 6-8 acceleration, 9 force, 10 yaw, 11 yaw rate)."""
        use_pos = not mask & 0b111
        use_vel = not mask & 0b111000
        use_acc = not mask & 0b111000000 and not mask & (1 << 9)
        use_yaw = not mask & (1 << 10)
        use_yaw_rate = not mask & (1 << 11)
        fields = []
        if use_pos:
            fields += list(position)
        if use_vel:
            fields += [msg.vx, msg.vy, msg.vz]
        if use_acc:
            fields += [msg.afx, msg.afy, msg.afz]
        if use_yaw:
            fields.append(msg.yaw)
        if use_yaw_rate:
            fields.append(msg.yaw_rate)
        return use_pos, use_vel, use_acc, use_yaw, use_yaw_rate, fields

    def _accept_setpoint(self, msg, pos, vel, acc, use_yaw: bool, use_yaw_rate: bool) -> None:
        """Hand one offboard setpoint (world z-up; None for unused parts) to the offboard mode, stamped."""
        v = self.vehicle
        yaw = float(frames.yaw_ned_to_enu(msg.yaw)) if use_yaw else None
        yaw_rate = -float(msg.yaw_rate) if use_yaw_rate else None
        now = v.now_s
        stamp = msg.time_boot_ms / 1000.0
        valid_from = stamp if 0.0 <= now - stamp <= 0.5 else now
        v.offboard.accept(OffboardSetpoint(pos, vel, acc, yaw, yaw_rate, received_s=now, valid_from_s=valid_from))

    def on_set_position_target_local_ned(self, ls, msg, addr) -> None:
        d = self.dialect
        mask = msg.type_mask
        frame = msg.coordinate_frame
        if frame not in (d.MAV_FRAME_LOCAL_NED, d.MAV_FRAME_BODY_NED, d.MAV_FRAME_LOCAL_OFFSET_NED,
                         d.MAV_FRAME_BODY_OFFSET_NED):
            self.stats.bad_fields += 1
            return
        use_pos, use_vel, use_acc, use_yaw, use_yaw_rate, fields = self._mask_fields(msg, mask, (msg.x, msg.y, msg.z))
        if not fields or not all(math.isfinite(f) and abs(f) < 1e6 for f in fields):
            self.stats.bad_fields += 1
            return
        v = self.vehicle
        here_ned = frames.enu_to_ned(v.position_m)
        yaw_ned = float(frames.yaw_enu_to_ned(v.yaw_rad))
        body = frame in (d.MAV_FRAME_BODY_NED, d.MAV_FRAME_BODY_OFFSET_NED)

        def rotate(vec):
            if not body:
                return np.asarray(vec, dtype=float)
            c, s = math.cos(yaw_ned), math.sin(yaw_ned)
            return np.array([c * vec[0] - s * vec[1], s * vec[0] + c * vec[1], vec[2]])

        pos = vel = acc = None
        if use_pos:
            p = rotate([msg.x, msg.y, msg.z])
            if frame in (d.MAV_FRAME_LOCAL_OFFSET_NED, d.MAV_FRAME_BODY_OFFSET_NED, d.MAV_FRAME_BODY_NED):
                p = p + here_ned
            pos = frames.ned_to_enu(p)
        if use_vel:
            vel = frames.ned_to_enu(rotate([msg.vx, msg.vy, msg.vz]))
        if use_acc:
            acc = frames.ned_to_enu(rotate([msg.afx, msg.afy, msg.afz]))
        self._accept_setpoint(msg, pos, vel, acc, use_yaw, use_yaw_rate)

    def on_set_position_target_global_int(self, ls, msg, addr) -> None:
        """SET_POSITION_TARGET_GLOBAL_INT (PX4 offboard): lat_int / lon_int degrees * 1e7, alt m by frame (AMSL or
        above home; terrain frames refused), velocity / acceleration NED; the type_mask as for the local message."""
        mask = msg.type_mask
        kind = frames.global_frame_altitude(msg.coordinate_frame)
        if kind is None or kind == frames.ALT_TERRAIN:
            self.stats.bad_fields += 1
            return
        use_pos, use_vel, use_acc, use_yaw, use_yaw_rate, fields = self._mask_fields(
            msg, mask, (float(msg.lat_int), float(msg.lon_int), msg.alt))
        if not fields or not all(math.isfinite(f) for f in fields):
            self.stats.bad_fields += 1
            return
        others = fields[3:] if use_pos else fields
        if not all(abs(f) < 1e6 for f in others):
            self.stats.bad_fields += 1
            return
        pos = vel = acc = None
        if use_pos:
            if msg.lat_int == frames.INT32_UNSET or msg.lon_int == frames.INT32_UNSET:
                self.stats.bad_fields += 1
                return
            pos = self._global_target(msg.coordinate_frame, msg.lat_int, msg.lon_int, msg.alt)
            if pos is None:
                self.stats.bad_fields += 1
                return
        if use_vel:
            vel = frames.ned_to_enu(np.array([msg.vx, msg.vy, msg.vz], dtype=float))
        if use_acc:
            acc = frames.ned_to_enu(np.array([msg.afx, msg.afy, msg.afz], dtype=float))
        self._accept_setpoint(msg, pos, vel, acc, use_yaw, use_yaw_rate)

    def on_set_attitude_target(self, ls, msg, addr) -> None:
        """Attitude / body-rate offboard setpoint (PX4 semantics): the quaternion FRD-to-NED, body rates FRD, thrust
        normalised 0..1 against MPC_THR_HOVER (or -thrust_body[2] with THRUST_BODY_SET); a bad field drops it."""
        mask = msg.type_mask
        use_att = not mask & ATT_ATTITUDE_IGNORE
        rate_bits = (ATT_ROLL_RATE_IGNORE, ATT_PITCH_RATE_IGNORE, ATT_YAW_RATE_IGNORE)
        rates_frd = (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate)
        used_rates = [not mask & bit for bit in rate_bits]
        if not use_att and not any(used_rates):
            self.stats.bad_fields += 1
            return
        rates = [r if used else 0.0 for r, used in zip(rates_frd, used_rates, strict=True)]
        if not all(math.isfinite(r) and abs(r) <= RATE_SETPOINT_MAX_RAD_S for r in rates):
            self.stats.bad_fields += 1
            return
        v = self.vehicle
        thrust_body = getattr(msg, "thrust_body", None)
        if mask & ATT_THRUST_IGNORE:
            thrust = v.param("MPC_THR_HOVER")  # ignored: hover thrust
        elif mask & ATT_THRUST_BODY_SET and thrust_body is not None:
            thrust = -float(thrust_body[2])  # FRD: up is -z
        else:
            thrust = float(msg.thrust)
        if not (math.isfinite(thrust) and 0.0 <= thrust <= 1.0):
            self.stats.bad_fields += 1
            return
        p, q, r = frames.body_rates_frd_to_flu(*rates)
        now = v.now_s
        if use_att:
            w, x, y, z = (float(c) for c in msg.q)
            norm = math.sqrt(w * w + x * x + y * y + z * z)
            if not math.isfinite(norm) or abs(norm - 1.0) > QUAT_UNIT_TOLERANCE:
                self.stats.bad_fields += 1
                return
            euler = frames.euler_zxy_from_quat_ned_frd(w, x, y, z)
            # given body rates are feed-forward on the attitude: as Euler rates at the commanded attitude
            euler_rate = euler_rates_from_body(euler[0], euler[1], p, q, r)
            sp = AttitudeSetpoint(euler, euler_rate, (p, q, r), v.thrust_n_from_normalised(thrust), False, now)
        else:
            sp = AttitudeSetpoint(body_rate_rad_s=(p, q, r), thrust_n=v.thrust_n_from_normalised(thrust),
                                  rate_only=True, received_s=now)
        v.offboard.accept(sp)

    def on_manual_control(self, ls, msg, addr) -> None:
        """Sticks (PX4): x pitch, y roll, r yaw in -1000..1000, z throttle 0..1000; out of range dropped and counted,
        a message for another system ignored."""
        if msg.target not in (0, self.system_id):
            self.stats.wrong_target += 1
            return
        full = STICK_FULL
        if not (all(-full <= a <= full for a in (msg.x, msg.y, msg.r)) and 0 <= msg.z <= full):
            self.stats.bad_fields += 1
            return
        if not self.vehicle.accept_manual(msg.x / full, msg.y / full, msg.r / full, msg.z / full):
            self.stats.manual_ignored += 1

    # ----- missions -----
    def on_mission_request_list(self, ls, msg, addr) -> None:
        self.missions.on_request_list(ls, msg, addr)

    def on_mission_request_int(self, ls, msg, addr) -> None:
        self.missions.on_request(ls, msg, addr, True)

    def on_mission_request(self, ls, msg, addr) -> None:
        self.missions.on_request(ls, msg, addr, False)

    def on_mission_clear_all(self, ls, msg, addr) -> None:
        self.missions.on_clear_all(ls, msg, addr)

    def on_mission_count(self, ls, msg, addr) -> None:
        self.missions.on_count(ls, msg, addr, self.vehicle.now_s)

    def on_mission_item_int(self, ls, msg, addr) -> None:
        self.missions.on_item(ls, msg, addr, self.vehicle.now_s, True)

    def on_mission_item(self, ls, msg, addr) -> None:
        self.missions.on_item(ls, msg, addr, self.vehicle.now_s, False)

    def on_mission_ack(self, ls, msg, addr) -> None:
        self.missions.on_ack(ls, msg, addr)

    def on_system_time(self, ls, msg, addr) -> None:
        """SYSTEM_TIME: read and ignored (the simulation clock is the vehicle's only clock)."""

    def _mission_changed(self, mission_type: int) -> None:
        ex = self.vehicle.mission
        if mission_type == 0:
            ex.set_mission(self.missions.mission, self.projection, self.missions.current_seq, self.missions.ids)
            self.vehicle.say(f"Mission accepted: {len(self.missions.mission)} items" if self.missions.mission
                             else "Mission cleared")
        else:
            ex.plan_ids = dict(self.missions.ids)

    def mission_current_fields(self) -> tuple:
        """MISSION_CURRENT's fields (from the executor)."""
        return self.vehicle.mission.current_fields()

    def on_mission_set_current(self, ls, msg, addr) -> None:
        if self.missions.set_current(msg.seq):
            self.vehicle.mission.set_current(msg.seq, self.vehicle)
        else:
            self.stats.bad_fields += 1
            self.vehicle.say(f"MISSION_SET_CURRENT: no item {msg.seq}", 4)


_NAMES: dict[int, str] = {}


def _message_name(dialect, msg_id: int) -> str | None:
    if not _NAMES:
        for name in dir(dialect):
            if name.startswith("MAVLINK_MSG_ID_"):
                _NAMES[getattr(dialect, name)] = name[len("MAVLINK_MSG_ID_"):]
    return _NAMES.get(msg_id)
