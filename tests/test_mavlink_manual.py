"""Loopback tests against a real `flightstack run`: MANUAL_CONTROL in the stick modes (issue 15).

POSCTL (sticks command velocity, centred they hold), ALTCTL (sticks attitude, throttle climb rate), STABILIZED
(sticks attitude and thrust), the manual-control loss failsafe (NAV_RCL_ACT after COM_RC_LOSS_T, sim time) and
PX4's rule that a stick mode needs a manual-control source before arming (COM_RC_IN_MODE). Sticks are streamed
at 20 Hz of the vehicle's own time.
"""

from __future__ import annotations

import math

import pytest
from support.mavclient import MODES, ManualControlStreamer, mavlink, vehicle_and_client

pytestmark = pytest.mark.timeout(90)

SET_MODE = mavlink.MAV_CMD_DO_SET_MODE
ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
ACCEPTED = mavlink.MAV_RESULT_ACCEPTED


def texts_until_ack(c, command: int, *params: float):
    """(COMMAND_ACK, STATUSTEXT texts seen up to 0.3 s of sim time after it) of one command."""
    c.command_long(command, *params)
    texts = []
    ack = c.wait(lambda m: (m.get_type() == "STATUSTEXT" and texts.append(m.text)) or
                 (m.get_type() == "COMMAND_ACK" and m.command == command), 10.0, "ack")
    # head: a STATUSTEXT right after the ACK comes before any time-stamped message (it goes out first in its I/O
    # tick) and would fall outside a window that opens at the first time stamp (a flake in a full-suite run)
    texts += [m.text for m in c.collect(["STATUSTEXT"], 0.3, drain=False, head=True)["STATUSTEXT"]]
    return ack, texts


def local(c):
    """The next LOCAL_POSITION_NED."""
    return c.wait("LOCAL_POSITION_NED", 5.0)


def test_arming_in_a_stick_mode_needs_manual_control_per_com_rc_in_mode():
    """GIVEN a ready vehicle in POSCTL and no MANUAL_CONTROL WHEN it is armed with COM_RC_IN_MODE 4, 0 and 3 THEN
    each is DENIED with its STATUSTEXT reason (disabled / RC only / no input); WHEN sticks stream (mode 3) THEN
    arming is ACCEPTED; with COM_RC_IN_MODE 0 the sticks are ignored (counted)."""
    with vehicle_and_client(speedup=10) as (proc, c):
        c.wait_ready()
        assert c.command(SET_MODE, 1, 3, 0).result == ACCEPTED
        expected = {4: "manual control disabled", 0: "RC only", 3: "no manual control input"}
        for mode, reason in expected.items():
            c.set_param_int("COM_RC_IN_MODE", mode)
            ack, texts = texts_until_ack(c, ARM, 1)
            assert ack.result == mavlink.MAV_RESULT_DENIED, (mode, ack)
            assert any(reason in t for t in texts), (mode, texts)
        c.set_param_int("COM_RC_IN_MODE", 0)
        sticks = ManualControlStreamer(c)
        sticks.send_now()
        c.wait_sim(0.1)
        assert proc.counters()["server"]["manual_ignored"] >= 1
        c.set_param_int("COM_RC_IN_MODE", 3)
        sticks.start()
        c.wait_sim(0.2)
        assert c.command(ARM, 1).result == ACCEPTED


def test_posctl_altctl_stabilized_respond_to_sticks_and_rc_loss_is_the_failsafe():
    """GIVEN an armed vehicle in POSCTL with sticks streaming WHEN the throttle is up THEN it climbs; centred it
    holds; WHEN pitch is forward (facing east) THEN it flies east (NED +y) and centred sticks stop it (< 0.1 m/s);
    WHEN ALTCTL with roll right THEN ATTITUDE.roll follows (> 10 deg) and the altitude holds within 0.3 m; throttle up
    climbs; WHEN STABILIZED with pitch forward THEN the nose goes down (pitch < -10 deg); WHEN the sticks stop THEN
    after COM_RC_LOSS_T the failsafe (Hold first for COM_FAIL_ACT_T, then Return: NAV_RCL_ACT 2, home set) acts."""
    with vehicle_and_client(speedup=10) as (_proc, c):
        c.set_param_real("COM_RC_LOSS_T", 2.0)  # tolerate client stalls until the loss part
        c.set_param_real("COM_FAIL_ACT_T", 1.0)
        c.wait_ready()
        assert c.command(SET_MODE, 1, 3, 0).result == ACCEPTED
        sticks = ManualControlStreamer(c)
        sticks.start()
        c.wait_sim(0.2)
        assert c.command(ARM, 1).result == ACCEPTED
        sticks.sticks(z=1000)
        c.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.z < -4.0, 20.0, "climb to 4 m")
        sticks.sticks()
        c.wait_sim(3.0)
        start = local(c)
        sticks.sticks(x=1000)
        c.wait_sim(2.0)
        moving = local(c)
        assert moving.y - start.y > 3.0 and moving.vy > 3.0, (moving.y, moving.vy)
        assert abs(moving.x - start.x) < 0.2
        sticks.sticks()
        c.wait_sim(5.0)
        stopped = local(c)
        assert math.hypot(stopped.vx, stopped.vy) < 0.1 and abs(stopped.z - start.z) < 0.3
        assert c.command(SET_MODE, 1, 2, 0).result == ACCEPTED
        c.wait_mode("ALTCTL", 3.0)
        sticks.sticks(y=600)
        c.wait_sim(1.0)
        att = c.wait("ATTITUDE", 5.0)
        assert math.degrees(att.roll) > 10.0, math.degrees(att.roll)
        assert abs(local(c).z - stopped.z) < 0.3
        sticks.sticks(z=900)
        c.wait_sim(1.5)
        assert local(c).vz < -0.5  # climbing (NED z down)
        sticks.sticks()
        assert c.command(SET_MODE, 1, 7, 0).result == ACCEPTED
        c.wait_mode("STABILIZED", 3.0)
        sticks.sticks(x=600)
        c.wait_sim(0.5)
        assert math.degrees(c.wait("ATTITUDE", 5.0).pitch) < -10.0
        sticks.sticks()
        c.wait_sim(0.5)
        assert c.heartbeat_msg().custom_mode == MODES["STABILIZED"]
        sticks.stop()
        last_ms = sticks.last_sent_ms
        hold = c.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == MODES["AUTO.LOITER"], 10.0, "Hold")
        assert hold.sim_ms - last_ms >= 2000
        c.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == MODES["AUTO.RTL"], 10.0, "Return")
