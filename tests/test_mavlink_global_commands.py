"""Issue 15 over pymavlink against a real `flightstack run`: the global frames of DO_REPOSITION and of
SET_POSITION_TARGET_GLOBAL_INT, DO_ORBIT's HEARTBEAT mode and ORBIT_EXECUTION_STATUS, DO_SET_HOME on every link,
flight termination, reboot and shutdown.

Positions are checked on LOCAL_POSITION_NED (north, east, down from the boot point, which is home until a
DO_SET_HOME); targets are built with the client's own small-offset geodesy (`offset_e7`), independent of the
vehicle's projection, and rounded to degrees * 1e7 (~1 cm).
"""

from __future__ import annotations

import math

import pytest
from support.mavclient import (
    HOME,
    MODES,
    MavClient,
    custom_mode,
    free_udp_port,
    mavlink,
    offset_e7,
    running_vehicle,
    takeoff,
    wait_still,
)
from support.vehicle import VehicleProcess

from sitl.params import GRAVITY_M_S2

pytestmark = pytest.mark.timeout(120)

NAN = math.nan
ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
DENIED = mavlink.MAV_RESULT_DENIED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
CHANGE_MODE = mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
UNSET_E7 = 2**31 - 1  # COMMAND_INT's "use the current value"
#: A commanded point is reached when the vehicle rests this close to it (m; degrees * 1e7 round to ~1 cm).
REACHED_M = 0.1
#: MIS_TAKEOFF_ALT's default, the altitude the flights start from (m above home).
TAKEOFF_ALT_M = 2.5
ORBIT_MODE = custom_mode(3, 1)  # PX4: POSCTL / POSCTL_ORBIT
#: SET_POSITION_TARGET_* type_mask: position + yaw (MAVSDK's), velocity + yaw.
MASK_POSITION = 0x9F8
MASK_VELOCITY = 0x9C7
#: Setpoints per burst (offboard needs a fresh one within COM_OF_LOSS_T; the client re-sends while waiting).
SETPOINT_BURST = 5
#: A terminated vehicle reaches the ground within this factor of the free-fall time (drag, I/O tick sampling).
FALL_MARGIN = 1.5


def rest_at(client: MavClient, north_m: float, east_m: float, down_m: float, timeout_s: float = 20.0):
    """The LOCAL_POSITION_NED at rest within REACHED_M of (north, east, down); AssertionError if it never gets there."""
    for _ in range(20):
        msg = wait_still(client, timeout_s=timeout_s)
        if math.dist((msg.x, msg.y, msg.z), (north_m, east_m, down_m)) < REACHED_M:
            return msg
    raise AssertionError(f"not at rest at {(north_m, east_m, down_m)}: last {msg}")


@pytest.fixture(scope="module")
def flying():
    """One vehicle in the air, holding at MIS_TAKEOFF_ALT, shared by the flights of this module."""
    with running_vehicle(speedup=10) as (proc, port):
        client = MavClient(port)
        client.connect()
        takeoff(client)
        yield proc, client
        client.close()


@pytest.mark.parametrize("frame, north_m, east_m, alt_m", [
    (mavlink.MAV_FRAME_GLOBAL, 6.0, 0.0, 4.0),
    (mavlink.MAV_FRAME_GLOBAL_INT, 6.0, 5.0, 5.0),
    (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, 0.0, 5.0, 3.0),
    (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, -4.0, -3.0, 4.5),
])
def test_reposition_in_every_global_frame_flies_there(flying, frame, north_m, east_m, alt_m):
    """GIVEN the vehicle in the air WHEN DO_REPOSITION by COMMAND_INT in frame (alt_m above home: AMSL in the
    plain global frames, relative in the RELATIVE_ALT ones; x / y always degrees * 1e7) with CHANGE_MODE
    THEN ACCEPTED, HEARTBEAT Hold, and the vehicle comes to rest at the point."""
    _proc, c = flying
    lat, lon = offset_e7(north_m, east_m)
    relative = frame in (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
    c.drain()
    c.command_int(mavlink.MAV_CMD_DO_REPOSITION, frame, -1, CHANGE_MODE, 0, NAN, lat, lon,
                  alt_m if relative else HOME[2] + alt_m)
    assert c.ack(mavlink.MAV_CMD_DO_REPOSITION).result == ACCEPTED
    assert c.heartbeat_msg().custom_mode == MODES["AUTO.LOITER"]
    rest_at(c, north_m, east_m, -alt_m)


def test_reposition_terrain_frames_are_unsupported(flying):
    """GIVEN the vehicle in the air WHEN DO_REPOSITION in GLOBAL_TERRAIN_ALT and its _INT twin THEN UNSUPPORTED
    (no terrain estimate in the simulation, as PX4 without one) and the vehicle stays where it rests."""
    _proc, c = flying
    here = wait_still(c)
    lat, lon = offset_e7(here.x + 5.0, here.y)
    for frame in (mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT):
        c.drain()
        c.command_int(mavlink.MAV_CMD_DO_REPOSITION, frame, -1, CHANGE_MODE, 0, NAN, lat, lon, 3.0)
        assert c.ack(mavlink.MAV_CMD_DO_REPOSITION).result == UNSUPPORTED
    rest_at(c, here.x, here.y, here.z)


def test_reposition_unset_fields_keep_the_position_and_speed_is_obeyed(flying):
    """GIVEN the vehicle resting in the air WHEN DO_REPOSITION with lat / lon INT32_MAX and a new altitude, then
    one with ground speed 1.5 m/s to a point 8 m east and NaN altitude THEN the first changes only the altitude;
    the second flies there at the altitude it had, never faster than 1.5 m/s (+5 %) horizontally."""
    _proc, c = flying
    here = wait_still(c)
    c.drain()
    c.command_int(mavlink.MAV_CMD_DO_REPOSITION, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, -1, CHANGE_MODE, 0, NAN,
                  UNSET_E7, UNSET_E7, 3.5)
    assert c.ack(mavlink.MAV_CMD_DO_REPOSITION).result == ACCEPTED
    rest_at(c, here.x, here.y, -3.5)
    speed_m_s = 1.5
    lat, lon = offset_e7(here.x, here.y + 8.0)
    c.drain()
    c.command_int(mavlink.MAV_CMD_DO_REPOSITION, mavlink.MAV_FRAME_GLOBAL_INT, speed_m_s, CHANGE_MODE, 0, NAN, lat,
                  lon, NAN)
    assert c.ack(mavlink.MAV_CMD_DO_REPOSITION).result == ACCEPTED
    track = c.collect(["LOCAL_POSITION_NED"], 8.0)["LOCAL_POSITION_NED"]
    fastest = max(math.hypot(m.vx, m.vy) for m in track)
    assert speed_m_s * 0.8 < fastest <= speed_m_s * 1.05
    rest_at(c, here.x, here.y + 8.0, -3.5)


def test_orbit_reports_px4s_orbit_mode_and_its_execution_status(flying):
    """GIVEN the vehicle resting in the air WHEN DO_ORBIT (COMMAND_INT, radius -3 m: counter-clockwise, 1.5 m/s,
    centre 3 m north of the vehicle, altitude NaN: the current one) THEN ACCEPTED, HEARTBEAT custom_mode is
    POSCTL / POSCTL_ORBIT, ORBIT_EXECUTION_STATUS comes at ~2 Hz with radius -3 and the centre, the vehicle circles
    counter-clockwise seen from above at 3 m (+-10 %); after Hold the status stops."""
    _proc, c = flying
    here = wait_still(c)
    lat, lon = offset_e7(here.x + 3.0, here.y)
    c.drain()
    c.command_int(mavlink.MAV_CMD_DO_ORBIT, mavlink.MAV_FRAME_GLOBAL, -3.0, 1.5, 0, NAN, lat, lon, NAN)
    assert c.ack(mavlink.MAV_CMD_DO_ORBIT).result == ACCEPTED
    c.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == ORBIT_MODE, 5.0, "HEARTBEAT in Orbit")
    got = c.collect(["ORBIT_EXECUTION_STATUS", "LOCAL_POSITION_NED"], 10.0)
    status = got["ORBIT_EXECUTION_STATUS"]
    assert 15 <= len(status) <= 25  # 2 Hz over 10 s of vehicle time
    last = status[-1]
    assert last.radius == pytest.approx(-3.0)
    assert last.frame == mavlink.MAV_FRAME_GLOBAL
    assert (last.x, last.y) == pytest.approx((lat, lon), abs=2)
    assert last.z == pytest.approx(HOME[2] - here.z, abs=0.05)
    track = got["LOCAL_POSITION_NED"][len(got["LOCAL_POSITION_NED"]) // 2:]  # on the circle by then
    centre = (here.x + 3.0, here.y)
    assert all(abs(math.hypot(m.x - centre[0], m.y - centre[1]) - 3.0) < 0.3 for m in track)
    # counter-clockwise from above in NED: the bearing (from north towards east) decreases
    bearings = [math.atan2(m.y - centre[1], m.x - centre[0]) for m in track]
    turns = [math.remainder(b - a, 2 * math.pi) for a, b in zip(bearings, bearings[1:], strict=False)]
    assert sum(turns) < -1.0
    assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 3).result == ACCEPTED
    c.wait_mode("AUTO.LOITER", 5.0)
    after = c.collect(["ORBIT_EXECUTION_STATUS"], 2.0)["ORBIT_EXECUTION_STATUS"]
    assert after == []
    wait_still(c)


@pytest.mark.parametrize("frame, alt_ref", [
    (mavlink.MAV_FRAME_GLOBAL, "amsl"),
    (mavlink.MAV_FRAME_GLOBAL_INT, "amsl"),
    (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, "home"),
    (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, "home"),
])
def test_offboard_global_setpoints_in_every_frame(flying, frame, alt_ref):
    """GIVEN the vehicle in the air WHEN SET_POSITION_TARGET_GLOBAL_INT position setpoints stream in frame (alt
    AMSL or above home), OFFBOARD is set, then velocity-only setpoints (north 1 m/s) THEN the vehicle rests at the
    point, then moves north at 1 m/s; Hold afterwards."""
    _proc, c = flying
    here = wait_still(c)
    north_m, east_m, alt_m = here.x - 3.0, here.y + 2.0, 4.0
    lat, lon = offset_e7(north_m, east_m)
    alt = HOME[2] + alt_m if alt_ref == "amsl" else alt_m

    def send(mask: int, vn: float = 0.0) -> None:
        for _ in range(SETPOINT_BURST):
            c.mav.set_position_target_global_int_send(0, 1, 1, frame, mask, lat, lon, alt, vn, 0, 0, 0, 0, 0, 0, 0)

    send(MASK_POSITION)
    assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0).result == ACCEPTED
    modes = []
    for _ in range(40):  # keep the stream alive (0.25 s of vehicle time per burst) until it rests at the point
        send(MASK_POSITION)
        got = c.collect(["LOCAL_POSITION_NED", "HEARTBEAT"], 0.25)
        modes += [m.custom_mode for m in got["HEARTBEAT"]]
        msg = got["LOCAL_POSITION_NED"][-1]
        if math.dist((msg.x, msg.y, msg.z), (north_m, east_m, -alt_m)) < REACHED_M and math.hypot(
                msg.vx, msg.vy, msg.vz) < 0.05:
            break
    else:
        raise AssertionError(f"offboard global setpoint not reached: {msg}")
    assert modes and set(modes) == {MODES["OFFBOARD"]}
    speeds = []
    for _ in range(12):
        send(MASK_VELOCITY, 1.0)
        speeds += [m.vx for m in c.collect(["LOCAL_POSITION_NED"], 0.25)["LOCAL_POSITION_NED"]]
    assert speeds[-1] == pytest.approx(1.0, abs=0.1)
    assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 3).result == ACCEPTED
    wait_still(c)


def test_set_home_moves_home_position_on_every_link():
    """GIVEN a vehicle on the ground with two links (GCS and a second one)
    WHEN DO_SET_HOME by COMMAND_INT (GLOBAL_INT: 20 m north, 10 m east, 495 m AMSL) is sent on the first
    THEN ACCEPTED, and both links get a HOME_POSITION with the new point (x, y, z in the local frame) within 0.5 s
    of vehicle time (PX4 publishes it when home changes), while GPS_GLOBAL_ORIGIN stays the boot point; param1 1
    puts home back at the vehicle."""
    port_a, port_b = free_udp_port(), free_udp_port()
    with VehicleProcess("--speedup", "10", "--mavlink", f"udpin:127.0.0.1:{port_a}", "--mavlink",
                        f"udpin:127.0.0.1:{port_b}") as _proc:
        a, b = MavClient(port_a), MavClient(port_b, source_system=254)
        try:
            a.connect()
            b.connect()
            a.wait_ready()
            lat, lon = offset_e7(20.0, 10.0)
            a.drain()
            b.drain()
            a.command_int(mavlink.MAV_CMD_DO_SET_HOME, mavlink.MAV_FRAME_GLOBAL_INT, 0, 0, 0, NAN, lat, lon, 495.0)
            assert a.ack(mavlink.MAV_CMD_DO_SET_HOME).result == ACCEPTED
            for client in (a, b):
                home = client.wait(lambda m: m.get_type() == "HOME_POSITION" and m.latitude == lat, 5.0,
                                   "HOME_POSITION at the new home")
                assert (home.longitude, home.altitude) == (lon, 495_000)
                assert (home.x, home.y, home.z) == pytest.approx((20.0, 10.0, -7.0), abs=0.02)
            origin = a.wait("GPS_GLOBAL_ORIGIN", 5.0)
            assert (origin.latitude, origin.longitude) == offset_e7(0.0, 0.0)
            assert a.command(mavlink.MAV_CMD_DO_SET_HOME, 1, 0, 0, 0, 0, 0, 0).result == ACCEPTED
            home = a.wait(lambda m: m.get_type() == "HOME_POSITION" and m.latitude != lat, 5.0, "home back")
            assert (home.latitude, home.longitude) == offset_e7(0.0, 0.0)
        finally:
            a.close()
            b.close()


def test_flight_termination_drops_the_vehicle_until_a_reboot():
    """GIVEN a vehicle in the air
    WHEN DO_FLIGHTTERMINATION param1 1, then ARM, then PREFLIGHT_REBOOT_SHUTDOWN param1 1, then ARM after the fix
    THEN termination is ACCEPTED: HEARTBEAT system_status FLIGHT_TERMINATION, disarmed, the vehicle falls to the
    ground; ARM is refused; the reboot is ACCEPTED (disarmed now), the vehicle's clock restarts, HEARTBEAT is
    STANDBY again and, after the new GPS fix, ARM is ACCEPTED."""
    with running_vehicle(speedup=10) as (_proc, port):
        c = MavClient(port)
        try:
            c.connect()
            takeoff(c)
            assert c.command(mavlink.MAV_CMD_DO_FLIGHTTERMINATION, 1).result == ACCEPTED
            terminated_ms = c.wait(lambda m: m.sim_ms is not None, 5.0, "a time stamp").sim_ms
            hb = c.wait(lambda m: m.get_type() == "HEARTBEAT"
                        and m.system_status == mavlink.MAV_STATE_FLIGHT_TERMINATION, 5.0, "termination state")
            assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
            ground = c.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.z > -0.05, 10.0, "on the ground")
            # motors off: it falls about as fast as free fall (drag is small), far faster than a landing
            free_fall_ms = 1000.0 * math.sqrt(2 * TAKEOFF_ALT_M / GRAVITY_M_S2)
            assert ground.time_boot_ms - terminated_ms < FALL_MARGIN * free_fall_ms
            assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result != ACCEPTED
            before_ms = c.wait_sim(0.1)
            assert c.command(mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1).result == ACCEPTED
            restarted = c.wait(lambda m: m.sim_ms is not None and m.sim_ms < before_ms - 1000, 10.0,
                               "the clock restarted")
            assert restarted.sim_ms < before_ms
            hb = c.heartbeat_msg()
            assert hb.system_status == mavlink.MAV_STATE_STANDBY and hb.custom_mode == MODES["AUTO.LOITER"]
            c.wait_ready()
            assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED
        finally:
            c.close()


def test_shutdown_ends_the_process_after_its_ack():
    """GIVEN a vehicle on the ground WHEN PREFLIGHT_REBOOT_SHUTDOWN param1 2 (shutdown) THEN ACCEPTED, and the
    process ends by itself with exit code 0 (PX4 SITL's shutdown ends its process)."""
    with running_vehicle(speedup=10) as (proc, port):
        c = MavClient(port)
        try:
            c.connect()
            assert c.command(mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 2).result == ACCEPTED
            assert proc.proc.wait(timeout=10) == 0
        finally:
            c.close()
