"""The vehicle without MAVLink: arming, modes as objects, controller switching, offboard loss (sim time)."""

from __future__ import annotations

import numpy as np
import pytest

from flightstack.modes import OffboardSetpoint, mode_for_custom
from flightstack.params import ParamStore
from flightstack.vehicle import ARM_DENIED_NOT_READY, CONTROLLER_BLEND_S, LANDED_IN_AIR, LANDED_ON_GROUND, Vehicle
from tests.support.ready import step_until_ready

TICKS = 5


def make_vehicle(controller: str = "pd") -> Vehicle:
    params = ParamStore("tuned")
    params.set("CTRL_TYPE", ["pd", "smc", "bsc"].index(controller))
    return Vehicle(params)


def run_until(vehicle: Vehicle, predicate, max_sim_s: float) -> bool:
    """Step until predicate(vehicle) or max_sim_s of sim time passed."""
    end = vehicle.now_s + max_sim_s
    while vehicle.now_s < end:
        vehicle.step(TICKS)
        if predicate(vehicle):
            return True
    return False


def airborne(controller: str = "pd", altitude: float | None = None) -> Vehicle:
    v = make_vehicle(controller)
    if altitude is not None:
        v.params.set("MIS_TAKEOFF_ALT", altitude)
    step_until_ready(v)
    assert v.arm() is None
    assert v.set_mode("AUTO.TAKEOFF") is None
    assert run_until(v, lambda x: x.mode.name == "AUTO.LOITER", 30.0)
    return v


def test_boots_disarmed_on_the_ground_in_hold():
    v = make_vehicle()
    v.step(TICKS)
    assert not v.armed and v.landed and v.mode.name == "AUTO.LOITER"
    assert v.landed_state == LANDED_ON_GROUND
    assert v.mode.custom_mode == (4 << 16) | (3 << 24)


def test_arming_refused_until_the_gps_fix_at_sim_gps_fix_t():
    """GIVEN a vehicle just booted (SIM_GPS_FIX_T = 3 s of sim time by default)
    WHEN it is asked to arm before and after the fix
    THEN before: refused with the reason, no GPS fix, no home, Return refused; the fix comes at the first step at
    or after SIM_GPS_FIX_T (within one I/O tick of 10 physics ticks), and then arming works."""
    v = make_vehicle()
    fix_s = v.param("SIM_GPS_FIX_T")
    assert fix_s == 3.0
    assert not v.gps_fixed and not v.home_set and not v.ready_to_arm
    assert v.arm() == ARM_DENIED_NOT_READY and len(ARM_DENIED_NOT_READY) < 50 and not v.armed
    assert v.modes["AUTO.RTL"].can_activate(v) == "no home position"
    while not v.ready_to_arm:
        assert v.now_s < fix_s + 1e-9, "no fix at SIM_GPS_FIX_T"
        assert v.arm() is not None
        v.step(10)
    assert fix_s <= v.now_s < fix_s + 0.010 + 1e-9
    assert v.gps_fixed and v.home_set and v.modes["AUTO.RTL"].can_activate(v) is None
    assert v.arm() is None and v.armed


def test_gps_fix_at_boot_with_sim_gps_fix_t_zero_and_force_arm_before_the_fix():
    """SIM_GPS_FIX_T = 0: ready at boot. A forced arm (PX4's magic 21196) skips the readiness check, as PX4's
    force-arm skips the pre-arm checks."""
    params = ParamStore("tuned")
    params.set("SIM_GPS_FIX_T", 0.0)
    assert Vehicle(params).ready_to_arm
    v = make_vehicle()
    assert v.arm(force=True) is None and v.armed and not v.gps_fixed


@pytest.mark.parametrize("controller", ["pd", "smc", "bsc"])
def test_takeoff_reaches_mis_takeoff_alt_then_holds(controller):
    # GIVEN MIS_TAKEOFF_ALT = 3 m, WHEN armed and switched to takeoff
    v = airborne(controller, altitude=3.0)
    # THEN it climbed to 3 m above home, switched to Hold and stays there
    assert v.position_m[2] == pytest.approx(3.0, abs=0.1)
    assert v.landed_state == LANDED_IN_AIR
    run_until(v, lambda x: False, 5.0)
    assert np.linalg.norm(v.position_m - [0, 0, 3.0]) < 0.05


def test_takeoff_refused_while_disarmed_and_arming_refused_in_air_without_force():
    v = make_vehicle()
    assert v.set_mode("AUTO.TAKEOFF") is not None
    v = airborne()
    v.armed = False
    assert v.arm() is not None  # not landed
    assert v.arm(force=True) is None


def test_disarm_in_air_needs_force():
    v = airborne()
    assert v.disarm() is not None and v.armed
    assert v.disarm(force=True) is None and not v.armed


def test_land_touches_down_and_disarms_after_com_disarm_land():
    # GIVEN a hovering vehicle and COM_DISARM_LAND = 2 s
    v = airborne()
    v.params.set("COM_DISARM_LAND", 2.0)
    assert v.set_mode("AUTO.LAND") is None
    # WHEN it lands
    assert run_until(v, lambda x: x.landed, 20.0)
    touchdown = v.now_s
    # THEN it disarms by itself COM_DISARM_LAND later (sim time), not before
    assert run_until(v, lambda x: not x.armed, 5.0)
    assert v.now_s - touchdown == pytest.approx(2.0, abs=0.1)
    assert v.position_m[2] == 0.0


def test_rtl_climbs_flies_home_and_lands():
    v = airborne()
    v.params.set("RTL_RETURN_ALT", 5.0)
    v.modes["AUTO.LOITER"].hold_at(v, np.array([6.0, -4.0, 2.5]), 0.0)
    assert run_until(v, lambda x: np.linalg.norm(x.position_m - [6, -4, 2.5]) < 0.05, 30.0)
    assert v.set_mode("AUTO.RTL") is None
    peak = 0.0
    end = v.now_s + 90
    while v.armed and v.now_s < end:
        v.step(TICKS)
        peak = max(peak, v.position_m[2])
    assert not v.armed
    assert peak == pytest.approx(5.0, abs=0.2)
    assert np.linalg.norm(v.position_m[:2]) < 0.1


@pytest.mark.parametrize("new", ["smc", "bsc"])
def test_ctrl_type_switch_in_flight_has_no_command_jump(new):
    """Changing CTRL_TYPE in flight crossfades: per 1 ms tick the thrust moves < 2% of hover and the torques
    < 1e-3 N m (a switch without the crossfade jumps by ~0.04 N m)."""
    v = airborne("pd")
    v.modes["AUTO.LOITER"].hold_at(v, np.array([3.0, 1.0, 2.5]), 0.0)
    run_until(v, lambda x: False, 0.5)  # moving
    thrusts, torques = [], []
    assert v.params.set("CTRL_TYPE", ["pd", "smc", "bsc"].index(new)).accepted
    assert v.bank.active == new
    for _ in range(int(2 * CONTROLLER_BLEND_S / 1e-3)):
        v.step(1)
        thrusts.append(v.command[0])
        torques.append(v.command[1:4].copy())
    assert np.abs(np.diff(thrusts)).max() < 0.02 * v.plant.hover_thrust_n
    assert np.abs(np.diff(np.array(torques), axis=0)).max() < 1e-3
    assert run_until(v, lambda x: np.linalg.norm(x.position_m - [3, 1, 2.5]) < 0.05, 20.0)


def test_gain_parameter_reaches_the_running_controller():
    v = make_vehicle("pd")
    assert v.params.set("PD_KP_X", 10.0).accepted
    assert v.bank.controllers["pd"].gain_values["kp_x"] == 10.0


def test_offboard_needs_setpoints_and_falls_back_after_com_of_loss_t():
    # GIVEN a hovering vehicle, no setpoints yet
    v = airborne()
    assert v.set_mode("OFFBOARD") is not None
    # WHEN setpoints arrive, offboard is accepted and followed
    target = np.array([1.0, 2.0, 3.0])
    v.offboard.accept(OffboardSetpoint(position_m=target, received_s=v.now_s))
    assert v.set_mode("OFFBOARD") is None
    feed_until = v.now_s + 8.0
    while v.now_s < feed_until:
        v.offboard.accept(OffboardSetpoint(position_m=target, received_s=v.now_s))
        v.step(TICKS)
    assert np.linalg.norm(v.position_m - target) < 0.05
    # THEN when they stop, the failsafe (COM_OBL_RC_ACT = 0: Position) fires after COM_OF_LOSS_T, not before
    last = v.now_s
    loss_t = v.param("COM_OF_LOSS_T")
    assert run_until(v, lambda x: x.mode.name != "OFFBOARD", 5.0)
    assert v.now_s - last == pytest.approx(loss_t, abs=0.02)
    assert v.mode.name == "POSCTL"


def test_offboard_velocity_setpoint_moves_the_vehicle():
    v = airborne()
    v.offboard.accept(OffboardSetpoint(velocity_m_s=np.array([1.0, 0.0, 0.0]), received_s=v.now_s))
    assert v.set_mode("OFFBOARD") is None
    start = v.position_m.copy()
    end = v.now_s + 3.0
    while v.now_s < end:
        v.offboard.accept(OffboardSetpoint(velocity_m_s=np.array([1.0, 0.0, 0.0]), received_s=v.now_s))
        v.step(TICKS)
    assert v.velocity_m_s[0] == pytest.approx(1.0, abs=0.05)
    assert v.position_m[0] - start[0] == pytest.approx(3.0, abs=0.3)


def test_px4_mode_numbers_map_to_modes():
    assert mode_for_custom(4, 3) == "AUTO.LOITER"
    assert mode_for_custom(4, 2) == "AUTO.TAKEOFF"
    assert mode_for_custom(4, 6) == "AUTO.LAND"
    assert mode_for_custom(4, 5) == "AUTO.RTL"
    assert mode_for_custom(4, 4) == "AUTO.MISSION"
    assert mode_for_custom(3, 0) == "POSCTL"
    assert mode_for_custom(6, 0) == "OFFBOARD"
    assert mode_for_custom(1, 0) is None


def test_thrust_envelope_keeps_the_thrust_up_and_the_tilt_bounded():
    """GIVEN tuned limits (tilt 45 deg, lift >= 0.2 g, 7 m/s^2 horizontal) WHEN the outer loop asks for 30 m/s^2
    sideways and 2 g downward THEN the vertical thrust acceleration is 0.2 g and the tilt exactly 45 deg; zero
    limits (the seed) leave the command alone."""
    from flightstack.control import pd
    from flightstack.control.common import thrust_envelope
    from sitl.params import GRAVITY_M_S2 as g

    gains = pd.GAINS.pack(pd.GAINS.values("tuned"))
    acc = np.array([30.0, 0.0, -2 * g])
    thrust_envelope(acc, gains, g)
    assert acc[2] + g == pytest.approx(0.2 * g)
    assert np.degrees(np.arctan2(np.hypot(acc[0], acc[1]), acc[2] + g)) == pytest.approx(45.0)
    seed = np.array([30.0, 0.0, -2 * g])
    thrust_envelope(seed, pd.GAINS.pack(pd.GAINS.values("seed")), g)
    assert seed.tolist() == [30.0, 0.0, -2 * g]


@pytest.mark.parametrize("controller", ["pd", "smc", "bsc"])
@pytest.mark.parametrize("target", [(3.0, 0.0, 2.0), (10.0, 0.0, 5.0), (0.0, 0.0, 20.0), (10.0, 10.0, 1.0)])
def test_offboard_position_step_from_the_ground_does_not_flip(controller, target):
    """Regression (found by the failsafe work): a bare offboard position step from the ground made the tuned
    loops ask for more than 1 g downward and flip the vehicle (PD 170 deg, BSC 175 deg, ending tens of metres
    away). GIVEN a vehicle on the ground WHEN OFFBOARD gets one position setpoint far away THEN it never tilts
    past 80 deg and holds the target within 5 cm after 25 s."""
    v = make_vehicle(controller)
    goal = np.array(target)
    step_until_ready(v)
    assert v.arm() is None

    def feed() -> None:
        v.offboard.accept(OffboardSetpoint(goal, None, None, 0.0, None, received_s=v.now_s, valid_from_s=v.now_s))

    feed()
    assert v.set_mode("OFFBOARD") is None
    max_tilt = 0.0
    end = v.now_s + 25.0
    while v.now_s < end:
        feed()
        v.step(10)
        max_tilt = max(max_tilt, v.tilt_rad)
    assert np.degrees(max_tilt) < 80.0
    assert v.armed and v.mode.name == "OFFBOARD"
    assert np.linalg.norm(v.position_m - goal) < 0.05


def test_all_finite_is_the_element_wise_test():
    """GIVEN lists with and without NaN / infinities, and finite values whose sum overflows
    WHEN all_finite (the step's fast test: one sum) checks them THEN it answers as all(map(math.isfinite, ...))."""
    import math

    from flightstack.vehicle import all_finite

    big = 1.7e308
    cases = [[], [0.0], [1.0, -2.5, 3e300], [big, big], [-big, -big, 1.0], [math.nan], [1.0, math.inf],
             [-math.inf, 2.0], [math.inf, -math.inf], [big, big, math.nan], [0.0] * 12 + [math.nan]]
    for values in cases:
        assert all_finite(values) == all(map(math.isfinite, values)), values
