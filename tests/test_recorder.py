"""groundstation.recorder.FlightRecorder and groundstation.summary: a synthetic helix flight into a .rrd and back.

The flight is made of pymavlink messages built with the project's dialect: on the ground disarmed in Hold,
armed, AUTO.TAKEOFF straight up at home (the helix centre, R off the helix), AUTO.MISSION where the positions
follow the analytic helix pushed out radially by OFFSET_M (so their cross-track distance is exactly OFFSET_M)
between MISSION_ITEM_REACHED of the helix items, then a descent off the helix and AUTO.LAND.
"""

from __future__ import annotations

import math
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import pytest

from flightstack import frames
from flightstack.mavlink import dialect
from flightstack.reference.helix import Helix
from groundstation.recorder import FlightRecorder, px4_mode_name
from groundstation.summary import (
    cross_track_m,
    helix_reference_ned,
    helix_window_from_events,
    metrics_from_track,
    read_log,
    summarize,
)

pytestmark = pytest.mark.timeout(120)

D = dialect.load()
HELIX = Helix(radius_m=2.0, period_s=8.0, climb_m_s=0.2, z0_m=1.0, duration_s=6.0, ramp_s=1.0)
OFFSET_M = 0.05
RATE_HZ = 50
DT_MS = 1000 // RATE_HZ
ARM_S, TAKEOFF_S, MISSION_S, HELIX_START_S = 0.5, 1.0, 2.0, 3.0
HELIX_END_S = HELIX_START_S + HELIX.duration_s
LAND_S = HELIX_END_S + 1.0
END_S = LAND_S + 1.0
HELIX_ITEMS = (2, 7)  # seq of the first and the last helix waypoint of the synthetic mission
WALL0 = 1_700_000_000.0


def custom_mode(main: int, sub: int) -> int:
    return (main << 16) | (sub << 24)


LOITER, TAKEOFF, MISSION, LAND = (custom_mode(4, 3), custom_mode(4, 2), custom_mode(4, 4), custom_mode(4, 6))


def position_ned(t_s: float, offset_m: float = OFFSET_M) -> tuple[float, float, float]:
    """Where the synthetic vehicle is at sim time t_s (NED m, home at the origin; on the helix offset_m out)."""
    if t_s < TAKEOFF_S:
        return 0.0, 0.0, 0.0
    if t_s < HELIX_START_S:  # straight up at home, then out to the helix start
        climb = min(1.0, (t_s - TAKEOFF_S) / (MISSION_S - TAKEOFF_S))
        out = max(0.0, (t_s - MISSION_S) / (HELIX_START_S - MISSION_S))
        return 0.0, out * (HELIX.radius_m + offset_m), -climb * HELIX.z0_m
    if t_s <= HELIX_END_S:
        enu = HELIX.evaluate(t_s - HELIX_START_S)[:3]
        radial = np.array([enu[0], enu[1], 0.0]) / math.hypot(enu[0], enu[1])
        return tuple(frames.enu_to_ned(enu + offset_m * radial).tolist())
    end = frames.enu_to_ned(HELIX.evaluate(HELIX.duration_s)[:3])
    return float(end[0]), float(end[1]), float(end[2] + (t_s - HELIX_END_S))  # descending off the helix


def flight_messages() -> list[tuple[float, object]]:
    """(sim s, message) of the synthetic flight in send order."""
    mav = D.MAVLink(None, 1, 1)
    gcs = D.MAVLink(None, 255, 190)
    out = []
    last_mode = None
    reached = iter([(MISSION_S + 0.1, 0), (MISSION_S + 0.1, 1)]
                   + [(HELIX_START_S + k * HELIX.duration_s / 5, HELIX_ITEMS[0] + k) for k in range(6)]
                   + [(LAND_S - 0.1, 8)])
    next_reached = next(reached)
    for k in range(int(END_S * 1000) // DT_MS + 1):
        ms = k * DT_MS
        t = ms / 1000
        mode = LOITER if t < TAKEOFF_S else TAKEOFF if t < MISSION_S else MISSION if t < LAND_S else LAND
        armed = t >= ARM_S
        yaw = 0.1 * t
        out.append((t, mav.attitude_quaternion_encode(ms, math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2), 0.0, 0.0,
                                                      0.1)))
        out.append((t, mav.attitude_encode(ms, 0.01, -0.02, yaw, 0.001, 0.002, 0.1)))
        n, e, d = position_ned(t)
        out.append((t, mav.local_position_ned_encode(ms, n, e, d, 0.0, 0.0, 0.0)))
        # unstamped messages take the latest stamp: here that of the LOCAL_POSITION_NED just sent
        if ms % 1000 == 0 or (mode, armed) != last_mode:
            out.append((t, mav.heartbeat_encode(2, 12, 1 | (128 if armed else 0), mode, 4)))
            last_mode = (mode, armed)
        if ms % 1000 == 500:
            out.append((t, gcs.heartbeat_encode(6, 8, 0, 0, 4)))  # a GCS heartbeat: no mode change
        while next_reached is not None and next_reached[0] <= t:
            out.append((t, mav.mission_item_reached_encode(next_reached[1])))
            next_reached = next(reached, None)
        if ms == 2500:
            out.append((t, mav.statustext_encode(4, b"wind warning")))
            out.append((t, mav.statustext_encode(6, b"mission started")))
        out.append((t, mav.position_target_local_ned_encode(ms, 1, 0, n, e, d, 0, 0, 0, 0, 0, 0, yaw, 0.1)))
        out.append((t, mav.actuator_control_target_encode(ms * 1000 + 500, 0, [0.001 * k, -0.002, 0.003, 5.0 + t,
                                                                                0, 0, 0, 0])))
        if ms % 1000 == 0:
            out.append((t, mav.sys_status_encode(1, 1, 1, 100, 16000 - ms // 100, 500, 90, 0, 0, 0, 0, 0, 0)))
            out.append((t, mav.battery_status_encode(0, 1, 3, 2500, [4000] * 4 + [65535] * 6, 500, 10, -1, 90)))
    return out


def record(path: Path, messages, *, wall=lambda k, t: WALL0 + t, **kwargs) -> FlightRecorder:
    kwargs.setdefault("helix_items", HELIX_ITEMS)
    rec = FlightRecorder(path, HELIX, controller="pd", via="mission", **kwargs)
    for k, (t, msg) in enumerate(messages):
        rec.on_message(msg, wall(k, t))
    return rec


def rerun_cli() -> str:
    return str(Path(sys.executable).parent / "rerun")


def verify(path: Path) -> subprocess.CompletedProcess:
    return subprocess.run([rerun_cli(), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=60)


@pytest.fixture(scope="module")
def messages():
    return flight_messages()


@pytest.fixture(scope="module")
def flown(tmp_path_factory, messages):
    """(path, closed recorder) of the synthetic flight."""
    path = tmp_path_factory.mktemp("rec") / "nested" / "dir" / "flight.rrd"
    rec = record(path, messages)
    rec.close()
    return path, rec


def expected_track() -> tuple[np.ndarray, np.ndarray]:
    ms = np.arange(0, int(END_S * 1000) + 1, DT_MS)
    return ms / 1000, np.array([position_ned(m / 1000) for m in ms], dtype=np.float32).astype(np.float64)


def test_the_file_verifies_and_reads_back(flown):
    """GIVEN the synthetic flight recorded and closed WHEN read back THEN `rerun rrd verify` passes and read_log
    returns the positions on sim_time, the reference, the control outputs, the mode changes, texts and metadata."""
    path, _rec = flown
    result = verify(path)
    assert result.returncode == 0, result.stdout + result.stderr
    import rerun as rr

    assert len(rr.chunk.RrdReader(str(path)).blueprints()) == 1, "the default blueprint is in the file"
    log = read_log(path)
    assert log["complete"]
    times, positions = expected_track()
    np.testing.assert_array_equal(log["times_s"], times)
    np.testing.assert_array_equal(log["positions_ned_m"], positions)
    assert np.allclose(log["wall_time_s"], WALL0 + times, atol=1e-6)
    ref = log["reference_ned_m"]
    assert ref.shape == (2000, 3)
    np.testing.assert_allclose(ref, helix_reference_ned(HELIX, 2000), atol=1e-6)
    c = log["control"]
    n = times.size
    np.testing.assert_allclose(c["times_s"], times + 0.0005, atol=1e-12)
    np.testing.assert_allclose(c["thrust_n"], 5.0 + times)
    np.testing.assert_allclose(c["torque_n_m"], np.column_stack([0.001 * np.arange(n), np.full(n, -0.002),
                                                                  np.full(n, 0.003)]))
    assert log["mode_changes"] == [(0.0, "AUTO.LOITER", False), (ARM_S, "AUTO.LOITER", True),
                                   (TAKEOFF_S, "AUTO.TAKEOFF", True), (MISSION_S, "AUTO.MISSION", True),
                                   (LAND_S, "AUTO.LAND", True)]
    assert [seq for _, seq in log["reached"]] == list(range(9))
    assert [(text, level) for _, text, level in log["texts"]["status/text"]] == [("wind warning", "WARN"),
                                                                                ("mission started", "INFO")]
    assert log["meta"]["controller"] == "pd" and log["meta"]["via"] == "mission"
    assert log["meta"]["helix"]["period_s"] == HELIX.period_s and log["meta"]["helix_items"] == list(HELIX_ITEMS)
    for name in ("attitude/roll", "attitude/pitch", "attitude/yaw", "rates/p", "rates/q", "rates/r",
                 "position/ned", "setpoint/ned", "battery/voltage_v", "battery/remaining"):
        assert name in log["series"], name
    t_att, yaw = log["series"]["attitude/yaw"]
    np.testing.assert_allclose(yaw[:, 0], 0.1 * t_att)
    t_bat, volts = log["series"]["battery/voltage_v"]
    assert volts.shape[0] == 2 * int(END_S + 1) and np.all((volts > 15.0) & (volts <= 16.0))
    np.testing.assert_allclose(log["series"]["battery/remaining"][1], 0.9)


def test_summary_from_the_file_equals_the_live_metrics_and_the_known_offset(flown):
    """GIVEN the recorded flight WHEN summarized from the file alone THEN the figures equal metrics_from_track on
    the recorder's live arrays (and its own metrics()), the helix window is the mission items' span, and the
    cross-track error is the radial offset built into the flight."""
    path, rec = flown
    s = summarize(path)
    window, rule = rec.helix_window()
    assert rule == s["window_rule"] == "mission items"
    assert window == (HELIX_START_S, HELIX_END_S)
    live = metrics_from_track(*rec.track(), HELIX, window)
    # a mission does not fly on the helix's clock, so its summary has no time-indexed error
    live = {k: v for k, v in live.items() if "time_indexed" not in k}
    assert {k: s[k] for k in live} == live
    assert not any("time_indexed" in k for k in s)
    assert {k: v for k, v in rec.metrics().items()} == {k: s[k] for k in rec.metrics()}
    assert s["samples"] == HELIX.duration_s * RATE_HZ + 1
    assert s["duration_s"] == pytest.approx(HELIX.duration_s)
    assert s["max_cross_track_m"] == pytest.approx(OFFSET_M, abs=2e-6)
    assert s["rms_cross_track_m"] == pytest.approx(OFFSET_M, abs=2e-6)
    assert metrics_from_track(*rec.track(), HELIX, window)["max_time_indexed_m"] == pytest.approx(OFFSET_M, abs=2e-6)
    assert s["controller"] == "pd" and s["complete"]


def test_cross_track_distance_is_exact_off_the_samples():
    """Points pushed radially off the helix by 0 .. 0.5 m lie at that distance within the chord sag of the dense
    curve (< 0.5 um), not within the sample spacing (2 mm)."""
    t = np.linspace(0.0, HELIX.duration_s, 997)
    enu = HELIX.sample(t)[:, :3]
    radial = np.column_stack([enu[:, 0], enu[:, 1], np.zeros(t.size)]) / HELIX.radius_m
    for offset in (0.0, 0.001, 0.05, 0.5):
        d = cross_track_m(frames.enu_to_ned(enu + offset * radial), HELIX)
        np.testing.assert_allclose(d, offset, rtol=0, atol=5e-7)


def test_the_sim_time_timeline_does_not_depend_on_wall_time(tmp_path, messages):
    """GIVEN the same messages recorded with wall times that jump around and with time.time() WHEN read back THEN
    sim_time, positions and controls are identical; only the wall_time timeline differs."""
    rng = np.random.default_rng(3)
    jitter = rng.uniform(-100.0, 100.0, len(messages))
    a = record(tmp_path / "a.rrd", messages, wall=lambda k, t: WALL0 + 5000.0 + jitter[k])
    b = record(tmp_path / "b.rrd", messages, wall=lambda k, t: None, flush_rows=7)
    a.close()
    b.close()
    la, lb = read_log(tmp_path / "a.rrd"), read_log(tmp_path / "b.rrd")
    np.testing.assert_array_equal(la["times_s"], lb["times_s"])
    np.testing.assert_array_equal(la["positions_ned_m"], lb["positions_ned_m"])
    for key in ("times_s", "thrust_n", "torque_times_s", "torque_n_m"):
        np.testing.assert_array_equal(la["control"][key], lb["control"][key])
    assert la["mode_changes"] == lb["mode_changes"]
    assert not np.allclose(la["wall_time_s"], lb["wall_time_s"])
    assert summarize(tmp_path / "a.rrd")["max_cross_track_m"] == summarize(tmp_path / "b.rrd")["max_cross_track_m"]


def test_helix_window_rules(tmp_path, messages):
    """Markers come first, then the mission items, then the armed AUTO.MISSION / OFFBOARD stretch, else all."""
    modes = [(0.0, "AUTO.LOITER", False), (1.0, "AUTO.LOITER", True), (2.0, "AUTO.MISSION", True),
             (9.0, "AUTO.LAND", True)]
    reached = [(3.0, 2), (8.0, 7)]
    assert helix_window_from_events(modes, reached, [(4.0, "start"), (5.0, "end")], (2, 7)) == ((4.0, 5.0),
                                                                                             "markers")
    assert helix_window_from_events(modes, reached, [(4.0, "start")], (2, 7)) == ((4.0, None), "markers")
    assert helix_window_from_events(modes, reached, [], (2, 7)) == ((3.0, 8.0), "mission items")
    assert helix_window_from_events(modes, reached[:1], [], (2, 7)) == ((3.0, None), "mission items")
    assert helix_window_from_events(modes, reached, [], None) == ((2.0, 9.0), "mode")
    assert helix_window_from_events(modes, reached, [], None, via="offboard") == (None, "all")
    offboard = [(0.0, "POSCTL", True), (1.0, "OFFBOARD", True)]
    assert helix_window_from_events(offboard, [], [], None, via="offboard") == ((1.0, None), "mode")
    assert helix_window_from_events([], [], [], None) == (None, "all")

    # recorded: markers beat the mission items; without helix_items the AUTO.MISSION stretch counts
    rec = record(tmp_path / "m.rrd", messages)
    rec.mark_helix_start(HELIX_START_S + 1.0)
    rec.mark_helix_end(HELIX_START_S + 2.0)
    rec.close()
    s = summarize(tmp_path / "m.rrd")
    assert s["window_rule"] == "markers" and s["helix_window_s"] == [HELIX_START_S + 1.0, HELIX_START_S + 2.0]
    assert s["samples"] == RATE_HZ + 1 and s == {**rec.metrics(), **{k: s[k] for k in s if k not in rec.metrics()}}
    rec = record(tmp_path / "n.rrd", messages, helix_items=None)
    rec.close()
    s = summarize(tmp_path / "n.rrd")
    assert s["window_rule"] == "mode" and s["helix_window_s"] == [MISSION_S, LAND_S]
    assert s["max_cross_track_m"] > 0.5  # the approach from the centre and the descent are not on the helix


def test_missing_or_corrupt_logs_give_value_errors(tmp_path, flown):
    """summarize / read_log raise ValueError with a message for a missing, empty, garbage, truncated or foreign
    file; a recorder cannot be opened on a directory."""
    path, _ = flown
    with pytest.raises(ValueError, match="not found"):
        summarize(tmp_path / "missing.rrd")
    (tmp_path / "empty.rrd").write_bytes(b"")
    (tmp_path / "garbage.rrd").write_bytes(b"this is not a rerun file" * 10)
    (tmp_path / "cut.rrd").write_bytes(path.read_bytes()[:300])
    for name in ("empty.rrd", "garbage.rrd", "cut.rrd"):
        with pytest.raises(ValueError, match="cannot read Rerun log"):
            summarize(tmp_path / name)
    with pytest.raises(ValueError, match="not a file"):
        summarize(tmp_path)
    import rerun as rr

    foreign = rr.RecordingStream("other")
    foreign.save(str(tmp_path / "foreign.rrd"))
    foreign.log("x", rr.Scalars(1.0))
    foreign.flush()
    foreign.disconnect()
    with pytest.raises(ValueError, match="not a flightstack ground-station log"):
        summarize(tmp_path / "foreign.rrd")
    (tmp_path / "adir.rrd").mkdir()
    with pytest.raises(ValueError, match="cannot open"):
        FlightRecorder(tmp_path / "adir.rrd", HELIX)
    with pytest.raises(ValueError):
        summarize(tmp_path / "adir.rrd")


def test_close_is_idempotent_and_the_recorder_is_a_context_manager(tmp_path, messages):
    with FlightRecorder(tmp_path / "cm.rrd", HELIX, via="offboard") as rec:
        for _, msg in messages[:500]:
            rec.on_message(msg)
        rec.log_error(1.0, 0.01, 0.02)
        rec.log_error(1.02, 0.011)
    assert rec.closed
    rec.close()
    rec.on_message(messages[600][1])  # ignored after close
    assert verify(tmp_path / "cm.rrd").returncode == 0
    log = read_log(tmp_path / "cm.rrd")
    assert log["series"]["errors/cross_track_m"][1][:, 0].tolist() == [0.01, 0.011]
    assert log["series"]["errors/time_indexed_m"][0].tolist() == [1.0]
    assert log["times_s"].size == rec.track()[0].size


def test_px4_mode_names():
    names = {(4, 3): "AUTO.LOITER", (4, 2): "AUTO.TAKEOFF", (4, 4): "AUTO.MISSION", (4, 5): "AUTO.RTL",
             (4, 6): "AUTO.LAND", (3, 0): "POSCTL", (6, 0): "OFFBOARD"}
    for (main, sub), name in names.items():
        assert px4_mode_name(custom_mode(main, sub)) == name
    assert px4_mode_name(custom_mode(4, 42)) == "MODE(4/42)"


def test_mission_helix_items_match_the_mission_helper():
    from groundstation.mission import NAV_WAYPOINT, helix_mission
    from groundstation.summary import mission_helix_items

    items = helix_mission(Helix(), (47.4, 8.5, 488.0), 20)
    first, last = mission_helix_items(20)
    assert [k for k, it in enumerate(items) if it.command == NAV_WAYPOINT] == list(range(first, last + 1))


# ---------------------------------------------------------------------------------------------------------------
# Ground truth (HIL_STATE_QUATERNION) beside the estimate
# ---------------------------------------------------------------------------------------------------------------

#: The synthetic truth is the helix pushed out by this much (the estimate by OFFSET_M).
TRUTH_OFFSET_M = 0.2
#: The vehicle's GPS_GLOBAL_ORIGIN (lat_e7, lon_e7, alt_mm) and when it is first sent (sim s).
ORIGIN_INT = (473977420, 85455940, 488000)
ORIGIN_S = 1.0
#: Truth samples are stamped this far after the positions (us): their own time_usec, not the latest stamp.
TRUTH_LAG_US = 10_000
#: Largest error (m) of a local position sent as lat / lon 1e-7 deg (1.1 cm of latitude) and alt mm.
QUANTUM_M = 0.01
TRUTH_YAW_RAD = 0.3


def truth_projection() -> frames.LocalProjection:
    return frames.LocalProjection(ORIGIN_INT[0] / 1e7, ORIGIN_INT[1] / 1e7, ORIGIN_INT[2] / 1000)


def with_truth(messages) -> list[tuple[float, object]]:
    """The synthetic flight plus GPS_GLOBAL_ORIGIN (1 Hz from ORIGIN_S) and a HIL_STATE_QUATERNION TRUTH_LAG_US
    after every position, from the start (those before the origin cannot be placed)."""
    mav = D.MAVLink(None, 1, 1)
    projection = truth_projection()
    q = [math.cos(TRUTH_YAW_RAD / 2), 0.0, 0.0, math.sin(TRUTH_YAW_RAD / 2)]
    out = []
    for t, msg in messages:
        out.append((t, msg))
        if msg.get_type() != "LOCAL_POSITION_NED":
            continue
        if t >= ORIGIN_S and msg.time_boot_ms % 1000 == 0:
            out.append((t, mav.gps_global_origin_encode(*ORIGIN_INT, msg.time_boot_ms * 1000)))
        lat, lon, alt = projection.to_global_int(*position_ned(t, TRUTH_OFFSET_M))
        out.append((t, mav.hil_state_quaternion_encode(msg.time_boot_ms * 1000 + TRUTH_LAG_US, q, 0, 0, 0, lat, lon,
                                                       alt, 0, 0, 0, 0, 0, 0, 0, 0)))
    return out


def expected_truth() -> tuple[np.ndarray, np.ndarray]:
    """(sim s, NED m as stored) of the truth samples the recorder can place (from the first origin on)."""
    projection = truth_projection()
    ms = np.arange(int(ORIGIN_S * 1000), int(END_S * 1000) + 1, DT_MS)
    p = [projection.to_local_int(*projection.to_global_int(*position_ned(m / 1000, TRUTH_OFFSET_M))) for m in ms]
    return (ms * 1000 + TRUTH_LAG_US) / 1e6, np.array(p, dtype=np.float32).astype(np.float64)


@pytest.fixture(scope="module")
def flown_with_truth(tmp_path_factory, messages):
    """(path, closed recorder) of the synthetic flight with its ground truth and a truth error series."""
    path = tmp_path_factory.mktemp("truth") / "flight.rrd"
    rec = record(path, with_truth(messages))
    rec.note_truth("ground truth: HIL_STATE_QUATERNION at 50 Hz")
    rec.log_truth_error(HELIX_START_S, 0.2)
    rec.log_truth_error(HELIX_START_S + 0.02, 0.21)
    rec.close()
    return path, rec


def test_the_truth_is_logged_in_the_local_frame_beside_the_estimate(flown_with_truth):
    """GIVEN the synthetic flight with GPS_GLOBAL_ORIGIN and HIL_STATE_QUATERNION (global truth) recorded
    WHEN read back
    THEN world/truth_path holds the truth in local NED (the origin's projection, on its own time_usec), those
    before the first origin are dropped and counted, world/truth carries the pose converted like world/vehicle
    (MAVLink w, x, y, z -> x, y, z, w), the estimate is unchanged, and the truth error series is there."""
    import pyarrow as pa
    import rerun as rr

    path, rec = flown_with_truth
    assert verify(path).returncode == 0
    log = read_log(path)
    t, p = expected_truth()
    np.testing.assert_array_equal(log["truth_times_s"], t)
    np.testing.assert_array_equal(log["truth_positions_ned_m"], p)
    assert np.abs(p - np.array([position_ned(ti - TRUTH_LAG_US / 1e6, TRUTH_OFFSET_M) for ti in t])).max() < \
        QUANTUM_M
    assert rec.truth_dropped == ORIGIN_S * RATE_HZ
    np.testing.assert_array_equal(log["times_s"], expected_track()[0])
    np.testing.assert_array_equal(log["positions_ned_m"], expected_track()[1])
    assert log["series"]["truth/ned"][1].shape == (t.size, 3)
    assert log["series"]["errors/truth/cross_track_m"][1][:, 0].tolist() == [0.2, 0.21]
    assert log["truth_status"] == "ground truth: HIL_STATE_QUATERNION at 50 Hz"
    store = rr.chunk.RrdReader(str(path)).stream().collect()
    chunks = [c for c in store.stream().to_chunks() if c.entity_path == "/world/truth" and not c.is_static]
    pose = pa.Table.from_batches([c.to_record_batch() for c in chunks])
    quats = np.array(pose["Transform3D:quaternion"].to_pylist(), dtype=np.float64).reshape(-1, 4)
    assert quats.shape[0] == t.size
    np.testing.assert_allclose(quats[0], [0.0, 0.0, math.sin(TRUTH_YAW_RAD / 2), math.cos(TRUTH_YAW_RAD / 2)],
                               atol=1e-7)


def test_the_summary_reports_the_truth_beside_the_estimate(flown_with_truth, flown, capsys):
    """GIVEN the synthetic flight with truth, and the same flight without (a log as written before the truth)
    WHEN summarized from the file, live, and by `groundstation summary`
    THEN the estimate's keys are exactly those of the log without truth, the truth_* keys are metrics_from_track
    of the truth over the same window (cross-track TRUTH_OFFSET_M within the lat / lon quantum), live equals
    the file, and the human summary prints the truth's line."""
    from groundstation.cli import main

    path, rec = flown_with_truth
    s = summarize(path)
    plain = summarize(flown[0])
    window = (HELIX_START_S, HELIX_END_S)
    assert s["window_rule"] == "mission items" and s["helix_window_s"] == list(window)
    estimate_keys = [k for k in plain if k != "path" and not k.startswith("truth_")]
    assert "max_cross_track_m" in estimate_keys and {k: s[k] for k in estimate_keys} == \
        {k: plain[k] for k in estimate_keys}
    truth = metrics_from_track(*expected_truth(), HELIX, window)
    assert {k: s["truth_" + k] for k in truth if k != "helix_window_s" and "time_indexed" not in k} == \
        {k: v for k, v in truth.items() if k != "helix_window_s" and "time_indexed" not in k}
    assert not any("time_indexed" in k for k in s)  # a mission: as the estimate's
    assert s["truth_samples"] == HELIX.duration_s * RATE_HZ  # stamped 10 ms after the window's first position
    assert s["truth_max_cross_track_m"] == pytest.approx(TRUTH_OFFSET_M, abs=QUANTUM_M)
    assert s["truth_rms_cross_track_m"] == pytest.approx(TRUTH_OFFSET_M, abs=QUANTUM_M)
    assert s["truth_logged"] is True and s["truth_status"] == rec.truth_status
    live = rec.metrics()
    assert live == {k: s[k] for k in live}
    capsys.readouterr()
    assert main(["summary", str(path)]) == 0
    out = capsys.readouterr().out
    assert "cross-track to the helix: max 5.00 cm" in out
    assert f"ground truth (HIL_STATE_QUATERNION): max cross-track {s['truth_max_cross_track_m'] * 100:.2f} cm" in out


def test_a_log_without_truth_summarizes_and_says_so(tmp_path, flown, messages, capsys):
    """GIVEN a log with no truth (written before it existed), and one whose vehicle refused the truth (seed
    profile: the recorder was told why)
    WHEN summarized
    THEN the estimate's figures are there as before, the truth's are None with 0 samples, truth_logged is False,
    truth_status is None resp. the reason, and the human summary prints no truth line resp. the reason."""
    from groundstation.cli import main

    old = summarize(flown[0])
    assert old["max_cross_track_m"] == pytest.approx(OFFSET_M, abs=2e-6)
    assert old["truth_samples"] == 0 and old["truth_max_cross_track_m"] is None
    assert old["truth_rms_cross_track_m"] is None
    assert old["truth_logged"] is False and old["truth_status"] is None
    capsys.readouterr()
    assert main(["summary", str(flown[0])]) == 0
    assert "truth" not in capsys.readouterr().out
    reason = "no ground truth: the vehicle did not accept HIL_STATE_QUATERNION (MAV_RESULT 4)"
    rec = record(tmp_path / "seed.rrd", messages)
    rec.note_truth(reason, "WARN")
    rec.close()
    s = summarize(tmp_path / "seed.rrd")
    assert s["truth_logged"] is False and s["truth_status"] == reason and s["truth_max_cross_track_m"] is None
    assert s["max_cross_track_m"] == old["max_cross_track_m"]
    assert main(["summary", str(tmp_path / "seed.rrd")]) == 0
    out = capsys.readouterr().out
    assert reason in out and "cross-track to the helix" in out


def _blueprint(path: Path) -> dict[str, dict]:
    """{blueprint entity path: {component column: first row's value}} of the file's default blueprint."""
    import rerun as rr

    reader = rr.chunk.RrdReader(str(path))
    out: dict[str, dict] = {}
    for c in reader.stream(store=reader.blueprints()[0]).collect().stream().to_chunks():
        batch = c.to_record_batch()
        row = out.setdefault(c.entity_path, {})
        for name in batch.schema.names:
            if ":" in name and "log_time" not in name:
                row[name] = batch[name].to_pylist()[0]
    return out


def _chunks(path: Path, entity: str) -> list:
    import rerun as rr

    return [c for c in rr.chunk.RrdReader(str(path)).stream().collect().stream().to_chunks()
            if c.entity_path == entity]


def _rgb(packed) -> np.ndarray:
    """N x 3 RGB of Rerun's packed 0xRRGGBBAA colours."""
    p = np.asarray(packed, dtype=np.uint32)
    return np.stack([(p >> 24) & 0xFF, (p >> 16) & 0xFF, (p >> 8) & 0xFF], axis=1).astype(np.uint8)


def test_the_blueprint_opens_on_sim_time_with_the_line_quad_and_docked_status_log(flown):
    """GIVEN the recorded flight WHEN its default blueprint is read back from the file THEN the time panel opens on
    sim_time following the data, the root splits the 3D view and plots from a status log docked along the bottom,
    and the 3D view of /world draws everything but the world/path points (the line draws the path)."""
    bp = _blueprint(flown[0])
    assert bp["/time_panel"]["TimePanelBlueprint:timeline"] == ["sim_time"]
    assert bp["/time_panel"]["TimePanelBlueprint:play_state"] == [3]  # PlayState.Following
    views = {k: v for k, v in bp.items() if k.startswith("/view/") and "ViewBlueprint:class_identifier" in v}
    root_id = uuid.UUID(bytes=bytes(bp["/viewport"]["ViewportBlueprint:root_container"][0]))
    root = bp[f"/container/{root_id}"]
    assert root["ContainerBlueprint:container_kind"] == [3]  # vertical
    assert root["ContainerBlueprint:row_shares"][0] > root["ContainerBlueprint:row_shares"][1]
    docked = views["/" + root["ContainerBlueprint:contents"][-1]]
    assert docked["ViewBlueprint:class_identifier"] == ["TextLog"]
    assert docked["ViewBlueprint:space_origin"] == ["/status"]
    (space,) = [k for k, v in views.items() if v["ViewBlueprint:class_identifier"] == ["3D"]]
    assert bp[space + "/ViewContents"]["ViewContents:query"] == ["+ /world/**", "- /world/path"]
    ref = helix_reference_ned(HELIX, 2000)
    eye = bp[space + "/EyeControls3D"]
    np.testing.assert_allclose(eye["EyeControls3D:look_target"][0], (ref.min(axis=0) + ref.max(axis=0)) / 2,
                               atol=1e-5)  # framed on the helix
    assert eye["EyeControls3D:position"][0][2] < ref[:, 2].min(), "the camera looks down from above the helix"


def test_the_flown_line_joins_the_positions_coloured_by_cross_track_error(flown):
    """GIVEN the recorded flight (on the helix OFFSET_M out; straight up at home, R off it, before) WHEN
    world/path_line is read back THEN it has one segment per position, from the previous position to this one,
    coloured by path_colours of that position's cross-track error: OFFSET_M's colour on the helix, the last
    (red) colour at home."""
    import pyarrow as pa

    from groundstation.recorder import PATH_ERROR_COLOURS, path_colours

    path, _rec = flown
    table = pa.Table.from_batches([c.to_record_batch() for c in _chunks(path, "/world/path_line")
                                   if not c.is_static]).sort_by("sim_time")
    times, positions = expected_track()
    np.testing.assert_array_equal(table["sim_time"].cast(pa.int64()).to_numpy(), np.rint(times * 1e9))
    strips = table["LineStrips3D:strips"].combine_chunks().flatten().flatten().flatten()
    seg = np.asarray(strips.to_numpy(zero_copy_only=False), dtype=np.float64).reshape(-1, 2, 3)
    np.testing.assert_array_equal(seg[:, 1], positions)
    np.testing.assert_array_equal(seg[1:, 0], positions[:-1])
    colours = _rgb(table["LineStrips3D:colors"].combine_chunks().flatten().to_numpy(zero_copy_only=False))
    np.testing.assert_array_equal(colours, path_colours(cross_track_m(positions, HELIX)))
    on_helix = (times > HELIX_START_S + 0.1) & (times < HELIX_END_S - 0.1)
    assert (colours[on_helix] == path_colours([OFFSET_M])[0]).all()
    assert (colours[times < TAKEOFF_S] == PATH_ERROR_COLOURS[-1][1]).all()


def test_path_colours_follow_the_stops():
    """path_colours is each stop's colour at the stop, linear between stops and the end colours beyond them."""
    from groundstation.recorder import PATH_ERROR_COLOURS, path_colours

    (e0, c0), (e1, c1) = PATH_ERROR_COLOURS[0], PATH_ERROR_COLOURS[1]
    got = path_colours([e0 - 1.0, e0, (e0 + e1) / 2, e1, PATH_ERROR_COLOURS[-1][0] + 10.0])
    assert got.dtype == np.uint8 and got.shape == (5, 3)
    assert got[0].tolist() == list(c0) and got[1].tolist() == list(c0) and got[3].tolist() == list(c1)
    np.testing.assert_allclose(got[2], (np.array(c0) + np.array(c1)) / 2, atol=0.5)
    assert got[4].tolist() == list(PATH_ERROR_COLOURS[-1][1])


def test_the_quad_is_a_static_plus_quadrotor_under_the_vehicle_pose(flown):
    """GIVEN the recorded flight WHEN world/vehicle/quad is read back THEN it is static only (it follows the pose of
    world/vehicle at no cost per frame) and draws the + airframe: two arms through the centre along body x and y
    of the airframe's arm length each way, and one disc centred on each arm end."""
    from sitl.airframe import Airframe

    path, _rec = flown
    chunks = _chunks(path, "/world/vehicle/quad")
    assert chunks and all(c.is_static for c in chunks)
    strips = chunks[-1].to_record_batch()["LineStrips3D:strips"].to_pylist()[0]
    arm = Airframe().arm_length_m
    arms = [np.asarray(s) for s in strips[:2]]
    np.testing.assert_allclose(arms[0], [[arm, 0, 0], [-arm, 0, 0]], atol=1e-6)
    np.testing.assert_allclose(arms[1], [[0, -arm, 0], [0, arm, 0]], atol=1e-6)  # FLU +y (rotor 2) is FRD -y
    discs = [np.asarray(s) for s in strips[2:]]
    centres = [d[:-1].mean(axis=0) for d in discs]  # closed rings: the last point is the first
    np.testing.assert_allclose(centres, [[arm, 0, 0], [0, -arm, 0], [-arm, 0, 0], [0, arm, 0]], atol=1e-6)
    for d, c in zip(discs, centres, strict=True):
        np.testing.assert_allclose(d[0], d[-1], atol=1e-7)
        radius = np.linalg.norm(d - c, axis=1)
        assert 0 < radius.min() and np.ptp(radius) < 1e-6 and radius.max() < arm, "a disc inside its arm's reach"
    transforms = [c for c in _chunks(path, "/world/vehicle") if not c.is_static]
    assert sum(c.num_rows for c in transforms) == expected_track()[0].size
