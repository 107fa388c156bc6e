"""Speed of `groundstation import`: .tlog frames per second into a .rrd, with pymavlink's parse rate of the same file.

    .venv/bin/python bench/bench_import.py [--tlog FILE.tlog] [--sim-seconds 1800] [--yardstick-frames 200000]

Without --tlog the input is a vehicle's GCS telemetry at the normal profile's rates for --sim-seconds of a helix
flight (bench_recorder.build_messages: every stream of the table, status texts, mission items), written as .tlog
records 100 us apart. The import (groundstation.tlog_import.import_tlog: read, framing and CRC, decode, every
column to the .rrd, close) is timed after one warm-up import of a small file (the numba kernel's load / compile,
reported on its own). Yardstick in the same run: pymavlink's `mavutil.mavlink_connection(FILE).recv_match()` over
the first --yardstick-frames records of the same file (parse and CRC only, no output).
Goal: >= 200,000 frames/s.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))
os.environ.setdefault("MAVLINK20", "1")

GOAL_FRAMES_S = 200_000
#: Receive-time spacing of the synthetic records, us.
RECORD_SPACING_US = 100
T0_US = 1_766_000_000_000_000


def synthetic_tlog(path: Path, sim_s: float) -> int:
    """Write a GCS-rate telemetry .tlog of sim_s seconds at path; the number of records."""
    from bench_recorder import build_messages

    from groundstation.tlog import STAMP

    msgs = build_messages(sim_s, "normal")
    with open(path, "wb") as f:
        f.write(b"".join(STAMP.pack(T0_US + k * RECORD_SPACING_US) + bytes(m.get_msgbuf())
                         for k, m in enumerate(msgs)))
    return len(msgs)


def pymavlink_rate(path: Path, limit: int) -> tuple[int, float]:
    """(frames, frames/s) of pymavlink's tlog reader over the first `limit` frames."""
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    n = 0
    t0 = time.perf_counter()
    while n < limit and conn.recv_match() is not None:
        n += 1
    dt = time.perf_counter() - t0
    conn.close()
    return n, n / dt


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tlog", default=None, help="a .tlog to import (default: a synthetic flight)")
    parser.add_argument("--sim-seconds", type=float, default=1800.0, help="length of the synthetic flight, s")
    parser.add_argument("--yardstick-frames", type=int, default=200_000, help="frames pymavlink parses")
    args = parser.parse_args()

    from groundstation.tlog_import import import_tlog

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if args.tlog:
            tlog = Path(args.tlog)
        else:
            tlog = tmp / "bench.tlog"
            t0 = time.perf_counter()
            n = synthetic_tlog(tlog, args.sim_seconds)
            print(f"synthetic .tlog: {n} records, {tlog.stat().st_size / 1e6:.1f} MB "
                  f"({args.sim_seconds:g} s of GCS telemetry; built in {time.perf_counter() - t0:.1f} s)")
        small = tmp / "warm.tlog"
        small.write_bytes(tlog.read_bytes()[:200_000])
        t0 = time.perf_counter()
        import_tlog(small, tmp / "warm.rrd")
        print(f"warm-up import (kernel load or compile, imports): {time.perf_counter() - t0:.2f} s")

        t0 = time.perf_counter()
        result = import_tlog(tlog, tmp / "bench.rrd")
        dt = time.perf_counter() - t0
        size = (tmp / "bench.rrd").stat().st_size
        rate = result.records / dt
        print(f"groundstation import: {result.records} frames in {dt:.3f} s = {rate:,.0f} frames/s "
              f"({result.positions} positions; .rrd {size / 1e6:.1f} MB; damage: {result.damage})")
        n, yard = pymavlink_rate(tlog, args.yardstick_frames)
        print(f"yardstick, pymavlink mavlink_connection(FILE.tlog).recv_match(): {yard:,.0f} frames/s "
              f"(over {n} frames, parse only) -> import is {rate / yard:.1f}x pymavlink's parse")
    met = rate >= GOAL_FRAMES_S
    print(f"goal >= {GOAL_FRAMES_S:,} frames/s: {'met' if met else 'NOT met'}")
    return 0 if met else 1


if __name__ == "__main__":
    sys.exit(main())
