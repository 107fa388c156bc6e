"""Loopback protocol tests against a real `flightstack run`: commands, COMMAND_ACK and flight modes.

Arm / disarm (400, force 21196), NAV_TAKEOFF (22, NaN params -> MIS_TAKEOFF_ALT), NAV_LAND (21, then the
disarm after COM_DISARM_LAND), RTL (20), DO_SET_MODE (176) and the SET_MODE message, MISSION_START (300),
DO_REPOSITION by COMMAND_INT, DO_CHANGE_SPEED (178), unknown commands, ACK addressing, and retransmitted
commands. Tests on the ground share one vehicle and leave it disarmed in Hold; every flight gets its own.
"""

from __future__ import annotations

import math

import pytest
from support.mavclient import (
    GCS_COMPID,
    GCS_SYSID,
    HOME,
    MODES,
    MavClient,
    mavlink,
    mode_name,
    reposition,
    running_vehicle,
    set_interval,
    takeoff,
    vehicle_and_client,
)

pytestmark = pytest.mark.timeout(90)

ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
TAKEOFF = mavlink.MAV_CMD_NAV_TAKEOFF
SET_MODE = mavlink.MAV_CMD_DO_SET_MODE
ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
DENIED = mavlink.MAV_RESULT_DENIED
ARMED_FLAG = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
NAN = math.nan
HEARTBEAT_ID = mavlink.MAVLINK_MSG_ID_HEARTBEAT


@pytest.fixture(scope="module")
def ground():
    """A vehicle on the ground shared by the tests that do not fly; each leaves it disarmed in Hold."""
    with running_vehicle(speedup=10) as (_proc, port):
        client = MavClient(port)
        client.connect()
        client.wait_ready()  # GPS fix, home set: arming allowed
        yield client
        client.close()


@pytest.fixture
def gcs(ground):
    yield ground
    ground.command(ARM, 0)
    ground.command(SET_MODE, 1, 4, 3)
    hb = ground.heartbeat_msg()
    assert not hb.base_mode & ARMED_FLAG and hb.custom_mode == MODES["AUTO.LOITER"], "test left the vehicle dirty"


def acked_to(ack, sysid: int = GCS_SYSID, compid: int = GCS_COMPID) -> bool:
    return (ack.target_system, ack.target_component) == (sysid, compid)


def test_arm_and_disarm(gcs):
    """ARM (400, param1 1) on the ground is ACCEPTED with an ACK addressed to (255, 190); the next HEARTBEATs
    show SAFETY_ARMED and system_status ACTIVE and a STATUSTEXT says "Armed"; DISARM (param1 0) is ACCEPTED
    and HEARTBEAT goes back to disarmed and STANDBY."""
    ack = gcs.command(ARM, 1)
    assert ack.result == ACCEPTED and acked_to(ack), ack
    text = gcs.wait(lambda m: m.get_type() == "STATUSTEXT" and "Armed" in m.text, 3.0, "STATUSTEXT Armed")
    assert text.severity >= mavlink.MAV_SEVERITY_WARNING
    hb = gcs.wait_armed(True, 3.0)
    assert hb.system_status == mavlink.MAV_STATE_ACTIVE
    ack = gcs.command(ARM, 0)
    assert ack.result == ACCEPTED and acked_to(ack), ack
    hb = gcs.wait_armed(False, 3.0)
    assert hb.system_status == mavlink.MAV_STATE_STANDBY


@pytest.mark.parametrize("param1", [0.5, 2.0, NAN])
def test_arm_with_a_meaningless_param1_is_denied(gcs, param1):
    """ARM with param1 other than 0 or 1 (0.5, 2, NaN) is DENIED and leaves the vehicle disarmed."""
    ack = gcs.command(ARM, param1)
    assert ack.result == DENIED, ack
    assert not gcs.heartbeat_msg().base_mode & ARMED_FLAG


def test_unknown_command_is_unsupported(gcs):
    """A command id the vehicle does not know (MAV_CMD_USER_1, 31010) is answered UNSUPPORTED, addressed to
    the sender."""
    ack = gcs.command(mavlink.MAV_CMD_USER_1, 1, 2, 3)
    assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED and acked_to(ack), ack


def test_ack_goes_to_the_sender_only(gcs):
    """With two GCSs connected, a command from (245, 190) is ACKed to (245, 190) at its own address; the
    other GCS (255, 190) receives no COMMAND_ACK for it."""
    other = MavClient(gcs.addr[1], source_system=245, source_component=190)
    try:
        other.connect()
        gcs.drain()
        ack = other.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
        assert ack.result == ACCEPTED and acked_to(ack, 245, 190), ack
    finally:
        other.close()
    for msg in gcs.messages(0.3):
        assert msg.get_type() != "COMMAND_ACK", f"the other GCS got {msg}"


def test_takeoff_is_denied_while_disarmed(gcs):
    """NAV_TAKEOFF on a disarmed vehicle is DENIED and the mode stays Hold."""
    ack = gcs.command(TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN, NAN)
    assert ack.result == DENIED, ack
    assert gcs.heartbeat_msg().custom_mode == MODES["AUTO.LOITER"]


def test_mission_start_without_a_mission_is_refused(gcs):
    """MISSION_START (300) with no mission uploaded is refused (DENIED or TEMPORARILY_REJECTED, not
    ACCEPTED and not UNSUPPORTED) and the mode stays Hold."""
    ack = gcs.command(mavlink.MAV_CMD_MISSION_START, 0, 0)
    assert ack.result in (DENIED, mavlink.MAV_RESULT_TEMPORARILY_REJECTED), ack
    assert gcs.heartbeat_msg().custom_mode == MODES["AUTO.LOITER"]


@pytest.mark.parametrize("params", [
    (1, 6, 0),  # OFFBOARD without setpoints
    (0, 3, 0),  # custom-mode bit clear
    (1, 4, 4),  # AUTO.MISSION without a mission
    (NAN, 3, 0),
    (1, NAN, 0),
], ids=["offboard-without-setpoints", "no-custom-bit", "mission-without-mission", "nan-base", "nan-main"])
def test_do_set_mode_refusals(gcs, params):
    """DO_SET_MODE that cannot be honoured (OFFBOARD with no setpoints, custom-mode bit 0 clear, a mission
    mode without a mission, NaN fields) is not ACCEPTED and the next HEARTBEAT still shows Hold."""
    ack = gcs.command(SET_MODE, *params)
    assert ack.result != ACCEPTED, ack
    assert gcs.heartbeat_msg().custom_mode == MODES["AUTO.LOITER"]


def test_do_set_mode_switches_position_and_hold(gcs):
    """DO_SET_MODE with param1 = pymavlink-style base mode (bit 0 set among others) main 3 gives POSCTL in
    HEARTBEAT (with MANUAL_INPUT, without AUTO); main 4 sub 3 gives AUTO.LOITER back. Both ACCEPTED."""
    base = (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
            | mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED)
    assert gcs.command(SET_MODE, base, 3, 0).result == ACCEPTED
    hb = gcs.wait_mode("POSCTL", 3.0)
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_AUTO_ENABLED
    assert gcs.command(SET_MODE, 1, 4, 3).result == ACCEPTED
    gcs.wait_mode("AUTO.LOITER", 3.0)


def test_set_mode_message_shows_in_the_next_heartbeat(gcs):
    """The SET_MODE message (QGroundControl's way, no ACK) with CUSTOM_MODE_ENABLED and custom_mode POSCTL
    shows in HEARTBEAT no later than the second one after it (the first may already be on its way); a
    SET_MODE without the custom-mode flag changes nothing."""
    set_interval(gcs, HEARTBEAT_ID, 100_000)  # 10 Hz, so "next" is close in time
    try:
        gcs.drain()
        gcs.mav.set_mode_send(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MODES["POSCTL"])
        beats = [gcs.heartbeat_msg() for _ in range(2)]
        assert beats[-1].custom_mode == MODES["POSCTL"], [mode_name(b.custom_mode) for b in beats]
        gcs.mav.set_mode_send(1, 0, MODES["AUTO.LOITER"])
        beats = [gcs.heartbeat_msg() for _ in range(4)]
        assert all(b.custom_mode == MODES["POSCTL"] for b in beats[1:]), [mode_name(b.custom_mode) for b in beats]
    finally:
        set_interval(gcs, HEARTBEAT_ID, 0)


def test_reposition_is_refused_on_the_ground_or_in_a_local_frame(gcs):
    """DO_REPOSITION on the ground (disarmed) is DENIED; in a frame that is not global (LOCAL_NED) it is
    UNSUPPORTED."""
    assert reposition(gcs, 10, 0, 5).result == DENIED
    assert reposition(gcs, 10, 0, 5, frame=mavlink.MAV_FRAME_LOCAL_NED).result == mavlink.MAV_RESULT_UNSUPPORTED


@pytest.mark.parametrize("speed", [NAN, 0.0, -5.0], ids=["nan", "zero", "negative"])
def test_do_change_speed_refusals(gcs, speed):
    """DO_CHANGE_SPEED with a NaN, zero or negative (other than -1, "no change") speed is DENIED."""
    assert gcs.command(mavlink.MAV_CMD_DO_CHANGE_SPEED, 1, speed, -1).result == DENIED


def test_auto_disarm_when_armed_without_takeoff(gcs):
    """Armed on the ground without a takeoff, the vehicle disarms itself COM_DISARM_PRFLT after arming (set to
    3 s; seen within 3.0-3.4 s of sim time with HEARTBEAT at 10 Hz)."""
    gcs.set_param_real("COM_DISARM_PRFLT", 3.0)
    set_interval(gcs, HEARTBEAT_ID, 100_000)
    try:
        assert gcs.command(ARM, 1).result == ACCEPTED
        armed_ms = gcs.wait(lambda m: m.sim_ms is not None, 3.0).sim_ms  # the first time stamp after the ACK
        hb = gcs.wait_armed(False, 5.0)
        delay = (hb.sim_ms - armed_ms) / 1000.0
        assert 3.0 <= delay <= 3.4, f"disarmed {delay:.2f} s after arming"
    finally:
        set_interval(gcs, HEARTBEAT_ID, 0)
        gcs.set_param_real("COM_DISARM_PRFLT", 10.0)


# Regression (was an xfail): BUG: flightstack/mavlink/server.py:MavlinkServer._command keys retransmissions  on
#  (sender, command id) only, so a DISARM with confirmation 1 sent right after an ARM is taken  for the ARM's
#  retransmission: ACKed ACCEPTED and not executed (vehicle stays armed)
def test_higher_confirmation_with_other_params_is_not_a_retransmission(gcs):
    """ARM (400, param1 1, confirmation 0) and then 400 with param1 0 and confirmation 1 (a DISARM whose first
    attempt was lost) is a different command, not a retransmission: it must disarm, or at least not report
    ACCEPTED while the vehicle stays armed."""
    assert gcs.command(ARM, 1).result == ACCEPTED
    ack = gcs.command(ARM, 0, confirmation=1)
    hb = gcs.heartbeat_msg()
    assert not (ack.result == ACCEPTED and hb.base_mode & ARMED_FLAG), "DISARM ACKed ACCEPTED, still armed"


# ----- flights: one vehicle each


def test_takeoff_with_nan_params_climbs_to_mis_takeoff_alt_then_holds():
    """With MIS_TAKEOFF_ALT = 4 m, ARM then NAV_TAKEOFF with every param NaN (MAVSDK's way) are ACCEPTED;
    HEARTBEAT shows AUTO.TAKEOFF, EXTENDED_SYS_STATE TAKEOFF during the climb, then AUTO.LOITER and IN_AIR,
    holding 4 m above home (LOCAL_POSITION_NED z and GLOBAL_POSITION_INT.relative_alt within 0.15 m), armed
    and ACTIVE. In that hover the inner loop's outputs (ACTUATOR_CONTROL_TARGET) are a positive thrust and
    ~zero torques, ATTITUDE_TARGET has a unit quaternion with the vehicle's yaw and a normalised thrust in
    (0.05, 0.95), and POSITION_TARGET_LOCAL_NED is the hover point."""
    with vehicle_and_client(speedup=20) as (_proc, c):
        c.wait_ready()
        c.set_param_real("MIS_TAKEOFF_ALT", 4.0)
        assert c.command(ARM, 1).result == ACCEPTED
        assert c.command(TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN, NAN).result == ACCEPTED
        c.wait_mode("AUTO.TAKEOFF", 3.0)
        c.wait(lambda m: m.get_type() == "EXTENDED_SYS_STATE" and m.landed_state == mavlink.MAV_LANDED_STATE_TAKEOFF,
               3.0, "landed_state TAKEOFF")
        hb = c.wait_mode("AUTO.LOITER", 20.0)
        assert hb.base_mode & ARMED_FLAG and hb.system_status == mavlink.MAV_STATE_ACTIVE
        c.wait(lambda m: m.get_type() == "EXTENDED_SYS_STATE" and m.landed_state == mavlink.MAV_LANDED_STATE_IN_AIR,
               3.0, "landed_state IN_AIR")
        c.wait_sim(1.0)
        lp = c.wait("LOCAL_POSITION_NED", 3.0)
        gp = c.wait("GLOBAL_POSITION_INT", 3.0)
        assert lp.z == pytest.approx(-4.0, abs=0.15) and math.hypot(lp.x, lp.y) < 0.1, lp
        assert gp.relative_alt == pytest.approx(4000, abs=150), gp
        act = c.wait("ACTUATOR_CONTROL_TARGET", 3.0)
        assert act.controls[3] > 0.1 and max(abs(t) for t in act.controls[:3]) < 1e-3, act.controls
        target, att = c.wait("ATTITUDE_TARGET", 3.0), c.wait("ATTITUDE", 3.0)
        w, x, y, z = target.q
        assert math.isclose(w * w + x * x + y * y + z * z, 1.0, abs_tol=1e-4)
        target_yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        assert abs(math.remainder(target_yaw - att.yaw, 2 * math.pi)) < math.radians(1)
        assert 0.05 < target.thrust < 0.95, target.thrust
        pt = c.wait("POSITION_TARGET_LOCAL_NED", 3.0)
        assert math.dist((pt.x, pt.y, pt.z), (0, 0, -4.0)) < 0.05 and max(abs(pt.vx), abs(pt.vy), abs(pt.vz)) < 0.01


# Regression (was an xfail): BUG: flightstack/vehicle.py:Vehicle.step(n) (n = app.IO_TICKS = 10 since  a4bee10)
#  extrapolates the mode reference over a 10-tick chunk, and trajectory.stop_segment (from  HoldMode.on_activation
#  after the takeoff, speed ~1e-3 m/s) is a 0.7 ms quintic (jerk 1.3e4 m/s^3,  snap -3.8e7 m/s^4): thrust dr
def test_takeoff_hands_over_to_hold_smoothly():
    """From the first AUTO.LOITER HEARTBEAT after NAV_TAKEOFF to 2.5 m, for 3 s of sim time, the vehicle stays
    within 0.15 m of the takeoff point (0, 0, -2.5) and slower than 0.5 m/s, and the thrust command
    (ACTUATOR_CONTROL_TARGET controls[3]) never drops below half of its hover value: Takeoff ends in a calm
    Hold."""
    with vehicle_and_client(speedup=20) as (_proc, c):
        c.wait_ready()
        assert c.command(ARM, 1).result == ACCEPTED
        assert c.command(TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN, NAN).result == ACCEPTED
        c.wait_mode("AUTO.LOITER", 20.0)
        got = c.collect(["LOCAL_POSITION_NED", "ACTUATOR_CONTROL_TARGET"], 3.0, drain=False)
        worst = max(got["LOCAL_POSITION_NED"], key=lambda m: math.dist((m.x, m.y, m.z), (0, 0, -2.5)))
        assert math.dist((worst.x, worst.y, worst.z), (0, 0, -2.5)) < 0.15, worst
        fastest = max(math.hypot(m.vx, m.vy, m.vz) for m in got["LOCAL_POSITION_NED"])
        assert fastest < 0.5, f"{fastest:.2f} m/s in Hold"
        thrust = [m.controls[3] for m in got["ACTUATOR_CONTROL_TARGET"]]
        assert min(thrust) > 0.5 * thrust[-1], f"thrust fell to {min(thrust):.3f} N (hover {thrust[-1]:.3f} N)"


def test_takeoff_to_the_altitude_in_param7():
    """NAV_TAKEOFF with param7 = 494 m AMSL (6 m above the 488 m home) climbs to 6 m and holds there."""
    with vehicle_and_client(speedup=20) as (_proc, c):
        c.wait_ready()
        assert c.command(ARM, 1).result == ACCEPTED
        assert c.command(TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN, HOME[2] + 6.0).result == ACCEPTED
        c.wait_mode("AUTO.LOITER", 20.0)
        c.wait_sim(1.0)
        assert c.wait("LOCAL_POSITION_NED", 3.0).z == pytest.approx(-6.0, abs=0.15)


def test_retransmitted_takeoff_runs_once():
    """NAV_TAKEOFF (confirmation 0) then the same command with confirmation 1 (a retransmission): both are
    ACKed ACCEPTED, but it runs once (one "Takeoff to" STATUSTEXT in the next 1 s of sim time); the same
    command sent afresh with confirmation 0 runs again (one more STATUSTEXT)."""
    with vehicle_and_client(speedup=10) as (_proc, c):
        c.wait_ready()
        assert c.command(ARM, 1).result == ACCEPTED

        def send_and_count(confirmations) -> tuple[list[int], int]:
            c.drain()
            for confirmation in confirmations:
                c.command_long(TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN, NAN, confirmation=confirmation)
            got = c.collect(["COMMAND_ACK", "STATUSTEXT"], 1.0, drain=False, head=True)
            results = [m.result for m in got["COMMAND_ACK"] if m.command == TAKEOFF]
            return results, sum("Takeoff to" in m.text for m in got["STATUSTEXT"])

        assert send_and_count((0, 1)) == ([ACCEPTED, ACCEPTED], 1)
        assert send_and_count((0,)) == ([ACCEPTED], 1)


def test_land_then_disarm_after_com_disarm_land():
    """In Hold at 2.5 m, NAV_LAND (21) is ACCEPTED: HEARTBEAT AUTO.LAND, EXTENDED_SYS_STATE LANDING, a descent
    at MPC_LAND_SPEED (0.7 m/s, +-0.1), touchdown, then the vehicle disarms itself COM_DISARM_LAND (set to 3 s)
    after touchdown (seen within 2.8-3.5 s of sim time, HEARTBEAT at 10 Hz)."""
    with vehicle_and_client(speedup=20) as (_proc, c):
        c.set_param_real("COM_DISARM_LAND", 3.0)
        takeoff(c)
        set_interval(c, HEARTBEAT_ID, 100_000)
        assert c.command(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, NAN, NAN, NAN, NAN).result == ACCEPTED
        c.wait_mode("AUTO.LAND", 3.0)
        c.wait(lambda m: m.get_type() == "EXTENDED_SYS_STATE" and m.landed_state == mavlink.MAV_LANDED_STATE_LANDING,
               3.0, "landed_state LANDING")
        max_descent, touchdown_ms = 0.0, None
        for msg in c.messages(20.0):
            if msg.get_type() == "LOCAL_POSITION_NED":
                max_descent = max(max_descent, msg.vz)
                if touchdown_ms is None and msg.z > -0.01 and abs(msg.vz) < 0.2:
                    touchdown_ms = msg.time_boot_ms
            if msg.get_type() == "HEARTBEAT" and not msg.base_mode & ARMED_FLAG:
                disarmed_ms = msg.sim_ms
                break
        else:
            raise AssertionError("never disarmed after landing")
        assert max_descent == pytest.approx(0.7, abs=0.1), f"descent {max_descent} m/s"
        assert touchdown_ms is not None, "no touchdown seen before the disarm"
        delay = (disarmed_ms - touchdown_ms) / 1000.0
        assert 2.8 <= delay <= 3.5, f"disarmed {delay:.2f} s after touchdown"


def test_rtl_climbs_returns_home_and_lands():
    """From Hold 30 m north at 2.5 m, RTL (20) is ACCEPTED: HEARTBEAT AUTO.RTL, a climb to RTL_RETURN_ALT (8 m,
    never more than 8.3 m), the flight home at that altitude, and a landing within 0.5 m of home that ends
    disarmed."""
    with vehicle_and_client(speedup=20) as (_proc, c):
        c.set_param_real("RTL_RETURN_ALT", 8.0)
        takeoff(c)
        assert reposition(c, 30, 0, 2.5).result == ACCEPTED
        c.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED" and abs(m.x - 30) < 0.2 and abs(m.vx) < 0.05, 10.0,
               "arrival 30 m north")
        assert c.command(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH).result == ACCEPTED
        c.wait_mode("AUTO.RTL", 3.0)
        top, over_home_alt, last = 0.0, None, None
        for msg in c.messages(30.0):
            if msg.get_type() == "LOCAL_POSITION_NED":
                last = msg
                top = max(top, -msg.z)
                if over_home_alt is None and math.hypot(msg.x, msg.y) < 0.5:
                    over_home_alt = -msg.z
            if msg.get_type() == "HEARTBEAT" and not msg.base_mode & ARMED_FLAG:
                break
        else:
            raise AssertionError("RTL did not end disarmed")
        assert 7.7 <= top <= 8.3, f"climbed to {top:.2f} m"
        assert over_home_alt is not None and over_home_alt > 7.0, f"reached home at {over_home_alt} m"
        assert math.hypot(last.x, last.y) < 0.5 and last.z > -0.05, last


def test_reposition_in_global_int_flies_there_and_holds():
    """DO_REPOSITION by COMMAND_INT in GLOBAL_INT (AMSL altitude) to 20 m north, 10 m east, 5 m above home is
    ACCEPTED with the mode Hold; the vehicle arrives (LOCAL_POSITION_NED within 0.3 m, GLOBAL_POSITION_INT
    within 0.5 m of the target's lat/lon) and stays there."""
    with vehicle_and_client(speedup=20) as (_proc, c):
        takeoff(c)
        ack = reposition(c, 20, 10, 5, frame=mavlink.MAV_FRAME_GLOBAL_INT)
        assert ack.result == ACCEPTED and acked_to(ack)
        c.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED" and math.hypot(m.vx, m.vy) > 1.0, 5.0, "moving")
        c.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED" and math.hypot(m.vx, m.vy, m.vz) < 0.02, 10.0,
               "stopped")
        c.wait_sim(1.0)
        lp, gp = c.wait("LOCAL_POSITION_NED"), c.wait("GLOBAL_POSITION_INT")
        assert math.dist((lp.x, lp.y, lp.z), (20, 10, -5)) < 0.3, lp
        lat, lon = (gp.lat / 1e7 - HOME[0]) * 111_195, (gp.lon / 1e7 - HOME[1]) * 111_195 * math.cos(
            math.radians(HOME[0]))
        assert math.dist((lat, lon), (20, 10)) < 0.5, gp
        assert c.heartbeat_msg().custom_mode == MODES["AUTO.LOITER"]


# Regression (was an xfail): BUG: flightstack/mavlink/server.py:MavlinkServer._reposition reads param4  (yaw) as
#  degrees (math.radians(p[3])); MAVLink (units rad), PX4 and MAVSDK use radians, so a yaw  of pi turns the vehicle to
#  3 deg instead of 180 deg
def test_reposition_yaw_is_in_radians():
    """DO_REPOSITION with param4 = pi (yaw to the south, in radians as MAVLink and MAVSDK send it) turns the
    vehicle to a heading of 180 deg (ATTITUDE.yaw within 3 deg of +-pi)."""
    with vehicle_and_client(speedup=20) as (_proc, c):
        takeoff(c)
        assert reposition(c, 5, 0, 2.5, yaw_rad=math.pi).result == ACCEPTED
        c.wait_sim(6.0)
        yaw = c.wait("ATTITUDE").yaw
        assert abs(math.remainder(yaw - math.pi, 2 * math.pi)) < math.radians(3), f"yaw {math.degrees(yaw):.1f} deg"


def test_do_change_speed_sets_the_cruise_speed():
    """DO_CHANGE_SPEED (178, ground speed 2 m/s) is ACCEPTED and the next DO_REPOSITION 20 m away flies at
    2 m/s (top ground speed 1.8-2.2 m/s instead of MPC_XY_CRUISE's 5)."""
    with vehicle_and_client(speedup=20) as (_proc, c):
        takeoff(c)
        assert c.command(mavlink.MAV_CMD_DO_CHANGE_SPEED, 1, 2.0, -1).result == ACCEPTED
        assert reposition(c, 20, 0, 2.5).result == ACCEPTED
        top = max(math.hypot(m.vx, m.vy) for m in c.collect(["LOCAL_POSITION_NED"], 12.0)["LOCAL_POSITION_NED"])
        assert 1.8 <= top <= 2.2, f"top speed {top:.2f} m/s"


# Regression (was an xfail): BUG: flightstack/mavlink/server.py:MavlinkServer.run_command (DO_CHANGE_SPEED)  checks
#  the speed against MPC_XY_VEL_MAX's declared maximum (20 m/s), not its value (12 m/s), and  nothing limits the
#  cruise speed: the vehicle flies 15 m/s
def test_do_change_speed_never_exceeds_mpc_xy_vel_max():
    """DO_CHANGE_SPEED to 15 m/s with MPC_XY_VEL_MAX at its default 12 m/s is either refused or capped: a
    DO_REPOSITION 150 m away never flies faster than 12 m/s (+5 %)."""
    with vehicle_and_client(speedup=20) as (_proc, c):
        takeoff(c)
        c.command(mavlink.MAV_CMD_DO_CHANGE_SPEED, 1, 15.0, -1)
        assert reposition(c, 150, 0, 2.5).result == ACCEPTED
        top = max(math.hypot(m.vx, m.vy) for m in c.collect(["LOCAL_POSITION_NED"], 15.0)["LOCAL_POSITION_NED"])
        assert top <= 12.0 * 1.05, f"top speed {top:.2f} m/s"


def test_position_mode_holds_in_flight():
    """In flight, DO_SET_MODE POSCTL (main 3) is ACCEPTED, HEARTBEAT shows POSCTL, and without sticks the
    vehicle holds its position (within 0.1 m over 3 s of sim time)."""
    with vehicle_and_client(speedup=20) as (_proc, c):
        takeoff(c)
        assert c.command(SET_MODE, 1, 3, 0).result == ACCEPTED
        c.wait_mode("POSCTL", 3.0)
        track = c.collect(["LOCAL_POSITION_NED"], 3.0)["LOCAL_POSITION_NED"]
        first = track[0]
        assert max(math.dist((m.x, m.y, m.z), (first.x, first.y, first.z)) for m in track) < 0.1
        assert first.z == pytest.approx(-2.5, abs=0.15)


def test_disarm_in_flight_needs_force():
    """In flight, DISARM (400, param1 0) is DENIED and the vehicle stays armed; with the force magic 21196 in
    param2 it is ACCEPTED and HEARTBEAT shows disarmed."""
    with vehicle_and_client(speedup=20) as (_proc, c):
        takeoff(c)
        assert c.command(ARM, 0).result == DENIED
        assert c.heartbeat_msg().base_mode & ARMED_FLAG
        assert c.command(ARM, 0, 21196).result == ACCEPTED
        c.wait_armed(False, 3.0)
