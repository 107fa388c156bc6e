"""The default helix flown as an uploaded mission by a real `flightstack run` process, measured over MAVLink.

For each inner loop (`--controller pd|smc|bsc`, tuned gains) a vehicle at SPEEDUP gets the helix mission of
`groundstation.mission.helix_mission(Helix())` (takeoff to z0, the speed item, 200 helix waypoints, land) by
pymavlink over loopback UDP, is armed and started with MISSION_START, and flies to mission_state COMPLETE.
The helix part is the span between MISSION_ITEM_REACHED of the helix start (seq 2) and of the last helix
waypoint; over it every LOCAL_POSITION_NED sample (NED -> z-up with flightstack.frames.ned_to_enu) is compared
with the analytic helix curve (cross-track distance). Goals (issue 4): <= 0.05 m calm, <= 0.15 m with the seed
wind step (5, 5, 5) m/s starting 25 s after the helix starts; the helix part lasts within 10% of the helix's
nominal duration.

The wind step is a process option (`--wind-at T`, absolute sim time), so T is planned before the vehicle
starts: the mission is started when the vehicle's clock reads GO_SIM_S, and the time from the mission start to
the helix start is deterministic in sim time (the executor's legs are timed from the mission, not from the
wall); it is computed beforehand by stepping an in-process Vehicle with the same mission, and the test checks
the onset it really got (T - reached(2)) is 25 s within a tolerance.

Figures are printed (run with -s) and recorded with record_property.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from flightstack import frames
from flightstack.mission import items as mi
from flightstack.params import ParamStore
from flightstack.reference.helix import Helix
from flightstack.vehicle import CONTROLLER_ORDER, Vehicle
from groundstation.mission import helix_mission
from tests.support.mavclient import HOME, MavClient, mavlink, running_vehicle, set_interval
from tests.support.mission_gcs import (
    ACCEPTED,
    PROJECTION,
    STATE_COMPLETE,
    MissionGcs,
    ext,
    from_groundstation,
)
from tests.support.ready import step_until_ready

pytestmark = pytest.mark.timeout(90)

SPEEDUP = 20.0
HELIX = Helix()
#: The mission is started once the vehicle's clock passes this (sim s), after connect and upload.
GO_SIM_S = 20.0
WIND = (5.0, 5.0, 5.0)
WIND_AFTER_HELIX_START_S = 25.0
#: The wind onset the test really gets may differ from the plan by the command's delivery delay (sim s).
ONSET_TOLERANCE_S = 0.5
#: High-rate streams this test does not read: switched off so the client keeps up at the speedup.
UNUSED_STREAMS = ("ATTITUDE", "ATTITUDE_QUATERNION", "GLOBAL_POSITION_INT", "ATTITUDE_TARGET",
                  "POSITION_TARGET_LOCAL_NED", "ACTUATOR_CONTROL_TARGET")
LOCAL_POSITION_HZ = 50.0
#: Wall bound of one flight (it takes ~3.2 s at 20x on an idle machine).
FLIGHT_WALL_CAP_S = 60.0


def mission_items():
    """The default helix mission as sent over the wire (takeoff and land "here": lat/lon 0, 0)."""
    return from_groundstation(helix_mission(HELIX, HOME))


def helix_start_offset_s(controller: str) -> float:
    """Sim time from entering AUTO.MISSION on the ground to MISSION_ITEM_REACHED(2), by an in-process vehicle."""
    params = ParamStore("tuned")
    params.set("CTRL_TYPE", CONTROLLER_ORDER.index(controller))
    v = Vehicle(params)
    items = [mi.MissionItem(k, it.frame, it.command, 1 if k == 0 else 0, it.autocontinue, it.param1, it.param2,
                            it.param3, it.param4, it.x, it.y, it.z) for k, it in enumerate(mission_items())]
    v.mission.set_mission(items, PROJECTION)
    v.step(100)
    step_until_ready(v)
    assert v.arm() is None and v.set_mode("AUTO.MISSION") is None
    t0 = v.now_s
    for _ in range(10_000):  # 100 s of sim time at most
        v.step(10)
        if 2 in v.mission.reached:
            return v.now_s - t0
    raise AssertionError("the in-process vehicle never reached the helix start")


def fly(controller: str, wind_at: float | None):
    """Upload, arm, start at GO_SIM_S, fly to COMPLETE; (LOCAL_POSITION_NED array [t s, n, e, d], reached
    {seq: sim s}, mission start sim s, wall s of the flight)."""
    extra = ["--controller", controller, "--duration", "1800"]  # a safety net: the 90 s timeout at 20x
    if wind_at is not None:
        extra += ["--wind", ",".join(f"{w:g}" for w in WIND), "--wind-at", f"{wind_at:.3f}"]
    items = mission_items()
    with running_vehicle(*extra, speedup=SPEEDUP) as (_proc, port):
        client = MavClient(port)
        try:
            client.connect()
            for name in UNUSED_STREAMS:
                set_interval(client, getattr(mavlink, f"MAVLINK_MSG_ID_{name}"), -1)
            gcs = MissionGcs(client)
            up = gcs.upload(items)
            assert up.ack.type == ACCEPTED, f"helix mission refused: {up.ack}"
            ready = client.wait(lambda m: m.sim_ms is not None, 5, "vehicle clock").sim_ms / 1000
            assert ready < GO_SIM_S - 1.0, f"connect + upload took until sim {ready:.1f} s (plan: go at {GO_SIM_S})"
            client.wait_ready()  # GPS fix and home, well before GO_SIM_S
            client.wait(lambda m: m.sim_ms is not None and m.sim_ms >= (GO_SIM_S - 0.3) * 1000, 10,
                        f"sim time {GO_SIM_S - 0.3} s")
            ack = client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            assert ack.result == mavlink.MAV_RESULT_ACCEPTED, ack
            client.wait(lambda m: m.sim_ms is not None and m.sim_ms >= GO_SIM_S * 1000, 10, f"sim {GO_SIM_S} s")
            client.command_long(mavlink.MAV_CMD_MISSION_START, 0, 0)
            ack = client.ack(mavlink.MAV_CMD_MISSION_START)
            assert ack.result == mavlink.MAV_RESULT_ACCEPTED, ack
            wall0 = ack.wall_s
            positions, reached, state, start_s, texts, last_hb = [], {}, None, None, [], None
            nominal = 30.0 + HELIX.duration_s  # takeoff, approach, helix, land: sim s (it takes ~64)
            # bounded in sim time (2 x nominal) and, should the vehicle be starved of CPU, in wall time
            complete = False
            for msg in client.messages(FLIGHT_WALL_CAP_S):
                if start_s is not None and msg.sim_ms is not None and msg.sim_ms / 1000 > start_s + 2 * nominal:
                    break
                kind = msg.get_type()
                if start_s is None and msg.sim_ms is not None:
                    start_s = msg.sim_ms / 1000  # the first time stamp after the ACK: the mission start
                if kind == "LOCAL_POSITION_NED":
                    positions.append((msg.time_boot_ms / 1000, msg.x, msg.y, msg.z))
                elif kind == "MISSION_ITEM_REACHED":
                    assert msg.seq not in reached, f"item {msg.seq} reported reached twice"
                    reached[msg.seq] = msg.sim_ms / 1000
                elif kind == "STATUSTEXT":
                    texts.append(msg.text)
                elif kind == "HEARTBEAT":
                    last_hb = msg
                elif kind == "MISSION_CURRENT":
                    state = ext(msg).mission_state
                    if state == STATE_COMPLETE:
                        complete = True
                        break
            if not complete:
                last = positions[-1] if positions else None
                raise AssertionError(f"mission not COMPLETE (state {state}); reached {len(reached)} items; last "
                                     f"position {last}; last HEARTBEAT {last_hb}; status texts {texts[-8:]}; "
                                     f"{client.received} messages received")
            wall = msg.wall_s - wall0
        finally:
            client.close()
    assert list(reached) == list(range(len(items))), "items not all reached, in order"
    return np.array(positions), reached, start_s, wall


def cross_track(positions: np.ndarray, t0: float, t1: float) -> np.ndarray:
    """Distances (m) of the samples in [t0, t1] to the analytic helix."""
    part = positions[(positions[:, 0] >= t0) & (positions[:, 0] <= t1)]
    gaps = np.diff(part[:, 0])
    assert part.shape[0] >= 0.9 * LOCAL_POSITION_HZ * (t1 - t0), f"only {part.shape[0]} samples in {t1 - t0:.1f} s"
    assert gaps.max() <= 0.1, f"LOCAL_POSITION_NED gap of {gaps.max():.3f} s sim"
    enu = frames.ned_to_enu(part[:, 1:4])
    dist, _ = cKDTree(HELIX.curve(40_000)).query(enu)
    return dist


@pytest.mark.parametrize("windy", [False, True], ids=["calm", "wind"])
@pytest.mark.parametrize("controller", ["pd", "smc", "bsc"])
def test_helix_mission_over_mavlink_tracks_the_helix(controller, windy, record_property):
    """GIVEN a `flightstack run --controller C` at 20x (tuned gains), calm or with the seed wind step planned 25 s
    after the helix starts
    WHEN the default helix mission is uploaded with pymavlink, the vehicle armed and MISSION_START sent
    THEN every item is reported reached in order and MISSION_CURRENT ends COMPLETE; between the helix start (seq 2)
    and the last helix waypoint every LOCAL_POSITION_NED sample is within 0.05 m (calm) / 0.15 m (wind) of the
    analytic helix, and that part lasts within 10% of the helix's nominal duration."""
    offset = helix_start_offset_s(controller)
    wind_at = GO_SIM_S + offset + WIND_AFTER_HELIX_START_S if windy else None
    positions, reached, start_s, wall = fly(controller, wind_at)
    last = len(reached) - 2  # the last helix waypoint (the final item is the land)
    t_start, t_end = reached[2], reached[last]
    duration = t_end - t_start
    dist = cross_track(positions, t_start, t_end)
    worst, rms = float(dist.max()), float(np.sqrt(np.mean(dist ** 2)))
    step_at = wind_at if wind_at is not None else t_start + WIND_AFTER_HELIX_START_S
    after_step = float(cross_track(positions, step_at, step_at + 5.0).max())  # the wind's window (calm: same time)
    case = f"{controller} {'wind' if windy else 'calm'}"
    onset = "" if wind_at is None else f", wind onset {wind_at - t_start:.2f} s after the helix start"
    print(f"\nhelix mission {case}: cross-track max {worst * 1000:.1f} mm RMS {rms * 1000:.1f} mm over "
          f"{dist.size} samples (max {after_step * 1000:.1f} mm in the 5 s from helix start + 25 s); helix part "
          f"{duration:.2f} s (nominal {HELIX.duration_s:g} s); start->helix {t_start - start_s:.2f} s (model "
          f"{offset:.2f} s){onset}; flight {wall:.2f} s wall at {SPEEDUP:g}x")
    record_property("cross_track_max_m", worst)
    record_property("cross_track_max_after_step_m", after_step)
    record_property("cross_track_rms_m", rms)
    record_property("helix_part_s", duration)
    assert abs((t_start - start_s) - offset) < ONSET_TOLERANCE_S, "the mission's timing differs from the model"
    if wind_at is not None:
        assert abs(wind_at - t_start - WIND_AFTER_HELIX_START_S) < ONSET_TOLERANCE_S
        assert t_end > wind_at + 5.0, "the helix ended before the wind did anything"
    assert abs(duration - HELIX.duration_s) <= 0.1 * HELIX.duration_s, f"helix part lasted {duration:.2f} s"
    assert worst <= (0.15 if windy else 0.05), f"cross-track error {worst:.3f} m ({case})"
    assert math.isfinite(rms)
