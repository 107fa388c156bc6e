"""Loopback protocol tests against a real `flightstack run`: offboard control.

SET_POSITION_TARGET_LOCAL_NED with MAVSDK's type masks (position 0x9F8, velocity 0x9C7, body velocity with
yaw rate 0x5C7 in BODY_NED), OFFBOARD accepted only while setpoints arrive, and the loss failsafe
(COM_OBL_RC_ACT after COM_OF_LOSS_T, sim time). Setpoints are streamed at 20 Hz of the vehicle's own time.
Every test flies its own vehicle.
"""

from __future__ import annotations

import math

import pytest
from support.mavclient import (
    MASK_POSITION,
    MASK_VELOCITY,
    MASK_VELOCITY_YAW_RATE,
    MODES,
    SetpointStreamer,
    mavlink,
    set_interval,
    takeoff,
    vehicle_and_client,
)

pytestmark = pytest.mark.timeout(60)

SET_MODE = mavlink.MAV_CMD_DO_SET_MODE
ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
EAST = math.pi / 2  # the vehicle boots facing east (NED yaw 90 deg)


def tolerate_client_stalls(c) -> None:
    """COM_OF_LOSS_T = 5 s: at speedup 10 the default 1 s of sim time is only 0.1 s of wall time, and a
    stall of this test process that long would trip the loss failsafe in tests that are not about it."""
    c.set_param_real("COM_OF_LOSS_T", 5.0)


def enter_offboard(c, sp: SetpointStreamer) -> None:
    """Stream for 0.3 s of sim time, then DO_SET_MODE OFFBOARD; must be ACCEPTED and show in HEARTBEAT."""
    sp.start()
    c.wait_sim(0.3)
    ack = c.command(SET_MODE, 1, 6, 0)
    assert ack.result == ACCEPTED, ack
    c.wait_mode("OFFBOARD", 3.0)


def settle(c, pred, sim_timeout_s: float, what: str):
    """The first LOCAL_POSITION_NED satisfying pred within sim_timeout_s of sim time."""
    start = c.wait(lambda m: m.sim_ms is not None, 3.0).sim_ms
    limit = start + int(sim_timeout_s * 1000)
    msg = c.wait(lambda m: (m.get_type() == "LOCAL_POSITION_NED" and pred(m)) or (m.sim_ms or 0) > limit, 20.0, what)
    assert msg.get_type() == "LOCAL_POSITION_NED" and pred(msg), f"no {what} within {sim_timeout_s} s of sim time"
    return msg


def test_offboard_position_from_the_ground():
    """With position setpoints (mask 0x9F8) streaming, OFFBOARD is ACCEPTED on the ground; after ARM the vehicle
    climbs to the setpoint (0, 0, -3) and then flies to (5, 2, -3), holding it within 0.2 m;
    POSITION_TARGET_LOCAL_NED reports that setpoint in NED and the yaw stays at the commanded 90 deg."""
    with vehicle_and_client(speedup=10) as (_proc, c):
        c.wait_ready()
        tolerate_client_stalls(c)
        sp = SetpointStreamer(c)
        sp.set(MASK_POSITION, x=0.0, y=0.0, z=-3.0, yaw=EAST)
        enter_offboard(c, sp)
        assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED
        settle(c, lambda m: abs(m.z + 3.0) < 0.1 and abs(m.vz) < 0.05, 10.0, "hover at 3 m")
        sp.set(MASK_POSITION, x=5.0, y=2.0, z=-3.0, yaw=EAST)
        settle(c, lambda m: math.dist((m.x, m.y, m.z), (5, 2, -3)) < 0.2 and math.hypot(m.vx, m.vy) < 0.05, 15.0,
               "arrival at (5, 2, -3)")
        target = c.wait("POSITION_TARGET_LOCAL_NED", 3.0)
        assert target.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED
        assert math.dist((target.x, target.y, target.z), (5, 2, -3)) < 0.05, target
        assert abs(math.remainder(c.wait("ATTITUDE").yaw - EAST, 2 * math.pi)) < math.radians(2)
        assert c.heartbeat_msg().custom_mode == MODES["OFFBOARD"]


def test_offboard_velocity_in_local_ned():
    """Velocity setpoints in LOCAL_NED (mask 0x9C7) vx = 1, vy = -0.5 m/s: the vehicle flies at that velocity
    (within 0.1 m/s after 3 s of sim time), keeping its altitude (vz ~0, z within 0.2 m)."""
    with vehicle_and_client(speedup=10) as (_proc, c):
        tolerate_client_stalls(c)
        takeoff(c)
        sp = SetpointStreamer(c)
        sp.set(MASK_VELOCITY, vx=1.0, vy=-0.5, vz=0.0, yaw=EAST)
        enter_offboard(c, sp)
        c.wait_sim(3.0)
        for m in c.collect(["LOCAL_POSITION_NED"], 1.0)["LOCAL_POSITION_NED"]:
            assert max(abs(m.vx - 1.0), abs(m.vy + 0.5), abs(m.vz)) < 0.1, m
            assert abs(m.z + 2.5) < 0.2, m


def test_offboard_body_velocity_with_yaw_rate():
    """Velocity setpoints in BODY_NED with yaw rate (mask 0x5C7, MAVSDK's body velocity): 1 m/s forward while
    the vehicle faces east moves it east (vy ~1, vx ~0 within 0.15 m/s); then a yaw rate of +0.5 rad/s turns
    it clockwise seen from above (ATTITUDE.yawspeed ~0.5, heading increasing by ~0.5 rad per second)."""
    with vehicle_and_client(speedup=10) as (_proc, c):
        tolerate_client_stalls(c)
        takeoff(c)
        sp = SetpointStreamer(c)
        sp.set(MASK_VELOCITY_YAW_RATE, frame=mavlink.MAV_FRAME_BODY_NED, vx=1.0, yaw_rate=0.0)
        enter_offboard(c, sp)
        c.wait_sim(3.0)
        m = c.wait("LOCAL_POSITION_NED")
        assert abs(m.vy - 1.0) < 0.15 and abs(m.vx) < 0.15, m
        sp.set(MASK_VELOCITY_YAW_RATE, frame=mavlink.MAV_FRAME_BODY_NED, yaw_rate=0.5)
        c.wait_sim(2.0)
        att = c.collect(["ATTITUDE"], 1.0)["ATTITUDE"]
        assert all(abs(a.yawspeed - 0.5) < 0.1 for a in att), [round(a.yawspeed, 3) for a in att]
        turned = math.remainder(att[-1].yaw - att[0].yaw, 2 * math.pi)
        span = (att[-1].time_boot_ms - att[0].time_boot_ms) / 1000.0
        assert turned / span == pytest.approx(0.5, abs=0.1)


def test_offboard_yaw_setpoint():
    """A position setpoint at the current point with yaw = 0 (north) turns the vehicle to face north
    (ATTITUDE.yaw within 2 deg) without moving it more than 0.2 m."""
    with vehicle_and_client(speedup=10) as (_proc, c):
        tolerate_client_stalls(c)
        takeoff(c)
        sp = SetpointStreamer(c)
        sp.set(MASK_POSITION, x=0.0, y=0.0, z=-2.5, yaw=0.0)
        enter_offboard(c, sp)
        c.wait_sim(4.0)
        assert abs(math.remainder(c.wait("ATTITUDE").yaw, 2 * math.pi)) < math.radians(2)
        m = c.wait("LOCAL_POSITION_NED")
        assert math.dist((m.x, m.y, m.z), (0, 0, -2.5)) < 0.2, m


def test_ignored_fields_may_be_nan_and_nan_in_used_fields_is_dropped():
    """A position setpoint (mask 0x9F8) whose ignored velocity / acceleration / yaw-rate fields are NaN is
    followed (the vehicle flies to (3, 0, -2.5)); a setpoint with NaN in a used field (x) is dropped: the
    target stays the last good one and no NaN reaches POSITION_TARGET_LOCAL_NED or the vehicle."""
    nan = math.nan
    with vehicle_and_client(speedup=10) as (_proc, c):
        tolerate_client_stalls(c)
        takeoff(c)
        sp = SetpointStreamer(c)
        sp.set(MASK_POSITION, x=3.0, y=0.0, z=-2.5, yaw=EAST, vx=nan, vy=nan, vz=nan, afx=nan, afy=nan, afz=nan,
               yaw_rate=nan)
        enter_offboard(c, sp)
        settle(c, lambda m: abs(m.x - 3.0) < 0.2 and abs(m.vx) < 0.05, 10.0, "arrival at x = 3")
        sp.set(MASK_POSITION, x=nan, y=0.0, z=-2.5, yaw=EAST)
        for _ in range(5):
            sp.send_now()
        got = c.collect(["POSITION_TARGET_LOCAL_NED", "LOCAL_POSITION_NED"], 0.5)
        for t in got["POSITION_TARGET_LOCAL_NED"]:
            assert math.isfinite(t.x) and abs(t.x - 3.0) < 0.05, t
        for m in got["LOCAL_POSITION_NED"]:
            assert math.isfinite(m.x) and abs(m.x - 3.0) < 0.2, m


@pytest.mark.parametrize("action, loss_s, expected", [
    (0, 1.0, "POSCTL"),  # PX4's defaults: Position after 1 s
    (5, 2.0, "AUTO.LOITER"),
    (4, 1.5, "AUTO.LAND"),
], ids=["position", "hold", "land"])
def test_setpoint_loss_triggers_com_obl_rc_act(action, loss_s, expected):
    """In OFFBOARD, when setpoints stop, the vehicle switches to the COM_OBL_RC_ACT mode COM_OF_LOSS_T after
    the last setpoint (sim time: seen in HEARTBEAT at 10 Hz within +0 .. +0.3 s of COM_OF_LOSS_T) and warns
    with a STATUSTEXT; OFFBOARD is then refused until setpoints arrive again. (Speedup 5, so the streaming
    phase tolerates a 0.2 s stall of this process.) The last setpoint's time is bounded on both sides in the
    vehicle's own time: not before this client's newest stamp when it sent it, not after the vehicle's receipt
    time (TIMESYNC tc1) of a TIMESYNC sent right after it, so a slow reader cannot shift the measured delay."""
    with vehicle_and_client(speedup=5) as (_proc, c):
        c.set_param_int("COM_OBL_RC_ACT", action)
        c.set_param_real("COM_OF_LOSS_T", loss_s)
        takeoff(c)
        set_interval(c, mavlink.MAVLINK_MSG_ID_HEARTBEAT, 100_000)
        sp = SetpointStreamer(c)
        sp.set(MASK_POSITION, x=0.0, y=0.0, z=-2.5, yaw=EAST)
        enter_offboard(c, sp)
        c.wait_sim(1.0)
        sp.stop()
        last_ms = sp.last_sent_ms
        c.mav.timesync_send(0, 4343)  # answered with the vehicle's time of receipt, after the last setpoint's
        warned = False
        sync = None
        for msg in c.messages(20.0):  # a hang guard (the failsafe is due after loss_s / 5 s of wall time)
            warned = warned or (msg.get_type() == "STATUSTEXT" and msg.severity <= mavlink.MAV_SEVERITY_WARNING)
            if msg.get_type() == "TIMESYNC" and msg.ts1 == 4343:
                sync = msg
            if msg.get_type() == "HEARTBEAT" and msg.custom_mode != MODES["OFFBOARD"]:
                switched = msg
                break
        else:
            raise AssertionError("still OFFBOARD 20 s (wall) after the setpoints stopped")
        assert sync is not None, "no TIMESYNC answer before the failsafe"
        assert switched.custom_mode == MODES[expected], f"failsafe went to {switched.custom_mode:#x}"
        received_by_ms = sync.tc1 / 1e6
        delay = (switched.sim_ms - last_ms) / 1000.0  # >= the delay from the setpoint's receipt
        delay_from_receipt = (switched.sim_ms - received_by_ms) / 1000.0  # <= it
        assert delay >= loss_s, f"failsafe {delay:.2f} s after the last setpoint was sent"
        assert delay_from_receipt <= loss_s + 0.3, f"failsafe {delay_from_receipt:.2f} s after it was received"
        warned = warned or any(m.severity <= mavlink.MAV_SEVERITY_WARNING
                               for m in c.collect(["STATUSTEXT"], 0.5, drain=False, head=True)["STATUSTEXT"])
        assert warned, "no warning STATUSTEXT about the lost setpoints"
        ack = c.command(SET_MODE, 1, 6, 0)
        assert ack.result != ACCEPTED, "OFFBOARD accepted without setpoints"
        sp.start()
        c.wait_sim(0.3)
        assert c.command(SET_MODE, 1, 6, 0).result == ACCEPTED
        c.wait_mode("OFFBOARD", 3.0)
