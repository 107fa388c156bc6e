"""50 seeded mission transfers through the fault proxy: 10% loss and 5% duplication each way plus 0-50 ms
jitter; every 100-item mission uploads (groundstation/link.py's client, as `groundstation fly` does it) and
downloads identical, field for field.

Each run is a fresh seed of the proxy and a fresh mission (positions, holds, yaws drawn from the seed), so a
download can only match if that run's upload really landed. The vehicles run at --speedup 1 (the protocol's
timeouts are wall time for the ground station), so a run is mostly waiting: VEHICLES vehicle+proxy pairs run
at once, RUNS // VEHICLES runs each. The seven 50 Hz telemetry streams are switched off first with
SET_MESSAGE_INTERVAL -1 (as a ground station on a thin link would do): the vehicle sends its mission replies in
datagrams of their own, so those streams change no fault a transfer meets, and parsing them in 25 ground
stations in one process would only load the 2-core machine.
"""

from __future__ import annotations

import math
import random
import statistics
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import pytest

from flightstack import frames
from flightstack.mavlink.streams import RATES_HZ
from groundstation.link import FlightError, VehicleLink
from groundstation.mission import (
    DO_CHANGE_SPEED,
    FRAME_GLOBAL_RELATIVE_ALT_INT,
    FRAME_MISSION,
    NAV_LAND,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    Item,
)

sys.path.insert(0, str(Path(__file__).parent))
from support.fault_proxy import FaultProxy, Faults  # noqa: E402
from support.mavclient import HOME  # noqa: E402
from support.mission_gcs import from_groundstation, keys, received_key  # noqa: E402
from support.vehicle import VehicleProcess  # noqa: E402

FAULTS = Faults(loss=0.10, duplicate=0.05, delay_min_s=0.0, delay_max_s=0.050)
RUNS = 50
#: Wall seconds all vehicles together may take to start (the barrier before the first transfer).
STARTUP_S = 120.0
VEHICLES = 25
ITEMS = 100
NAV_LOITER_TIME = 19
FAST_STREAMS = [name for name, hz in RATES_HZ["normal"].items() if hz >= 50]
#: A command is tried this many times (each with the link's own retries) while setting up a vehicle.
SETUP_TRIES = 5


def mission_for(seed: int) -> list[Item]:
    """A seeded 100-item mission: takeoff, a speed change, waypoints and timed loiters within 1 km, a land."""
    rng = random.Random(seed)
    proj = frames.LocalProjection(*HOME)
    out = [Item(FRAME_GLOBAL_RELATIVE_ALT_INT, NAV_TAKEOFF, 0.0, 0.0, 0.0, math.nan, 0, 0, rng.uniform(2, 20)),
           Item(FRAME_MISSION, DO_CHANGE_SPEED, 1.0, rng.uniform(1, 12), -1.0, 0.0, 0, 0, 0.0)]
    while len(out) < ITEMS - 1:
        lat, lon, _ = proj.to_global_int(rng.uniform(-1000, 1000), rng.uniform(-1000, 1000), 0.0)
        command = rng.choice((NAV_WAYPOINT, NAV_WAYPOINT, NAV_LOITER_TIME))
        yaw = math.nan if rng.random() < 0.3 else rng.uniform(-180, 180)
        out.append(Item(FRAME_GLOBAL_RELATIVE_ALT_INT, command, rng.uniform(0, 30), rng.uniform(0, 5), 0.0, yaw,
                        lat, lon, rng.uniform(2, 120)))
    out.append(Item(FRAME_GLOBAL_RELATIVE_ALT_INT, NAV_LAND, 0.0, 0.0, 0.0, math.nan, 0, 0, 0.0))
    return out


@dataclass
class Run:
    """One seeded transfer: whether the download matched the upload, how long each took (wall s), the faults."""

    seed: int
    identical: bool = False
    upload_s: float = math.nan
    download_s: float = math.nan
    error: str = ""
    proxy: dict | None = None


def quiet_fast_streams(link: VehicleLink) -> None:
    d = link.dialect
    for name in FAST_STREAMS:
        msg_id = getattr(d, f"MAVLINK_MSG_ID_{name}")
        for _ in range(SETUP_TRIES):
            try:
                result = link.command(d.MAV_CMD_SET_MESSAGE_INTERVAL, [msg_id, -1])
            except FlightError:
                continue
            assert result == d.MAV_RESULT_ACCEPTED, f"SET_MESSAGE_INTERVAL {name}: {result}"
            break


def transfers(seeds: list[int], all_ready: threading.Barrier | None = None) -> list[Run]:
    """One vehicle behind one proxy (vehicle udpout -> proxy -> ground station udpin): the runs of `seeds`. With
    all_ready, the runs start once every vehicle of the test is up: 25 vehicles starting at once saturate both
    cores for seconds, and a transfer caught in that (its ground station and proxy starved of CPU for 5 s of
    wall time, the vehicle's item timeout at --speedup 1) was once given up by the vehicle."""
    runs = [Run(seed) for seed in seeds]
    link = VehicleLink("udpin:127.0.0.1:0")  # bound first, on a port nobody else can take meanwhile
    try:
        gs_port = link.udp.local_port
        with FaultProxy(gs_port, vehicle_side="client", to_vehicle=FAULTS, to_gs=FAULTS, seed=seeds[0]) as proxy, \
                VehicleProcess("--mavlink", f"udpout:127.0.0.1:{proxy.port}", "--speedup", "1") as vehicle:
            link.wait_heartbeat(30.0)
            quiet_fast_streams(link)
            if all_ready is not None:
                all_ready.wait(STARTUP_S)
            for run in runs:
                proxy.reseed(run.seed)
                items = mission_for(run.seed)
                try:
                    start = time.monotonic()
                    link.upload_mission(items)
                    run.upload_s = time.monotonic() - start
                    start = time.monotonic()
                    back = link.download_mission()
                    run.download_s = time.monotonic() - start
                except FlightError as exc:  # what the vehicle saw goes with it, to find the cause of a failure
                    counters = vehicle.counters()
                    run.error = f"{exc}; vehicle: mission {counters['mission']}, links {counters['links']}"
                    continue
                finally:
                    run.proxy = proxy.counters()
                run.identical = [received_key(m) for m in back] == keys(from_groundstation(items))
    finally:
        link.close()
    return runs


@pytest.mark.timeout(400)
def test_fifty_seeded_100_item_missions_upload_and_download_identical_through_the_fault_proxy():
    """10% loss, 5% duplication and 0-50 ms jitter each way: 50 of 50 seeded 100-item missions upload (the
    vehicle re-requests lost items, the ground station repeats a lost count or final item) and download
    identical; the faults really happened in both directions of every run."""
    seeds = list(range(1, RUNS + 1))
    shares = [seeds[k::VEHICLES] for k in range(VEHICLES)]
    with ThreadPoolExecutor(VEHICLES) as pool:
        all_ready = threading.Barrier(VEHICLES)
        runs = [run for share in pool.map(lambda share: transfers(share, all_ready), shares) for run in share]
    failed = [(r.seed, r.error or "download differs") for r in runs if not r.identical]
    assert len(runs) == RUNS and not failed, f"{len(failed)} of {RUNS} runs failed: {failed}"
    for r in runs:
        assert r.proxy["to_vehicle"]["dropped"] > 0 and r.proxy["to_gs"]["dropped"] > 0, r
        assert r.proxy["to_vehicle"]["duplicated"] + r.proxy["to_gs"]["duplicated"] > 0, r
    up = [r.upload_s for r in runs]
    down = [r.download_s for r in runs]
    print(f"\n{RUNS} runs of {ITEMS} items, {VEHICLES} at once: upload {statistics.mean(up):.1f} s "
          f"(max {max(up):.1f}), download {statistics.mean(down):.1f} s (max {max(down):.1f}) per run")
