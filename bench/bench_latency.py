"""Protocol round trips of `flightstack run` at the speedup a QGroundControl user runs (1, the default), over
loopback UDP, from a client that parses every frame the vehicle sends while it streams its full telemetry.

    .venv/bin/python bench/bench_latency.py [--speedups 1,10,100] [--samples 500] [--items 500]

For each speedup a fresh vehicle (`--mavlink udpin:...` with the normal profile for the client, plus an onboard
link streaming to a sink socket, as PX4 SITL's two links do) is asked, in lock step:
1. PARAM_REQUEST_READ (by name, cycling through every parameter) -> its PARAM_VALUE: p50 / p99 / max (ms);
2. COMMAND_LONG MAV_CMD_REQUEST_MESSAGE(AUTOPILOT_VERSION), as QGC's connect sends -> its COMMAND_ACK;
3. a --items mission upload (MISSION_COUNT / MISSION_REQUEST_INT / MISSION_ITEM_INT ... MISSION_ACK) and its
   download, items per second, the download checked identical to the upload.
Goals (issue 10): p99 <= 2 ms for both, >= 2000 items/s each way, at 1x and still at 10x and 100x.
The yardstick printed first is this machine's speed at a fixed piece of pure-Python work (pymavlink encoding and
parsing 20,000 HEARTBEATs), so figures from different machines or sessions can be compared.
"""

from __future__ import annotations

import argparse
import os
import socket
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MAVLINK20", "1")

from bench.bench_mission import LeanClient, download, mission_items, upload  # noqa: E402
from flightstack.mavlink import dialect as dialect_module  # noqa: E402
from tests.support.vehicle import VehicleProcess, free_udp_port  # noqa: E402

D = dialect_module.load()
MAV_CMD_REQUEST_MESSAGE = 512
AUTOPILOT_VERSION_ID = 148


class EveryId:
    """A set that holds every message id."""

    def __contains__(self, _msgid: object) -> bool:
        return True


class FullClient(LeanClient):
    """A GCS (255, 190) on its own socket that parses every frame of every datagram with pymavlink."""

    def __init__(self, port: int) -> None:
        super().__init__(port)
        self.parsed = EveryId()


def percentiles_ms(samples: list[float]) -> tuple[float, float, float]:
    """(p50, p99, max) of wall-second samples, in ms."""
    s = sorted(samples)
    return (1000 * statistics.median(s), 1000 * s[min(len(s) - 1, int(0.99 * len(s)))], 1000 * s[-1])


def param_round_trips(c: FullClient, names: list[str], n: int) -> list[float]:
    """n lock-step PARAM_REQUEST_READ -> PARAM_VALUE round trips (wall s)."""
    out = []
    for k in range(n):
        name = names[k % len(names)]
        t0 = time.perf_counter()
        c.send(c.mav.param_request_read_encode(1, 1, name.encode(), -1))
        c.wait(lambda m, nm=name: m.get_type() == "PARAM_VALUE" and m.param_id == nm, 5, f"PARAM_VALUE {name}")
        out.append(time.perf_counter() - t0)
    return out


def command_round_trips(c: FullClient, n: int) -> list[float]:
    """n lock-step COMMAND_LONG (REQUEST_MESSAGE AUTOPILOT_VERSION) -> COMMAND_ACK round trips (wall s)."""
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        c.send(c.mav.command_long_encode(1, 1, MAV_CMD_REQUEST_MESSAGE, 0, AUTOPILOT_VERSION_ID, 0, 0, 0, 0, 0, 0))
        ack = c.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == MAV_CMD_REQUEST_MESSAGE, 5, "ACK")
        out.append(time.perf_counter() - t0)
        if ack.result != 0:
            raise RuntimeError(f"REQUEST_MESSAGE refused: {ack.result}")
    return out


def yardstick_s() -> float:
    """Wall seconds to encode and parse 20,000 HEARTBEATs with pymavlink (this machine's pure-Python speed)."""
    mav = D.MAVLink(None, srcSystem=1, srcComponent=1)
    parser = D.MAVLink(None)
    t0 = time.perf_counter()
    for _ in range(20_000):
        parser.parse_buffer(mav.heartbeat_encode(2, 12, 0, 0, 3).pack(mav))
    return time.perf_counter() - t0


def bench(speedup: float, samples: int, items_n: int) -> dict:
    """Every figure at one speedup (a fresh vehicle)."""
    port, sink_port = free_udp_port(), free_udp_port()
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", sink_port))
    sink.setblocking(False)
    v = VehicleProcess("--mavlink", f"udpin:127.0.0.1:{port}", "--mavlink", f"udpout:127.0.0.1:{sink_port},onboard",
                       "--speedup", f"{speedup:g}", timeout_s=300)
    c = FullClient(port)
    try:
        c.wait(lambda m: m.get_type() == "HEARTBEAT", 10, "HEARTBEAT")
        c.send(c.mav.param_request_list_encode(1, 1))
        names: set[str] = set()
        total = None
        for _ in range(100_000):
            m = c.wait(lambda m: m.get_type() == "PARAM_VALUE", 5, "PARAM_VALUE")
            if not m.param_id.startswith("_"):
                names.add(m.param_id)
                total = m.param_count
            if total is not None and len(names) >= total:
                break
        param = param_round_trips(c, sorted(names), samples)
        command = command_round_trips(c, samples)
        items = mission_items(items_n)
        up_s = upload(c, items)
        down_s, got = download(c)
        if [(m.x, m.y, m.command) for m in got] != [(it[9], it[10], it[2]) for it in items]:
            raise RuntimeError("download differs from the upload")
        frames = c.frames
        counters = v.counters()
        return {"speedup": speedup, "param_ms": percentiles_ms(param), "command_ms": percentiles_ms(command),
                "upload_items_s": items_n / up_s, "download_items_s": items_n / down_s, "frames_parsed": frames,
                "max_loop_gap_ms": counters.get("max_loop_gap_ms"),
                "handler_errors": counters["server"]["handler_errors"]}
    finally:
        c.close()
        v.stop()
        sink.close()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speedups", default="1,10,100")
    ap.add_argument("--samples", type=int, default=500)
    ap.add_argument("--items", type=int, default=500)
    args = ap.parse_args()
    print(f"yardstick: 20,000 pymavlink HEARTBEAT encode+parse in {yardstick_s() * 1000:.0f} ms")
    ok = True
    for speedup in (float(s) for s in args.speedups.split(",")):
        r = bench(speedup, args.samples, args.items)
        p, c = r["param_ms"], r["command_ms"]
        met = p[1] <= 2.0 and c[1] <= 2.0 and min(r["upload_items_s"], r["download_items_s"]) >= 2000
        ok = ok and met
        print(f"speedup {speedup:g}: PARAM_REQUEST_READ p50 {p[0]:.2f} ms p99 {p[1]:.2f} ms max {p[2]:.2f} ms; "
              f"COMMAND_LONG p50 {c[0]:.2f} ms p99 {c[1]:.2f} ms max {c[2]:.2f} ms; {args.items}-item mission "
              f"upload {r['upload_items_s']:.0f} items/s, download {r['download_items_s']:.0f} items/s; "
              f"{r['frames_parsed']} frames parsed; max loop gap {r['max_loop_gap_ms']} ms; handler errors "
              f"{r['handler_errors']}; goals {'met' if met else 'NOT met'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
