"""Persistence over loopback with real `flightstack run --state-dir` processes: parameters and plans survive a
stop and a kill -9, failed uploads leave the stored mission, and the restart test of issue 6 (kill -9 at seeded
random moments, in flight and while saving, 100 times: every restart comes up disarmed with the complete old
or the complete new mission and untorn parameters). GIVEN / WHEN / THEN.
"""

from __future__ import annotations

import contextlib
import math
import os
import random
import signal
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from flightstack.mission.protocol import ITEM_TIMEOUT_S, MAX_RETRIES
from flightstack.state import PLANS_FILE, TMP_MARK
from tests.support.mavclient import (
    MODES,
    PARAM_INT32,
    PARAM_REAL32,
    VEHICLE_COMPID,
    VEHICLE_SYSID,
    MavClient,
    int32_to_wire,
    mavlink,
    wire_to_int32,
)
from tests.support.mission_gcs import (
    ACCEPTED,
    CANCELLED,
    ERROR,
    FENCE,
    FENCE_CIRCLE_EXCLUSION,
    INVALID_PARAM5_X,
    MISSION,
    RALLY,
    RALLY_POINT,
    UNSUPPORTED,
    MissionGcs,
    WireItem,
    ext,
    f32,
    keys,
    received_key,
    waypoint,
)
from tests.support.vehicle import VehicleProcess, free_udp_port
from tests.test_mission_loopback import big_mission

SPEEDUP = 10.0
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED


@contextlib.contextmanager
def vehicle(state_dir: Path, *extra: str, speedup: float = SPEEDUP) -> Iterator[tuple[VehicleProcess, MavClient]]:
    """`flightstack run --state-dir state_dir` on a free udpin port and a connected client; both closed after."""
    port = free_udp_port()
    proc = VehicleProcess("--mavlink", f"udpin:127.0.0.1:{port}", "--speedup", f"{speedup:g}",
                          "--state-dir", str(state_dir), *extra)
    client = None
    try:
        client = MavClient(port)
        client.connect()
        yield proc, client
    finally:
        if client is not None:
            client.close()
        proc.stop()


def kill9(proc: VehicleProcess) -> None:
    """SIGKILL the vehicle and reap it."""
    os.kill(proc.proc.pid, signal.SIGKILL)
    proc.proc.wait(timeout=10)


def assert_disarmed_in_hold(client: MavClient) -> None:
    """The vehicle's first HEARTBEATs: disarmed, in Hold (AUTO.LOITER), on the ground (standby)."""
    hb = client.heartbeat_msg()
    assert not hb.base_mode & ARMED, f"came up armed: base_mode {hb.base_mode:#x}"
    assert hb.custom_mode == MODES["AUTO.LOITER"], f"came up in custom_mode {hb.custom_mode:#x}"
    assert hb.system_status == mavlink.MAV_STATE_STANDBY, hb


def param_list(client: MavClient, timeout_s: float = 10.0) -> dict[str, tuple[float, int]]:
    """Every parameter (PARAM_REQUEST_LIST): name -> (wire value, type); NaN-free by construction."""
    client.drain()
    client.mav.param_request_list_send(VEHICLE_SYSID, VEHICLE_COMPID)
    got: dict[int, tuple[str, float, int]] = {}
    total = None
    for msg in client.messages(timeout_s):
        if msg.get_type() == "PARAM_VALUE" and msg.param_id != "_HASH_CHECK":  # PX4's hash is no parameter
            got[msg.param_index] = (msg.param_id, msg.param_value, msg.param_type)
            total = msg.param_count
            if len(got) == total:
                return {name: (value, ptype) for name, value, ptype in got.values()}
    raise AssertionError(f"PARAM_REQUEST_LIST: {len(got)} of {total} parameters in {timeout_s} s")


def download_keys(gcs: MissionGcs, mission_type: int = MISSION) -> tuple[list[tuple], int]:
    """(the plan in WireItem.key() form, MISSION_COUNT.opaque_id)."""
    count, items = gcs.download(mission_type)
    return [received_key(m) for m in items], count.opaque_id


def upload_ok(gcs: MissionGcs, items: list[WireItem], mission_type: int = MISSION) -> int:
    """Upload; must be ACCEPTED; the plan id."""
    ack = gcs.upload(items, mission_type).ack
    assert ack.type == ACCEPTED, ack
    return ack.opaque_id


# ---------------------------------------------------------------------------------------------------------------


@pytest.mark.timeout(90)
def test_parameters_and_plans_survive_a_restart(tmp_path):
    """GIVEN a vehicle with a state directory, whose parameters were set (REAL32, INT32, the inner loop
    switched to SMC by CTRL_TYPE) and which holds an uploaded 60-item mission, a fence and a rally plan
    WHEN it is stopped in flight (SIGTERM while armed, after a takeoff) and started again with the same
    --state-dir, then once more with --controller bsc
    THEN it comes up disarmed in Hold; every parameter (PARAM_REQUEST_LIST, compared value for value) is as
    before; the mission, fence and rally download item for item as uploaded with the same plan ids in
    MISSION_COUNT and MISSION_CURRENT; the ready line names the stored controller; the explicit --controller
    wins over the stored CTRL_TYPE and the other parameters stay."""
    state = tmp_path / "state"
    mission = big_mission(60)
    fence = [waypoint(30.0, 30.0, 0.0, hold_s=5.0, yaw_deg=0.0, command=FENCE_CIRCLE_EXCLUSION)]
    rally = [waypoint(-4.0, 3.0, 10.0, command=RALLY_POINT)]
    with vehicle(state) as (proc, client):
        client.set_param_real("MPC_XY_CRUISE", 7.5)
        client.set_param_real("PD_KP_Z", 3.25)
        client.set_param_int("COM_OBL_RC_ACT", 4)
        client.set_param_int("CTRL_TYPE", 1)
        gcs = MissionGcs(client)
        ids = {MISSION: upload_ok(gcs, mission), FENCE: upload_ok(gcs, fence, FENCE),
               RALLY: upload_ok(gcs, rally, RALLY)}
        before = param_list(client)
        client.wait_ready()
        assert client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mavlink.MAV_RESULT_ACCEPTED
        nan = math.nan
        assert client.command(mavlink.MAV_CMD_NAV_TAKEOFF, nan, nan, nan, nan, nan, nan, nan).result == 0
        client.wait_armed(True)
        assert proc.stop() == 0
    with vehicle(state) as (proc, client):
        assert "controller smc" in proc.ready, proc.ready
        assert_disarmed_in_hold(client)
        assert param_list(client) == before
        gcs = MissionGcs(client)
        for mission_type, items in ((MISSION, mission), (FENCE, fence), (RALLY, rally)):
            got, opaque = download_keys(gcs, mission_type)
            assert got == keys(items), f"plan type {mission_type} changed over the restart"
            assert opaque == ids[mission_type], f"plan type {mission_type}: id {opaque} != {ids[mission_type]}"
        current = gcs.mission_current()
        assert (current.mission_id, current.fence_id, current.rally_points_id) == (ids[MISSION], ids[FENCE],
                                                                                   ids[RALLY])
    with vehicle(state, "--controller", "bsc") as (proc, client):
        assert "controller bsc" in proc.ready, proc.ready
        after = param_list(client)
        assert wire_to_int32(after["CTRL_TYPE"][0]) == 2
        assert {k: v for k, v in after.items() if k != "CTRL_TYPE"} == {
            k: v for k, v in before.items() if k != "CTRL_TYPE"}


@pytest.mark.timeout(90)
def test_interrupted_cancelled_and_invalid_uploads_leave_the_stored_mission(tmp_path):
    """GIVEN a vehicle with a state directory holding an accepted 5-item mission A
    WHEN uploads of other missions are cancelled (MISSION_ACK OPERATION_CANCELLED after 3 items), carry an item
    with an impossible latitude (95 deg) or an unsupported command (9999), are abandoned by the GCS until the
    vehicle gives up (MISSION_ACK ERROR), and finally one is abandoned mid-way and the vehicle killed (-9)
    THEN each failed upload ends as the protocol says, the vehicle still holds A (download, id) after each,
    the stored plans file is never rewritten, and after the restart the vehicle holds A with A's id."""
    state = tmp_path / "state"
    a = [waypoint(1.0 + k, -2.0 * k, 7.0, yaw_deg=10.0 * k) for k in range(5)]
    other = [waypoint(k, k, 4.0) for k in range(8)]
    with vehicle(state, "--duration", "3000") as (proc, client):
        gcs = MissionGcs(client)
        a_id = upload_ok(gcs, a)
        stored = (state / PLANS_FILE).read_bytes()

        def still_a() -> None:
            assert download_keys(gcs) == (keys(a), a_id), "the accepted mission changed"
            assert (state / PLANS_FILE).read_bytes() == stored, "a failed upload rewrote the stored plans"

        # cancelled
        client.drain()
        gcs.send_count(len(other))
        gcs.answer(other, stop_after=3)
        gcs.send_ack(CANCELLED)
        still_a()
        # invalid: impossible coordinates, unsupported command
        for change, result in ((dict(x=950_000_000), INVALID_PARAM5_X), (dict(command=9999), UNSUPPORTED)):
            items = list(other)
            items[4] = WireItem(**{**other[4].__dict__, **change})
            ack = gcs.upload(items).ack
            assert ack.type == result, f"MISSION_ACK {ack.type}, expected {result}"
            still_a()
        # interrupted: the GCS stops answering, the vehicle re-requests, then gives up
        client.drain()
        gcs.send_count(len(other))
        gcs.answer(other, stop_after=3)
        deadline_s = (MAX_RETRIES + 3) * ITEM_TIMEOUT_S + 5.0
        ack = ext(client.wait("MISSION_ACK", deadline_s, "MISSION_ACK ending the abandoned upload"))
        assert ack.type == ERROR, ack
        still_a()
        # interrupted, then killed
        client.drain()
        gcs.send_count(len(other))
        gcs.answer(other, stop_after=len(other) - 1)
        kill9(proc)
    assert (state / PLANS_FILE).read_bytes() == stored
    with vehicle(state) as (proc, client):
        assert proc.counters()["state"] == {"params": 0, "plans": 0, "failed": 0}
        assert_disarmed_in_hold(client)
        assert download_keys(MissionGcs(client)) == (keys(a), a_id)


# ------------------------------------------------------------------------------------------------ kill -9


#: Kill -9 this many times in all (issue 6), spread over LANES vehicles running side by side.
KILLS = 100
LANES = 2
KILL_SPEEDUP = 20.0
#: The kill comes uniformly in [0, ACTIVITY_MAX_S] wall seconds after the vehicle is LIFTOFF_M up.
ACTIVITY_MAX_S = 0.25
LIFTOFF_M = 0.3
#: Wall time the climb to LIFTOFF_M may take (the first flight after a source edit compiles numba kernels).
LIFTOFF_TIMEOUT_S = 60.0
SEED = 6
#: Parameters streamed during the flights, and how their k-th value is chosen (exact in float32).
STREAMED = {"MPC_XY_CRUISE": (PARAM_REAL32, lambda k: 3.0 + (k % 64) / 4),
            "RTL_RETURN_ALT": (PARAM_REAL32, lambda k: 10.0 + (k % 128)),
            "NAV_ACC_RAD": (PARAM_REAL32, lambda k: 0.5 + (k % 32) / 8),
            "COM_OBL_RC_ACT": (PARAM_INT32, lambda k: k % 8)}
NAMES = tuple(STREAMED)
MISSION_A = [waypoint(2.0 + k, 1.0, 5.0, yaw_deg=float(k)) for k in range(6)]
MISSION_B = [waypoint(-1.0, 2.0 + k, 6.0, hold_s=0.5) for k in range(6)]
PLANS = {"A": MISSION_A, "B": MISSION_B}
#: How long (wall s) one lock-step exchange may take before it is resent.
RESEND_S = 0.5


def _wire(name: str, value: float) -> float:
    return int32_to_wire(int(value)) if STREAMED[name][0] == PARAM_INT32 else value


def _read_value(msg) -> float:
    return float(wire_to_int32(msg.param_value)) if msg.param_type == PARAM_INT32 else f32(msg.param_value)


@dataclass
class Lane:
    """One vehicle and its state directory, killed and restarted over and over; what each restart may hold."""

    state_dir: Path
    rng: random.Random
    #: Acceptable streamed-parameter states (tuples in NAMES order) and missions ("A", "B" or "" for none).
    params_ok: list[tuple] = field(default_factory=list)
    missions_ok: set[str] = field(default_factory=lambda: {""})
    ids: dict[str, int] = field(default_factory=dict)
    counter: int = 0
    kills: int = 0
    kills_in_flight: int = 0
    kills_mid_save: int = 0
    errors: list[str] = field(default_factory=list)

    def run(self, iterations: int) -> None:
        """iterations x (restart, check, fly and save, kill -9), then a last restart and check."""
        try:
            for _ in range(iterations):
                self.iteration(kill=True)
            self.iteration(kill=False)
        except Exception as exc:  # reported by the test thread
            self.errors.append(f"{type(exc).__name__}: {exc}")

    def iteration(self, kill: bool) -> None:
        port = free_udp_port()
        proc = VehicleProcess("--mavlink", f"udpin:127.0.0.1:{port}", "--speedup", f"{KILL_SPEEDUP:g}",
                              "--state-dir", str(self.state_dir))
        client = None
        try:
            left = [p for p in os.listdir(self.state_dir) if TMP_MARK in p]
            assert not left, f"temporary files survived the restart: {left}"
            client = MavClient(port)
            client.connect()
            state = self.check(client)
            if kill:
                self.fly_and_save(client, state)
                kill9(proc)
                self.kills += 1
                self.kills_mid_save += any(TMP_MARK in p for p in os.listdir(self.state_dir))
        finally:
            if client is not None:
                client.close()
            proc.stop()

    def check(self, client: MavClient) -> tuple:
        """Disarmed in Hold, a whole acceptable mission with its id, acceptable parameters; the state found."""
        assert_disarmed_in_hold(client)
        gcs = MissionGcs(client)
        got, opaque = download_keys(gcs)
        names = {tuple(keys(items)): name for name, items in PLANS.items()}
        name = "" if not got else names.get(tuple(got))
        assert name is not None, f"restart {self.kills}: a mission that is neither A nor B: {got}"
        assert name in self.missions_ok, f"restart {self.kills}: mission {name!r}, expected one of {self.missions_ok}"
        if name:  # the id is the one its MISSION_ACK carried (or, never acknowledged, the first seen)
            assert opaque == self.ids.setdefault(name, opaque), f"restart {self.kills}: {name} with id {opaque}"
        self.missions_ok = {name}
        state = tuple(_read_value(client.param_read(n)) for n in NAMES)
        if self.params_ok:
            assert state in self.params_ok, (f"restart {self.kills}: parameters {state}, expected one of "
                                             f"{self.params_ok}")
        self.params_ok = [state]
        return state

    def fly_and_save(self, client: MavClient, state: tuple) -> None:
        """Arm, take off, then stream lock-step PARAM_SETs and alternate A / B uploads until a seeded random
        moment; what a restart may then hold goes to params_ok / missions_ok."""
        client.wait_ready()  # a fresh boot: its GPS fix comes SIM_GPS_FIX_T after the start
        ack = client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED, f"arm: {ack}"
        nan = math.nan
        ack = client.command(mavlink.MAV_CMD_NAV_TAKEOFF, nan, nan, nan, nan, nan, nan, nan)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED, f"takeoff: {ack}"
        after_liftoff_s = self.rng.uniform(0.0, ACTIVITY_MAX_S)
        deadline = time.monotonic() + LIFTOFF_TIMEOUT_S
        airborne = False
        states = [state]  # states[j]: after j PARAM_SETs of this flight
        echoed = 0
        inflight = None  # (name, value, sent at)
        accepted = next(iter(self.missions_ok))
        pending, final_sent, asked_at = None, False, 0.0
        maybe: set[str] = set()  # final item sent, no MISSION_ACK seen: it may have been stored
        altitude = 0.0
        gcs = MissionGcs(client)
        for _ in range(10_000_000):
            now = time.monotonic()
            if now >= deadline:
                break
            if inflight is None:
                name = NAMES[self.counter % len(NAMES)]
                value = STREAMED[name][1](self.counter // len(NAMES))
                self.counter += 1
                new = list(states[-1])
                new[NAMES.index(name)] = value
                states.append(tuple(new))
                inflight = (name, value, now)
                client.mav.param_set_send(VEHICLE_SYSID, VEHICLE_COMPID, name.encode(), _wire(name, value),
                                          STREAMED[name][0])
            elif now - inflight[2] > RESEND_S:
                name, value, _ = inflight
                inflight = (name, value, now)
                client.mav.param_set_send(VEHICLE_SYSID, VEHICLE_COMPID, name.encode(), _wire(name, value),
                                          STREAMED[name][0])
            if pending is None or now - asked_at > RESEND_S:
                pending = "B" if accepted == "A" else "A"
                final_sent, asked_at = False, now
                gcs.send_count(len(PLANS[pending]))
            msg = client.recv(min(0.01, max(0.0, deadline - now)))
            if msg is None:
                continue
            kind = msg.get_type()
            if kind == "PARAM_VALUE" and inflight is not None and msg.param_id == inflight[0]:
                if _read_value(msg) == inflight[1]:
                    echoed += 1
                    inflight = None
            elif (kind == "MISSION_REQUEST_INT" and msg.mission_type == MISSION and pending is not None
                  and 0 <= msg.seq < len(PLANS[pending])):
                gcs.send_item(msg.seq, PLANS[pending][msg.seq])
                asked_at = now
                if msg.seq == len(PLANS[pending]) - 1:
                    final_sent = True
                    maybe.add(pending)
            elif kind == "MISSION_ACK" and pending is not None:
                ack = ext(msg)
                if ack.type == ACCEPTED:  # stored before it was acknowledged: nothing older can come back
                    self.ids[pending] = ack.opaque_id
                    accepted, pending, maybe = pending, None, set()
                else:  # the vehicle gave up on items we were too slow to send (a loaded machine): try again
                    assert not final_sent, f"upload of {pending} ended with {ack.type} after its final item"
                    pending = None
            elif kind == "LOCAL_POSITION_NED":
                altitude = -msg.z
                if not airborne and altitude > LIFTOFF_M:
                    airborne = True
                    deadline = time.monotonic() + after_liftoff_s
        else:
            raise AssertionError("the flight loop did not end")
        assert airborne, f"no liftoff within {LIFTOFF_TIMEOUT_S} s"
        self.kills_in_flight += altitude > LIFTOFF_M
        self.params_ok = states[max(0, echoed - 1):]
        self.missions_ok = {accepted} | maybe


@pytest.mark.timeout(660)
def test_kill_9_at_random_moments_never_tears_the_state(tmp_path, monkeypatch):
    """GIVEN LANES vehicles with their own state directories, each streaming lock-step PARAM_SETs of four
    parameters and re-uploading missions A and B alternately while it takes off and flies (speedup 20)
    WHEN each is killed with SIGKILL at a seeded random moment (0-0.25 s wall, 0-5 s of flight, after it left
    the ground) and restarted, KILLS times in all
    THEN every restart comes up disarmed in Hold and without temporary files; its mission downloads as exactly
    A or B (or none before the first upload) with that mission's id: the one acknowledged last, or the one
    whose final item was in flight; each streamed parameter holds the value of the last acknowledged
    PARAM_SET, the one before it or the one in flight (the saved set is a whole tick's). Every kill hit the
    vehicle in the air and some hit it in the middle of a save (a temporary file left behind)."""
    # 101 process starts: let them cache their bytecode as Python normally does (this sandbox turns it off)
    monkeypatch.delenv("PYTHONDONTWRITEBYTECODE", raising=False)
    lanes = [Lane(tmp_path / f"lane{i}", random.Random(SEED + i)) for i in range(LANES)]
    per_lane = [KILLS // LANES + (1 if i < KILLS % LANES else 0) for i in range(LANES)]
    threads = [threading.Thread(target=lane.run, args=(n,), daemon=True) for lane, n in zip(lanes, per_lane,
                                                                                           strict=True)]
    start = time.monotonic()
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=600)  # a bound for a heavily loaded machine; about 70 s on two idle cores
    wall = time.monotonic() - start
    assert not any(t.is_alive() for t in threads), "a lane did not finish"
    errors = [e for lane in lanes for e in lane.errors]
    assert not errors, errors
    kills = sum(lane.kills for lane in lanes)
    in_flight = sum(lane.kills_in_flight for lane in lanes)
    mid_save = sum(lane.kills_mid_save for lane in lanes)
    print(f"\n{kills} kills in {wall:.1f} s wall: {in_flight} in flight, {mid_save} mid-save")
    assert kills == KILLS
    assert in_flight == kills, f"only {in_flight} of {kills} kills hit the vehicle in the air"
    assert mid_save >= 1, "no kill hit a save in progress"
