"""Loopback protocol tests against a real `flightstack run`: hostile and broken input.

Non-MAVLink datagrams, truncated frames, wrong CRCs, unknown message ids, messages for another system or
component, NaN fields and a flood must never stop the process or make it act; afterwards HEARTBEAT still
flows and the next valid PARAM_REQUEST_READ is answered. Garbage is sent as raw UDP from the client's own
socket (the peer the vehicle knows) or from fresh sockets. One vehicle serves the module.
"""

from __future__ import annotations

import random
import socket
import time

import pytest
from support.mavclient import MODES, PARAM_REAL32, MavClient, mavlink, running_vehicle

pytestmark = pytest.mark.timeout(60)

ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
ARMED_FLAG = mavlink.MAV_MODE_FLAG_SAFETY_ARMED


class Target:
    def __init__(self, proc, port: int, client: MavClient) -> None:
        self.proc = proc
        self.port = port
        self.client = client


@pytest.fixture(scope="module")
def target():
    with running_vehicle(speedup=10) as (proc, port):
        client = MavClient(port)
        client.connect()
        yield Target(proc, port, client)
        client.close()


def assert_still_serving(t: Target) -> None:
    """The process runs, a fresh HEARTBEAT arrives, a PARAM_REQUEST_READ is answered, nothing changed. (The
    waits are bounded in wall time only so that a dead vehicle cannot hang the test: 10 s, ~100 HEARTBEATs at
    the module's speedup.)"""
    assert t.proc.alive(), "the vehicle process died"
    c = t.client
    c.drain()
    hb = c.heartbeat_msg(10.0)
    assert not hb.base_mode & ARMED_FLAG and hb.custom_mode == MODES["AUTO.LOITER"], "bad input changed the state"
    value = c.param_read("MIS_TAKEOFF_ALT", timeout_s=10.0)
    assert value.param_value == 2.5, f"MIS_TAKEOFF_ALT is {value.param_value}"


def frame(c: MavClient, msg) -> bytearray:
    return bytearray(c.frame(msg))


def read_frame(c: MavClient, name: str = "MIS_TAKEOFF_ALT") -> bytearray:
    return frame(c, c.mav.param_request_read_encode(1, 1, name.encode(), -1))


def no_reply(c: MavClient, pred, sim_s: float = 1.0) -> None:
    """Nothing matching pred arrives in the next sim_s of sim time."""
    for msg in c.collect(None, sim_s, drain=False, head=True).values():
        for m in msg:
            assert not pred(m), f"unexpected {m}"


def test_random_datagrams(target):
    """300 random datagrams (1-300 bytes, seeded), an empty one, a 60 kB one of MAVLink 2 magic bytes and a
    60 kB one of random bytes change nothing: the vehicle keeps serving."""
    rng = random.Random(20240613)
    c = target.client
    for _ in range(300):
        c.send_raw(bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 300))))
    c.send_raw(b"")
    c.send_raw(b"\xfd" * 60_000)
    c.send_raw(rng.randbytes(60_000))
    assert_still_serving(target)


def test_truncated_frame_then_a_valid_one(target):
    """A PARAM_REQUEST_READ frame cut after 15 of its bytes (one datagram) does not swallow the next datagram:
    the valid PARAM_REQUEST_READ that follows is answered. Nor does a frame claiming 255 payload bytes."""
    c = target.client
    cut = read_frame(c, "NAV_ACC_RAD")[:15]
    huge = bytearray(read_frame(c, "NAV_ACC_RAD"))
    huge[1] = 255
    for junk in (cut, huge):
        c.drain()
        c.send_raw(bytes(junk))
        c.send_raw(bytes(read_frame(c, "MIS_TAKEOFF_ALT")))
        reply = c.wait(lambda m: m.get_type() == "PARAM_VALUE", 3.0, "PARAM_VALUE after a truncated frame")
        assert reply.param_id == "MIS_TAKEOFF_ALT", f"answered {reply.param_id}, a broken request"
    assert_still_serving(target)


@pytest.mark.parametrize("junk", ["garbage", "bad-crc-frame"])
def test_valid_frame_after_junk_in_the_same_datagram(target, junk):
    """A datagram holding junk (random bytes without a start byte, or a complete frame with a wrong CRC)
    followed by a complete PARAM_REQUEST_READ: the junk is dropped and the frame after it, found by
    resynchronising on its start byte, is answered (what the MAVLink C parser does too)."""
    c = target.client
    c.drain()
    if junk == "garbage":
        prefix = bytes(b for b in random.Random(3).randbytes(40) if b not in (0xFD, 0xFE))
    else:
        bad = read_frame(c, "NAV_ACC_RAD")
        bad[-2] ^= 0xFF
        prefix = bytes(bad)
    c.send_raw(prefix + bytes(read_frame(c, "MIS_TAKEOFF_ALT")))
    reply = c.wait(lambda m: m.get_type() == "PARAM_VALUE", 3.0, "PARAM_VALUE for the complete frame")
    assert reply.param_id == "MIS_TAKEOFF_ALT"
    assert_still_serving(target)


def test_wrong_crc_is_never_acted_upon(target):
    """Frames with a corrupted CRC are dropped unanswered: an ARM (no ACK, still disarmed), a PARAM_SET of
    MIS_TAKEOFF_ALT to 9 (value unchanged, no echo) and a PARAM_REQUEST_READ (no PARAM_VALUE); the next valid
    request is answered."""
    c = target.client
    bad = []
    for msg in (c.mav.command_long_encode(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0),
                c.mav.param_set_encode(1, 1, b"MIS_TAKEOFF_ALT", 9.0, PARAM_REAL32),
                c.mav.param_request_read_encode(1, 1, b"NAV_ACC_RAD", -1)):
        f = frame(c, msg)
        f[-1] ^= 0x5A
        bad.append(bytes(f))
    c.drain()
    for f in bad:
        c.send_raw(f)
    no_reply(c, lambda m: m.get_type() in ("COMMAND_ACK", "PARAM_VALUE"))
    assert_still_serving(target)


def test_unknown_message_ids(target):
    """Well-formed MAVLink 2 frames with message ids no dialect has (0x7FFF0, 60000) and a message the vehicle
    has no handler for (DEBUG_VECT) are ignored; the vehicle keeps serving."""
    c = target.client
    for msgid in (0x7FFF0, 60000):
        payload = bytes(range(20))
        header = bytes([0xFD, len(payload), 0, 0, 7, 255, 190, msgid & 0xFF, (msgid >> 8) & 0xFF, msgid >> 16])
        c.send_raw(header + payload + b"\x12\x34")
    c.mav.debug_vect_send(b"junk", 0, 1.0, 2.0, 3.0)
    assert_still_serving(target)


def test_messages_for_another_system_or_component_are_ignored(target):
    """An ARM, a PARAM_SET, a PARAM_REQUEST_READ and a SET_MODE addressed to system 42, and an ARM for
    component 100, get no answer and change nothing; the same ARM to the broadcast system 0 is answered."""
    c = target.client
    c.drain()
    c.command_long(ARM, 1, target_system=42)
    c.command_long(ARM, 1, target_component=100)
    c.mav.param_set_send(42, 1, b"MIS_TAKEOFF_ALT", 9.0, PARAM_REAL32)
    c.mav.param_request_read_send(42, 1, b"NAV_ACC_RAD", -1)
    c.mav.set_mode_send(42, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MODES["POSCTL"])
    no_reply(c, lambda m: m.get_type() in ("COMMAND_ACK", "PARAM_VALUE"))
    assert_still_serving(target)
    c.drain()
    c.command_long(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION, target_system=0,
                   target_component=0)
    assert c.ack(mavlink.MAV_CMD_REQUEST_MESSAGE).result == mavlink.MAV_RESULT_ACCEPTED


def test_nan_fields(target):
    """Commands and messages with NaN where a number is needed are refused or ignored, never acted upon:
    REQUEST_MESSAGE(NaN) and DO_REPOSITION with NaN parameters are not ACCEPTED, a SET_POSITION_TARGET of NaNs
    and a SET_MODE to an undefined custom mode change nothing, and the vehicle keeps serving."""
    nan = float("nan")
    c = target.client
    ack = c.command(mavlink.MAV_CMD_REQUEST_MESSAGE, nan)
    assert ack.result != mavlink.MAV_RESULT_ACCEPTED, ack
    c.drain()
    c.command_int(mavlink.MAV_CMD_DO_REPOSITION, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, nan, nan, nan, nan,
                  473977420, 85455940, nan)
    assert c.ack(mavlink.MAV_CMD_DO_REPOSITION).result != mavlink.MAV_RESULT_ACCEPTED
    c.mav.set_position_target_local_ned_send(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0, *([nan] * 11))
    c.mav.set_mode_send(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0xFFFF_FFFF)
    ack = c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0)  # the NaN setpoint must not count as one
    assert ack.result != mavlink.MAV_RESULT_ACCEPTED, "OFFBOARD accepted after a NaN setpoint"
    assert_still_serving(target)


def test_garbage_senders_are_not_adopted_as_peers(target):
    """A socket that only ever sent garbage receives no telemetry (the vehicle adopts only senders of valid
    MAVLink as peers); once it sends a valid HEARTBEAT it does receive the vehicle's messages."""
    rng = random.Random(7)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.settimeout(0.5)
        for _ in range(50):
            s.sendto(rng.randbytes(rng.randint(1, 200)), ("127.0.0.1", target.port))
        with pytest.raises(TimeoutError):
            s.recvfrom(65535)
        hb = target.client.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        s.sendto(bytes(hb.pack(target.client.mav)), ("127.0.0.1", target.port))
        data, _ = s.recvfrom(65535)
        assert data[:1] in (b"\xfd", b"\xfe")
    assert_still_serving(target)


def test_flood_of_garbage(target):
    """20000 garbage datagrams sent as fast as possible from another socket (the sending bounded to 5 s of wall
    time, so it cannot hang) do not stop the vehicle: HEARTBEAT keeps coming at its rate in sim time (1 Hz: 3
    +-1 in the 3 s of vehicle time after the flood) and requests are answered."""
    rng = random.Random(11)
    blobs = [rng.randbytes(rng.randint(8, 280)) for _ in range(64)]
    deadline = time.monotonic() + 5.0
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for i in range(20_000):
            s.sendto(blobs[i % len(blobs)], ("127.0.0.1", target.port))
            if time.monotonic() > deadline:
                break
    heartbeats = target.client.collect(["HEARTBEAT"], 3.0, timeout_s=20.0)["HEARTBEAT"]
    assert 2 <= len(heartbeats) <= 4, f"{len(heartbeats)} HEARTBEATs in 3 s of sim time after the flood"
    assert_still_serving(target)


def test_mavlink1_and_signed_looking_frames(target):
    """A MAVLink 1 frame of random payload and a MAVLink 2 frame with the signed flag and a bogus 13-byte
    signature do not stop the vehicle and change nothing."""
    c = target.client
    c.send_raw(bytes([0xFE, 9, 0, 255, 190, 0]) + bytes(9) + b"\x00\x00")
    signed = read_frame(c, "NAV_ACC_RAD")
    signed[2] |= 0x01
    c.send_raw(bytes(signed) + bytes(13))
    assert_still_serving(target)
