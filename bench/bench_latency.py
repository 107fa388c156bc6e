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
from collections import deque
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MAVLINK20", "1")

from bench.bench_mission import mission_items  # noqa: E402
from flightstack.mavlink import dialect as dialect_module  # noqa: E402
from tests.support.vehicle import VehicleProcess, free_udp_port  # noqa: E402

D = dialect_module.load()
MAV_CMD_REQUEST_MESSAGE = 512
AUTOPILOT_VERSION_ID = 148


class FullClient:
    """A GCS (255, 190) on its own socket that parses every frame of every datagram with pymavlink."""

    def __init__(self, port: int) -> None:
        self.addr = ("127.0.0.1", port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.mav = D.MAVLink(None, srcSystem=255, srcComponent=190)
        self.parser = D.MAVLink(None)
        self.parser.robust_parsing = True
        self.frames = 0
        self.queue: deque = deque()
        self._hb = -1e9
        self.heartbeat()

    def send(self, msg) -> None:
        """Pack and send one message to the vehicle."""
        self.sock.sendto(msg.pack(self.mav), self.addr)

    def heartbeat(self) -> None:
        """A GCS HEARTBEAT (keeps the client a peer)."""
        self.send(self.mav.heartbeat_encode(6, 8, 0, 0, 4))
        self._hb = time.monotonic()

    def wait(self, pred, timeout_s: float, what: str):
        """The first message with pred(m) within timeout_s wall seconds; every frame on the way is parsed."""
        while self.queue:  # what an earlier datagram carried after the message an earlier wait returned
            m = self.queue.popleft()
            if pred(m):
                return m
        deadline = time.monotonic() + timeout_s
        for _ in range(10_000_000):
            now = time.monotonic()
            if now > deadline:
                break
            if now - self._hb > 0.5:
                self.heartbeat()
            try:
                data = self.sock.recv(65535)
            except (TimeoutError, BlockingIOError):
                continue
            p = self.parser
            p.buf, p.buf_index, p.expected_length, p.have_prefix_error = bytearray(), 0, D.HEADER_LEN_V1 + 2, False
            msgs = p.parse_buffer(data) or []
            self.frames += len(msgs)
            self.queue.extend(msgs)
            while self.queue:
                m = self.queue.popleft()
                if pred(m):
                    return m
        raise RuntimeError(f"no {what} within {timeout_s} s")

    def close(self) -> None:
        """Close the socket."""
        self.sock.close()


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


def upload(c: FullClient, items: list[tuple]) -> float:
    """Lock-step upload; wall seconds from MISSION_COUNT to the MISSION_ACK."""
    t0 = time.perf_counter()
    c.send(c.mav.mission_count_encode(1, 1, len(items), 0, 0))
    for _ in range(10 * len(items) + 10):
        m = c.wait(lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_ACK"), 10, "request")
        if m.get_type() == "MISSION_ACK":
            if m.type != 0:
                raise RuntimeError(f"upload refused: MISSION_ACK {m.type}")
            return time.perf_counter() - t0
        c.send(c.mav.mission_item_int_encode(1, 1, *items[m.seq]))
    raise RuntimeError("upload did not end")


def download(c: FullClient) -> tuple[float, list]:
    """Lock-step download; (wall seconds from MISSION_REQUEST_LIST to the last item, the items)."""
    t0 = time.perf_counter()
    c.send(c.mav.mission_request_list_encode(1, 1, 0))
    count = c.wait(lambda m: m.get_type() == "MISSION_COUNT", 5, "MISSION_COUNT").count
    got = []
    for seq in range(count):
        c.send(c.mav.mission_request_int_encode(1, 1, seq, 0))
        got.append(c.wait(lambda m, s=seq: m.get_type() == "MISSION_ITEM_INT" and m.seq == s, 5, f"item {seq}"))
    elapsed = time.perf_counter() - t0
    c.send(c.mav.mission_ack_encode(1, 1, 0, 0, 0))
    return elapsed, got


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
