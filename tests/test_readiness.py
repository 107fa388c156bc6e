"""Readiness as PX4 SITL shows it, over loopback against a real `flightstack run` freshly booted: the simulated
GPS gets its fix SIM_GPS_FIX_T (3 s) of sim time after boot; before it arming is refused with PX4's answer
(COMMAND_ACK TEMPORARILY_REJECTED and a CRITICAL STATUSTEXT saying why), GPS_RAW_INT has no fix, SYS_STATUS's GPS
and pre-arm bits are unhealthy and there is no HOME_POSITION; at the fix all of it turns within one I/O tick
(10 ms) and arming works. Also what QGroundControl needs to show the vehicle set up (CAL_*0_ID non-zero) and
where it reads position and state from (component 1, EXTENDED_SYS_STATE on the GCS profile).
"""

from __future__ import annotations

import pytest
from support.mavclient import (
    PARAM_INT32,
    VEHICLE_COMPID,
    VEHICLE_SYSID,
    mavlink,
    set_interval,
    vehicle_and_client,
    wire_to_int32,
)
from support.ready import step_until_ready

from flightstack.mavlink.streams import streams_for
from flightstack.vehicle import ARM_DENIED_NOT_READY

pytestmark = pytest.mark.timeout(90)

FIX_MS = 3000  # SIM_GPS_FIX_T's default
IO_TICK_MS = 10
READY = mavlink.MAV_SYS_STATUS_PREARM_CHECK | mavlink.MAV_SYS_STATUS_SENSOR_GPS
ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM


def test_arming_refused_until_the_gps_fix_then_home_set_and_arming_works():
    """GIVEN a vehicle just booted (speedup 1, so the client is set up well before the fix)
    WHEN the GCS asks for HOME_POSITION and to arm before the fix, then watches SYS_STATUS, GPS_RAW_INT and
    HOME_POSITION at 100 Hz across the fix, then arms again
    THEN before: REQUEST_MESSAGE(HOME_POSITION) DENIED, arming TEMPORARILY_REJECTED with a STATUSTEXT (CRITICAL,
    < 50 chars) saying why, GPS_RAW_INT NO_FIX with 0 satellites, SYS_STATUS GPS present but unhealthy and the
    pre-arm bit clear, no HOME_POSITION; the first 3D fix is stamped within one I/O tick after 3 s of sim time,
    SYS_STATUS turns ready then too, HOME_POSITION comes only from the fix on; afterwards arming is ACCEPTED."""
    with vehicle_and_client(speedup=1.0) as (_proc, c):
        for msg_id in (mavlink.MAVLINK_MSG_ID_SYS_STATUS, mavlink.MAVLINK_MSG_ID_GPS_RAW_INT,
                       mavlink.MAVLINK_MSG_ID_HOME_POSITION):
            set_interval(c, msg_id, 10_000)
        ack = c.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
        assert ack.result == mavlink.MAV_RESULT_DENIED, ack
        c.drain()
        c.command_long(ARM, 1)
        texts, ack = [], None
        for msg in c.messages(3.0):
            if msg.get_type() == "STATUSTEXT":
                texts.append(msg)
            elif msg.get_type() == "COMMAND_ACK" and msg.command == ARM:
                ack = msg
            if ack is not None and texts:
                break
        assert ack is not None and ack.result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED, ack
        assert (ack.target_system, ack.target_component) == (c.sysid, c.compid)
        why = texts[0]
        assert why.text.startswith("Arming denied") and "GPS" in why.text and len(why.text) < 50, why
        assert why.severity == mavlink.MAV_SEVERITY_CRITICAL, why

        before = {"SYS_STATUS": [], "GPS_RAW_INT": [], "HOME_POSITION": []}
        first_fix = first_ready = first_home = None
        for msg in c.messages(15.0):
            kind = msg.get_type()
            if kind == "GPS_RAW_INT":
                if msg.fix_type >= 3:
                    first_fix = first_fix or msg
                elif first_fix is None:
                    before[kind].append(msg)
                else:
                    raise AssertionError(f"the fix was lost again: {msg}")
            elif kind == "SYS_STATUS":
                if msg.onboard_control_sensors_health & READY == READY:
                    first_ready = first_ready or msg
                elif first_ready is None:
                    before[kind].append(msg)
                else:
                    raise AssertionError(f"not ready again: {msg}")
            elif kind == "HOME_POSITION":
                first_home = first_home or msg
                if first_fix is None:
                    before[kind].append(msg)
            if first_fix and first_ready and first_home:
                break
        assert first_fix and first_ready and first_home, (first_fix, first_ready, first_home)
        assert not before["HOME_POSITION"], f"HOME_POSITION before the fix: {before['HOME_POSITION'][:1]}"
        assert len(before["GPS_RAW_INT"]) >= 10 and len(before["SYS_STATUS"]) >= 10, "too few pre-fix messages"
        for raw in before["GPS_RAW_INT"]:
            assert raw.fix_type == mavlink.GPS_FIX_TYPE_NO_FIX and raw.satellites_visible == 0, raw
            assert raw.time_usec // 1000 < FIX_MS, raw
        for s in before["SYS_STATUS"]:
            assert s.onboard_control_sensors_present & READY == READY, s  # the GPS is there...
            assert s.onboard_control_sensors_health & READY == 0, s  # ...without a fix; the pre-arm check fails
        fix_ms = first_fix.time_usec // 1000
        assert FIX_MS <= fix_ms <= FIX_MS + IO_TICK_MS, f"first 3D fix stamped {fix_ms} ms"
        assert first_fix.satellites_visible >= 6, first_fix
        # SYS_STATUS has no time stamp: it carries the newest one read before it (the previous I/O tick at worst)
        assert FIX_MS - IO_TICK_MS <= first_ready.sim_ms <= FIX_MS + IO_TICK_MS, first_ready.sim_ms
        assert FIX_MS <= first_home.time_usec // 1000 <= FIX_MS + IO_TICK_MS, first_home

        assert c.command(ARM, 1).result == mavlink.MAV_RESULT_ACCEPTED
        c.wait_armed(True)
        assert c.command(ARM, 0).result == mavlink.MAV_RESULT_ACCEPTED


def test_qgc_set_up_and_sources():
    """GIVEN a vehicle on its GCS (normal) profile
    THEN PARAM_REQUEST_READ gives CAL_ACC0_ID, CAL_GYRO0_ID and CAL_MAG0_ID as non-zero INT32 (PX4 SITL's simulated
    sensors' device ids: QGroundControl counts the sensors as calibrated) and SENS_BOARD_ROT 0;
    GLOBAL_POSITION_INT and (after the fix) HOME_POSITION come from the autopilot component (1, 1), and
    EXTENDED_SYS_STATE is streamed on this profile, from (1, 1), ON_GROUND."""
    expected = {"CAL_ACC0_ID": 1310988, "CAL_GYRO0_ID": 1310988, "CAL_MAG0_ID": 197388, "SENS_BOARD_ROT": 0}
    with vehicle_and_client(speedup=10.0) as (_proc, c):
        for name, value in expected.items():
            p = c.param_read(name)
            assert p.param_type == PARAM_INT32 and wire_to_int32(p.param_value) == value, p
        c.wait_ready()
        got = {}
        for msg in c.messages(10.0):
            if msg.get_type() in ("GLOBAL_POSITION_INT", "HOME_POSITION", "EXTENDED_SYS_STATE"):
                got.setdefault(msg.get_type(), msg)
            if len(got) == 3:
                break
        assert len(got) == 3, f"only {sorted(got)}"
        for name, msg in got.items():
            assert (msg.get_srcSystem(), msg.get_srcComponent()) == (VEHICLE_SYSID, VEHICLE_COMPID), name
        assert got["EXTENDED_SYS_STATE"].landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND


# ----- in process: the server's answer and the streams' contents, deterministic in sim time


def test_in_process_arm_refusal_and_streams_across_the_fix():
    """GIVEN an in-process app (vehicle + MAVLink server), just booted
    WHEN ARM runs through the server's command path before the fix, and the streams are built before and after it
    THEN before: TEMPORARILY_REJECTED with a CRITICAL STATUSTEXT queued, SYS_STATUS without the GPS and pre-arm
    health bits, GPS_RAW_INT NO_FIX, no HOME_POSITION / GPS_GLOBAL_ORIGIN to send; after stepping to
    SIM_GPS_FIX_T: all healthy, 3D fix, HOME_POSITION at home, and ARM is ACCEPTED."""
    from flightstack.app import App, RunConfig

    app = App(RunConfig(links=[("udpin:127.0.0.1:0", "normal", None)]))
    try:
        server, v = app.server, app.vehicle
        ls = server.links[0]
        mav = ls.link.mav
        streams = streams_for("normal")

        def built(name: str):
            return streams[name].build(mav, v, server.snapshot())

        v.statustexts.clear()
        assert server.run_command(ls, ("127.0.0.1", 9), ARM, (1.0, 0, 0, 0, 0, 0, 0), None) == \
            mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        assert [(t.text, t.severity) for t in v.statustexts] == [(ARM_DENIED_NOT_READY, mavlink.MAV_SEVERITY_CRITICAL)]
        assert not v.armed
        health = built("SYS_STATUS").onboard_control_sensors_health
        assert health & READY == 0 and health & mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
        raw = built("GPS_RAW_INT")
        assert (raw.fix_type, raw.satellites_visible, raw.lat, raw.lon) == (mavlink.GPS_FIX_TYPE_NO_FIX, 0, 0, 0)
        assert built("HOME_POSITION") is None and built("GPS_GLOBAL_ORIGIN") is None

        assert FIX_MS / 1000 <= step_until_ready(v) <= (FIX_MS + IO_TICK_MS) / 1000 + 1e-9
        server._snap = None  # a new I/O tick
        assert built("SYS_STATUS").onboard_control_sensors_health & READY == READY
        raw = built("GPS_RAW_INT")
        assert raw.fix_type == mavlink.GPS_FIX_TYPE_3D_FIX and raw.satellites_visible >= 6
        home = built("HOME_POSITION")
        assert home is not None and (home.latitude, home.longitude) == app.projection.home_int[:2]
        assert built("GPS_GLOBAL_ORIGIN") is not None
        assert server.run_command(ls, ("127.0.0.1", 9), ARM, (1.0, 0, 0, 0, 0, 0, 0), None) == \
            mavlink.MAV_RESULT_ACCEPTED
        assert v.armed
    finally:
        app.close()
