"""Bad values (issue 6): each is refused with the protocol's own error and changes nothing on the vehicle.

One real `flightstack run` (flying, in Hold, with a mission and set parameters) receives, one after the other,
NaN / infinite setpoints, out-of-range and wrong-type parameters, mission items with impossible coordinates,
commands with bad parameters and messages addressed to another system. After each, the vehicle's state as a
ground station sees it (armed, mode, parameters, the mission downloaded, the position setpoint) is compared with
the state before, and the refusal the protocol defines (COMMAND_ACK result, MISSION_ACK type, PARAM_VALUE
echo of the old value, silence) is checked.
"""

from __future__ import annotations

import math

import pytest

from flightstack.mavlink import dialect as dialect_module
from tests.support.mavclient import (
    MODES,
    PARAM_INT32,
    PARAM_REAL32,
    VEHICLE_COMPID,
    VEHICLE_SYSID,
    MavClient,
    int32_to_wire,
    running_vehicle,
    wire_to_int32,
)
from tests.support.mission_gcs import (
    INVALID_PARAM5_X,
    INVALID_PARAM6_Y,
    MissionGcs,
    WireItem,
    keys,
    waypoint,
)

D = dialect_module.load()
INF = math.inf
NAN = math.nan
WATCHED_PARAMS = ("MPC_XY_CRUISE", "MIS_TAKEOFF_ALT", "CTRL_TYPE", "COM_DISARM_LAND")
MISSION = [waypoint(0, 0, 5), waypoint(20, 0, 5), waypoint(20, 20, 5)]


def state(client: MavClient, gcs: MissionGcs) -> dict:
    """What a ground station can see of the vehicle's state (position setpoint rounded to 1 cm)."""
    hb = client.heartbeat_msg()
    params = {}
    for name in WATCHED_PARAMS:
        pv = client.param_read(name)
        params[name] = wire_to_int32(pv.param_value) if pv.param_type == PARAM_INT32 else round(pv.param_value, 5)
    target = client.wait("POSITION_TARGET_LOCAL_NED", 5.0)
    home = client.wait("HOME_POSITION", 5.0)
    return {"armed": bool(hb.base_mode & D.MAV_MODE_FLAG_SAFETY_ARMED), "mode": hb.custom_mode,
            "params": params, "mission": gcs.keys(),
            "setpoint": tuple(round(v, 2) for v in (target.x, target.y, target.z)),
            "home": (home.latitude, home.longitude, home.altitude)}


@pytest.fixture(scope="module")
def flying():
    """A vehicle in the air, holding at 5 m, with MISSION uploaded and MPC_XY_CRUISE set."""
    with running_vehicle(speedup=10) as (proc, port):
        client = MavClient(port)
        client.connect()
        gcs = MissionGcs(client)
        assert gcs.upload(MISSION).ack.type == 0
        client.set_param_real("MPC_XY_CRUISE", 4.0)
        client.set_param_real("MIS_TAKEOFF_ALT", 5.0)
        client.wait_ready()
        assert client.command(D.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == D.MAV_RESULT_ACCEPTED
        assert client.command(D.MAV_CMD_NAV_TAKEOFF, NAN, 0, 0, NAN, NAN, NAN, NAN).result == 0
        client.wait_mode("AUTO.LOITER", 30.0)
        client.wait_sim(3.0)
        yield proc, client, gcs
        client.close()


def _setpoint(client, mask, frame=D.MAV_FRAME_LOCAL_NED, pos=(0, 0, -5), vel=(0, 0, 0), acc=(0, 0, 0), yaw=0.0,
              yaw_rate=0.0, target_system=VEHICLE_SYSID):
    for _ in range(20):  # a stream, as offboard control sends it
        client.mav.set_position_target_local_ned_send(0, target_system, VEHICLE_COMPID, frame, mask, *pos, *vel,
                                                      *acc, yaw, yaw_rate)


POS_ONLY = 0b110111111000
VEL_ONLY = 0b110111000111
ACC_ONLY = 0b110000111111


def _offboard_refused(client):
    """Switching to OFFBOARD is refused: no valid setpoint ever arrived."""
    ack = client.command(D.MAV_CMD_DO_SET_MODE, D.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0)
    assert ack.result != D.MAV_RESULT_ACCEPTED, "OFFBOARD entered on bad setpoints"


BAD_SETPOINTS = {
    "nan position": dict(mask=POS_ONLY, pos=(NAN, 0, -5)),
    "infinite position": dict(mask=POS_ONLY, pos=(0, INF, -5)),
    "-inf velocity": dict(mask=VEL_ONLY, vel=(0, 0, -INF)),
    "nan acceleration": dict(mask=ACC_ONLY, acc=(NAN, 0, 0)),
    "huge position": dict(mask=POS_ONLY, pos=(1e30, 0, -5)),
    "nan yaw": dict(mask=POS_ONLY & ~(1 << 10), yaw=NAN),
    "unknown frame": dict(mask=POS_ONLY, frame=D.MAV_FRAME_GLOBAL),
    "for another system": dict(mask=POS_ONLY, pos=(10, 10, -8), target_system=42),
}


@pytest.mark.parametrize("case", list(BAD_SETPOINTS))
def test_bad_setpoints_are_dropped(flying, case):
    """NaN, infinite, absurd, wrongly framed and misaddressed SET_POSITION_TARGET_LOCAL_NED: dropped; OFFBOARD
    cannot be entered on them; nothing else changes."""
    proc, client, gcs = flying
    before = state(client, gcs)
    _setpoint(client, **BAD_SETPOINTS[case])
    _offboard_refused(client)
    assert state(client, gcs) == before


UNIT_Q = [1.0, 0.0, 0.0, 0.0]
ATT_ONLY = 0b00000111  # attitude + thrust, body rates ignored
RATES_ONLY = 0b10000000  # body rates + thrust, attitude ignored
BAD_ATTITUDE_TARGETS = {
    "nan quaternion": dict(q=[NAN, 0.0, 0.0, 0.0]),
    "zero quaternion": dict(q=[0.0, 0.0, 0.0, 0.0]),
    "non-unit quaternion": dict(q=[2.0, 0.0, 0.0, 0.0]),
    "nan rate": dict(mask=RATES_ONLY, rates=(NAN, 0.0, 0.0)),
    "huge rate": dict(mask=RATES_ONLY, rates=(0.0, 0.0, 1e4)),
    "infinite rate": dict(mask=RATES_ONLY, rates=(0.0, -INF, 0.0)),
    "thrust above 1": dict(thrust=1.5),
    "negative thrust": dict(thrust=-0.1),
    "nan thrust": dict(thrust=NAN),
    "everything ignored": dict(mask=0b11000111),
}


def _attitude_target(client, mask=ATT_ONLY, q=UNIT_Q, rates=(0.0, 0.0, 0.0), thrust=0.5):
    for _ in range(20):  # a stream, as offboard control sends it
        client.mav.set_attitude_target_send(0, VEHICLE_SYSID, VEHICLE_COMPID, mask, q, *rates, thrust)


@pytest.mark.parametrize("case", list(BAD_ATTITUDE_TARGETS))
def test_bad_attitude_targets_are_dropped_and_counted(flying, case):
    """GIVEN a flying vehicle in Hold WHEN 20 SET_ATTITUDE_TARGET with a NaN / zero / non-unit quaternion, NaN or
    huge body rates, thrust outside 0..1 or every field ignored arrive THEN each is dropped and counted
    (bad_fields + 20), OFFBOARD cannot be entered on them and nothing else changes."""
    proc, client, gcs = flying
    before = state(client, gcs)
    refused = proc.counters()["server"]["bad_fields"]
    _attitude_target(client, **BAD_ATTITUDE_TARGETS[case])
    _offboard_refused(client)
    assert state(client, gcs) == before
    assert proc.counters()["server"]["bad_fields"] >= refused + 20


BAD_STICKS = {
    "pitch above 1000": dict(x=1001),
    "roll below -1000": dict(y=-1001),
    "yaw at int16 min": dict(r=-32768),
    "negative throttle": dict(z=-1),
    "throttle above 1000": dict(z=1001),
}


@pytest.mark.parametrize("case", list(BAD_STICKS))
def test_bad_manual_control_is_dropped_and_counted(flying, case):
    """GIVEN a flying vehicle in Hold that never had sticks WHEN 20 MANUAL_CONTROL with a value outside PX4's range
    arrive THEN each is dropped and counted (bad_fields + 20), ALTCTL (which needs sticks) stays refused and
    nothing else changes."""
    proc, client, gcs = flying
    before = state(client, gcs)
    refused = proc.counters()["server"]["bad_fields"]
    sticks = {"x": 0, "y": 0, "z": 500, "r": 0}
    sticks.update(BAD_STICKS[case])
    for _ in range(20):
        client.mav.manual_control_send(VEHICLE_SYSID, sticks["x"], sticks["y"], sticks["z"], sticks["r"], 0)
    ack = client.command(D.MAV_CMD_DO_SET_MODE, D.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 2, 0)
    assert ack.result != D.MAV_RESULT_ACCEPTED, "ALTCTL entered on bad sticks"
    assert state(client, gcs) == before
    assert proc.counters()["server"]["bad_fields"] >= refused + 20


BAD_PARAMS = {
    "above max": ("MPC_XY_CRUISE", 1e6, PARAM_REAL32),
    "below min": ("MPC_XY_CRUISE", -3.0, PARAM_REAL32),
    "nan": ("MIS_TAKEOFF_ALT", NAN, PARAM_REAL32),
    "inf": ("MIS_TAKEOFF_ALT", INF, PARAM_REAL32),
    "real32 for an int32": ("CTRL_TYPE", 1.0, PARAM_REAL32),
    "int32 out of range": ("CTRL_TYPE", int32_to_wire(7), PARAM_INT32),
    "int32 for a real32": ("MPC_XY_CRUISE", int32_to_wire(5), PARAM_INT32),
    "unknown type": ("COM_DISARM_LAND", 1.0, 77),
}


@pytest.mark.parametrize("case", list(BAD_PARAMS))
def test_bad_param_sets_echo_the_old_value(flying, case):
    """PARAM_SET out of range / NaN / inf / of the wrong type: PARAM_VALUE echoes the old value, nothing changes."""
    proc, client, gcs = flying
    before = state(client, gcs)
    name, wire, ptype = BAD_PARAMS[case]
    echo = client.param_set(name, wire, ptype)
    old = before["params"][name]
    got = wire_to_int32(echo.param_value) if echo.param_type == PARAM_INT32 else round(echo.param_value, 5)
    assert got == old
    assert state(client, gcs) == before


def _at(item: WireItem, **changes) -> WireItem:
    fields = {name: getattr(item, name) for name in WireItem.__dataclass_fields__}
    return WireItem(**(fields | changes))


BAD_MISSIONS = {
    "latitude beyond the pole": ([waypoint(0, 0, 5), _at(waypoint(10, 0, 5), x=950_000_000)], INVALID_PARAM5_X),
    "longitude beyond 180": ([waypoint(0, 0, 5), _at(waypoint(10, 0, 5), y=1_900_000_000)], INVALID_PARAM6_Y),
    "waypoint 1000 km away": ([waypoint(0, 0, 5), waypoint(1_000_000, 0, 5)], INVALID_PARAM5_X),
    "nan altitude": ([waypoint(0, 0, 5), _at(waypoint(10, 0, 5), z=NAN)], 12),  # MAV_MISSION_INVALID_PARAM7
    "unsupported command": ([waypoint(0, 0, 5), _at(waypoint(10, 0, 5), command=31000)], 3),  # UNSUPPORTED
}


@pytest.mark.parametrize("case", list(BAD_MISSIONS))
def test_impossible_mission_items_are_refused_and_the_old_mission_stays(flying, case):
    """An upload with an impossible item ends with that item's MAV_MISSION_RESULT; the old mission stays."""
    proc, client, gcs = flying
    before = state(client, gcs)
    items, result = BAD_MISSIONS[case]
    assert gcs.upload(items).ack.type == result
    after = state(client, gcs)
    assert after == before and after["mission"] == keys(MISSION)


BAD_COMMANDS = {
    "arm with param1 2": (D.MAV_CMD_COMPONENT_ARM_DISARM, (2,), D.MAV_RESULT_DENIED),
    "arm with nan": (D.MAV_CMD_COMPONENT_ARM_DISARM, (NAN,), D.MAV_RESULT_DENIED),
    "speed nan": (D.MAV_CMD_DO_CHANGE_SPEED, (1, NAN, -1), D.MAV_RESULT_DENIED),
    "speed -inf": (D.MAV_CMD_DO_CHANGE_SPEED, (1, -INF, -1), D.MAV_RESULT_DENIED),
    "mode unknown main": (D.MAV_CMD_DO_SET_MODE, (D.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 99, 0), None),
    "mode nan": (D.MAV_CMD_DO_SET_MODE, (D.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, NAN, 0), None),
    "interval nan": (D.MAV_CMD_SET_MESSAGE_INTERVAL, (30, NAN), None),
    "request unknown message": (D.MAV_CMD_REQUEST_MESSAGE, (987654,), None),
    "unknown command": (45678, (), D.MAV_RESULT_UNSUPPORTED),
    "orbit radius below PX4's 1 m": (D.MAV_CMD_DO_ORBIT, (0.5, 1, 0, 0, NAN, NAN, NAN), D.MAV_RESULT_DENIED),
    "orbit radius above MC_ORBIT_RAD_MAX": (D.MAV_CMD_DO_ORBIT, (2e4, 1, 0, 0, NAN, NAN, NAN), D.MAV_RESULT_DENIED),
    "orbit radius inf": (D.MAV_CMD_DO_ORBIT, (INF, 1, 0, 0, NAN, NAN, NAN), D.MAV_RESULT_DENIED),
    "orbit velocity 50 m/s": (D.MAV_CMD_DO_ORBIT, (5, 50, 0, 0, NAN, NAN, NAN), D.MAV_RESULT_DENIED),
    "orbit velocity -inf": (D.MAV_CMD_DO_ORBIT, (5, -INF, 0, 0, NAN, NAN, NAN), D.MAV_RESULT_DENIED),
    "orbit yaw behaviour 9": (D.MAV_CMD_DO_ORBIT, (5, 1, 9, 0, NAN, NAN, NAN), D.MAV_RESULT_DENIED),
    "orbit centre beyond the pole": (D.MAV_CMD_DO_ORBIT, (5, 1, 0, 0, 95.0, 8.5, NAN), D.MAV_RESULT_DENIED),
    "orbit centre altitude inf": (D.MAV_CMD_DO_ORBIT, (5, 1, 0, 0, NAN, NAN, INF), D.MAV_RESULT_DENIED),
    "set home without a position": (D.MAV_CMD_DO_SET_HOME, (0, 0, 0, 0, NAN, NAN, NAN), D.MAV_RESULT_DENIED),
    "set home beyond 180 deg": (D.MAV_CMD_DO_SET_HOME, (0, 0, 0, 0, 47.0, 190.0, 500.0), D.MAV_RESULT_DENIED),
    "set home param1 inf": (D.MAV_CMD_DO_SET_HOME, (INF, 0, 0, 0, 47.0, 8.5, 500.0), D.MAV_RESULT_DENIED),
    "termination nan": (D.MAV_CMD_DO_FLIGHTTERMINATION, (NAN,), D.MAV_RESULT_DENIED),
    "reboot while armed": (D.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, (1,), D.MAV_RESULT_DENIED),
    "shutdown while armed": (D.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, (2,), D.MAV_RESULT_DENIED),
    "reboot nan": (D.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, (NAN,), D.MAV_RESULT_DENIED),
    "reboot to bootloader": (D.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, (3,), D.MAV_RESULT_UNSUPPORTED),
    "reposition by COMMAND_LONG": (D.MAV_CMD_DO_REPOSITION, (-1, 1, 0, 0, 47.4, 8.5, 500), D.MAV_RESULT_UNSUPPORTED),
}
#: A latitude / longitude (degrees * 1e7) beyond the pole and beyond 180 deg, and "unset" (COMMAND_INT's INT32_MAX).
LAT_BEYOND_POLE_E7 = 950_000_000
LON_BEYOND_180_E7 = 1_900_000_000
UNSET_E7 = 2**31 - 1
HOME_E7 = (473977420, 85455940)
REL = D.MAV_FRAME_GLOBAL_RELATIVE_ALT
BAD_INT_COMMANDS = {
    "reposition latitude beyond the pole": (D.MAV_CMD_DO_REPOSITION, REL, (-1, 1, 0, NAN),
                                            (LAT_BEYOND_POLE_E7, HOME_E7[1], 5.0), D.MAV_RESULT_DENIED),
    "reposition longitude beyond 180": (D.MAV_CMD_DO_REPOSITION, D.MAV_FRAME_GLOBAL_INT, (-1, 1, 0, NAN),
                                        (HOME_E7[0], LON_BEYOND_180_E7, 500.0), D.MAV_RESULT_DENIED),
    "reposition only the latitude": (D.MAV_CMD_DO_REPOSITION, REL, (-1, 1, 0, NAN), (HOME_E7[0], UNSET_E7, 5.0),
                                     D.MAV_RESULT_DENIED),
    "reposition altitude inf": (D.MAV_CMD_DO_REPOSITION, REL, (-1, 1, 0, NAN), (*HOME_E7, INF), D.MAV_RESULT_DENIED),
    "reposition below the ground": (D.MAV_CMD_DO_REPOSITION, REL, (-1, 1, 0, NAN), (*HOME_E7, -20.0),
                                    D.MAV_RESULT_DENIED),
    "reposition yaw inf": (D.MAV_CMD_DO_REPOSITION, REL, (-1, 1, 0, INF), (*HOME_E7, 5.0), D.MAV_RESULT_DENIED),
    "reposition speed inf": (D.MAV_CMD_DO_REPOSITION, REL, (INF, 1, 0, NAN), (*HOME_E7, 5.0), D.MAV_RESULT_DENIED),
    "reposition terrain frame": (D.MAV_CMD_DO_REPOSITION, D.MAV_FRAME_GLOBAL_TERRAIN_ALT, (-1, 1, 0, NAN),
                                 (*HOME_E7, 5.0), D.MAV_RESULT_UNSUPPORTED),
    "reposition 1000 km away": (D.MAV_CMD_DO_REPOSITION, REL, (-1, 1, 0, NAN), (HOME_E7[0] + 90_000_000,
                                                                                 HOME_E7[1], 5.0), D.MAV_RESULT_DENIED),
    "orbit centre beyond the pole": (D.MAV_CMD_DO_ORBIT, D.MAV_FRAME_GLOBAL, (5, 1, 0, NAN),
                                     (LAT_BEYOND_POLE_E7, HOME_E7[1], NAN), D.MAV_RESULT_DENIED),
    "orbit radius 0": (D.MAV_CMD_DO_ORBIT, D.MAV_FRAME_GLOBAL, (0, 1, 0, NAN), (*HOME_E7, NAN), D.MAV_RESULT_DENIED),
    "set home longitude beyond 180": (D.MAV_CMD_DO_SET_HOME, D.MAV_FRAME_GLOBAL, (0, 0, 0, NAN),
                                      (HOME_E7[0], LON_BEYOND_180_E7, 490.0), D.MAV_RESULT_DENIED),
    "set home unset position": (D.MAV_CMD_DO_SET_HOME, D.MAV_FRAME_GLOBAL, (0, 0, 0, NAN), (UNSET_E7, UNSET_E7, 490.0),
                                D.MAV_RESULT_DENIED),
}


@pytest.mark.parametrize("case", list(BAD_COMMANDS))
def test_commands_with_bad_parameters_are_refused(flying, case):
    """COMMAND_LONG with meaningless parameters: a refusing COMMAND_ACK (DENIED / UNSUPPORTED / FAILED), no
    change."""
    proc, client, gcs = flying
    before = state(client, gcs)
    command, params, result = BAD_COMMANDS[case]
    ack = client.command(command, *params)
    if result is None:
        assert ack.result not in (D.MAV_RESULT_ACCEPTED, D.MAV_RESULT_IN_PROGRESS), ack
    else:
        assert ack.result == result, ack
    assert state(client, gcs) == before


@pytest.mark.parametrize("case", list(BAD_INT_COMMANDS))
def test_int_commands_with_bad_coordinates_are_refused(flying, case):
    """GIVEN the flying vehicle WHEN a COMMAND_INT (reposition, orbit, set home) carries a latitude / longitude out
    of range, half a position, a non-finite or underground altitude, a non-finite speed / yaw or a terrain frame
    THEN the ACK refuses it (DENIED; the terrain frame UNSUPPORTED) and nothing changes (mode, setpoint, home)."""
    proc, client, gcs = flying
    before = state(client, gcs)
    command, frame, params, xyz, result = BAD_INT_COMMANDS[case]
    client.drain()
    client.command_int(command, frame, *params, *xyz)
    assert client.ack(command).result == result
    assert state(client, gcs) == before


def _global_setpoint(client, mask, frame=D.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, lat_lon_e7=HOME_E7, alt_m=5.0,
                     vel=(0, 0, 0), acc=(0, 0, 0), yaw=0.0, yaw_rate=0.0, target_system=VEHICLE_SYSID):
    for _ in range(20):  # a stream, as offboard control sends it
        client.mav.set_position_target_global_int_send(0, target_system, VEHICLE_COMPID, frame, mask, *lat_lon_e7,
                                                       alt_m, *vel, *acc, yaw, yaw_rate)


BAD_GLOBAL_SETPOINTS = {
    "latitude beyond the pole": dict(mask=POS_ONLY, lat_lon_e7=(LAT_BEYOND_POLE_E7, HOME_E7[1])),
    "longitude beyond 180": dict(mask=POS_ONLY, lat_lon_e7=(HOME_E7[0], -LON_BEYOND_180_E7)),
    "unset latitude": dict(mask=POS_ONLY, lat_lon_e7=(UNSET_E7, HOME_E7[1])),
    "nan altitude": dict(mask=POS_ONLY, alt_m=NAN),
    "altitude below the ground": dict(mask=POS_ONLY, alt_m=-50.0),
    "inf velocity": dict(mask=VEL_ONLY, vel=(INF, 0, 0)),
    "nan acceleration": dict(mask=ACC_ONLY, acc=(0, NAN, 0)),
    "terrain frame": dict(mask=POS_ONLY, frame=D.MAV_FRAME_GLOBAL_TERRAIN_ALT),
    "terrain int frame": dict(mask=POS_ONLY, frame=D.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT),
    "local frame": dict(mask=POS_ONLY, frame=D.MAV_FRAME_LOCAL_NED),
    "for another system": dict(mask=POS_ONLY, alt_m=8.0, target_system=42),
}


@pytest.mark.parametrize("case", list(BAD_GLOBAL_SETPOINTS))
def test_bad_global_setpoints_are_dropped(flying, case):
    """GIVEN the flying vehicle WHEN SET_POSITION_TARGET_GLOBAL_INT streams an impossible latitude / longitude,
    a non-finite or underground altitude, a non-finite velocity / acceleration, a terrain or non-global frame, or
    another system THEN it is dropped: OFFBOARD cannot be entered on it and nothing changes."""
    proc, client, gcs = flying
    before = state(client, gcs)
    _global_setpoint(client, **BAD_GLOBAL_SETPOINTS[case])
    _offboard_refused(client)
    assert state(client, gcs) == before


def test_messages_for_another_system_change_nothing(flying):
    """Disarm, land, PARAM_SET and a mission upload addressed to system 42: no answer, nothing changes."""
    proc, client, gcs = flying
    before = state(client, gcs)
    wrong_before = proc.counters()["server"]["wrong_target"]
    client.drain()
    client.mav.command_long_send(42, VEHICLE_COMPID, D.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0)
    client.mav.command_long_send(42, VEHICLE_COMPID, D.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0)
    client.mav.param_set_send(42, VEHICLE_COMPID, b"MPC_XY_CRUISE", 9.0, PARAM_REAL32)
    client.mav.mission_clear_all_send(42, VEHICLE_COMPID, 0)
    answers = [m for m in client.messages(1.0) if m.get_type() in ("COMMAND_ACK", "PARAM_VALUE", "MISSION_ACK")]
    assert answers == []
    assert state(client, gcs) == before
    assert proc.counters()["server"]["wrong_target"] >= wrong_before + 4
    assert before["mode"] == MODES["AUTO.LOITER"] and before["armed"]
