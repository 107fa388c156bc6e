"""Loopback tests against a real `flightstack run`: attitude and body-rate offboard (SET_ATTITUDE_TARGET, issue 15).

Every controller (pd, smc, bsc) flies its own vehicle: takeoff, OFFBOARD on a stream of level attitude setpoints
with the hover thrust (MPC_THR_HOVER), a 10 deg roll step held within 1.5 deg from 1 s after it (sim time, read
from ATTITUDE), then a yaw-rate setpoint held. Entry needs the stream and setpoint loss is the failsafe of
position setpoints (COM_OBL_RC_ACT after COM_OF_LOSS_T).
"""

from __future__ import annotations

import math

import pytest
from support.mavclient import (
    MASK_ATTITUDE,
    MASK_RATES,
    AttitudeTargetStreamer,
    mavlink,
    set_interval,
    takeoff,
    vehicle_and_client,
)

from flightstack import frames
from flightstack.mavlink import dialect

pytestmark = pytest.mark.timeout(90)

SET_MODE = mavlink.MAV_CMD_DO_SET_MODE
ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
EAST_NED_RAD = math.pi / 2  # the vehicle boots facing east
HOVER = 0.5  # MPC_THR_HOVER's default
ROLL_DEG = 10.0
BAND_DEG = 1.5
YAW_RATE_RAD_S = 0.5
#: ATTITUDE every 5 ms of sim time: the step is sampled finely enough to see it.
ATTITUDE_INTERVAL_US = 5000


def quat(roll_deg: float, pitch_deg: float = 0.0, yaw_rad: float = EAST_NED_RAD) -> list[float]:
    """FRD-to-NED quaternion (w, x, y, z) of NED Euler angles."""
    return [float(c) for c in frames.quat_from_euler_ned(math.radians(roll_deg), math.radians(pitch_deg), yaw_rad)]


def attitudes(c, sim_s: float) -> list:
    """ATTITUDE messages of the next sim_s seconds of vehicle time."""
    return c.collect(["ATTITUDE"], sim_s, timeout_s=20.0)["ATTITUDE"]


@pytest.mark.parametrize("controller", ["pd", "smc", "bsc"])
def test_roll_step_and_yaw_rate_over_mavlink(controller):
    """GIVEN a vehicle with CTRL_TYPE `controller` hovering after takeoff, streaming level SET_ATTITUDE_TARGET with
    the hover thrust and switched to OFFBOARD WHEN the setpoint becomes a 10 deg roll THEN from 1 s to 1.5 s after
    it ATTITUDE.roll stays within 1.5 deg of 10 deg; WHEN a body-rate setpoint of 0.5 rad/s yaw (attitude
    ignored) follows THEN ATTITUDE.yawspeed stays within 0.05 rad/s of it from 0.5 s to 1 s after."""
    with vehicle_and_client("--controller", controller, speedup=5) as (_proc, c):
        c.set_param_real("COM_OF_LOSS_T", 5.0)  # tolerate client stalls: not what this test is about
        set_interval(c, mavlink.MAVLINK_MSG_ID_ATTITUDE, ATTITUDE_INTERVAL_US)
        takeoff(c)
        sp = AttitudeTargetStreamer(c)
        sp.set_attitude(MASK_ATTITUDE, quat(0.0), (0.0, 0.0, 0.0), HOVER)
        sp.start()
        c.wait_sim(0.3)
        assert c.command(SET_MODE, 1, 6, 0).result == ACCEPTED
        c.wait_mode("OFFBOARD", 3.0)
        sp.set_attitude(MASK_ATTITUDE, quat(ROLL_DEG), (0.0, 0.0, 0.0), HOVER)
        sp.send_now()
        start_ms = c.wait_sim(0.0)
        held = [m for m in attitudes(c, 1.5) if m.time_boot_ms >= start_ms + 1000]
        assert held, "no ATTITUDE from 1 s after the step"
        worst = max(abs(math.degrees(m.roll) - ROLL_DEG) for m in held)
        assert worst <= BAND_DEG, f"{controller}: roll off by {worst:.2f} deg"
        sp.set_attitude(MASK_RATES, quat(0.0), (0.0, 0.0, YAW_RATE_RAD_S), HOVER)
        sp.send_now()
        start_ms = c.wait_sim(0.0)
        turning = [m for m in attitudes(c, 1.0) if m.time_boot_ms >= start_ms + 500]
        assert turning
        assert all(abs(m.yawspeed - YAW_RATE_RAD_S) < 0.05 for m in turning), [m.yawspeed for m in turning][:5]
        assert c.heartbeat_msg().custom_mode == (6 << 16)


def test_offboard_attitude_needs_the_stream_and_loss_is_the_failsafe():
    """GIVEN a hovering vehicle WHEN OFFBOARD is asked before any SET_ATTITUDE_TARGET THEN it is refused; WHEN
    attitude setpoints stream THEN it is ACCEPTED; WHEN they stop THEN after COM_OF_LOSS_T (1 s, sim) the vehicle
    falls back to Position (COM_OBL_RC_ACT 0), not before 1 s."""
    with vehicle_and_client(speedup=5) as (_proc, c):
        takeoff(c)
        assert c.command(SET_MODE, 1, 6, 0).result != ACCEPTED
        sp = AttitudeTargetStreamer(c)
        sp.set_attitude(MASK_ATTITUDE, quat(0.0), (0.0, 0.0, 0.0), HOVER)
        sp.start()
        c.wait_sim(0.3)
        assert c.command(SET_MODE, 1, 6, 0).result == ACCEPTED
        c.wait_mode("OFFBOARD", 3.0)
        c.wait_sim(0.5)
        sp.stop()
        stopped_ms = sp.last_sent_ms
        hb = c.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == (3 << 16), 10.0, "Position fallback")
        assert hb.sim_ms - stopped_ms >= 1000, hb.sim_ms - stopped_ms


#: SET_ATTITUDE_TARGET type_mask bit: use thrust_body instead of thrust (ATTITUDE_TARGET_TYPEMASK_THRUST_BODY_SET).
THRUST_BODY_SET = 32


class ThrustBodyStreamer(AttitudeTargetStreamer):
    """Sends SET_ATTITUDE_TARGET with the thrust_body extension (the vehicle's dialect; pymavlink 2.4.50's common
    lacks the field), level attitude, `thrust` in the old field and `thrust_body_z` (FRD, up is negative)."""

    def __init__(self, client, thrust_body_z: float) -> None:
        super().__init__(client)
        self.dialect = dialect.load()
        self.encoder = self.dialect.MAVLink(None, client.mav.srcSystem, client.mav.srcComponent)
        self.thrust_body_z = thrust_body_z

    def send_now(self) -> None:
        c = self.client
        msg = self.dialect.MAVLink_set_attitude_target_message(
            c.sim_ms or 0, 1, 1, MASK_ATTITUDE | THRUST_BODY_SET, quat(0.0), 0.0, 0.0, 0.0, HOVER,
            [0.0, 0.0, self.thrust_body_z])
        c.send_raw(bytes(msg.pack(self.encoder)))
        self.last_sent_ms = c.sim_ms
        self.sent += 1


def test_thrust_body_set_takes_the_thrust_from_thrust_body():
    """GIVEN a hovering vehicle in OFFBOARD on level SET_ATTITUDE_TARGET with THRUST_BODY_SET, `thrust` at hover and
    thrust_body[2] -0.7 (FRD: up) WHEN 1 s of sim time passes THEN it climbs (LOCAL_POSITION_NED vz < -0.5 m/s);
    WHEN thrust_body[2] becomes -0.3 THEN 2 s later it descends (vz > 0.5 m/s): thrust_body, not thrust, is flown."""
    with vehicle_and_client(speedup=5) as (_proc, c):
        c.set_param_real("COM_OF_LOSS_T", 5.0)
        takeoff(c)
        sp = ThrustBodyStreamer(c, -0.7)
        sp.start()
        c.wait_sim(0.3)
        assert c.command(SET_MODE, 1, 6, 0).result == ACCEPTED
        c.wait_mode("OFFBOARD", 3.0)
        c.wait_sim(1.0)
        climbing = c.collect(["LOCAL_POSITION_NED"], 0.2)["LOCAL_POSITION_NED"]
        assert climbing and all(m.vz < -0.5 for m in climbing), [round(m.vz, 2) for m in climbing][:5]
        sp.thrust_body_z = -0.3
        c.wait_sim(2.0)  # the climb is braked first (0.4 g), then the vehicle sinks
        sinking = c.collect(["LOCAL_POSITION_NED"], 0.2)["LOCAL_POSITION_NED"]
        assert sinking and all(m.vz > 0.5 for m in sinking), [round(m.vz, 2) for m in sinking][:5]
