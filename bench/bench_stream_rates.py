"""Wall-clock rate of the telemetry streams against --speedup: the wall-clock figures the loopback tests no
longer assert (tests/test_mavlink_streams.py asserts the sim-time rates only).

    .venv/bin/python bench/bench_stream_rates.py [--speedups 10,20] [--sim-seconds 12.5] [--repeats 3]

For each speedup X a fresh `flightstack run --speedup X` streams the normal (GCS) profile to one pymavlink
client (the tests' MavClient) that collects ATTITUDE over a window of the vehicle's own time (time_boot_ms).
Printed per run: ATTITUDE in sim time (50 Hz expected), in wall time (50 X Hz expected), and the achieved
speedup (sim span / wall span of the window); "ok" when the wall rate and the achieved speedup are within
15 % of 50 X Hz and X (the bounds the tests used to assert; a loaded machine misses them, which is why they
live here).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
os.environ.setdefault("MAVLINK20", "1")

from support.mavclient import MavClient, running_vehicle  # noqa: E402

ATTITUDE_HZ = 50.0
TOLERANCE = 0.15


def measure(speedup: float, sim_seconds: float) -> dict:
    """One vehicle at `speedup`: ATTITUDE over sim_seconds of its clock; the figures."""
    with running_vehicle(speedup=speedup) as (_proc, port):
        client = MavClient(port)
        try:
            client.connect()
            att = client.collect(["ATTITUDE"], sim_seconds, timeout_s=60.0)["ATTITUDE"]
        finally:
            client.close()
    sim_span = (att[-1].time_boot_ms - att[0].time_boot_ms) / 1000.0
    wall_span = att[-1].wall_s - att[0].wall_s
    out = {"speedup": speedup, "messages": len(att), "sim_hz": (len(att) - 1) / sim_span,
           "wall_hz": (len(att) - 1) / wall_span, "achieved": sim_span / wall_span}
    out["ok"] = (abs(out["wall_hz"] - ATTITUDE_HZ * speedup) <= TOLERANCE * ATTITUDE_HZ * speedup
                 and abs(out["achieved"] - speedup) <= TOLERANCE * speedup)
    return out


def main() -> int:
    """One line per run."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--speedups", default="10,20")
    parser.add_argument("--sim-seconds", type=float, default=12.5)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    for text in args.speedups.split(","):
        speedup = float(text)
        for _ in range(args.repeats):
            r = measure(speedup, args.sim_seconds)
            print(f"speedup {speedup:5g}: ATTITUDE {r['messages']:4d} msgs, {r['sim_hz']:6.2f} Hz sim "
                  f"(expected {ATTITUDE_HZ:g}), {r['wall_hz']:7.1f} Hz wall (expected {ATTITUDE_HZ * speedup:g}), "
                  f"achieved speedup {r['achieved']:6.2f}x, within {TOLERANCE:.0%}: {r['ok']}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
