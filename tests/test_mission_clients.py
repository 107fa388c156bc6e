"""Real mission clients against a real `flightstack run`: MAVSDK's mission_raw plugin and MAVProxy's `wp` module.

Both get the same short helix mission (`groundstation.mission.helix_mission(Helix(duration_s=15))`, takeoff,
speed item, HELIX_POINTS waypoints, land), upload it, read it back, start it and fly it to the end. An
independent observer link (pymavlink, MISSION_CURRENT re-parsed with the project's dialect for mission_state
and mission_id) checks what the vehicle really holds and that the mission ends COMPLETE.

What MAVProxy 1.8.75 does with a QGC WPL 110 file (mission_item_protocol.load_waypoints / send_all_items and
pymavlink mavwp._read_waypoints_v110): it uploads every row, row 0 (home) included, as mission item 0:
MISSION_ITEM_INT seq 0, frame 0 (MAV_FRAME_GLOBAL), command 16, current 1, params 0, x/y = int(lat * 1e7) /
int(lon * 1e7) (truncated, not rounded), z = the home altitude AMSL; row k becomes item k, frames as in the
file (3 = GLOBAL_RELATIVE_ALT, in MISSION_ITEM_INT), current 0. For ArduPilot item 0 is home; for PX4 it is a
real item, so a PX4 vehicle gets one more item than the file's mission: a waypoint at home on the ground
(0 m above home), before the takeoff; the helix start becomes item 3. (The file also carries NaN params, e.g.
the takeoff / land yaw, as 0, which to_qgc_wpl writes for NaN.) The tests below are written for that mission,
the one a MAVProxy user gets.

The vehicle used to refuse that upload (UNSUPPORTED_FRAME for frames 0 / 3 in MISSION_ITEM_INT, BUG_FRAMES,
fixed): one test flies the file exactly as generated, the other the same file with the frames written 5 / 6
(the synonymous *_INT frames), which is the same mission.
"""

from __future__ import annotations

import asyncio
import math
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mavsdk.asyncio.plugins.mission_raw import MissionItem, MissionRawAsync

from flightstack.reference.helix import Helix
from groundstation.mission import helix_mission
from tests.support.mavclient import HOME
from tests.support.mavproxy_process import MavproxyProcess, Observer, tlog_summary
from tests.support.mavsdk_session import Session, await_bounded, mavsdk_session, run
from tests.support.mission_gcs import (
    ACCEPTED,
    NAV_WAYPOINT,
    STATE_COMPLETE,
    WireItem,
    ext,
    from_groundstation,
    keys,
    received_key,
)
from tests.support.vehicle import ROOT, VehicleProcess, free_udp_port

pytestmark = pytest.mark.timeout(90)

HELIX = Helix(duration_s=15.0)
HELIX_POINTS = 60
SPEEDUP = 5.0
CALL_S = 15.0
#: A safety net for an orphaned vehicle, never the end of a flight: the module's 90 s timeout at SPEEDUP.
VEHICLE_MAX_SIM_S = 450.0
BUG_FRAMES = ("BUG: flightstack/mission/items.py:validate refuses MISSION_ITEM_INT in frames MAV_FRAME_GLOBAL (0) and "
              "MAV_FRAME_GLOBAL_RELATIVE_ALT (3) with UNSUPPORTED_FRAME; MAVLink made the *_INT frames 5/6 "
              "'superseded by' 0/3 (synonymous, degE7 in MISSION_ITEM_INT), PX4 accepts them, and MAVProxy (and "
              "QGroundControl) send them: every `wp load` fails at item 0")


def mission_wire() -> list[WireItem]:
    """The short helix mission as MISSION_ITEM_INTs (takeoff and land "here": lat/lon 0, 0)."""
    return from_groundstation(helix_mission(HELIX, HOME, HELIX_POINTS))


def observer_messages(obs: Observer, timeout_s: float, max_messages: int = 2_000_000):
    """Every message the observer receives for timeout_s wall seconds (Observer.wait() returns the first match
    of a datagram and drops the rest of it, which loses MISSION_ITEM_REACHED sent in the same I/O tick)."""
    deadline = time.monotonic() + timeout_s
    n = 0
    while time.monotonic() < deadline and n < max_messages:
        for m in obs._receive():
            n += 1
            yield m


def observer_download(obs: Observer, timeout_s: float = 5.0) -> list:
    """The vehicle's mission, downloaded by the observer (MISSION_ITEM_INTs, lock step)."""
    obs.drain()
    obs.send(obs.mav.mission_request_list_encode(1, 1, 0))
    count = obs.wait(lambda m: m.get_type() == "MISSION_COUNT", timeout_s, "MISSION_COUNT").count
    items = []
    for seq in range(count):
        obs.send(obs.mav.mission_request_int_encode(1, 1, seq, 0))
        items.append(obs.wait(lambda m, seq=seq: m.get_type() == "MISSION_ITEM_INT" and m.seq == seq, timeout_s,
                              f"MISSION_ITEM_INT {seq}"))
    obs.send(obs.mav.mission_ack_encode(1, 1, ACCEPTED, 0))
    return items


def observer_mission_current(obs: Observer, timeout_s: float = 10.0):
    """The next MISSION_CURRENT sent from now on (project dialect: mission_state, mission_id)."""
    obs.drain()
    return ext(obs.wait(lambda m: m.get_type() == "MISSION_CURRENT", timeout_s, "MISSION_CURRENT"))


def same_frames(key: tuple) -> tuple:
    """A WireItem key with the superseded *_INT frames 5 / 6 written as their replacements 0 / 3."""
    return ({5: 0, 6: 3}.get(key[0], key[0]), *key[1:])


# ----- MAVSDK -------------------------------------------------------------------------------------------------


async def wait_armable(s: Session) -> None:
    await s.watch.until(lambda w: w.health is not None and w.health.is_armable, 15, "health: armable")


def to_mavsdk(items: list[WireItem]) -> list[MissionItem]:
    return [MissionItem(seq, it.frame, it.command, 1 if seq == 0 else 0, it.autocontinue, it.param1, it.param2,
                        it.param3, it.param4, it.x, it.y, it.z, 0) for seq, it in enumerate(items)]


def mavsdk_key(m: MissionItem) -> tuple:
    return WireItem(m.frame, m.command, m.param1, m.param2, m.param3, m.param4, m.x, m.y, m.z, m.autocontinue).key()


async def mavsdk_fly(items: list[WireItem]) -> dict:
    """Upload with MissionRawAsync, download and compare, arm, start_mission, follow mission_progress to the end."""
    with Observer() as obs:
        async with mavsdk_session(SPEEDUP, "--mavlink", f"udpout:127.0.0.1:{obs.port}") as s:
            mission = MissionRawAsync(s.drone)
            progress: list = []
            task = None
            try:
                await await_bounded(mission.upload_mission(to_mavsdk(items)), CALL_S, "upload_mission")
                got = await await_bounded(mission.download_mission(), CALL_S, "download_mission")
                assert [mavsdk_key(m) for m in got] == keys(items), "MAVSDK read back another mission"
                assert [m.seq for m in got] == list(range(len(items)))
                assert [m.current for m in got] == [1] + [0] * (len(items) - 1)

                async def follow():
                    async for p in mission.subscribe_mission_progress():
                        progress.append((p.current, p.total))
                        await s.watch._notify()

                task = asyncio.create_task(follow())
                await wait_armable(s)
                await await_bounded(s.action.arm(), CALL_S, "arm")
                wall0 = time.monotonic()
                await await_bounded(mission.start_mission(), CALL_S, "start_mission")
                nominal_s = HELIX.duration_s + 30.0
                await s.watch.until(lambda w: progress and progress[-1][0] == progress[-1][1] == len(items),
                                    3 * nominal_s / SPEEDUP + 15, f"mission progress {len(items)}/{len(items)}")
                wall = time.monotonic() - wall0
                assert await await_bounded(mission.is_mission_finished(), CALL_S, "is_mission_finished")
                await s.watch.until(lambda w: w.armed is False, 30, "disarmed after the land item")
                loop = asyncio.get_running_loop()
                current = await loop.run_in_executor(None, observer_mission_current, obs)
                return {"progress": progress, "current": current, "wall_s": wall, "items": len(items)}
            finally:
                if task is not None:
                    task.cancel()
                    await asyncio.gather(task, return_exceptions=True)
                mission.destroy()


def test_mavsdk_mission_raw_uploads_reads_back_and_flies_the_helix():
    """GIVEN a vehicle on MAVSDK's API link at 5x and the short helix mission as helix_mission() writes it
    WHEN MAVSDK's mission_raw uploads it, downloads it, arms and start_mission()s
    THEN the download equals the upload field for field (item 0 current); mission progress climbs to
    total / total, is_mission_finished() is true, the vehicle lands and disarms, and the vehicle's own
    MISSION_CURRENT says COMPLETE with total = the item count."""
    out = run(mavsdk_fly(mission_wire()), 80)
    current = out["current"]
    seen = [c for c, _ in out["progress"]]
    assert seen == sorted(seen), f"mission progress went backwards: {seen}"
    assert current.mission_state == STATE_COMPLETE and current.total == out["items"], current
    print(f"\nMAVSDK helix mission ({out['items']} items, {HELIX.duration_s:g} s helix): flown in {out['wall_s']:.2f} s"
          f" wall at {SPEEDUP:g}x; progress updates {len(out['progress'])}")


# ----- MAVProxy -----------------------------------------------------------------------------------------------

WP_LINE = re.compile(r"(\d+) (\d+) (-?\d+\.\d{10}) (-?\d+\.\d{10}) (-?\d+\.\d+) p1=(\S+) p2=(\S+) p3=(\S+) "
                     r"p4=(\S+) cur=(\d) auto=(\d)")


def write_wpl(path: Path) -> list[list[str]]:
    """`python -m groundstation mission` for the short helix into path; its rows (split on tabs)."""
    cmd = [sys.executable, "-m", "groundstation", "mission", "--duration", f"{HELIX.duration_s:g}", "--points",
           str(HELIX_POINTS), "--home", ",".join(f"{v}" for v in HOME), "--out", str(path)]
    subprocess.run(cmd, cwd=ROOT, check=True, timeout=60, capture_output=True)
    lines = path.read_text().splitlines()
    assert lines[0] == "QGC WPL 110"
    return [line.split("\t") for line in lines[1:]]


def int_frames(rows: list[list[str]]) -> list[list[str]]:
    """The rows with frames 0 / 3 written as their synonyms 5 / 6 (works around BUG_FRAMES; same mission)."""
    return [[r[0], r[1], {"0": "5", "3": "6"}.get(r[2], r[2]), *r[3:]] for r in rows]


def expected_upload(rows: list[list[str]]) -> list[tuple]:
    """What MAVProxy sends for the file's rows (every row, home included; x/y truncated to degE7), as keys."""
    out = []
    for row in rows:
        frame, command = int(row[2]), int(row[3])
        p = [float(v) for v in row[4:8]]
        lat, lon, alt = float(row[8]), float(row[9]), float(row[10])
        if command == 178:  # no location (pymavlink's has_location): x, y sent as they are
            x, y = int(lat), int(lon)
        else:
            x, y = int(lat * 1e7), int(lon * 1e7)
        out.append(same_frames(WireItem(frame, command, *p, x, y, alt, int(row[11])).key()))
    return out


def mavproxy_fly(tmp_path: Path, rows: list[list[str]]) -> dict:
    """Write rows as a WPL file, `wp load` it, `wp list`, check what the vehicle holds, arm and MISSION_START,
    fly to COMPLETE (observer)."""
    wpl = tmp_path / "helix-mission.txt"
    wpl.write_text("QGC WPL 110\n" + "".join("\t".join(r) + "\n" for r in rows))
    port = free_udp_port()
    with Observer() as obs, VehicleProcess("--speedup", f"{SPEEDUP:g}", "--duration", f"{VEHICLE_MAX_SIM_S:g}",
                                           "--mavlink", f"udpout:127.0.0.1:{port}",
                                           "--mavlink", f"udpout:127.0.0.1:{obs.port}") as vehicle:
        obs.wait(lambda m: m.get_type() == "HEARTBEAT", 10, "first HEARTBEAT")
        with MavproxyProcess(port, tmp_path) as mp:
            mp.expect(r"Received \d+ parameters", 30, "parameter download")
            mp.send(f"wp load {wpl}")
            loaded = int(mp.expect(r"Loaded (\d+) waypoints from", 10, "wp load").group(1))
            assert loaded == len(rows), "MAVProxy did not read every row"
            try:
                result = mp.expect(r"Got MISSION_ACK: TYPE_MISSION: (\w+)", 20, "MISSION_ACK of the upload").group(1)
            except AssertionError as exc:  # what the vehicle saw of the upload, for the report
                raise AssertionError(f"{exc}; vehicle counters: {vehicle.counters()}; MAVProxy's tlog: "
                                     f"{tlog_summary(tmp_path / 'mav.tlog')}") from None
            assert result == "ACCEPTED", f"the vehicle refused MAVProxy's upload: {result}; {mp.tail()}"
            held = observer_download(obs)
            assert len(held) == len(rows), f"vehicle holds {len(held)} items, the file has {len(rows)} rows"
            assert [same_frames(received_key(m)) for m in held] == expected_upload(rows)
            assert (held[0].command, held[0].current) == (NAV_WAYPOINT, 1), "row 0 (home) is not item 0"

            mp.send("wp list")
            mp.expect(r"Requesting (\d+) waypoints", 10, "wp list")
            listed = [mp.expect(WP_LINE.pattern, 10, f"wp list line {k}") for k in range(len(rows))]
            assert [int(m.group(1)) for m in listed] == [int(r[3]) for r in rows], "wp list shows other commands"
            for m, r in zip(listed, rows, strict=True):
                if int(r[3]) != 178:
                    assert math.isclose(float(m.group(3)), float(r[8]), abs_tol=2e-7)
                    assert math.isclose(float(m.group(4)), float(r[9]), abs_tol=2e-7)
                assert math.isclose(float(m.group(5)), float(r[10]), abs_tol=1e-3)

            obs.wait_ready()

            mp.send("arm throttle")
            obs.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1 and m.base_mode & 128, 10,
                     "armed HEARTBEAT")
            wall0 = time.monotonic()
            mp.send("long MISSION_START 0 0 0 0 0 0 0")
            ack = mp.expect(r"Got COMMAND_ACK: MISSION_START: (\w+)", 10, "MISSION_START ACK").group(1)
            assert ack == "ACCEPTED", ack
            nominal_s = HELIX.duration_s + 30.0
            reached = []
            done = None
            for m in observer_messages(obs, 3 * nominal_s / SPEEDUP + 15):
                if m.get_type() == "MISSION_ITEM_REACHED":
                    reached.append(m.seq)
                elif m.get_type() == "MISSION_CURRENT" and ext(m).mission_state == STATE_COMPLETE:
                    done = ext(m)
                    break
            assert done is not None, f"mission not COMPLETE; reached {reached[-5:]}"
            wall = time.monotonic() - wall0
            assert reached == list(range(len(rows))), f"items reached {reached}"
            assert done.total == len(rows)
            obs.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1
                     and not m.base_mode & 128, 30, "disarmed HEARTBEAT after the land item")
    return {"items": len(rows), "wall_s": wall}


def test_mavproxy_wp_load_flies_the_helix_file(tmp_path):
    """GIVEN the QGC WPL file of `python -m groundstation mission` for the short helix, its frames 0 / 3 written as
    their synonyms 5 / 6 (BUG_FRAMES), and MAVProxy connected to a vehicle at 5x
    WHEN `wp load FILE`, `wp list`, `arm throttle` and `long MISSION_START 0 0 0 0 0 0 0` are typed
    THEN MAVProxy sends every row, home included: the vehicle ACCEPTs and holds 1 + N items, item 0 the home row
    (NAV_WAYPOINT at home, current), items 1.. the file's mission (x/y as MAVProxy truncates them); `wp list`
    shows them; the mission flies every item in order to COMPLETE and the vehicle lands and disarms."""
    rows = int_frames(write_wpl(tmp_path / "generated.txt"))
    out = mavproxy_fly(tmp_path, rows)
    print(f"\nMAVProxy helix mission ({out['items']} items incl. home row, {HELIX.duration_s:g} s helix): flown in "
          f"{out['wall_s']:.2f} s wall at {SPEEDUP:g}x")


# Regression (BUG_FRAMES, fixed): the generated file's frames 0 / 3 in MISSION_ITEM_INT were refused.
def test_mavproxy_wp_load_of_the_generated_file_is_accepted(tmp_path):
    """GIVEN the QGC WPL file exactly as `python -m groundstation mission` writes it and MAVProxy's defaults
    WHEN `wp load FILE` is typed (and then the flight as above)
    THEN the vehicle accepts what MAVProxy sends (1 + N items), and the mission flies to COMPLETE."""
    rows = write_wpl(tmp_path / "generated.txt")
    mavproxy_fly(tmp_path, rows)
