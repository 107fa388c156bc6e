"""Offline fuzzing of the vehicle's receive path: 100,000+ mutated datagrams through `UdpLink._parse` and
`MavlinkServer.dispatch` of an in-process vehicle (built by `flightstack.app.App`, links on loopback), seeded.

Mutations: every message id of the dialect with a random payload and the CRC right (so NaN, inf, huge and
negative numbers, random strings reach the handlers; payloads are random bytes read by the generated class's
own struct, as pymavlink's decoder does, then the message is packed by pymavlink), the same with special values
(NaN, +-inf, float extremes, integer extremes) and with target ids biased to this vehicle and command ids
biased to the ones it handles, MAVLink FTP requests with plausible headers (real opcodes, paths, sessions, sizes
and offsets, each sometimes wrong); bit flips, truncation, changed length bytes, MAVLink 1 frames, frames signed by
pymavlink with a random key and frames with only the signed flag set; random bytes; several frames in one
datagram. No exception may escape, no handler may raise (`handler_errors` stays 0: a handler exception is a
bug), and a valid frame still parses after all that.
"""

from __future__ import annotations

import math
import random
import select
import socket
import struct
import time
import traceback

import pytest

from flightstack.app import App, RunConfig
from flightstack.mavlink import dialect as dialect_module
from flightstack.mavlink import signing
from flightstack.mavlink.ftp import pack_payload
from flightstack.mavlink.link import MAX_PARSED_BYTES, UdpLink
from flightstack.mavlink.server import POWER_REBOOT

pytestmark = pytest.mark.timeout(120)

D = dialect_module.load()
FRAMES = 100_000
SEED = 20240614
IO_EVERY = 500
#: Fuzzed reboots actually performed (each builds a new vehicle); later ones are only acknowledged.
MAX_REBOOTS = 3
#: Physics ticks (1 kHz) run before each of those I/O ticks: 0.1 s, 20 s of sim time in all.
TICKS_PER_IO = 100
FLOAT_SPECIALS = (math.nan, math.inf, -math.inf, 3.4e38, -3.4e38, 1e-45, -0.0, 0.0, 1e6, -1e6)
DOUBLE_SPECIALS = (math.nan, math.inf, -math.inf, 1.7e308, -1.7e308, 5e-324)
INT_RANGES = {"int8_t": (-128, 127), "uint8_t": (0, 255), "int16_t": (-32768, 32767), "uint16_t": (0, 65535),
              "int32_t": (-2**31, 2**31 - 1), "uint32_t": (0, 2**32 - 1), "int64_t": (-2**63, 2**63 - 1),
              "uint64_t": (0, 2**64 - 1)}
HOME_E7 = (473977420, 85455940)
MODES = tuple((main << 16) | (sub << 24)
              for main, sub in ((4, 2), (4, 3), (4, 4), (4, 5), (4, 6), (3, 0), (3, 1), (6, 0), (2, 0), (7, 0)))
MISSION_COMMANDS = (16, 19, 20, 21, 22, 178, 5001, 5004, 5100)
#: Per message, values a field is given half of the time, so the fuzz also reaches the deeper branches (arming,
#: modes, uploads that progress, setpoints in every frame) and not only the first validity check.
PLAUSIBLE = {
    "COMMAND_LONG": {"param1": (0.0, 1.0, 2.0, 4.0, 6.0), "param2": (0.0, 1.0, 3.0, 4.0, 6.0, 21196.0),
                     "param3": (0.0, 2.0, 3.0, 4.0, 6.0), "confirmation": (0, 1, 2)},
    "COMMAND_INT": {"param1": (-1.0, 0.0, 1.0, 5.0), "frame": (0, 3, 5, 6, 10, 11), "x": (0, HOME_E7[0], 2**31 - 1),
                    "y": (0, HOME_E7[1], 2**31 - 1), "z": (0.0, 5.0, 490.0)},
    "SET_MODE": {"base_mode": (0, 1, 129), "custom_mode": MODES},
    "MISSION_COUNT": {"count": (0, 1, 2, 3, 2001), "mission_type": (0, 1, 2, 255)},
    "MISSION_ITEM_INT": {"seq": (0, 1, 2), "frame": (0, 1, 2, 3, 5, 6), "command": MISSION_COMMANDS,
                         "x": (0, HOME_E7[0]), "y": (0, HOME_E7[1]), "z": (0.0, 5.0), "mission_type": (0, 1, 2),
                         "param1": (0.0, 1.0), "param2": (0.0, 1.0, -1.0)},
    "MISSION_ITEM": {"seq": (0, 1, 2), "frame": (0, 1, 2, 3), "command": MISSION_COMMANDS, "x": (0.0, 47.397742),
                     "y": (0.0, 8.545594), "z": (0.0, 5.0), "mission_type": (0, 1, 2)},
    "MISSION_REQUEST_INT": {"seq": (0, 1, 2, 65535), "mission_type": (0, 1, 2)},
    "MISSION_REQUEST": {"seq": (0, 1, 2, 65535), "mission_type": (0, 1, 2)},
    "MISSION_SET_CURRENT": {"seq": (0, 1, 2)},
    "MISSION_ACK": {"type": (0, 1, 15)},
    "SET_POSITION_TARGET_LOCAL_NED": {"coordinate_frame": (1, 7, 8, 9), "type_mask": (0x9F8, 0x9C7, 0x5C7, 0, 0xFFF)},
    "SET_ATTITUDE_TARGET": {"type_mask": (0, 7, 64, 128, 135, 255), "thrust": (0.0, 0.5, 1.0, 1.5, -0.1),
                            "body_yaw_rate": (0.0, 0.5, 1e3)},
    "MANUAL_CONTROL": {"target": (0, 1, 2), "x": (0, 1000, -1000, 1001), "y": (0, 500, -1001),
                       "z": (0, 500, 1000, -1, 1001), "r": (0, 1000, -32768)},
    "SET_POSITION_TARGET_GLOBAL_INT": {"coordinate_frame": (0, 3, 5, 6, 10, 11),
                                       "type_mask": (0x9F8, 0x9C7, 0x5C7, 0, 0xFFF), "lat_int": (HOME_E7[0],),
                                       "lon_int": (HOME_E7[1],), "alt": (5.0, 490.0)},
    "PARAM_REQUEST_READ": {"param_index": (-1, 0, 5, 32767)},
    "TIMESYNC": {"tc1": (0,)},
    "HEARTBEAT": {"type": (6, 2), "autopilot": (8, 12)},
    "FILE_TRANSFER_PROTOCOL": {"target_network": (0,)},
}
#: MAVLink FTP requests: real opcodes (and junk), paths the vehicle serves and ones it must refuse.
FTP_OPCODES = (*range(17), 128, 129, 255)
FTP_PATHS = (b"/", b"/metadata", b"/metadata/general.json", b"metadata/parameters.json", b"/../../etc/passwd", b"",
             b"@PARAM/param.pck", b"/" + b"a" * 238)


def ftp_payload(rng: random.Random) -> bytes:
    """A FILE_TRANSFER_PROTOCOL payload with a plausible header: opcode, session, size, offset and a path, each
    sometimes wrong (size past the data field, offsets past the end, sessions never opened, no NUL)."""
    data = rng.choice(FTP_PATHS) + rng.choice((b"", b"\0", rng.randbytes(rng.randint(0, 40))))
    size = rng.choice((len(data), len(data), rng.randint(0, 255)))
    offset = rng.choice((0, 0, 239, 4780, 2**32 - 1, rng.randint(0, 40_000)))
    return pack_payload(rng.randint(0, 0xFFFF), rng.choice((0, 0, 1, rng.randint(0, 255))), rng.choice(FTP_OPCODES),
                        size, rng.randint(0, 255), rng.randint(0, 1), offset, data)
#: Commands the vehicle acts on (so random parameters reach those branches).
COMMANDS = (D.MAV_CMD_COMPONENT_ARM_DISARM, D.MAV_CMD_NAV_TAKEOFF, D.MAV_CMD_NAV_LAND, D.MAV_CMD_NAV_RETURN_TO_LAUNCH,
            D.MAV_CMD_DO_SET_MODE, D.MAV_CMD_MISSION_START, D.MAV_CMD_DO_SET_MISSION_CURRENT, D.MAV_CMD_DO_REPOSITION,
            D.MAV_CMD_DO_CHANGE_SPEED, D.MAV_CMD_REQUEST_MESSAGE, D.MAV_CMD_SET_MESSAGE_INTERVAL,
            D.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, D.MAV_CMD_REQUEST_PROTOCOL_VERSION, D.MAV_CMD_DO_ORBIT,
            D.MAV_CMD_DO_SET_HOME, D.MAV_CMD_DO_FLIGHTTERMINATION, D.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN)


def message_from_payload(cls, raw: bytes):
    """A message of class cls whose fields are the payload bytes `raw` read as the wire would (the generated
    class's struct, fields regrouped into the constructor's order as pymavlink's decode() does)."""
    t = cls.unpacker.unpack(raw)
    if sum(cls.lengths) == len(cls.lengths):
        values = [t[cls.orders[i]] for i in range(len(t))]
    else:
        values = []
        for order in cls.orders:
            n = cls.lengths[order]
            tip = sum(cls.lengths[:order])
            values.append(t[tip] if n == 1 or isinstance(t[tip], bytes) else list(t[tip:tip + n]))
    return cls(*[v.rstrip(b"\x00") if isinstance(v, bytes) else v for v in values])


class Fuzzer:
    """Seeded mutated datagrams from pymavlink-built frames."""

    def __init__(self, seed: int, handled: set[str], param_names: tuple[str, ...]) -> None:
        self.rng = random.Random(seed)
        self.classes = sorted(D.mavlink_map.values(), key=lambda c: c.id)
        self.handled = [c for c in self.classes if c.msgname in handled]
        self.v1_classes = [c for c in self.classes if c.id < 256]
        self.param_names = param_names
        self.mav = D.MAVLink(None, srcSystem=255, srcComponent=190)
        self.signer = D.MAVLink(None, srcSystem=255, srcComponent=190)
        self.signer.signing.secret_key = bytes(self.rng.getrandbits(8) for _ in range(32))
        self.signer.signing.sign_outgoing = True
        self.signer.signing.link_id = 1
        self.counts: dict[str, int] = {}

    def random_message(self, classes=None, special: bool = False):
        rng = self.rng
        cls = rng.choice(classes or (self.handled if rng.random() < 0.6 else self.classes))
        msg = message_from_payload(cls, rng.randbytes(cls.unpacker.size))
        if rng.random() < 0.8:  # aim at this vehicle, so the handlers run
            for name in ("target_system", "target_component"):
                if isinstance(getattr(msg, name, None), int):
                    setattr(msg, name, rng.choice((0, 1, 1, 1, rng.randint(0, 255))))
        if isinstance(getattr(msg, "command", None), int) and rng.random() < 0.7:
            msg.command = rng.choice(COMMANDS)
        if cls.msgname in ("PARAM_SET", "PARAM_REQUEST_READ") and rng.random() < 0.7:
            msg.param_id = rng.choice(self.param_names).encode()
        if cls.msgname == "PARAM_SET" and rng.random() < 0.7:
            msg.param_type = rng.choice((D.MAV_PARAM_TYPE_REAL32, D.MAV_PARAM_TYPE_INT32, rng.randint(0, 255)))
        for name, choices in PLAUSIBLE.get(cls.msgname, {}).items():
            if rng.random() < 0.5:
                setattr(msg, name, rng.choice(choices))
        if cls.msgname == "FILE_TRANSFER_PROTOCOL" and rng.random() < 0.8:
            msg.payload = ftp_payload(rng)
        if special:
            self._specials(msg, cls)
        return msg

    def _specials(self, msg, cls) -> None:
        rng = self.rng
        arrays = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
        for name, kind in zip(cls.fieldnames, cls.fieldtypes, strict=True):
            if arrays[name] or rng.random() < 0.5:
                continue
            if kind == "float":
                setattr(msg, name, rng.choice(FLOAT_SPECIALS))
            elif kind == "double":
                setattr(msg, name, rng.choice(DOUBLE_SPECIALS))
            elif kind in INT_RANGES:
                setattr(msg, name, rng.choice(INT_RANGES[kind]))

    def frame(self) -> bytes:
        return bytes(self.random_message().pack(self.mav))

    def datagram(self) -> bytes:
        """One mutated datagram (its kind is counted in self.counts)."""
        rng = self.rng
        kind = rng.choices(("fields", "specials", "bit_flip", "truncate", "length", "mavlink1", "signed",
                            "signed_flag", "random", "several"), weights=(25, 20, 12, 8, 8, 8, 5, 4, 5, 5))[0]
        self.counts[kind] = self.counts.get(kind, 0) + 1
        if kind == "fields":
            return self.frame()
        if kind == "specials":
            return bytes(self.random_message(special=True).pack(self.mav))
        if kind == "mavlink1":
            msg = self.random_message(self.v1_classes, special=rng.random() < 0.5)
            return bytes(msg.pack(self.mav, force_mavlink1=True))
        if kind == "signed":
            return bytes(self.random_message(special=rng.random() < 0.5).pack(self.signer))
        frame = bytearray(self.frame())
        if kind == "bit_flip":
            for bit in rng.sample(range(len(frame) * 8), rng.randint(1, min(8, len(frame) * 8))):
                frame[bit // 8] ^= 1 << (bit % 8)
        elif kind == "truncate":
            del frame[rng.randint(0, len(frame) - 1):]
        elif kind == "length":
            frame[1] = rng.randint(0, 255)
        elif kind == "signed_flag":  # the flag without (or with a random) signature
            frame[2] |= D.MAVLINK_IFLAG_SIGNED
            if rng.random() < 0.5:
                frame += rng.randbytes(13)
        elif kind == "random":
            return rng.randbytes(rng.randint(0, 400))
        elif kind == "several":
            parts = [self.frame() if rng.random() < 0.5 else self.datagram() for _ in range(rng.randint(2, 5))]
            return b"".join(parts)[:MAX_PARSED_BYTES]
        return bytes(frame)


ONE_DAY = 24 * 3600 * signing.TIMESTAMP_UNITS_PER_S


@pytest.fixture(params=["unsigned", "signed"])
def vehicle(request):
    """An in-process App; "signed": it enforces signing with the key of the fuzzer's signed frames."""
    key = Fuzzer(SEED, set(), ()).signer.signing.secret_key if request.param == "signed" else None
    app = App(RunConfig(links=[("udpin:127.0.0.1:0", "normal", None)], signing_key=key))
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # where the replies go; never read
    sink.bind(("127.0.0.1", 0))
    try:
        yield app, sink.getsockname()
    finally:
        app.close()
        sink.close()


def test_100k_mutated_frames_through_parse_and_dispatch_raise_nothing(vehicle):
    """GIVEN an in-process vehicle WHEN 100,000 seeded mutated datagrams go through its link's parser and every
    message that comes out through the server's dispatch (an I/O tick, after its physics, every 500 datagrams)
    THEN no exception escapes, handler_errors stays 0, every mutation kind was used and messages reached the
    handlers, and a valid PARAM_REQUEST_READ still parses afterwards."""
    app, addr = vehicle
    server = app.server
    ls = server.links[0]
    link = ls.link
    fuzzer = Fuzzer(SEED, set(server._handlers), app.params.names())
    fuzzer.signer.signing.timestamp = signing.unix_to_timestamp(time.time())  # a live stream, not a stale one
    key, local0 = server.signing.key, server.signing.local_timestamp
    key_changes = 0  # a fuzzed SETUP_SIGNING may (rightly) set a key; put the test's back to keep fuzzing deep
    handler_failures = []
    dispatched = 0
    by_type: dict[str, int] = {}
    reboots = 0
    for k in range(FRAMES):
        data = fuzzer.datagram()
        for msg in link._parse(data)[0]:
            before = server.stats.handler_errors
            server.dispatch(ls, msg, addr)
            dispatched += 1
            by_type[msg.get_type()] = by_type.get(msg.get_type(), 0) + 1
            if server.signing.key != key or server.signing.local_timestamp > local0 + ONE_DAY:
                server.set_signing_key(key)  # (and its initial_timestamp may have moved the clock far ahead)
                server.signing.local_timestamp = local0
                key_changes += 1
            if server.stats.handler_errors != before and len(handler_failures) < 5:
                try:  # run the handler again, unguarded, for the traceback
                    server._handlers[msg.get_type()](ls, msg, addr)
                    trace = "(not raised again)"
                except Exception:
                    trace = traceback.format_exc(limit=4)
                handler_failures.append(f"{msg}\n{trace}")
        if k % IO_EVERY == 0:
            app.vehicle.step(TICKS_PER_IO)  # time moves (upload timeouts, offboard loss, flying), state goes out
            server.io()
        if server.power_request is not None:  # a fuzzed PREFLIGHT_REBOOT_SHUTDOWN got through: reboot (a few times)
            if server.power_request == POWER_REBOOT and reboots < MAX_REBOOTS:
                app.reboot()
                reboots += 1
            server.power_request = None
    server.io()
    assert not handler_failures, "\n\n".join(handler_failures)
    assert server.stats.handler_errors == 0
    assert set(fuzzer.counts) == {"fields", "specials", "bit_flip", "truncate", "length", "mavlink1", "signed",
                                  "signed_flag", "random", "several"}
    assert link.stats.dropped_bad > 0 and link.stats.dropped_incomplete > 0
    signer = D.MAVLink(None, 255, 190)
    if server.signing.enabled:  # only the correctly signed frames reached the handlers; the rest was rejected
        assert dispatched > fuzzer.counts["signed"] / 2 and link.stats.rejected_unsigned > FRAMES / 2
        signer = fuzzer.signer
    else:
        assert dispatched > FRAMES / 2
        assert by_type.get("SET_ATTITUDE_TARGET", 0) > 50 and by_type.get("MANUAL_CONTROL", 0) > 50, by_type
        ftp = server.ftp.stats
        assert ftp.requests > 300 and ftp.acks > 10 and ftp.naks > 100, ftp  # the FTP server was reached, deeply
    probe = signer.param_request_read_encode(1, 1, b"MIS_TAKEOFF_ALT", -1)
    got, _ = link._parse(bytes(probe.pack(signer)))
    assert [m.get_type() for m in got] == ["PARAM_REQUEST_READ"]


def poll_one(link: UdpLink, data: bytes) -> list:
    """Send data to the link from a fresh socket and poll it once it is readable."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.sendto(data, ("127.0.0.1", link.local_port))
        readable, _, _ = select.select([link.sock], [], [], 5.0)
        assert readable, "the datagram did not arrive"
        return link.poll(0.0)


def test_regression_a_65507_byte_datagram_is_parsed_only_up_to_px4s_buffer():
    """Regression (bug: pymavlink needs ~10 ms for 64 kB of junk, so a flood of 65,507-byte datagrams stalled
    the vehicle's loop and its mission did not fly; found by the flood test). GIVEN a 65,507-byte datagram with
    a valid frame at its start and another past MAX_PARSED_BYTES WHEN the link reads it THEN the first frame is
    delivered, the one past the limit is not, and dropped_oversize counts the datagram."""
    link = UdpLink("udpin:127.0.0.1:0", D, 1, 1)
    try:
        mav = D.MAVLink(None, 255, 190)
        first = bytes(mav.param_request_read_encode(1, 1, b"MIS_TAKEOFF_ALT", -1).pack(mav))
        late = bytes(mav.param_request_read_encode(1, 1, b"NAV_ACC_RAD", -1).pack(mav))
        data = first + b"\x00" * (MAX_PARSED_BYTES + 100) + late
        data += b"\x00" * (65_507 - len(data))
        got = poll_one(link, data)
        assert [m.param_id for m, _ in got] == ["MIS_TAKEOFF_ALT"]
        assert link.stats.dropped_oversize == 1 and link.stats.datagrams == 1
    finally:
        link.close()


def test_a_frame_cut_by_the_end_of_its_datagram_is_counted_incomplete():
    """GIVEN a PARAM_REQUEST_READ frame cut after 15 bytes WHEN parsed THEN nothing comes out and
    dropped_incomplete counts it; a complete frame after it in the next datagram is not swallowed."""
    link = UdpLink("udpin:127.0.0.1:0", D, 1, 1)
    try:
        mav = D.MAVLink(None, 255, 190)
        frame = bytes(mav.param_request_read_encode(1, 1, b"MIS_TAKEOFF_ALT", -1).pack(mav))
        assert link._parse(frame[:15]) == ([], False) and link.stats.dropped_incomplete == 1
        assert [m.get_type() for m in link._parse(frame)[0]] == ["PARAM_REQUEST_READ"]
        assert link.stats.dropped_incomplete == 1 and struct.unpack("<B", frame[1:2])[0] > 0
    finally:
        link.close()
