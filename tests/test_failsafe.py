"""Failsafes (flightstack/failsafe.py): GCS link loss, offboard loss, geofence, battery and the numerical guard.

In-process against the Vehicle stepped as `flightstack run` steps it (IO_TICKS per call, the failsafes
evaluated at the end of each step, sim time): each failsafe fires at the first I/O tick after its condition
holds for its timeout (so within timeout + one tick <= timeout + 0.5 s) and never before, says why in a
STATUSTEXT, shows in HEARTBEAT (custom_mode and system_status, built by the real stream class) and clears as
PX4's does. Two loopback tests drive a real `flightstack run` with pymavlink: GCS link loss and the geofence.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from support.mavclient import MODES, mavlink, reposition, set_interval, takeoff, vehicle_and_client
from support.ready import step_until_ready

from flightstack import frames
from flightstack.app import IO_TICKS
from flightstack.failsafe import (
    ENVELOPE_BODY_RATE_RAD_S,
    ENVELOPE_DISTANCE_M,
    ENVELOPE_SPEED_M_S,
    Action,
    BatteryLevel,
    BatteryWarning,
    FailsafeState,
    GcsLinkLoss,
    Geofence,
    NumericalGuard,
    OffboardLoss,
)
from flightstack.mavlink import dialect as dialect_module
from flightstack.mavlink.streams import STREAM_CLASSES, HeartbeatStream, take_snapshot
from flightstack.modes import OffboardSetpoint
from flightstack.params import ParamStore
from flightstack.vehicle import Vehicle
from sitl.dynamics import X_OMEGA, X_POS, X_QUAT, X_VEL

HOME = (47.397742, 8.545594, 488.0)
PROJECTION = frames.LocalProjection(*HOME)
TICK_S = IO_TICKS * 1e-3
#: A failsafe must fire within its timeout plus this (sim s).
FIRE_WITHIN_S = 0.5
D = dialect_module.load()
MAV = D.MAVLink(None, 1, 1)


# ------------------------------------------------------------------------------------------------ helpers

def make_vehicle(**params) -> Vehicle:
    """A vehicle with the given parameters, stepped past its GPS fix (ready to arm)."""
    store = ParamStore("tuned")
    for name, value in params.items():
        assert store.set(name, value).accepted, name
    v = Vehicle(store)
    step_until_ready(v)
    return v


def run_until(v: Vehicle, predicate, max_sim_s: float, each=None) -> bool:
    """Step IO_TICKS at a time until predicate(v) (checked after every step) or max_sim_s of sim time."""
    end = v.now_s + max_sim_s
    while v.now_s < end:
        if each is not None:
            each(v)
        v.step(IO_TICKS)
        if predicate(v):
            return True
    return False


def airborne(**params) -> Vehicle:
    """Armed, taken off to MIS_TAKEOFF_ALT and holding; STATUSTEXTs so far dropped."""
    v = make_vehicle(**params)
    assert v.arm() is None and v.set_mode("AUTO.TAKEOFF") is None
    assert run_until(v, lambda x: x.mode.name == "AUTO.LOITER", 30.0)
    v.statustexts.clear()
    return v


def texts(v: Vehicle) -> list[tuple[str, int]]:
    """The STATUSTEXTs queued since the last call (text, severity)."""
    out = [(t.text, t.severity) for t in v.statustexts]
    v.statustexts.clear()
    return out


def heartbeat(v: Vehicle):
    """The HEARTBEAT the vehicle would send now."""
    return HeartbeatStream(1_000_000).build(MAV, v, take_snapshot(v, PROJECTION))


def feed_gcs(v: Vehicle) -> None:
    """A GCS HEARTBEAT arriving now (what MavlinkServer.on_heartbeat records)."""
    v.last_gcs_heartbeat_s = v.now_s


def state(**fields) -> FailsafeState:
    s = FailsafeState()
    for name, value in fields.items():
        setattr(s, name, value)
    return s


def defaults(*names: str) -> dict:
    store = ParamStore("tuned")
    return {n: store.get(n) for n in names}


# ------------------------------------------------------------------------------------------------ the checks

def test_gcs_check_arms_only_once_a_gcs_was_seen_and_only_in_flight():
    """GIVEN NAV_DLL_ACT = 2 and COM_DL_LOSS_T = 10 s
    WHEN no GCS was ever seen, or the vehicle is disarmed / landed / landing, THEN no verdict at any age;
    WHEN flying with the last GCS HEARTBEAT 10 s old THEN none (not before), 10.001 s old THEN Return."""
    p = dict(defaults(*GcsLinkLoss.params), NAV_DLL_ACT=2, COM_DL_LOSS_T=10)
    check = GcsLinkLoss()
    flying = dict(armed=True, landed=False, mode="AUTO.MISSION")
    assert check.check(state(gcs_heartbeat_s=None, **flying), p, 1000.0) is None
    assert check.check(state(gcs_heartbeat_s=0.0, **dict(flying, armed=False)), p, 100.0) is None
    assert check.check(state(gcs_heartbeat_s=0.0, **dict(flying, landed=True)), p, 100.0) is None
    assert check.check(state(gcs_heartbeat_s=0.0, **dict(flying, mode="AUTO.LAND")), p, 100.0) is None
    assert check.check(state(gcs_heartbeat_s=5.0, **flying), p, 15.0) is None
    assert check.check(state(gcs_heartbeat_s=5.0, **flying), p, 15.001).action is Action.RTL
    assert check.check(state(gcs_heartbeat_s=5.0, **flying), dict(p, NAV_DLL_ACT=0), 1000.0) is None


def test_geofence_limits_and_zero_means_off():
    """GIVEN GF_MAX_HOR_DIST = 5 m, GF_MAX_VER_DIST = 4 m, GF_ACTION = 2 (Hold)
    THEN (3, 4, 2) (5 m out, 2 m up) is inside, (3, 4.01, 2) and (0, 0, 4.01) are breaches (Hold), and with both
    limits 0 nothing at 9 km; GF_ACTION = 0 disables it."""
    p = dict(defaults(*Geofence.params), GF_MAX_HOR_DIST=5.0, GF_MAX_VER_DIST=4.0, GF_ACTION=2)
    check = Geofence()

    def at(x, y, z, params=p):
        return check.check(state(armed=True, landed=False, x=[x, y, z] + [0.0] * 10), params, 0.0)

    assert at(3.0, 4.0, 2.0) is None
    assert at(3.0, 4.01, 2.0).action is Action.HOLD
    assert at(0.0, 0.0, 4.01).action is Action.HOLD
    assert at(9000.0, 0.0, 900.0, dict(p, GF_MAX_HOR_DIST=0.0, GF_MAX_VER_DIST=0.0)) is None
    assert at(9.0, 0.0, 0.0, dict(p, GF_ACTION=0)) is None


@pytest.mark.parametrize("act, critical, emergency", [(0, Action.WARN, Action.WARN), (2, Action.LAND, Action.LAND),
                                                      (3, Action.RTL, Action.LAND)])
def test_battery_levels_and_com_low_bat_act(act, critical, emergency):
    """GIVEN PX4's thresholds (low 0.15, critical 0.07, emergency 0.05), armed at full charge
    THEN 0.15 is fine, 0.149 a low warning, 0.069 critical and 0.049 emergency, with COM_LOW_BAT_ACT's actions
    (0 warn, 2 Land, 3 Return then Land); disarmed nothing."""
    p = dict(defaults(*BatteryLevel.params), COM_LOW_BAT_ACT=act)
    check = BatteryLevel()
    assert check.check(state(armed=True, battery_remaining=1.0), p, 0.0) is None  # armed at full charge
    assert check.check(state(armed=True, battery_remaining=0.15), p, 0.0) is None
    assert check.check(state(armed=True, battery_remaining=0.149), p, 0.0).action is Action.WARN
    assert check.check(state(armed=True, battery_remaining=0.069), p, 0.0).action is critical
    assert check.check(state(armed=True, battery_remaining=0.049), p, 0.0).action is emergency
    assert check.check(state(armed=False, battery_remaining=0.049), p, 0.0) is None
    assert BatteryLevel.warning(0.069, p) is BatteryWarning.CRITICAL


def test_battery_warning_present_at_arming_only_warns():
    """GIVEN COM_LOW_BAT_ACT = 3 and a battery already critical when armed (forced)
    THEN critical only warns (PX4 acts only on a warning worse than at arming); emergency lands."""
    p = dict(defaults(*BatteryLevel.params), COM_LOW_BAT_ACT=3)
    check = BatteryLevel()
    assert check.check(state(armed=False, battery_remaining=0.06), p, 0.0) is None
    assert check.check(state(armed=True, battery_remaining=0.06), p, 0.0).action is Action.WARN
    assert check.check(state(armed=True, battery_remaining=0.04), p, 0.0).action is Action.LAND


def test_offboard_check_within_and_after_com_of_loss_t():
    """GIVEN COM_OF_LOSS_T = 1 s: in OFFBOARD a setpoint 1 s old is fine, 1.001 s old is a loss; outside
    OFFBOARD nothing."""
    p = dict(defaults(*OffboardLoss.params), COM_OF_LOSS_T=1.0)
    check = OffboardLoss()
    assert check.check(state(mode="OFFBOARD", offboard_setpoint_s=2.0), p, 3.0) is None
    assert check.check(state(mode="OFFBOARD", offboard_setpoint_s=2.0), p, 3.001).target_mode == "POSCTL"
    assert check.check(state(mode="AUTO.LOITER", offboard_setpoint_s=2.0), p, 30.0) is None


@pytest.mark.parametrize("index, value, why", [
    (X_OMEGA, ENVELOPE_BODY_RATE_RAD_S * 1.01, "body rate"),
    (X_VEL, ENVELOPE_SPEED_M_S * 1.01, "speed"),
    (X_POS, ENVELOPE_DISTANCE_M * 1.01, "km from home"),
    (X_VEL + 2, math.nan, "not finite"),
    (X_POS, math.inf, "not finite"),
])
def test_numerical_guard_envelope_and_non_finite_state(index, value, why):
    """GIVEN an armed vehicle's state with one value beyond the envelope or not finite
    THEN the guard terminates and says which limit; the same state just inside the envelope passes."""
    x = [0.0] * 13
    x[X_QUAT] = 1.0
    check = NumericalGuard()
    assert check.check(state(armed=True, x=list(x)), {}, 0.0) is None
    x[index] = value
    verdict = check.check(state(armed=True, x=x), {}, 0.0)
    assert verdict.action is Action.TERMINATE and why in verdict.text, verdict


def test_attitude_failure_only_warns():
    """GIVEN an armed vehicle about 97 deg from upright (w = 0.66, x = 0.75) THEN a CRITICAL 'Attitude failure'
    warning, no termination (PX4's failure detector with its default circuit breaker); 89 deg passes."""
    check = NumericalGuard()
    for angle_deg, expected in ((97.0, Action.WARN), (89.0, None)):
        half = math.radians(angle_deg) / 2
        x = [0.0] * 13
        x[X_QUAT], x[X_QUAT + 1] = math.cos(half), math.sin(half)
        verdict = check.check(state(armed=True, x=x), {}, 0.0)
        if expected is None:
            assert verdict is None, (angle_deg, verdict)
        else:
            assert verdict.action is expected and verdict.text.startswith("Attitude failure"), (angle_deg, verdict)


# ------------------------------------------------------------------------------------------------ GCS link loss

@pytest.mark.parametrize("act, expected", [(2, "AUTO.RTL"), (3, "AUTO.LAND")], ids=["return", "land"])
def test_gcs_link_loss_fires_after_com_dl_loss_t_not_before(act, expected):
    """GIVEN a GCS heartbeating, NAV_DLL_ACT Return / Land, COM_DL_LOSS_T = 5 s, COM_FAIL_ACT_T = 0
    WHEN the heartbeats stop THEN the mode changes at the first I/O tick more than 5 s (sim) after the last one
    (within 5 + 0.5 s, never before), with a CRITICAL STATUSTEXT and HEARTBEAT custom_mode / CRITICAL."""
    v = airborne(NAV_DLL_ACT=act, COM_DL_LOSS_T=5, COM_FAIL_ACT_T=0.0)
    run_until(v, lambda x: False, 2.0, each=feed_gcs)
    last = v.last_gcs_heartbeat_s
    assert not v.failsafe and heartbeat(v).system_status == D.MAV_STATE_ACTIVE
    assert run_until(v, lambda x: x.mode.name != "AUTO.LOITER", 10.0)
    delay = v.now_s - last
    assert 5.0 < delay <= 5.0 + TICK_S + 1e-9 <= 5.0 + FIRE_WITHIN_S, delay
    assert v.mode.name == expected and v.failsafe
    hb = heartbeat(v)
    assert hb.custom_mode == MODES[expected] and hb.system_status == D.MAV_STATE_CRITICAL
    said = texts(v)
    assert any(t.startswith("GCS connection lost") and s <= D.MAV_SEVERITY_CRITICAL for t, s in said), said


def test_gcs_link_regained_keeps_the_failsafe_mode_until_the_user_switches():
    """GIVEN a GCS-loss Return in force (NAV_DLL_ACT = 2)
    WHEN the link comes back THEN 'GCS connection regained', but the vehicle stays in Return with the failsafe in
    force (PX4: cleared on a mode change or disarm); WHEN the user then selects Hold THEN it holds, the failsafe is
    over (HEARTBEAT ACTIVE); and a second loss fires again."""
    v = airborne(NAV_DLL_ACT=2, COM_DL_LOSS_T=5, COM_FAIL_ACT_T=0.0)
    feed_gcs(v)
    assert run_until(v, lambda x: x.mode.name == "AUTO.RTL", 6.0)
    texts(v)
    run_until(v, lambda x: False, 1.0, each=feed_gcs)
    assert ("GCS connection regained", D.MAV_SEVERITY_INFO) in texts(v)
    assert v.mode.name == "AUTO.RTL" and v.failsafe
    assert v.set_mode("AUTO.LOITER") is None
    run_until(v, lambda x: False, 0.5, each=feed_gcs)
    assert v.mode.name == "AUTO.LOITER" and not v.failsafe
    assert heartbeat(v).system_status == D.MAV_STATE_ACTIVE
    last = v.last_gcs_heartbeat_s
    assert run_until(v, lambda x: x.mode.name == "AUTO.RTL", 6.0)
    assert 5.0 < v.now_s - last <= 5.0 + FIRE_WITHIN_S


def test_gcs_link_loss_with_com_fail_act_t_holds_first():
    """GIVEN NAV_DLL_ACT = 2 and PX4's default COM_FAIL_ACT_T = 5 s, flying a mission-like reposition
    WHEN the link is lost THEN the vehicle holds at COM_DL_LOSS_T (the failsafe shows at once) and returns
    COM_FAIL_ACT_T later; WHEN instead the user selects a mode during the hold THEN the Return never comes."""
    for user_takes_over in (False, True):
        v = airborne(NAV_DLL_ACT=2, COM_DL_LOSS_T=5)
        assert v.param("COM_FAIL_ACT_T") == 5.0
        v.modes["AUTO.LOITER"].hold_at(v, np.array([40.0, 0.0, 2.5]), 0.0)
        feed_gcs(v)
        last = v.now_s
        assert run_until(v, lambda x: x.failsafe, 6.0)
        assert 5.0 < v.now_s - last <= 5.0 + FIRE_WITHIN_S
        assert v.mode.name == "AUTO.LOITER" and np.linalg.norm(v.modes["AUTO.LOITER"].segment.end - [40, 0, 2.5]) > 1
        assert any("in 5 s (Hold)" in t for t, _ in texts(v))
        held = v.now_s
        if user_takes_over:
            assert v.set_mode("POSCTL") is None
            assert not run_until(v, lambda x: x.mode.name == "AUTO.RTL", 8.0)
        else:
            assert run_until(v, lambda x: x.mode.name == "AUTO.RTL", 8.0)
            assert 5.0 <= round(v.now_s - held, 6) <= 5.0 + FIRE_WITHIN_S  # the sim clock counts whole us


@pytest.mark.parametrize("act", [5, 6], ids=["terminate", "disarm"])
def test_gcs_link_loss_terminate_and_disarm(act):
    """NAV_DLL_ACT 5 (Terminate): motors off, disarmed, HEARTBEAT FLIGHT_TERMINATION, arming refused until a
    reboot; 6 (Disarm): disarmed in the air, HEARTBEAT STANDBY, and it may be armed again on the ground."""
    v = airborne(NAV_DLL_ACT=act, COM_DL_LOSS_T=5)
    feed_gcs(v)
    last = v.now_s
    assert run_until(v, lambda x: not x.armed, 6.0)
    assert 5.0 < v.now_s - last <= 5.0 + FIRE_WITHIN_S
    assert any(s == D.MAV_SEVERITY_EMERGENCY for _, s in texts(v))
    assert run_until(v, lambda x: x.landed, 10.0)  # it falls
    status = heartbeat(v).system_status
    if act == 5:
        assert v.terminated and status == D.MAV_STATE_FLIGHT_TERMINATION
        assert v.arm(force=True) is not None
    else:
        assert not v.terminated and status == D.MAV_STATE_STANDBY
        assert v.arm() is None


def test_no_gcs_loss_without_a_gcs_or_on_the_ground():
    """GIVEN NAV_DLL_ACT = 2: a vehicle that never heard a GCS flies 30 s without a failsafe; one whose GCS went
    silent while it sat disarmed does not fail safe either."""
    v = airborne(NAV_DLL_ACT=2, COM_DL_LOSS_T=5)
    assert not run_until(v, lambda x: x.failsafe or x.mode.name != "AUTO.LOITER", 30.0)
    v = make_vehicle(NAV_DLL_ACT=2, COM_DL_LOSS_T=5)
    feed_gcs(v)
    assert not run_until(v, lambda x: x.failsafe or x.mode.name != "AUTO.LOITER", 10.0)


# ------------------------------------------------------------------------------------------------ offboard

@pytest.mark.parametrize("act", [6, 7], ids=["terminate", "disarm"])
def test_offboard_loss_terminate_and_disarm(act):
    """COM_OBL_RC_ACT 6 (Terminate) and 7 (Disarm): the motors stop COM_OF_LOSS_T after the last setpoint."""
    v = airborne(COM_OBL_RC_ACT=act)
    here = v.position_m.copy()
    v.offboard.accept(OffboardSetpoint(position_m=here, received_s=v.now_s))
    assert v.set_mode("OFFBOARD") is None
    run_until(v, lambda x: False, 1.0, each=lambda x: x.offboard.accept(OffboardSetpoint(position_m=here,
                                                                                         received_s=x.now_s)))
    last = v.offboard.setpoint.received_s
    assert run_until(v, lambda x: not x.armed, 2.0)
    assert 1.0 < v.now_s - last <= 1.0 + FIRE_WITHIN_S
    assert v.terminated == (act == 6)


# ------------------------------------------------------------------------------------------------ geofence

def test_geofence_hold_stops_at_the_fence_and_clears_after_the_user_comes_back():
    """GIVEN GF_MAX_HOR_DIST = 5 m, GF_ACTION = 2 (Hold), a reposition to 20 m north
    THEN the failsafe fires at the first I/O tick beyond 5 m (never before), brakes (from ~5 m/s at MPC_ACC_HOR:
    it stops ~6 m further) and holds short of the target (HEARTBEAT CRITICAL); the user's mode change takes over
    at once (no longer CRITICAL) and flying back inside ends it; leaving the fence again fires again."""
    v = airborne(GF_MAX_HOR_DIST=5.0)
    hold = v.modes["AUTO.LOITER"]
    hold.hold_at(v, np.array([20.0, 0.0, 2.5]), 0.0)
    prev = [0.0]

    def distance(x) -> float:
        return float(np.hypot(*x.position_m[:2]))

    def remember(x):
        prev[0] = distance(x)

    assert run_until(v, lambda x: x.failsafe, 10.0, each=remember)
    assert prev[0] <= 5.0 < distance(v)
    assert ("Geofence breached: failsafe Hold", D.MAV_SEVERITY_CRITICAL) in texts(v)
    assert heartbeat(v).system_status == D.MAV_STATE_CRITICAL
    run_until(v, lambda x: False, 5.0)
    assert 5.0 < distance(v) < 13.0 and np.linalg.norm(v.velocity_m_s) < 0.05
    # the user takes over with a commanded Hold and flies back inside
    assert v.set_mode("AUTO.LOITER") is None
    hold.hold_at(v, np.array([3.0, 0.0, 2.5]), 0.0)
    v.step(IO_TICKS)
    assert not v.failsafe and heartbeat(v).system_status == D.MAV_STATE_ACTIVE
    assert run_until(v, lambda x: distance(x) < 5.0, 10.0)
    v.step(IO_TICKS)
    assert "geofence" not in v.failsafes.active
    hold.hold_at(v, np.array([8.0, 0.0, 2.5]), 0.0)
    assert run_until(v, lambda x: x.failsafe, 10.0)


def test_geofence_vertical_return_lands_home_and_clears_on_disarm():
    """GIVEN GF_MAX_VER_DIST = 4 m, GF_ACTION = 3 (Return), COM_FAIL_ACT_T = 0, a takeoff to 6 m
    THEN Return starts at the first I/O tick above 4 m, the vehicle lands at home and disarms, and the failsafe
    is over (HEARTBEAT STANDBY)."""
    v = make_vehicle(GF_MAX_VER_DIST=4.0, GF_ACTION=3, COM_FAIL_ACT_T=0.0, MIS_TAKEOFF_ALT=6.0, RTL_RETURN_ALT=3.0)
    assert v.arm() is None and v.set_mode("AUTO.TAKEOFF") is None
    prev = [0.0]
    assert run_until(v, lambda x: x.mode.name == "AUTO.RTL", 20.0,
                     each=lambda x: prev.__setitem__(0, float(x.position_m[2])))
    assert prev[0] <= 4.0 < v.position_m[2]
    assert heartbeat(v).custom_mode == MODES["AUTO.RTL"]
    assert run_until(v, lambda x: not x.armed, 60.0)
    assert np.linalg.norm(v.position_m) < 0.2 and not v.failsafe and not v.failsafes.active
    assert heartbeat(v).system_status == D.MAV_STATE_STANDBY


# ------------------------------------------------------------------------------------------------ battery

def test_battery_low_critical_emergency_each_at_its_threshold():
    """GIVEN BAT1_CAPACITY = 30 mAh (~33 s of hover), COM_LOW_BAT_ACT = 3, COM_FAIL_ACT_T = 0, hovering
    THEN each level acts at the first I/O tick below its threshold, never before: low warns (WARNING, still Hold),
    critical returns (CRITICAL), emergency lands (EMERGENCY); HEARTBEAT shows Return then Land, CRITICAL."""
    v = airborne(BAT1_CAPACITY=30.0, COM_LOW_BAT_ACT=3, COM_FAIL_ACT_T=0.0)
    expected = [("BAT_LOW_THR", "Low battery level", D.MAV_SEVERITY_WARNING, "AUTO.LOITER"),
                ("BAT_CRIT_THR", "Critical battery: failsafe Return", D.MAV_SEVERITY_CRITICAL, "AUTO.RTL"),
                ("BAT_EMERGEN_THR", "Emergency battery: failsafe Land", D.MAV_SEVERITY_EMERGENCY, "AUTO.LAND")]
    for threshold, text, severity, mode in expected:
        thr = v.param(threshold)
        said: list[tuple[str, int]] = []
        end = v.now_s + 60.0
        while v.now_s < end and not any(t.startswith(text) for t, _ in said):
            before = v.battery.remaining
            v.step(IO_TICKS)
            said += texts(v)
        assert before >= thr > v.battery.remaining, (threshold, before, v.battery.remaining)
        assert (text, severity) in [(t[:len(text)], s) for t, s in said], said
        assert v.mode.name == mode
        if mode != "AUTO.LOITER":
            hb = heartbeat(v)
            assert hb.custom_mode == MODES[mode] and hb.system_status == D.MAV_STATE_CRITICAL


def test_battery_user_takeover_until_the_next_level():
    """GIVEN a critical-battery Return (COM_LOW_BAT_ACT = 3) WHEN the user selects Hold THEN it holds (takeover)
    until the emergency level, which lands regardless."""
    v = airborne(BAT1_CAPACITY=30.0, COM_LOW_BAT_ACT=3, COM_FAIL_ACT_T=0.0)
    assert run_until(v, lambda x: x.mode.name == "AUTO.RTL", 60.0)
    assert v.set_mode("AUTO.LOITER") is None
    thr = v.param("BAT_EMERGEN_THR")
    assert run_until(v, lambda x: x.mode.name != "AUTO.LOITER", 30.0)
    assert v.mode.name == "AUTO.LAND" and v.battery.remaining < thr


# ------------------------------------------------------------------------------------------------ numerical guard

def all_telemetry_encodes(v: Vehicle) -> None:
    """Every stream builds and packs (nothing raises on the state after a fault)."""
    snap = take_snapshot(v, PROJECTION)
    for cls in STREAM_CLASSES.values():
        msg = cls(1_000_000).build(MAV, v, snap)
        if msg is not None:
            msg.pack(MAV)


def assert_terminated(v: Vehicle, why: str) -> None:
    said = texts(v)
    assert any(t.startswith("Numerical guard") and why in t and s == D.MAV_SEVERITY_EMERGENCY for t, s in said), said
    assert v.terminated and not v.armed and v.failsafe
    assert heartbeat(v).system_status == D.MAV_STATE_FLIGHT_TERMINATION
    assert np.all(np.isfinite(v.quad.x)) and np.all(np.isfinite(v.command))
    all_telemetry_encodes(v)
    assert v.arm(force=True) is not None  # until a reboot
    run_until(v, lambda x: False, 3.0)  # it keeps running, motors off
    assert not v.armed and v.landed
    all_telemetry_encodes(v)


@pytest.mark.parametrize("blending", [False, True], ids=["chunk", "controller-switch"])
def test_nan_in_the_inner_loop_terminates_instead_of_raising(blending):
    """GIVEN a hovering vehicle (steady, or crossfading after a CTRL_TYPE switch) WHEN the inner loop's gains are
    forced to NaN (so its command is NaN) THEN at the end of that step: motors off, terminated and disarmed, an
    EMERGENCY STATUSTEXT says why, HEARTBEAT FLIGHT_TERMINATION, every telemetry message still encodes."""
    v = airborne()
    if blending:
        assert v.params.set("CTRL_TYPE", 1).accepted
    for ctrl in v.bank.controllers.values():
        ctrl.gains[:] = np.nan
    v.step(IO_TICKS)
    assert_terminated(v, "inner loop output not finite")


@pytest.mark.parametrize("mode", ["AUTO.LOITER", "AUTO.TAKEOFF", "AUTO.LAND", "AUTO.RTL", "POSCTL", "OFFBOARD"])
def test_nan_in_the_state_terminates_in_every_mode(mode):
    """GIVEN a flying vehicle in `mode` WHEN NaN is forced into its velocity THEN nothing raises, the vehicle is
    terminated and put back (finite) on the ground below where it was."""
    v = airborne()
    v.offboard.accept(OffboardSetpoint(position_m=v.position_m.copy(), received_s=v.now_s))
    assert v.set_mode(mode) is None
    v.step(IO_TICKS)
    texts(v)
    v.quad.x[X_VEL:X_VEL + 3] = np.nan
    v.step(IO_TICKS)
    assert_terminated(v, "not finite")


def test_leaving_the_envelope_in_flight_terminates():
    """GIVEN a hovering vehicle WHEN its body rates are forced past ENVELOPE_BODY_RATE_RAD_S THEN the next I/O
    tick terminates the flight (EMERGENCY STATUSTEXT naming the limit)."""
    v = airborne()
    v.quad.x[X_OMEGA:X_OMEGA + 3] = [1.5 * ENVELOPE_BODY_RATE_RAD_S, 5.0, 0.0]
    v.step(IO_TICKS)
    assert_terminated(v, "body rate")


# ------------------------------------------------------------------------------------------------ loopback

#: LOCAL_POSITION_NED carries float32 metres: the vehicle's float64 fence test may differ by this much (m).
FLOAT32_M = 1e-5
SPEEDUP = 5.0  # a 0.5 s stall of this test process is 2.5 s of vehicle time, well inside COM_DL_LOSS_T


def fast_heartbeats(c) -> None:
    """HEARTBEAT and ATTITUDE every I/O tick, so a mode change is stamped to 10 ms."""
    set_interval(c, mavlink.MAVLINK_MSG_ID_HEARTBEAT, 10_000)
    set_interval(c, mavlink.MAVLINK_MSG_ID_ATTITUDE, 10_000)


@pytest.mark.timeout(90)
def test_loopback_gcs_link_loss_returns_and_regain_keeps_return():
    """A real `flightstack run` with NAV_DLL_ACT = 2 (Return), COM_FAIL_ACT_T = 0: when the pymavlink GCS stops
    heartbeating, HEARTBEAT shows AUTO.RTL / CRITICAL no earlier than COM_DL_LOSS_T (10 s) after the last GCS
    HEARTBEAT could have arrived and no later than 10.5 s after it surely had (a TIMESYNC answered right after
    it bounds that), with a CRITICAL STATUSTEXT; heartbeating again brings 'GCS connection regained' but the
    vehicle stays in Return until the GCS selects Hold."""
    with vehicle_and_client(speedup=SPEEDUP) as (_proc, c):
        c.set_param_int("NAV_DLL_ACT", 2)
        c.set_param_real("COM_FAIL_ACT_T", 0.0)
        takeoff(c)
        fast_heartbeats(c)
        c.wait_sim(0.2)
        before_ms = c.sim_ms
        c.heartbeat()
        c.keepalive_s = math.inf  # the GCS goes silent
        c.mav.timesync_send(0, 4242)
        sync = c.wait(lambda m: m.get_type() == "TIMESYNC" and m.ts1 == 4242, 3.0)
        received_by_ms = sync.tc1 / 1e6
        warned = []
        for msg in c.messages(20.0):
            if msg.get_type() == "STATUSTEXT":
                warned.append(msg)
            if msg.get_type() == "HEARTBEAT" and msg.custom_mode != MODES["AUTO.LOITER"]:
                switched = msg
                break
        else:
            raise AssertionError("no failsafe 20 s (wall) after the GCS went silent")
        after = c.wait(lambda m: m.sim_ms is not None and m.sim_ms > switched.sim_ms, 3.0)
        assert switched.custom_mode == MODES["AUTO.RTL"] and switched.system_status == mavlink.MAV_STATE_CRITICAL
        assert after.sim_ms - before_ms >= 10_000, "fired before COM_DL_LOSS_T"
        assert switched.sim_ms - received_by_ms <= 10_000 + FIRE_WITHIN_S * 1000, "fired late"
        assert any(m.text.startswith("GCS connection lost") and m.severity <= mavlink.MAV_SEVERITY_CRITICAL
                   for m in warned + c.collect(["STATUSTEXT"], 0.3, drain=False, head=True)["STATUSTEXT"])
        c.keepalive_s = 0.1
        c.heartbeat()
        regained = c.wait(lambda m: m.get_type() == "STATUSTEXT" and m.text == "GCS connection regained", 5.0)
        assert regained.severity == mavlink.MAV_SEVERITY_INFO
        hb = c.heartbeat_msg()
        assert hb.custom_mode == MODES["AUTO.RTL"] and hb.system_status == mavlink.MAV_STATE_CRITICAL
        assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 3).result == mavlink.MAV_RESULT_ACCEPTED
        hb = c.wait_mode("AUTO.LOITER", 3.0)
        hb = c.wait(lambda m: m.get_type() == "HEARTBEAT" and m.system_status == mavlink.MAV_STATE_ACTIVE, 3.0)
        assert hb.custom_mode == MODES["AUTO.LOITER"]


@pytest.mark.timeout(90)
def test_loopback_geofence_return():
    """A real `flightstack run` with GF_MAX_HOR_DIST = 4 m, GF_ACTION = 3 (Return), COM_FAIL_ACT_T = 0: a
    DO_REPOSITION 8 m north crosses the fence; HEARTBEAT shows AUTO.RTL / CRITICAL within 0.5 s (sim) of the
    first LOCAL_POSITION_NED beyond 4 m and not while inside, with a CRITICAL STATUSTEXT; the vehicle returns,
    lands home, disarms and the failsafe is over (STANDBY)."""
    with vehicle_and_client(speedup=10) as (_proc, c):
        c.set_param_real("GF_MAX_HOR_DIST", 4.0)
        c.set_param_int("GF_ACTION", 3)
        c.set_param_real("COM_FAIL_ACT_T", 0.0)
        c.set_param_real("RTL_RETURN_ALT", 2.5)
        takeoff(c)
        fast_heartbeats(c)
        set_interval(c, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 10_000)
        assert reposition(c, 8.0, 0.0, 2.5).result == mavlink.MAV_RESULT_ACCEPTED
        inside_ms = switched = beyond = None
        texts_seen = []
        for msg in c.messages(20.0):
            kind = msg.get_type()
            if kind == "STATUSTEXT":
                texts_seen.append(msg)
            elif kind == "HEARTBEAT" and msg.custom_mode != MODES["AUTO.LOITER"] and switched is None:
                switched = msg
            elif kind == "LOCAL_POSITION_NED":
                if switched is not None:
                    beyond = msg  # the first position of the I/O tick that fired (sent after its HEARTBEAT)
                    break
                assert math.hypot(msg.x, msg.y) <= 4.0 + FLOAT32_M, f"beyond the fence, no failsafe: {msg}"
                inside_ms = msg.time_boot_ms
        else:
            raise AssertionError("no geofence failsafe")
        assert switched.custom_mode == MODES["AUTO.RTL"] and switched.system_status == mavlink.MAV_STATE_CRITICAL
        assert math.hypot(beyond.x, beyond.y) > 4.0 - FLOAT32_M, beyond
        assert beyond.time_boot_ms - inside_ms <= FIRE_WITHIN_S * 1000
        assert any(m.text.startswith("Geofence breached") and m.severity <= mavlink.MAV_SEVERITY_CRITICAL
                   for m in texts_seen + c.collect(["STATUSTEXT"], 0.3, drain=False, head=True)["STATUSTEXT"])
        disarmed = c.wait_armed(False, 30.0)
        assert disarmed.system_status == mavlink.MAV_STATE_STANDBY
        pos = c.wait("LOCAL_POSITION_NED", 3.0)
        assert math.hypot(pos.x, pos.y) < 0.3 and abs(pos.z) < 0.05, pos


def test_a_failsafe_its_parameters_turn_off_answers_none_in_every_state():
    """GIVEN the failsafes that say when their parameters turn them off (enabled(params) False: the manager then
    skips their check) WHEN each is checked under every such parameter set, in states armed or not, landed or
    not, in every mode, with and without a GCS HEARTBEAT, near and far from home, at any time THEN the check is
    None every time, as skipping it assumes; and with the parameters on it is called (needs_check True)."""
    import itertools

    from flightstack.failsafe import needs_check

    modes = ("AUTO.LOITER", "AUTO.LAND", "AUTO.MISSION", "OFFBOARD", "POSCTL")
    positions = ([0.0] * 13, [30.0, -40.0, 120.0] + [0.0] * 10, [1e4, 1e4, 5e3] + [0.0] * 10)
    states = [state(armed=armed, landed=landed, mode=mode, gcs_heartbeat_s=hb, x=list(x))
              for armed, landed, mode, hb, x in itertools.product((False, True), (False, True), modes,
                                                                  (None, 0.0, 50.0), positions)]
    grids = {
        GcsLinkLoss: {"NAV_DLL_ACT": range(0, 7), "COM_DL_LOSS_T": (5, 10, 300)},
        Geofence: {"GF_ACTION": range(0, 6), "GF_MAX_HOR_DIST": (0.0, 10.0, 10000.0),
                   "GF_MAX_VER_DIST": (0.0, 5.0, 10000.0)},
    }
    skipped = called = 0
    for cls, grid in grids.items():
        fs = cls()
        assert set(grid) == set(cls.params)
        for values in itertools.product(*grid.values()):
            p = dict(zip(grid, values, strict=True))
            if needs_check(fs, p):
                called += 1
                continue
            skipped += 1
            for s, now in itertools.product(states, (0.0, 49.0, 1000.0)):
                assert fs.check(s, p, now) is None, (cls.__name__, p)
    assert skipped and called
    assert needs_check(NumericalGuard(), {}) and needs_check(BatteryLevel(), defaults(*BatteryLevel.params))
    assert not needs_check(GcsLinkLoss(), defaults(*GcsLinkLoss.params))  # NAV_DLL_ACT 0 by default
    assert not needs_check(Geofence(), defaults(*Geofence.params))  # both limits 0 by default
