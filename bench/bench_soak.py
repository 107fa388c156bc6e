"""Soak: `flightstack run` for many hours of sim time at a high speedup while a client exercises it every sim minute.

    .venv/bin/python bench/bench_soak.py [--sim-hours 10] [--speedup 100] [--items 100]

Every sim minute the client (a GCS on the vehicle's udpin link, parsing the frames it needs and walking the
headers of the rest) reads five parameters by name, uploads a --items mission and downloads it (checked equal),
and switches CTRL_TYPE to the next controller (checked by the PARAM_VALUE echo). Every request must be answered
(a missing answer ends the run with an error). Reported: the vehicle's resident memory (VmRSS) after the first sim
minute and at the end, its growth (goal <= 10 MB), the requests made, the sim/wall rate achieved (does the speedup
keep up with the client's load?), the longest loop gap, and the handler errors in the counters (goal 0).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.bench_mission import LeanClient, download, mission_items, upload  # noqa: E402
from tests.support.mavclient import int32_to_wire, wire_to_int32  # noqa: E402
from tests.support.vehicle import VehicleProcess, free_udp_port  # noqa: E402

PARAM_VALUE_ID = 22
READ_PARAMS = ("MPC_XY_CRUISE", "MIS_TAKEOFF_ALT", "COM_DISARM_LAND", "PD_KP_X", "BSC_C1")
INT32 = 6


def rss_kb(pid: int) -> int:
    """Resident set size of a process (kB, /proc)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise RuntimeError("no VmRSS")


def wait_sim_ms(c: LeanClient, sim_ms: int, timeout_s: float) -> None:
    """Read until the vehicle's clock (its time stamps) reaches sim_ms."""
    deadline = time.monotonic() + timeout_s
    while c.sim_ms is None or c.sim_ms < sim_ms:
        if time.monotonic() > deadline:
            raise RuntimeError(f"vehicle clock did not reach {sim_ms} ms")
        try:
            c.wait(lambda m: c.sim_ms is not None and c.sim_ms >= sim_ms, 0.2, "sim time")
        except RuntimeError:
            continue


def read_param(c: LeanClient, name: str) -> float:
    """PARAM_REQUEST_READ by name; its value."""
    c.send(c.mav.param_request_read_encode(1, 1, name.encode(), -1))
    return c.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, 5, f"PARAM_VALUE {name}").param_value


def set_ctrl_type(c: LeanClient, value: int) -> None:
    """PARAM_SET CTRL_TYPE (INT32, bit for bit) and its echo."""
    c.send(c.mav.param_set_encode(1, 1, b"CTRL_TYPE", int32_to_wire(value), INT32))
    echo = c.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "CTRL_TYPE", 5, "CTRL_TYPE echo")
    if wire_to_int32(echo.param_value) != value:
        raise RuntimeError(f"CTRL_TYPE echo {wire_to_int32(echo.param_value)}, wanted {value}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim-hours", type=float, default=10.0)
    ap.add_argument("--speedup", type=float, default=100.0)
    ap.add_argument("--items", type=int, default=100)
    args = ap.parse_args()
    minutes = int(round(args.sim_hours * 60))
    port = free_udp_port()
    v = VehicleProcess("--mavlink", f"udpin:127.0.0.1:{port}", "--speedup", f"{args.speedup:g}", "--duration",
                       f"{minutes * 60 + 120}")
    c = LeanClient(port)
    c.parsed = c.parsed | {PARAM_VALUE_ID}
    items = mission_items(args.items)
    requests = 0
    rss_start = None
    try:
        c.wait(lambda m: m.get_type() == "HEARTBEAT", 10, "HEARTBEAT")
        wall0, sim0 = time.monotonic(), None
        for minute in range(1, minutes + 1):
            wait_sim_ms(c, minute * 60_000, 600)
            if sim0 is None:
                sim0 = c.sim_ms
                wall0 = time.monotonic()
            for name in READ_PARAMS:
                read_param(c, name)
            upload(c, items)
            _, got = download(c)
            if [(m.x, m.y, m.command) for m in got] != [(it[9], it[10], it[2]) for it in items]:
                raise RuntimeError(f"minute {minute}: download differs from the upload")
            set_ctrl_type(c, minute % 3)
            requests += len(READ_PARAMS) + 2 * len(items) + 3
            if minute == 1:
                rss_start = rss_kb(v.proc.pid)
            if minute % 60 == 0 or minute == minutes:
                wall = time.monotonic() - wall0
                print(f"sim {minute / 60:5.1f} h: rss {rss_kb(v.proc.pid) / 1024:6.1f} MB, {wall:6.0f} s wall, "
                      f"{(c.sim_ms - sim0) / 1000 / max(wall, 1e-9):.1f}x", flush=True)
        wall = time.monotonic() - wall0
        rss_end = rss_kb(v.proc.pid)
        counters = v.counters()
    finally:
        c.close()
        v.stop()
    growth_mb = (rss_end - rss_start) / 1024
    rate = (c.sim_ms - sim0) / 1000 / wall
    errors = counters["server"]["handler_errors"]
    print(f"soak: {minutes / 60:g} h of sim time asked at {args.speedup:g}x, achieved {rate:.1f}x ({wall:.0f} s wall); "
          f"{requests} requests, all answered; rss after the first sim minute {rss_start / 1024:.1f} MB, at the end "
          f"{rss_end / 1024:.1f} MB, growth {growth_mb:+.1f} MB (goal <= 10); handler errors {errors} (goal 0); "
          f"max loop gap {counters['max_loop_gap_ms']} ms")
    return 0 if growth_mb <= 10 and errors == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
