"""The mission executor in the vehicle (no sockets): the helix mission flown as the helix, pause, resume."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from flightstack import frames
from flightstack.mission import items as mi
from flightstack.mission.executor import STATE_ACTIVE, STATE_COMPLETE, STATE_PAUSED
from flightstack.params import ParamStore
from flightstack.reference.helix import Helix
from flightstack.vehicle import Vehicle
from groundstation.mission import helix_mission
from sitl import WindField
from tests.support.ready import step_until_ready

HOME = (47.397742, 8.545594, 488.0)
PROJ = frames.LocalProjection(*HOME)


def mission_items(helix: Helix, points: int = 200) -> list[mi.MissionItem]:
    raw = helix_mission(helix, HOME, points)
    out = [mi.MissionItem(k, it.frame, it.command, 1 if k == 0 else 0, 1, it.param1, it.param2, it.param3, it.param4,
                          it.x, it.y, it.z) for k, it in enumerate(raw)]
    assert all(mi.validate(it, mi.TYPE_MISSION) == mi.ACCEPTED for it in out)
    # regression: a takeoff / land "here" (lat = lon = 0) was refused as 5000 km from home
    assert all(mi.validate_range(it, PROJ) == mi.ACCEPTED for it in out)
    return out


def vehicle_with_mission(controller: str, items) -> Vehicle:
    params = ParamStore("tuned")
    params.set("CTRL_TYPE", ["pd", "smc", "bsc"].index(controller))
    v = Vehicle(params)
    v.mission.set_mission(items, PROJ)
    step_until_ready(v)
    assert v.arm() is None
    assert v.set_mode("AUTO.MISSION") is None
    return v


def fly(v: Vehicle, items, windy: bool, max_s: float = 120.0):
    """Fly to the end; (positions log, reached (seq, t) list)."""
    log, reached = [], []
    start_seq = 2  # the helix start waypoint
    while v.now_s < max_s and v.armed:
        v.step(10)
        for seq in v.mission.reached:
            reached.append((seq, v.now_s))
            if windy and seq == start_seq:
                v.quad.set_wind(WindField.step((5.0, 5.0, 5.0), v.now_s + 25.0))
        v.mission.reached.clear()
        log.append((v.now_s, *v.position_m))
    return np.array(log), reached


@pytest.mark.parametrize("windy", [False, True])
@pytest.mark.parametrize("controller", ["pd", "smc", "bsc"])
def test_helix_mission_is_flown_as_the_helix(controller, windy):
    """Cross-track error to the analytic helix <= 0.05 m calm / 0.15 m in the seed wind; the last helix
    waypoint within 10% of the helix's nominal 50 s; every item reached in order; it lands and disarms."""
    helix = Helix()
    items = mission_items(helix)
    v = vehicle_with_mission(controller, items)
    log, reached = fly(v, items, windy)
    seqs = [s for s, _ in reached]
    assert seqs == list(range(len(items)))
    t_start = dict(reached)[2]
    t_end = dict(reached)[len(items) - 2]
    assert abs((t_end - t_start) - helix.duration_s) <= 0.1 * helix.duration_s
    helix_part = log[(log[:, 0] >= t_start) & (log[:, 0] <= t_end), 1:4]
    dist, _ = cKDTree(helix.curve(40000)).query(helix_part)
    assert dist.max() <= (0.15 if windy else 0.05)
    assert v.mission.state == STATE_COMPLETE and not v.armed and v.landed


def test_pause_in_hold_and_resume_continue_the_mission():
    items = mission_items(Helix(duration_s=20.0), 80)
    v = vehicle_with_mission("pd", items)
    while v.mission.current_seq < 30:
        v.step(10)
    # WHEN paused (Hold), the vehicle stops and the mission is PAUSED at its current item
    assert v.set_mode("AUTO.LOITER") is None
    paused_at = v.mission.current_seq
    for _ in range(500):
        v.step(10)
    assert v.mission.state == STATE_PAUSED and np.linalg.norm(v.velocity_m_s) < 0.01
    assert v.mission.current_seq == paused_at
    # THEN resuming continues from there to the end
    v.mission.reached.clear()
    assert v.set_mode("AUTO.MISSION") is None and v.mission.state == STATE_ACTIVE
    reached = []
    while v.armed and v.now_s < 200:
        v.step(10)
        reached += v.mission.reached
        v.mission.reached.clear()
    assert reached[0] == paused_at and reached[-1] == len(items) - 1


def test_restart_from_an_item():
    items = mission_items(Helix(duration_s=20.0), 40)
    v = vehicle_with_mission("pd", items)
    while v.mission.current_seq < 20:
        v.step(10)
    assert v.mission.set_current(5, v)
    v.mission.reached.clear()
    for _ in range(1500):
        v.step(10)
    assert v.mission.reached and v.mission.reached[0] == 5


# Regression: a mission mode entered on a vehicle that had disarmed (PX4's no-takeoff auto-disarm on a slow link)
# "reached" every item on the ground by time, and `groundstation fly` took that for a flown helix.
def test_a_disarmed_vehicle_does_not_advance_its_mission_and_starts_it_once_armed():
    """GIVEN a ready, disarmed vehicle with the helix mission WHEN AUTO.MISSION is entered and 30 s of sim time pass
    THEN no item is reached, the current item stays 0 and the vehicle stays on the ground; WHEN it is armed THEN
    the mission takes off and reaches its items in order from the first."""
    items = mission_items(Helix(duration_s=20.0), 40)
    params = ParamStore("tuned")
    v = Vehicle(params)
    v.mission.set_mission(items, PROJ)
    step_until_ready(v)
    assert v.set_mode("AUTO.MISSION") is None
    for _ in range(3000):
        v.step(10)
    assert v.mission.reached == [] and v.mission.current_seq == 0
    assert v.position_m[2] < 0.01 and not v.armed
    assert v.arm() is None
    reached = []
    while v.now_s < 60.0 and len(reached) < 5:
        v.step(10)
        reached += v.mission.reached
        v.mission.reached.clear()
    assert reached[:5] == [0, 1, 2, 3, 4] and v.position_m[2] > 0.5


def test_mission_without_items_is_refused():
    v = Vehicle(ParamStore("tuned"))
    step_until_ready(v)
    assert v.arm() is None
    assert v.set_mode("AUTO.MISSION") == "no mission uploaded"


def test_return_item_hands_over_to_rtl():
    local = [mi.MissionItem(0, mi.FRAME_GLOBAL_RELATIVE_ALT_INT, mi.NAV_TAKEOFF, 1, 1, 0, 0, 0, float("nan"), 0, 0,
                            3.0)]
    lat, lon, _ = PROJ.to_global_int(5.0, 0.0, 0.0)
    local.append(mi.MissionItem(1, mi.FRAME_GLOBAL_RELATIVE_ALT_INT, mi.NAV_WAYPOINT, 0, 1, 0, 0, 0, float("nan"),
                                lat, lon, 3.0))
    local.append(mi.MissionItem(2, mi.FRAME_MISSION, mi.NAV_RETURN_TO_LAUNCH, 0, 1, 0, 0, 0, 0, 0, 0, 0.0))
    v = vehicle_with_mission("pd", local)
    v.params.set("RTL_RETURN_ALT", 4.0)
    while v.mode.name != "AUTO.RTL" and v.now_s < 60:
        v.step(10)
    assert v.mode.name == "AUTO.RTL" and v.mission.state == STATE_COMPLETE
    while v.armed and v.now_s < 120:
        v.step(10)
    assert not v.armed and np.linalg.norm(v.position_m[:2]) < 0.1
