"""Throughput of groundstation.recorder.FlightRecorder: pymavlink messages per second into a .rrd file.

    .venv/bin/python bench/bench_recorder.py [--sim-seconds 600] [--profile normal|onboard] [--out DIR]

The message mix is a vehicle's telemetry at the link profile's rates (flightstack.mavlink.streams.RATES_HZ, every
stream of the table, recorded or not) for --sim-seconds of a helix flight, plus a mode change, status texts and
mission items. Messages are encoded and decoded through the wire (as the ground station receives them) before
the clock starts. Reported: messages/s through on_message alone and including close() (flush, file footer),
and the file size. Goal: >= 10,000 messages/s.
"""

from __future__ import annotations

import argparse
import heapq
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MAVLINK20", "1")

GOAL_MSGS_S = 10_000


def build_messages(sim_s: float, profile: str) -> list:
    """Decoded pymavlink messages of a helix flight at the profile's rates, in sim-time order."""
    import math

    from flightstack import frames
    from flightstack.mavlink import dialect
    from flightstack.mavlink.streams import RATES_HZ
    from flightstack.reference.helix import Helix

    d = dialect.load()
    tx = d.MAVLink(None, 1, 1)
    rx = d.MAVLink(None, 255, 190)
    helix = Helix()
    mission = (4 << 16) | (4 << 24)
    cells = [4000] * 4 + [65535] * 6

    def encode(name: str, t: float):
        ms, us = int(t * 1000), int(t * 1e6)
        p = frames.enu_to_ned(helix.evaluate(t % helix.duration_s)[:3])
        if name == "HEARTBEAT":
            return tx.heartbeat_encode(2, 12, 129 | 28, mission, 4)
        if name == "SYS_STATUS":
            return tx.sys_status_encode(1, 1, 1, 100, 16000, 500, 80, 0, 0, 0, 0, 0, 0)
        if name == "BATTERY_STATUS":
            return tx.battery_status_encode(0, 1, 3, 2500, cells, 500, 100, -1, 80)
        if name == "ATTITUDE":
            return tx.attitude_encode(ms, 0.01, 0.02, 0.3, 0.001, 0.002, 0.003)
        if name == "ATTITUDE_QUATERNION":
            return tx.attitude_quaternion_encode(ms, math.cos(0.15), 0.0, 0.0, math.sin(0.15), 0.0, 0.0, 0.0)
        if name == "LOCAL_POSITION_NED":
            return tx.local_position_ned_encode(ms, *p, 0.1, 0.2, 0.0)
        if name == "POSITION_TARGET_LOCAL_NED":
            return tx.position_target_local_ned_encode(ms, 1, 0, *p, 0, 0, 0, 0, 0, 0, 0, 0)
        if name == "ACTUATOR_CONTROL_TARGET":
            return tx.actuator_control_target_encode(us, 0, [0.001, -0.002, 0.0003, 5.3, 0, 0, 0, 0])
        if name == "GLOBAL_POSITION_INT":
            return tx.global_position_int_encode(ms, 473977420, 85455940, 489000, 1000, 10, 20, 0, 9000)
        if name == "ATTITUDE_TARGET":
            return tx.attitude_target_encode(ms, 0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.5)
        if name == "VFR_HUD":
            return tx.vfr_hud_encode(0.6, 0.6, 90, 50, 489.0, 0.1)
        if name == "GPS_RAW_INT":
            return tx.gps_raw_int_encode(us, 3, 473977420, 85455940, 489000, 70, 90, 60, 9000, 12)
        if name == "ALTITUDE":
            return tx.altitude_encode(us, 489.0, 489.0, 1.0, 1.0, float("nan"), 1.0)
        if name == "EXTENDED_SYS_STATE":
            return tx.extended_sys_state_encode(0, 2)
        if name == "SYSTEM_TIME":
            return tx.system_time_encode(1_700_000_000_000_000 + us, ms)
        if name == "HIGHRES_IMU":
            return tx.highres_imu_encode(us, 0, 0, -9.8, 0, 0, 0, 0.2, 0, 0.4, 1013.0, 0, 489.0, 25.0, 0x1FFF)
        if name == "MISSION_CURRENT":
            return tx.mission_current_encode(int(t) % 200, 203, 3)
        if name == "HOME_POSITION":
            return tx.home_position_encode(473977420, 85455940, 488000, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0, us)
        if name == "GPS_GLOBAL_ORIGIN":
            return tx.gps_global_origin_encode(473977420, 85455940, 488000, us)
        if name == "ODOMETRY":
            return tx.odometry_encode(us, 1, 12, *p, [1, 0, 0, 0], 0, 0, 0, 0, 0, 0, [float("nan")] + [0.0] * 20,
                                      [float("nan")] + [0.0] * 20, 0, 0, 100)
        return None

    rates = RATES_HZ[profile]
    queue = [(0.0, name, 1.0 / hz) for name, hz in rates.items() if hz > 0]
    heapq.heapify(queue)
    out = []
    while queue and queue[0][0] <= sim_s:
        t, name, dt = heapq.heappop(queue)
        heapq.heappush(queue, (t + dt, name, dt))
        msg = encode(name, t)
        if msg is not None:
            out.append(rx.decode(bytearray(msg.pack(tx))))
        if int(t / 10.0) != int((t - dt) / 10.0) and name == "HEARTBEAT":
            out.append(rx.decode(bytearray(tx.statustext_encode(6, b"benchmark text").pack(tx))))
            out.append(rx.decode(bytearray(tx.mission_item_reached_encode(int(t) % 200).pack(tx))))
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sim-seconds", type=float, default=600.0)
    parser.add_argument("--profile", choices=["normal", "onboard"], default="normal")
    parser.add_argument("--out", default=None, help="directory for the .rrd (default: a temporary directory)")
    args = parser.parse_args()

    from flightstack.reference.helix import Helix
    from groundstation.recorder import FlightRecorder

    msgs = build_messages(args.sim_seconds, args.profile)
    kinds: dict[str, int] = {}
    for m in msgs:
        kinds[m.get_type()] = kinds.get(m.get_type(), 0) + 1
    print(f"{len(msgs)} messages ({args.sim_seconds:g} s of sim time, {args.profile} profile): "
          + ", ".join(f"{k} {v}" for k, v in sorted(kinds.items(), key=lambda kv: -kv[1])))

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(args.out or tmp) / "bench_recorder.rrd"
        rec = FlightRecorder(path, Helix(), controller="pd", via="mission")
        wall0 = time.time()
        t0 = time.perf_counter()
        for k, m in enumerate(msgs):
            rec.on_message(m, wall0 + k * 1e-4)
        t1 = time.perf_counter()
        rec.close()
        t2 = time.perf_counter()
        size = path.stat().st_size
    rate_on = len(msgs) / (t1 - t0)
    rate_all = len(msgs) / (t2 - t0)
    print(f"on_message: {rate_on:,.0f} messages/s ({(t1 - t0) * 1e6 / len(msgs):.2f} us each); "
          f"with close(): {rate_all:,.0f} messages/s (close {t2 - t1:.3f} s); file {size / 1e6:.1f} MB")
    print(f"goal >= {GOAL_MSGS_S:,} messages/s: {'met' if rate_all >= GOAL_MSGS_S else 'NOT met'}")
    return 0 if rate_all >= GOAL_MSGS_S else 1


if __name__ == "__main__":
    raise SystemExit(main())
