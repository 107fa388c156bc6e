"""`flightstack run --count N`: many vehicles, each its own PX4 SITL instance, in one process per core."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from flightstack import frames, ports
from flightstack.app import DEFAULT_HOME, RunConfig
from flightstack.fleet import instance_config, partition
from flightstack.mavlink import dialect
from flightstack.testing import free_instances
from tests.support.procstat import children
from tests.support.vehicle import ROOT, VehicleProcess

MAV_MODE_FLAG_SAFETY_ARMED = 128


# ----- the port layout and the grid -----

def test_ports_are_px4s_where_px4_has_no_collision_and_disjoint_for_every_instance():
    # GIVEN every instance the layout allows
    instances = range(ports.MAX_INSTANCE + 1)
    binds = [p for i in instances for _u, _k, p in ports.instance_links(i)]
    api_dests = [ports.api_dest_port(i) for i in instances]
    # THEN PX4 SITL's ports where they collide with nothing (ROMFS px4-rc.mavlink)
    for i in list(range(10)) + list(range(11, 40)):
        assert ports.instance_links(i) == [("udpout:127.0.0.1:14550", "normal", 18570 + i),
                                           (f"udpout:127.0.0.1:{14540 + i}", "onboard", 14580 + i)]
    # AND no bind port twice, no destination twice, no destination a bind port or QGC's 14550
    assert len(set(binds)) == len(binds)
    assert len(set(api_dests)) == len(api_dests)
    assert not set(api_dests) & set(binds)
    assert ports.GCS_DEST_PORT not in api_dests and ports.GCS_DEST_PORT not in binds
    assert max(binds + api_dests) < 65536


@pytest.mark.parametrize("count", [1, 2, 7, 20, 100])
def test_homes_lie_on_a_grid_spacing_apart_around_the_home(count):
    # GIVEN a fleet of `count` around Zurich, 5 m apart
    base = RunConfig(home=DEFAULT_HOME)
    configs = [instance_config(base, j, count, 5.0) for j in range(count)]
    proj = frames.LocalProjection(*DEFAULT_HOME)
    local = np.array([proj.to_local(*c.home)[:2] for c in configs])
    # THEN no two share a point: the nearest neighbour of each is the spacing away (a square grid)
    if count > 1:
        d = np.linalg.norm(local[:, None, :] - local[None, :, :], axis=2) + np.eye(count) * 1e9
        assert d.min(axis=1) == pytest.approx(np.full(count, 5.0), abs=1e-3)
    # AND the grid is centred on the home, at its altitude
    rows = -(-count // int(np.ceil(np.sqrt(count))))
    assert np.abs(local.mean(axis=0)).max() <= 5.0 * max(1, rows) / 2
    assert all(c.home[2] == pytest.approx(DEFAULT_HOME[2], abs=1e-6) for c in configs)
    # AND each vehicle is instance j with sysid 1 + j and case seed 1 + j
    assert [c.instance for c in configs] == list(range(count))
    assert [c.system_id for c in configs] == [1 + j for j in range(count)]
    assert [c.seed for c in configs] == [1 + j for j in range(count)]
    assert [c.links for c in configs] == [ports.instance_links(j) for j in range(count)]


def test_the_processes_share_the_vehicles_in_contiguous_slices():
    for count, processes in ((1, 1), (5, 2), (100, 2), (7, 3)):
        slices = partition(count, processes)
        assert [i for s in slices for i in s] == list(range(count))
        assert max(map(len, slices)) - min(map(len, slices)) <= 1


# ----- real fleets -----

class ApiReader:
    """The API destination ports of a fleet: HEARTBEATs and GLOBAL_POSITION_INT per sysid, commands back."""

    def __init__(self, first: int, count: int) -> None:
        self.d = dialect.load()
        self.socks = []
        for i in range(first, first + count):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)  # a backlog while the others are read
            s.bind(("127.0.0.1", ports.api_dest_port(i)))
            s.settimeout(0.2)
            self.socks.append(s)
        self.mav = self.d.MAVLink(None, srcSystem=255, srcComponent=190)
        self.parsers = [self.d.MAVLink(None) for _ in self.socks]
        for p in self.parsers:
            p.robust_parsing = True
        self.addr: dict[int, tuple] = {}

    def drain(self, k: int) -> None:
        """Forget what vehicle k's API link sent so far (a backlog from while the others were read)."""
        self.socks[k].setblocking(False)
        try:
            while True:
                try:
                    _, self.addr[k] = self.socks[k].recvfrom(65535)
                except BlockingIOError:
                    break
        finally:
            self.socks[k].settimeout(0.2)
        self.parsers[k] = self.d.MAVLink(None)
        self.parsers[k].robust_parsing = True

    def collect(self, k: int, names: set[str], wall_s: float, until=None, fresh: bool = False) -> list:
        """Messages of these names that vehicle k's API link sends within wall_s (or until one satisfies until);
        fresh: only what it sends from now on (the backlog forgotten first)."""
        if fresh:
            self.drain(k)
        out = []
        end = time.monotonic() + wall_s
        while time.monotonic() < end and not (until and out and until(out[-1])):
            try:
                data, addr = self.socks[k].recvfrom(65535)
            except TimeoutError:
                continue
            self.addr[k] = addr
            for m in self.parsers[k].parse_buffer(data) or []:
                if m.get_type() in names:
                    out.append(m)
        return out

    def send(self, k: int, msg) -> None:
        self.socks[k].sendto(msg.pack(self.mav), self.addr[k])

    def close(self) -> None:
        for s in self.socks:
            s.close()


def test_a_fleet_of_three_in_two_processes_is_three_independent_px4_instances():
    count = 3
    first = free_instances(count)
    reader = ApiReader(first, count)
    try:
        with VehicleProcess("--count", str(count), "--instance", str(first), "--processes", "2",
                            "--speedup", "10") as fleet:
            # THEN one ready line names every vehicle's links on its instance's ports
            for j in range(count):
                i = first + j
                assert (f"sysid {1 + j}: normal:udpout:127.0.0.1:14550 (local {18570 + i}), "
                        f"onboard:udpout:127.0.0.1:{ports.api_dest_port(i)} (local {14580 + i})") in fleet.ready
            assert fleet.ready.startswith(f"flightstack ready: {count} vehicles")
            # AND two processes host them, stopped with the command
            kids = children(fleet.proc.pid)
            assert len(kids) == 2
            # AND each API port hears its own vehicle only, at its own home on the grid
            homes = []
            for k in range(count):
                msgs = reader.collect(k, {"HEARTBEAT", "GLOBAL_POSITION_INT"}, 1.5, fresh=True)
                assert {m.get_srcSystem() for m in msgs} == {1 + k}
                pos = [m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT"]
                assert pos
                homes.append((pos[-1].lat / 1e7, pos[-1].lon / 1e7))
            proj = frames.LocalProjection(*DEFAULT_HOME)
            local = np.array([proj.to_local(lat, lon, DEFAULT_HOME[2])[:2] for lat, lon in homes])
            assert np.linalg.norm(local[0] - local[1]) == pytest.approx(5.0, abs=0.2)
            # WHEN the middle vehicle is armed and takes off through its API link
            reader.drain(1)
            reader.send(1, reader.mav.command_long_encode(2, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
            reader.send(1, reader.mav.command_long_encode(2, 1, 22, 0, *[float("nan")] * 7))
            acks = reader.collect(1, {"COMMAND_ACK"}, 5.0, until=lambda m: m.command == 22)
            assert [(m.command, m.result) for m in acks] == [(400, 0), (22, 0)]
            # THEN it flies and the others stand disarmed on the ground
            armed = []
            for k in range(count):
                beat = reader.collect(k, {"HEARTBEAT"}, 5.0, until=lambda m: True, fresh=True)[-1]
                armed.append(bool(beat.base_mode & MAV_MODE_FLAG_SAFETY_ARMED))
            assert armed == [False, True, False]
            # WHEN the command is asked for its counters (SIGUSR1)
            lines = []
            import json
            fleet.proc.send_signal(__import__("signal").SIGUSR1)
            for _ in range(count):
                lines.append(json.loads(fleet._line_starting("flightstack counters ", 10.0)[20:]))
            # THEN one line per vehicle, named by sysid
            assert sorted(c["sysid"] for c in lines) == [1, 2, 3]
            assert fleet.stop() == 0
        # AND SIGTERM stopped every process of the fleet
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and any(os.path.exists(f"/proc/{p}") for p in kids):
            time.sleep(0.05)
        assert not [p for p in kids if os.path.exists(f"/proc/{p}")]
    finally:
        reader.close()


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "flightstack", "run", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)


def test_a_fleet_whose_ports_cannot_all_be_bound_is_refused_with_one_line():
    first = free_instances(3)
    # GIVEN the second vehicle's GCS port taken by someone else
    blocker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    blocker.bind(("127.0.0.1", 18570 + first + 1))
    try:
        r = run_cli("--count", "3", "--instance", str(first))
    finally:
        blocker.close()
    # THEN one clear line, exit 2, no vehicle started
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "Traceback" not in r.stderr
    assert f"port {18570 + first + 1}" in r.stderr and "ready" not in r.stdout


@pytest.mark.parametrize("args, words", [
    (("--count", "0"), "--count must be between 1"),
    (("--count", "251"), "--count must be between 1"),
    (("--count", "3", "--sysid", "249"), "sysids up to 251"),
    (("--count", "2", "--mavlink", "udpout:127.0.0.1:14550"), "--mavlink does not go with it"),
    (("--count", "2", "--instance", "999"), "instances up to 1000"),
    (("--count", "2", "--spacing", "0"), "--spacing must be between"),
    (("--count", "2", "--processes", "3"), "--processes must be between 1 and the count"),
    (("--spacing", "5"), "--spacing, --processes and --gcs-port go with --count"),
    (("--count", "2", "--gcs-port", "70000"), "--gcs-port must be a UDP port"),
])
def test_bad_fleet_options_are_one_line_and_exit_2(args, words):
    r = run_cli(*args)
    assert r.returncode == 2
    assert words in r.stderr and "Traceback" not in r.stderr
    assert r.stderr.strip().count("\n") == 0


# ----- a swarm flown by one ground station -----

def test_one_ground_station_flies_the_helix_mission_on_every_vehicle_of_a_swarm(tmp_path):
    # GIVEN a fleet of three on free ports, its GCS links sending to one ground-station port
    from flightstack.testing import free_udp_port

    count = 3
    first = free_instances(count)
    gcs = free_udp_port()
    with VehicleProcess("--count", str(count), "--instance", str(first), "--gcs-port", str(gcs), "--speedup",
                        "10") as fleet:
        assert f"normal:udpout:127.0.0.1:{gcs}" in fleet.ready
        # WHEN `groundstation fly --vehicles 3` listens there, as QGroundControl on 14550
        r = subprocess.run([sys.executable, "-m", "groundstation", "fly", "--vehicles", str(count), "--connect",
                            f"udpin:127.0.0.1:{gcs}", "--log-dir", str(tmp_path), "--json"], cwd=ROOT,
                           capture_output=True, text=True, timeout=300)
        assert fleet.alive()
    # THEN every vehicle flew its own helix (centred on its home) within the seed profile's bound
    import json

    summary = json.loads(r.stdout)
    assert r.returncode == 0, summary
    assert summary["ok"] and summary["vehicles"] == count and summary["completed"] == count
    assert summary["failed"] == {}
    assert summary["worst_max_cross_track_m"] <= 0.05
    by = summary["by_sysid"]
    assert sorted(by) == ["1", "2", "3"]
    for sysid, one in by.items():
        assert one["ok"] and one["duration_s"] >= 45.0, (sysid, one)
        assert one["log"] == summary["log"]
    # AND one recording holds them all, each vehicle's subtree placed at its home in one 3D scene
    import pyarrow as pa
    import rerun as rr

    store = rr.chunk.RrdReader(summary["log"]).stream().collect()
    paths = {c.entity_path for c in store.stream().to_chunks()}
    for sysid in by:
        assert f"/world/vehicles/{sysid}/path" in paths and f"/vehicles/{sysid}/errors/cross_track_m" in paths
    offsets = {}
    for c in store.stream().to_chunks():
        if c.entity_path.startswith("/world/vehicles/") and c.entity_path.count("/") == 3:
            tbl = pa.Table.from_batches([c.to_record_batch()])
            col = [n for n in tbl.column_names if n.endswith("translation")][0]
            offsets[c.entity_path.rsplit("/", 1)[1]] = np.array(tbl[col][0].as_py())
    assert sorted(offsets) == sorted(by)
    assert np.linalg.norm(offsets["1"]) < 1e-6
    assert np.linalg.norm(offsets["2"] - offsets["1"]) == pytest.approx(5.0, abs=0.05)
    # AND `groundstation summary` reads the swarm's log back to the same per-vehicle figures
    r = subprocess.run([sys.executable, "-m", "groundstation", "summary", summary["log"], "--json"], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    back = json.loads(r.stdout)
    assert back["swarm"] and back["vehicles"] == count and back["with_helix"] == count
    for sysid, one in by.items():
        assert back["by_sysid"][sysid]["max_cross_track_m"] == pytest.approx(one["max_cross_track_m"], abs=1e-6)
        assert back["by_sysid"][sysid]["rms_cross_track_m"] == pytest.approx(one["rms_cross_track_m"], abs=1e-6)
    assert back["worst_max_cross_track_m"] == pytest.approx(summary["worst_max_cross_track_m"], abs=1e-6)
    text = subprocess.run([sys.executable, "-m", "groundstation", "summary", summary["log"]], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert text.returncode == 0 and "a swarm of 3, 3 with a helix" in text.stdout
    assert summary["median_max_cross_track_m"] == sorted(v["max_cross_track_m"] for v in by.values())[1]


def test_a_vehicle_that_never_answers_is_reported_by_sysid_and_the_others_fly(tmp_path):
    # GIVEN one vehicle (sysid 1) and a ground station asked for sysids 1 and 7
    from flightstack.testing import free_udp_port

    first = free_instances(1)
    gcs = free_udp_port()
    with VehicleProcess("--count", "1", "--instance", str(first), "--gcs-port", str(gcs), "--speedup", "20"):
        r = subprocess.run([sys.executable, "-m", "groundstation", "fly", "--sysids", "1,7", "--connect",
                            f"udpin:127.0.0.1:{gcs}", "--log-dir", str(tmp_path), "--timeout", "3", "--json"],
                           cwd=ROOT, capture_output=True, text=True, timeout=300)
    import json

    summary = json.loads(r.stdout)
    # THEN vehicle 1 flew, vehicle 7 is named as never answering, and the exit code says the swarm did not all fly
    assert r.returncode == 1
    assert summary["completed"] == 1 and summary["by_sysid"]["1"]["ok"]
    assert "never answered" in summary["failed"]["7"]


def test_mavproxy_on_the_ground_station_port_sees_every_vehicle_of_the_swarm(tmp_path):
    # GIVEN a fleet of three sending to one port, and MAVProxy listening there (as on QGroundControl's 14550)
    from flightstack.testing import free_udp_port
    from tests.support.mavproxy_process import MavproxyProcess

    first = free_instances(3)
    gcs = free_udp_port()
    with VehicleProcess("--count", "3", "--instance", str(first), "--gcs-port", str(gcs), "--speedup", "2"):
        with MavproxyProcess(gcs, tmp_path) as mp:
            # THEN it detects each system by its HEARTBEAT (in whatever order they come)
            seen = {int(mp.expect(r"Detected vehicle (\d+):1", 30, "a vehicle").group(1)) for _ in range(3)}
            assert seen == {1, 2, 3}


def test_mavsdk_flies_the_first_middle_and_last_vehicle_of_a_swarm_on_their_api_ports():
    # GIVEN a fleet of five (instances from 40 on: API destinations in the collision-free range)

    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    from tests.support.mavsdk_session import await_bounded, run

    count = 5
    first = free_instances(count)

    async def first_where(gen, predicate, timeout_s: float, what: str):
        """The first item of a MAVSDK stream satisfying predicate (bounded), then the stream closed."""
        async def scan():
            async for item in gen:
                if predicate(item):
                    return item
        try:
            return await await_bounded(scan(), timeout_s, what)
        finally:
            await gen.aclose()

    async def fly(index: int) -> float:
        """MAVSDK on vehicle index's API port: arm, take off, land; the highest altitude seen (m)."""
        mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            await await_bounded(mavsdk.add_any_connection(f"udpin://127.0.0.1:{ports.api_dest_port(first + index)}"),
                                10, "connect")
            drone = await mavsdk.first_autopilot(timeout_s=15)
            assert drone is not None
            telemetry, action = TelemetryAsync(drone), ActionAsync(drone)
            try:
                await first_where(telemetry.subscribe_health(), lambda h: h.is_armable, 20, "armable")
                await await_bounded(action.arm(), 10, "arm")
                await await_bounded(action.takeoff(), 10, "takeoff")
                pos = await first_where(telemetry.subscribe_position(), lambda p: p.relative_altitude_m > 2.0, 30,
                                        "above 2 m")
                await await_bounded(action.land(), 10, "land")
                await first_where(telemetry.subscribe_armed(), lambda armed: not armed, 60, "landed and disarmed")
                return pos.relative_altitude_m
            finally:
                telemetry.destroy()
                action.destroy()
        finally:
            mavsdk.destroy()

    with VehicleProcess("--count", str(count), "--instance", str(first), "--speedup", "5") as fleet:
        # WHEN MAVSDK flies vehicles 0, N/2 and N-1, one after the other
        flown = [run(fly(index), 90) for index in (0, count // 2, count - 1)]
        # THEN each took off above 2 m and landed
        assert all(top > 2.0 for top in flown)
        # AND the fleet served them all and is still running; each vehicle's counters show only its own link used
        counters = []
        import json
        import signal

        fleet.proc.send_signal(signal.SIGUSR1)
        for _ in range(count):
            counters.append(json.loads(fleet._line_starting("flightstack counters ", 10.0)[20:]))
        by_sysid = {c["sysid"]: c for c in counters}
        for sysid in range(1, count + 1):
            api = [v for k, v in by_sysid[sysid]["links"].items() if k != "udpout:127.0.0.1:14550"][0]
            assert (api["messages"] > 0) == (sysid in (1, 1 + count // 2, count)), (sysid, api)


def test_junk_and_a_nan_setpoint_at_one_vehicle_leave_the_others_streaming_at_their_rates():
    # GIVEN a fleet of three, read on their API ports
    import json
    import signal

    count = 3
    first = free_instances(count)
    reader = ApiReader(first, count)
    rng = np.random.default_rng(13)
    try:
        with VehicleProcess("--count", str(count), "--instance", str(first), "--speedup", "2") as fleet:
            for k in range(count):
                reader.collect(k, {"HEARTBEAT"}, 5.0, until=lambda m: True, fresh=True)
            # WHEN the middle vehicle gets a NaN position setpoint and a flood of junk on both its ports
            nan = float("nan")
            reader.send(1, reader.mav.set_position_target_local_ned_encode(0, 2, 1, 1, 0b110111111000, nan, nan,
                                                                           nan, 0, 0, 0, 0, 0, 0, 0, 0))
            junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                for n in range(3000):
                    data = bytes(rng.integers(0, 256, size=int(rng.integers(1, 300)), dtype=np.uint8))
                    if n % 3 == 0:
                        data = b"\xfd" + data  # a MAVLink 2 start byte, then garbage
                    junk.sendto(data, ("127.0.0.1", (18570 if n % 2 else 14580) + first + 1))
            finally:
                junk.close()
            # THEN the other two stream ATTITUDE on their API links at the onboard rate (100 Hz of vehicle time)
            for k in (0, 2):
                att = reader.collect(k, {"ATTITUDE"}, 1.5, fresh=True)
                span_s = (att[-1].time_boot_ms - att[0].time_boot_ms) / 1000.0
                assert span_s > 1.0 and (len(att) - 1) / span_s == pytest.approx(100.0, rel=0.1)
            # AND only the middle vehicle saw the junk and refused the setpoint; it still streams too
            assert reader.collect(1, {"ATTITUDE"}, 1.0, fresh=True)
            fleet.proc.send_signal(signal.SIGUSR1)
            counters = [json.loads(fleet._line_starting("flightstack counters ", 10.0)[20:]) for _ in range(count)]
            by = {c["sysid"]: c for c in counters}
            for sysid in (1, 3):
                links = by[sysid]["links"].values()
                assert sum(v["dropped_bad"] + v["dropped_unknown"] for v in links) == 0
                assert by[sysid]["server"]["bad_fields"] == 0
            assert sum(v["datagrams"] for v in by[2]["links"].values()) >= 1000
            assert by[2]["server"]["bad_fields"] >= 1
    finally:
        reader.close()


def test_a_bad_mission_and_a_wrong_signing_key_at_one_vehicle_change_nothing_of_the_others(flightstack_vehicle):
    # GIVEN a signed fleet of three from the pytest plugin (count), read on its API ports
    import json
    import signal

    key = bytes(range(32))
    fleet = flightstack_vehicle(count=3, speedup=2, signing_key=key)
    assert fleet.sysids == [1, 2, 3] and len(fleet.mavsdk_urls) == 3
    first = fleet.api_ports[0] - ports.API_DEST_SPILL_BASE
    reader = ApiReader(first, 3)
    try:
        mav = reader.mav
        mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.link_id = key, True, 0
        mav.signing.timestamp = int((time.time() - 1420070400) * 100000)
        for k in range(3):
            reader.collect(k, {"HEARTBEAT"}, 5.0, until=lambda m: True, fresh=True)

        def state(k: int) -> tuple:
            """What vehicle k holds: armed / mode (HEARTBEAT) and its mission count (a signed download)."""
            beat = reader.collect(k, {"HEARTBEAT"}, 5.0, until=lambda m: True, fresh=True)[-1]
            reader.drain(k)
            reader.send(k, mav.mission_request_list_encode(1 + k, 1, 0))
            count = reader.collect(k, {"MISSION_COUNT"}, 5.0, until=lambda m: True)[-1].count
            return beat.base_mode, beat.custom_mode, count

        before = [state(k) for k in (0, 2)]
        # WHEN the middle vehicle is sent a mission it cannot hold, and then a command signed with another key
        reader.drain(1)  # the answer is read behind nothing older (CI: it drowned in a backlog once)
        reader.send(1, mav.mission_count_encode(2, 1, 60000, 0))
        acks = reader.collect(1, {"MISSION_ACK"}, 5.0, until=lambda m: True)
        mav.signing.secret_key = bytes(32 * [7])
        reader.drain(1)
        reader.send(1, mav.command_long_encode(2, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
        late = reader.collect(1, {"COMMAND_ACK"}, 1.0)
        mav.signing.secret_key = key
        # THEN it refuses both (NO_SPACE; the forged command unanswered and counted)
        assert acks and acks[-1].type == 4  # MAV_MISSION_NO_SPACE
        assert late == []
        fleet.proc.send_signal(signal.SIGUSR1)
        counters = {c["sysid"]: c for c in
                    (json.loads(fleet._line_starting("flightstack counters ", 10.0)[20:]) for _ in range(3))}
        assert sum(v["rejected_bad_signature"] for v in counters[2]["links"].values()) >= 1
        assert counters[2]["mission"]["failed_uploads"] == 1
        # AND the other two are as they were, with nothing refused
        assert [state(k) for k in (0, 2)] == before
        for sysid in (1, 3):
            assert sum(v["rejected_bad_signature"] for v in counters[sysid]["links"].values()) == 0
            assert counters[sysid]["mission"]["failed_uploads"] == 0
    finally:
        reader.close()
