"""`groundstation fly` (mission) against a scripted vehicle link that loses chosen messages, so what a lossy
link can do to the flight's figures is checked exactly (no sockets, no vehicle process)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest

from flightstack import frames
from flightstack.mavlink import dialect as dialect_module
from flightstack.reference.helix import Helix
from groundstation import fly as fly_module
from groundstation.fly import Flight, FlightConfig
from groundstation.recorder import FlightRecorder
from groundstation.summary import mission_helix_items, summarize

pytestmark = pytest.mark.timeout(60)

D = dialect_module.load()
HELIX = Helix(radius_m=2.0, period_s=8.0, climb_m_s=0.2, z0_m=1.0, duration_s=6.0, ramp_s=1.0)
POINTS = 7
HOME = (47.397742, 8.545594, 488.0)
RATE_HZ = 50
TAKEOFF_S, HELIX_START_S = 1.0, 4.0
HELIX_END_S = HELIX_START_S + HELIX.duration_s
LANDED_S = HELIX_END_S + 2.0
MISSION_MODE = (4 << 16) | (4 << 24)
MISSION_ACTIVE, MISSION_COMPLETE = 3, 5


def position_ned(t: float) -> tuple[float, float, float]:
    """The scripted vehicle: on the ground at home, straight up to z0, out to the helix start, the helix
    exactly, then straight down."""
    start = frames.enu_to_ned(HELIX.evaluate(0.0)[:3])
    end = frames.enu_to_ned(HELIX.evaluate(HELIX.duration_s)[:3])
    if t < TAKEOFF_S:
        return 0.0, 0.0, 0.0
    if t < HELIX_START_S - 1.0:
        return 0.0, 0.0, -HELIX.z0_m * (t - TAKEOFF_S) / (HELIX_START_S - 1.0 - TAKEOFF_S)
    if t < HELIX_START_S:
        f = t - (HELIX_START_S - 1.0)
        return f * start[0], f * start[1], -HELIX.z0_m
    if t <= HELIX_END_S:
        return tuple(frames.enu_to_ned(HELIX.evaluate(t - HELIX_START_S)[:3]).tolist())
    f = min(1.0, (t - HELIX_END_S) / (LANDED_S - HELIX_END_S - 0.5))
    return float(end[0]), float(end[1]), float(end[2] * (1.0 - f))


#: The scripted vehicle's GPS_GLOBAL_ORIGIN (lat_e7, lon_e7, alt_mm): its home.
ORIGIN_INT = (int(round(HOME[0] * 1e7)), int(round(HOME[1] * 1e7)), int(round(HOME[2] * 1000)))
#: The scripted truth is this far out of the estimate, radially from the helix's axis (m).
TRUTH_OFFSET_M = 0.1
#: Largest error (m) of a local position sent as lat / lon 1e-7 deg (1.1 cm of latitude) and alt mm.
QUANTUM_M = 0.01


def script(lost: set[tuple[str, int]], ready: bool = True, disarmed_before_s: float = 0.0,
           truth: bool = False) -> list[list]:
    """Batches of messages, one per 1/RATE_HZ of sim time; `lost` = {(type, seq)} never sent; with ready False
    no SYS_STATUS ever says ready to arm; HEARTBEATs before disarmed_before_s say disarmed (in AUTO.MISSION); with
    truth, GPS_GLOBAL_ORIGIN (1 Hz) and HIL_STATE_QUATERNION (the position moved TRUTH_OFFSET_M out) too."""
    mav = D.MAVLink(None, srcSystem=1, srcComponent=1)
    projection = frames.LocalProjection(ORIGIN_INT[0] / 1e7, ORIGIN_INT[1] / 1e7, ORIGIN_INT[2] / 1000)
    first, last = mission_helix_items(POINTS)
    reach_at = {first + k: HELIX_START_S + k * HELIX.duration_s / (POINTS - 1) for k in range(POINTS)}
    reach_at.update({0: HELIX_START_S - 1.0, 1: HELIX_START_S - 1.0, last + 1: LANDED_S - 0.5})
    batches, sent_reached = [], set()
    for k in range(int((LANDED_S + 1.0) * RATE_HZ)):
        t = k / RATE_HZ
        ms = int(round(t * 1000))
        armed = disarmed_before_s <= t < LANDED_S
        batch = [mav.local_position_ned_encode(ms, *position_ned(t), 0.0, 0.0, 0.0)]
        if truth:
            if k % RATE_HZ == 0:
                batch.append(mav.gps_global_origin_encode(*ORIGIN_INT, ms * 1000))
            n, e, d = position_ned(t)
            r = math.hypot(n, e)
            out = 1.0 + TRUTH_OFFSET_M / r if r > 0.0 else 1.0
            batch.append(mav.hil_state_quaternion_encode(ms * 1000, [1.0, 0.0, 0.0, 0.0], 0, 0, 0,
                                                         *projection.to_global_int(n * out, e * out, d),
                                                         0, 0, 0, 0, 0, 0, 0, 0))
        if k == 0 and ready:  # ready to arm (pre-arm checks and GPS healthy): what `groundstation fly` waits for first
            ready = D.MAV_SYS_STATUS_PREARM_CHECK | D.MAV_SYS_STATUS_SENSOR_GPS
            batch.append(mav.sys_status_encode(ready, ready, ready, 0, 12000, 0, 100, 0, 0, 0, 0, 0, 0))
        if k % RATE_HZ == 0 or t >= LANDED_S:
            batch.append(mav.heartbeat_encode(D.MAV_TYPE_QUADROTOR, D.MAV_AUTOPILOT_PX4,
                                              (128 if armed else 0) | 1, MISSION_MODE, 4))
        for seq, at in reach_at.items():
            if at <= t and seq not in sent_reached:
                sent_reached.add(seq)
                if ("MISSION_ITEM_REACHED", seq) not in lost:
                    batch.append(mav.mission_item_reached_encode(seq))
        if k % (RATE_HZ // 2) == 0:
            current = 1 + max((s for s, at in reach_at.items() if at <= t), default=-1)
            state = MISSION_COMPLETE if current > last + 1 else MISSION_ACTIVE
            if state == MISSION_COMPLETE or ("MISSION_CURRENT", min(current, last + 1)) not in lost:
                batch.append(mav.mission_current_encode(min(current, last + 1), last + 2, state, 0, 0, 0, 0))
        parser = D.MAVLink(None)
        batches.append([parser.parse_buffer(m.pack(mav))[0] for m in batch])
    return batches


class ScriptedLink:
    """Stands in for groundstation.link.VehicleLink: accepts everything, then plays the script."""

    def __init__(self, url: str, on_message=None, **_ignored) -> None:
        self.dialect = D
        self.on_message = on_message
        self.target_system, self.target_component = 1, 1
        self.sim_time_s = 0.0
        self.last = {"HOME_POSITION": SimpleNamespace(latitude=int(HOME[0] * 1e7), longitude=int(HOME[1] * 1e7),
                                                      altitude=int(HOME[2] * 1000))}
        self.items = []
        self.batches = iter(ScriptedLink.script)

    def wait_heartbeat(self, timeout_s: float):
        return None

    def wait_for(self, predicate, timeout_s: float, what: str):
        return None

    def param(self, name: str) -> int:
        return 0

    def upload_mission(self, items) -> int:
        self.items = items
        return 1

    def download_mission(self) -> list:
        return self.items

    def command(self, command: int, params, **_ignored) -> int:
        return D.MAV_RESULT_ACCEPTED

    per_pump = 1  # script batches one pump delivers (a ground station running behind gets many at once)

    def pump(self, timeout_s: float = 0.05) -> list:
        batch = [msg for _ in range(self.per_pump) for msg in next(self.batches, [])]
        for msg in batch:
            stamp = getattr(msg, "time_boot_ms", None)
            if stamp is not None:
                self.sim_time_s = max(self.sim_time_s, stamp / 1000.0)
            self.last[msg.get_type()] = msg
            self.on_message(msg)
        return batch

    def check_link(self) -> None:
        return None

    def close(self) -> None:
        return None


def fly_scripted(tmp_path, monkeypatch, lost: set[tuple[str, int]], ready: bool = True,
                 disarmed_before_s: float = 0.0, truth: bool = False) -> dict:
    ScriptedLink.script = script(lost, ready, disarmed_before_s, truth)
    monkeypatch.setattr(fly_module, "VehicleLink", ScriptedLink)

    def recorder(path, helix, controller, via, rerun_url):
        return FlightRecorder(path, helix, controller=controller, via=via, rerun_url=None,
                              helix_items=mission_helix_items(POINTS))

    flight = Flight(FlightConfig(connect="scripted", via="mission", helix=HELIX, log_dir=tmp_path, points=POINTS),
                    recorder)
    try:
        return flight.run()
    finally:
        flight.close()


@pytest.mark.parametrize("lost", [set(), {("MISSION_ITEM_REACHED", 2)}, {("MISSION_ITEM_REACHED", POINTS + 1)},
                                  {("MISSION_ITEM_REACHED", POINTS + 1), ("MISSION_CURRENT", POINTS + 2)}],
                         ids=["nothing lost", "first helix item lost", "last helix item lost",
                              "last helix item and the MISSION_CURRENTs after it lost"])
def test_regression_a_lost_item_reached_does_not_put_the_takeoff_into_the_helix_figures(tmp_path, monkeypatch, lost):
    """Regression (bug: when the MISSION_ITEM_REACHED of the first or last helix waypoint was lost, the flight
    went on, but the log's helix window fell back to the whole AUTO.MISSION stretch, so the takeoff from home,
    2.2 m off the helix, became its max cross-track error; found by the fault-proxy flight test).
    GIVEN a scripted flight exactly on the helix WHEN one of those messages is lost THEN the live and the logged
    summary agree, cover the helix (within one waypoint) and show no error. Regression too (seen once in CI
    through the fault proxy, max 2.24 m): with the MISSION_CURRENTs after the last helix item lost as well, the
    next one to arrive said COMPLETE after the landing, and the window ended there; an inferred reach now takes
    the time the track was nearest that waypoint."""
    live = fly_scripted(tmp_path, monkeypatch, lost)
    logged = summarize(live["log"])
    assert live["ok"] and logged["max_cross_track_m"] == live["max_cross_track_m"] < 1e-3
    assert logged["duration_s"] >= HELIX.duration_s * (1 - 1 / (POINTS - 1)) - 0.1


def test_regression_a_ground_station_running_behind_stamps_each_reached_item_when_it_was_parsed(tmp_path,
                                                                                               monkeypatch):
    """Regression (a fault-proxy flight in a CI run measured a 39.9 s window of the 50 s helix: at 10x a loaded
    machine let one pump take up to 2000 frames, seconds of vehicle time, and each MISSION_ITEM_REACHED got the
    link's clock at the end of the pump). GIVEN a ground station that receives two seconds of vehicle time per
    pump WHEN the scripted helix is flown THEN the window still covers the helix within one waypoint."""
    monkeypatch.setattr(ScriptedLink, "per_pump", 2 * RATE_HZ)
    live = fly_scripted(tmp_path, monkeypatch, set())
    assert live["ok"] and live["max_cross_track_m"] < 1e-3
    assert live["duration_s"] >= HELIX.duration_s * (1 - 1 / (POINTS - 1)) - 0.1


def test_fly_waits_for_ready_to_arm_in_vehicle_time_and_says_why_it_gave_up(tmp_path, monkeypatch):
    """GIVEN a scripted vehicle whose SYS_STATUS never says ready to arm (no GPS fix) and a 5 s readiness timeout
    WHEN `groundstation fly` runs THEN it never arms and fails after 5 s of the vehicle's time, saying what it waited
    for."""
    monkeypatch.setattr(fly_module, "READY_TIMEOUT_SIM_S", 5.0)
    commands = []
    monkeypatch.setattr(ScriptedLink, "command", lambda self, command, params, **_: commands.append(command) or 0)
    with pytest.raises(fly_module.FlightError) as err:
        fly_scripted(tmp_path, monkeypatch, set(), ready=False)
    assert "ready to arm" in str(err.value) and "5 s of vehicle time" in str(err.value), err.value
    assert D.MAV_CMD_COMPONENT_ARM_DISARM not in commands


# Regression (a fault-proxy flight in a full-suite run, max cross-track 2.24 m): arming, then the mode change retried
# on the lossy link took over 10 s of vehicle time at 10x, the vehicle disarmed itself (no takeoff), its mission
# "reached" every item on the ground, and `fly` summarized a one-sample window at home as the flown helix.
def test_a_vehicle_that_disarmed_before_the_mission_took_off_is_armed_again(tmp_path, monkeypatch):
    """GIVEN a scripted vehicle whose first HEARTBEAT after the mission mode says disarmed (in AUTO.MISSION, nothing
    reached) WHEN `groundstation fly` runs THEN it arms a second time and the helix is flown and summarized."""
    commands = []
    accepted = D.MAV_RESULT_ACCEPTED
    monkeypatch.setattr(ScriptedLink, "command",
                        lambda self, command, params, **_: commands.append(command) or accepted)
    live = fly_scripted(tmp_path, monkeypatch, set(), disarmed_before_s=0.5)
    assert commands.count(D.MAV_CMD_COMPONENT_ARM_DISARM) == 2, commands
    assert live["ok"] and live["max_cross_track_m"] < 1e-3


def test_a_helix_reached_too_fast_is_an_error_not_a_summary(tmp_path, monkeypatch):
    """GIVEN a scripted flight WHEN its helix waypoints were reached in less than MIN_HELIX_FRACTION of the helix's
    duration (here: the fraction raised above 1) THEN `fly` fails saying the helix was not flown."""
    monkeypatch.setattr(fly_module, "MIN_HELIX_FRACTION", 1.5)
    with pytest.raises(fly_module.FlightError) as err:
        fly_scripted(tmp_path, monkeypatch, set())
    assert "the helix was not flown" in str(err.value), err.value


def test_fly_logs_the_truth_a_vehicle_sends_beside_the_estimate(tmp_path, monkeypatch, capsys):
    """GIVEN a scripted vehicle that accepts the truth stream and sends HIL_STATE_QUATERNION TRUTH_OFFSET_M out of
    its LOCAL_POSITION_NED (which is exactly on the helix)
    WHEN `groundstation fly` flies the mission
    THEN it asked for HIL_STATE_QUATERNION at 50 Hz once it was connected, the estimate's figures are unchanged
    (no error), the truth's are its offset (within the lat / lon quantum) over the same window, the truth error
    series is logged, the file says the same, and nothing is said about missing truth."""
    sent = []
    monkeypatch.setattr(ScriptedLink, "command",
                        lambda self, command, params, **_: sent.append((command, list(params))) or
                        D.MAV_RESULT_ACCEPTED)
    live = fly_scripted(tmp_path, monkeypatch, set(), truth=True)
    assert sent[0] == (D.MAV_CMD_SET_MESSAGE_INTERVAL, [D.MAVLINK_MSG_ID_HIL_STATE_QUATERNION,
                                                        1e6 / fly_module.TRUTH_RATE_HZ])
    assert live["ok"] and live["max_cross_track_m"] < 1e-3 and live["truth_logged"]
    assert live["truth_samples"] == live["samples"]
    assert live["truth_max_cross_track_m"] == pytest.approx(TRUTH_OFFSET_M, abs=QUANTUM_M)
    assert live["truth_rms_cross_track_m"] == pytest.approx(TRUTH_OFFSET_M, abs=QUANTUM_M)
    logged = summarize(live["log"])
    assert {k: logged[k] for k in live if k.startswith("truth_")} == {k: v for k, v in live.items()
                                                                      if k.startswith("truth_")}
    from groundstation.summary import read_log

    errors = read_log(live["log"])["series"]["errors/truth/cross_track_m"][1][:, 0]
    assert errors.size >= live["truth_samples"] - 1 and errors.max() == pytest.approx(TRUTH_OFFSET_M, abs=QUANTUM_M)
    assert "ground truth" not in capsys.readouterr().err


@pytest.mark.parametrize("accepted", [False, True], ids=["refused", "accepted but never sent"])
def test_without_truth_fly_flies_as_before_and_says_so_once(tmp_path, monkeypatch, capsys, accepted):
    """GIVEN a scripted vehicle that refuses HIL_STATE_QUATERNION (as the seed profile does: MAV_RESULT_DENIED), or
    accepts it and never sends one
    WHEN `groundstation fly` flies the mission
    THEN the flight and the estimate's figures are as before, no truth is logged, and fly says why once on stderr
    and in the log (status/truth, the summary's truth_status)."""
    result = D.MAV_RESULT_ACCEPTED if accepted else D.MAV_RESULT_DENIED
    monkeypatch.setattr(ScriptedLink, "command",
                        lambda self, command, params, **_: result if command == D.MAV_CMD_SET_MESSAGE_INTERVAL else
                        D.MAV_RESULT_ACCEPTED)
    live = fly_scripted(tmp_path, monkeypatch, set())
    assert live["ok"] and live["max_cross_track_m"] < 1e-3
    assert live["duration_s"] >= HELIX.duration_s * (1 - 1 / (POINTS - 1)) - 0.1
    assert not live["truth_logged"] and live["truth_samples"] == 0 and live["truth_max_cross_track_m"] is None
    err = capsys.readouterr().err
    assert err.count("no ground truth") == 1, err
    why = "accepted HIL_STATE_QUATERNION but none was logged" if accepted else f"MAV_RESULT {D.MAV_RESULT_DENIED}"
    assert why in err and why in live["truth_status"]
    assert summarize(live["log"])["truth_status"] == live["truth_status"]


OFFBOARD_MODE, LOITER_MODE, POSCTL_MODE = 6 << 16, (4 << 16) | (3 << 24), 3 << 16


def offboard_script(lost_at_s: float) -> list[list]:
    """A scripted offboard flight: in Hold at z0 above home until 2 s, then OFFBOARD at the helix start, flying it
    from 3 s, until the offboard-loss failsafe switches to POSCTL at lost_at_s (with PX4's STATUSTEXT)."""
    mav = D.MAVLink(None, srcSystem=1, srcComponent=1)
    start = frames.enu_to_ned(HELIX.evaluate(0.0)[:3])
    batches = []
    for k in range(int(12.0 * RATE_HZ)):
        t = k / RATE_HZ
        ms = int(round(t * 1000))
        if t < 2.0:
            pos, mode = (0.0, 0.0, -HELIX.z0_m), LOITER_MODE
        elif t < 3.0:
            pos, mode = tuple(start.tolist()), OFFBOARD_MODE
        else:
            pos = tuple(frames.enu_to_ned(HELIX.evaluate(min(t - 3.0, HELIX.duration_s))[:3]).tolist())
            mode = OFFBOARD_MODE if t < lost_at_s else POSCTL_MODE
        batch = [mav.local_position_ned_encode(ms, *pos, 0.0, 0.0, 0.0)]
        if k == 0:
            ready = D.MAV_SYS_STATUS_PREARM_CHECK | D.MAV_SYS_STATUS_SENSOR_GPS
            batch.append(mav.sys_status_encode(ready, ready, ready, 0, 12000, 0, 100, 0, 0, 0, 0, 0, 0))
        if k % (RATE_HZ // 5) == 0:
            batch.append(mav.heartbeat_encode(D.MAV_TYPE_QUADROTOR, D.MAV_AUTOPILOT_PX4, 128 | 1, mode, 4))
        if t >= lost_at_s and k == int(lost_at_s * RATE_HZ):
            batch.append(mav.statustext_encode(4, b"Offboard setpoints lost: failsafe Position"))
        parser = D.MAVLink(None)
        batches.append([parser.parse_buffer(m.pack(mav))[0] for m in batch])
    return batches


def test_regression_an_offboard_helix_the_vehicle_left_is_an_error_not_a_summary(tmp_path, monkeypatch):
    """Regression (under load at speedup 10 the vehicle's offboard-loss failsafe switched to POSCTL mid-helix, it
    held on the curve, and `fly` summarized a small cross-track error as a flown helix, ok).
    GIVEN a scripted offboard flight whose vehicle leaves OFFBOARD for POSCTL 2 s into the helix
    WHEN `groundstation fly --via offboard` flies it
    THEN it fails, naming the mode it left for and what the vehicle said."""
    ScriptedLink.script = offboard_script(lost_at_s=5.0)
    monkeypatch.setattr(fly_module, "VehicleLink", ScriptedLink)
    sent = []
    monkeypatch.setattr(ScriptedLink, "mav", SimpleNamespace(
        set_position_target_local_ned_send=lambda *fields: sent.append(fields)), raising=False)

    def recorder(path, helix, controller, via, rerun_url):
        return FlightRecorder(path, helix, controller=controller, via=via, rerun_url=None)

    flight = Flight(FlightConfig(connect="scripted", via="offboard", helix=HELIX, log_dir=tmp_path), recorder)
    try:
        with pytest.raises(fly_module.FlightError) as err:
            flight.run()
    finally:
        flight.close()
    assert "left OFFBOARD for POSCTL" in str(err.value) and "Offboard setpoints lost" in str(err.value), err.value
    assert sent  # the setpoints were streamed until then
