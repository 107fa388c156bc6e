"""Loopback protocol tests against a real `flightstack run`: who the vehicle says it is.

HEARTBEAT, AUTOPILOT_VERSION (REQUEST_MESSAGE 512 and the old REQUEST_AUTOPILOT_CAPABILITIES 520),
PROTOCOL_VERSION (id 300, unknown to pymavlink's dialects, so read from the frame's bytes) and TIMESYNC.
One vehicle process serves the whole module: nothing here changes its state.
"""

from __future__ import annotations

import struct

import pytest
from support.mavclient import (
    GCS_COMPID,
    GCS_SYSID,
    MODES,
    PROTOCOL_VERSION_ID,
    VEHICLE_COMPID,
    VEHICLE_SYSID,
    MavClient,
    mavlink,
    raw_msgid,
    raw_payload,
    running_vehicle,
    source,
)

pytestmark = pytest.mark.timeout(60)

REQUIRED_CAPS = {
    "MISSION_INT": mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
    "PARAM_FLOAT": mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT,
    "COMMAND_INT": mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
    "SET_POSITION_TARGET_LOCAL_NED": mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
    "MAVLINK2": mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
}


@pytest.fixture(scope="module")
def gcs():
    with running_vehicle(speedup=10) as (_proc, port):
        client = MavClient(port)
        client.connect()
        client.wait_ready()  # home set (HOME_POSITION is requested below)
        yield client
        client.close()


def is_protocol_version(msg) -> bool:
    return msg.get_msgId() == PROTOCOL_VERSION_ID or raw_msgid(msg) == PROTOCOL_VERSION_ID


def test_frames_carry_consecutive_sequence_numbers(gcs):
    """Regression (every frame used to carry seq 0, which a ground station counts as 255 lost frames each):
    600 consecutive frames from the vehicle's link, more than one wrap of the 8-bit counter, step their
    sequence number by one modulo 256."""
    gcs.drain()
    seqs = [msg.get_seq() for msg, _ in zip(gcs.messages(timeout_s=20.0), range(600), strict=False)]
    assert len(seqs) == 600
    steps = {(b - a) % 256 for a, b in zip(seqs, seqs[1:], strict=False)}
    assert steps == {1}, f"sequence steps {sorted(steps)}"


def test_heartbeat_identifies_a_disarmed_px4_quadrotor(gcs):
    """HEARTBEAT from (1, 1) in a MAVLink 2 frame: type QUADROTOR, autopilot PX4, mavlink_version 3,
    base_mode with CUSTOM_MODE_ENABLED and without SAFETY_ARMED, custom_mode AUTO.LOITER (PX4's
    main << 16 | sub << 24 encoding, the mode a PX4 vehicle boots into), system_status STANDBY."""
    hb = gcs.heartbeat_msg()
    assert bytes(hb.get_msgbuf())[0] == 0xFD, "HEARTBEAT must be a MAVLink 2 frame"
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (VEHICLE_SYSID, VEHICLE_COMPID)
    assert hb.type == mavlink.MAV_TYPE_QUADROTOR
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
    assert hb.mavlink_version == 3
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == MODES["AUTO.LOITER"], hex(hb.custom_mode)
    assert hb.system_status == mavlink.MAV_STATE_STANDBY


def check_autopilot_version(msg) -> None:
    missing = [name for name, bit in REQUIRED_CAPS.items() if not msg.capabilities & bit]
    assert not missing, f"capabilities {msg.capabilities:#x} lack {missing}"
    major, minor = msg.flight_sw_version >> 24, (msg.flight_sw_version >> 16) & 0xFF
    assert (major, minor) >= (1, 15), f"flight_sw_version {msg.flight_sw_version:#010x}"
    assert (msg.get_srcSystem(), msg.get_srcComponent()) == (VEHICLE_SYSID, VEHICLE_COMPID)


def test_request_message_autopilot_version(gcs):
    """REQUEST_MESSAGE(148) is ACCEPTED with an ACK addressed to the requester (255, 190) and answered with
    AUTOPILOT_VERSION carrying MISSION_INT, PARAM_FLOAT, COMMAND_INT, SET_POSITION_TARGET_LOCAL_NED and
    MAVLINK2 capabilities and flight_sw_version >= 1.15."""
    gcs.drain()
    gcs.command_long(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    got = {}
    for msg in gcs.messages(3.0):
        if msg.get_type() == "AUTOPILOT_VERSION":
            got["version"] = msg
        elif msg.get_type() == "COMMAND_ACK" and msg.command == mavlink.MAV_CMD_REQUEST_MESSAGE:
            got["ack"] = msg
        if len(got) == 2:
            break
    assert "ack" in got and "version" in got, f"got only {sorted(got)}"
    ack = got["ack"]
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert (ack.target_system, ack.target_component) == (GCS_SYSID, GCS_COMPID)
    check_autopilot_version(got["version"])


def test_old_request_autopilot_capabilities(gcs):
    """The old MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES (520), which MAVSDK alternates with 512, is ACCEPTED
    and answered with the same AUTOPILOT_VERSION."""
    gcs.drain()
    gcs.command_long(mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)
    version = gcs.wait("AUTOPILOT_VERSION", 3.0)
    check_autopilot_version(version)
    ack = gcs.ack(mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert (ack.target_system, ack.target_component) == (GCS_SYSID, GCS_COMPID)


def test_request_message_protocol_version(gcs):
    """REQUEST_MESSAGE(300) is ACCEPTED and answered with PROTOCOL_VERSION (message id 300, read from the
    frame because pymavlink's dialect lacks it) from (1, 1): version 200, min_version <= 200 and
    max_version 200, so QGroundControl stays on MAVLink 2."""
    gcs.drain()
    gcs.command_long(mavlink.MAV_CMD_REQUEST_MESSAGE, PROTOCOL_VERSION_ID)
    msg = gcs.wait(is_protocol_version, 3.0, "PROTOCOL_VERSION (id 300)")
    assert source(msg) == (VEHICLE_SYSID, VEHICLE_COMPID)
    payload = raw_payload(msg).ljust(22, b"\0")  # MAVLink 2 trims trailing zero bytes
    version, min_version, max_version = struct.unpack_from("<HHH", payload)
    assert version == 200 and max_version == 200 and 100 <= min_version <= 200, (version, min_version, max_version)
    ack = gcs.ack(mavlink.MAV_CMD_REQUEST_MESSAGE)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED


def test_request_message_for_a_stream_sends_it_at_once(gcs):
    """REQUEST_MESSAGE(HOME_POSITION) is ACCEPTED and a HOME_POSITION follows well before its 0.5 Hz stream
    would bring one (within 0.5 s of sim time of the request's arrival, bounded by the vehicle's receipt time of
    a TIMESYNC sent just before it: how late this process reads its socket does not count)."""
    gcs.drain()
    gcs.wait(lambda m: m.sim_ms is not None, 3.0)
    gcs.mav.timesync_send(0, 5151)
    gcs.command_long(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
    sync = home = None
    for msg in gcs.messages(10.0):  # a hang guard
        if msg.get_type() == "TIMESYNC" and msg.ts1 == 5151:
            sync = msg
        elif msg.get_type() == "HOME_POSITION" and sync is not None:
            home = msg
            break
    assert sync is not None and home is not None, (sync, home)
    start = sync.tc1 / 1e6  # <= the request's receipt (sent after the TIMESYNC, from the same socket)
    assert home.sim_ms - start <= 500, f"HOME_POSITION {home.sim_ms - start} ms of sim time after the request"
    assert gcs.ack(mavlink.MAV_CMD_REQUEST_MESSAGE).result == mavlink.MAV_RESULT_ACCEPTED


def test_request_message_for_a_message_the_vehicle_does_not_have(gcs):
    """REQUEST_MESSAGE for a message id the vehicle cannot produce (ADSB_VEHICLE, 246) is answered
    UNSUPPORTED, addressed to the requester."""
    ack = gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_ADSB_VEHICLE)
    assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED
    assert (ack.target_system, ack.target_component) == (GCS_SYSID, GCS_COMPID)


def test_timesync_request_is_answered_and_answers_are_not(gcs):
    """TIMESYNC with tc1 = 0 is answered with ts1 echoed and tc1 = the vehicle's clock in ns (within 0.1 s
    of the sim time stamps it sends); a TIMESYNC with tc1 != 0 (itself an answer) gets no reply."""
    ts1 = 123_456_789_012
    gcs.drain()
    gcs.mav.timesync_send(0, ts1)
    reply = gcs.wait(lambda m: m.get_type() == "TIMESYNC" and m.ts1 == ts1, 3.0, "TIMESYNC reply")
    after = reply.sim_ms if reply.sim_ms is not None else gcs.wait(lambda m: m.sim_ms is not None, 3.0).sim_ms
    assert reply.tc1 > 0
    assert abs(reply.tc1 / 1e6 - after) <= 100, (reply.tc1, after)
    answer_ts1 = 987_654_321
    gcs.mav.timesync_send(5_000_000, answer_ts1)
    for msg in gcs.messages(0.5):
        assert not (msg.get_type() == "TIMESYNC" and msg.ts1 == answer_ts1), "answered a TIMESYNC answer"
