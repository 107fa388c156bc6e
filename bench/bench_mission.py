"""Mission protocol throughput and mission flight wall time of `flightstack run`, over loopback UDP with pymavlink.

    .venv/bin/python bench/bench_mission.py [--items 500] [--repeat 3] [--transfer-speedup 1000]
                                            [--speedups 10,25,40] [--controller pd]

1. Transfer: one vehicle at --transfer-speedup (high, so its protocol timeouts, which are the peer's wall time,
   never fire and its I/O runs as often as the CPU allows) gets a --items mission uploaded and downloaded in lock
   step (MISSION_COUNT / MISSION_REQUEST_INT / MISSION_ITEM_INT ... MISSION_ACK; MISSION_REQUEST_LIST /
   MISSION_COUNT / MISSION_REQUEST_INT / MISSION_ITEM_INT ...), --repeat times; items per second both ways
   (goal >= 2000/s). The download is checked identical to the upload.
2. Flight: for each speedup a fresh vehicle flies the default helix mission (groundstation.mission.helix_mission
   of the seed helix: takeoff, speed, 200 waypoints, land) from MISSION_START to MISSION_CURRENT.mission_state
   COMPLETE; the wall time, the sim time it took, and whether the vehicle kept up (sim advanced >= 97% of
   speedup x wall). The highest speedup that keeps up is printed.

The client is pymavlink's generated parser (the project's dialect, which has MISSION_CURRENT.mission_state and
MISSION_ACK.opaque_id) behind a plain socket that walks the frame headers of each datagram and parses only the
mission, command and heartbeat frames: the vehicle streams its full telemetry meanwhile (at a high speedup tens
of thousands of frames per second), which a client parsing every frame would spend its time on.
"""

from __future__ import annotations

import argparse
import math
import os
import socket
import statistics
import struct
import sys
import time
from collections import deque
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MAVLINK20", "1")

from flightstack import frames  # noqa: E402
from flightstack.mavlink import dialect as dialect_module  # noqa: E402
from flightstack.reference.helix import Helix  # noqa: E402
from groundstation.mission import helix_mission  # noqa: E402
from tests.support.vehicle import VehicleProcess, free_udp_port  # noqa: E402

D = dialect_module.load()
HOME = (47.397742, 8.545594, 488.0)
#: Frames the client parses; every other frame is skipped by its header.
PARSED = {0, 42, 44, 46, 47, 51, 73, 77, 253}  # HEARTBEAT, MISSION_CURRENT/COUNT/ITEM_REACHED/ACK/REQUEST_INT,
#                                                 MISSION_ITEM_INT, COMMAND_ACK, STATUSTEXT
STAMPED = {30, 32}  # ATTITUDE, LOCAL_POSITION_NED: time_boot_ms first


class Vehicle(VehicleProcess):
    """`flightstack run` on a free loopback udpin port (the tests' VehicleProcess)."""

    def __init__(self, speedup: float, *extra: str) -> None:
        self.port = free_udp_port()
        super().__init__("--mavlink", f"udpin:127.0.0.1:{self.port}", "--speedup", f"{speedup:g}", "--duration",
                         "100000", *extra)


class LeanClient:
    """A GCS (255, 190) on its own socket: pymavlink's parser for the frames in PARSED, headers for the rest."""

    def __init__(self, port: int) -> None:
        self.addr = ("127.0.0.1", port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.mav = D.MAVLink(None, srcSystem=255, srcComponent=190)
        self.parser = D.MAVLink(None)
        self.parser.robust_parsing = True
        self.sim_ms: int | None = None
        self.parsed = PARSED  # message ids parsed (a user of the client may add to it)
        self.frames = 0  # frames parsed
        self.queue: deque = deque()  # parsed, not yet returned by wait()
        self._hb = -math.inf
        self.heartbeat()

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), self.addr)

    def heartbeat(self) -> None:
        self.send(self.mav.heartbeat_encode(6, 8, 0, 0, 4))
        self._hb = time.monotonic()

    def _frames(self, data: bytes) -> list:
        """The parsed messages of one datagram (ids in self.parsed); the time stamp of STAMPED frames noted."""
        out = []
        i, n = 0, len(data)
        while i + 12 <= n and data[i] == 0xFD:
            length = data[i + 1]
            end = i + 12 + length + (13 if data[i + 2] & 1 else 0)
            msgid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
            if msgid in STAMPED:
                self.sim_ms = struct.unpack_from("<I", data[i + 10:i + 10 + length] + bytes(4))[0]
            if msgid in self.parsed:
                self.parser.buf = bytearray()
                self.parser.buf_index = 0
                self.parser.expected_length = D.HEADER_LEN_V1 + 2
                self.parser.have_prefix_error = False
                for m in self.parser.parse_buffer(data[i:end]) or []:
                    self.frames += 1
                    if not m.get_type().startswith(("BAD", "UNKNOWN")):
                        out.append(m)
            i = end
        return out

    def wait(self, pred, timeout_s: float, what: str):
        """The first parsed message with pred(m), within timeout_s wall seconds (messages of a datagram that come
        after it stay queued for the next wait)."""
        queue = self.queue
        while queue:
            m = queue.popleft()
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
            queue.extend(self._frames(data))
            while queue:
                m = queue.popleft()
                if pred(m):
                    return m
        raise RuntimeError(f"no {what} within {timeout_s} s")

    def command(self, command: int, *params: float):
        p = list(params) + [0.0] * (7 - len(params))
        self.send(self.mav.command_long_encode(1, 1, command, 0, *p))
        return self.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == command, 5, f"ACK {command}")

    def close(self) -> None:
        self.sock.close()


def mission_items(n: int) -> list[tuple]:
    """n waypoint MISSION_ITEM_INT field tuples (seq .. mission_type)."""
    proj = frames.LocalProjection(*HOME)
    out = []
    for k in range(n):
        lat, lon, _ = proj.to_global_int(0.3 * k, 10.0 * math.sin(k / 9.0), 0.0)
        out.append((k, 6, 16, 1 if k == 0 else 0, 1, 0.0, 0.0, 0.0, float(k % 360), lat, lon, 2.0 + k / 100, 0))
    return out


def upload(c: LeanClient, items: list[tuple], timeout_s: float = 30.0) -> float:
    """Lock-step upload; wall seconds from MISSION_COUNT to the MISSION_ACK."""
    t0 = time.perf_counter()
    c.send(c.mav.mission_count_encode(1, 1, len(items), 0, 0))
    for _ in range(10 * len(items) + 10):
        m = c.wait(lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_ACK"), timeout_s, "request")
        if m.get_type() == "MISSION_ACK":
            if m.type != 0:
                raise RuntimeError(f"upload refused: MISSION_ACK {m.type}")
            return time.perf_counter() - t0
        c.send(c.mav.mission_item_int_encode(1, 1, *items[m.seq]))
    raise RuntimeError("upload did not end")


def download(c: LeanClient, timeout_s: float = 5.0) -> tuple[float, list]:
    """Lock-step download; (wall seconds from MISSION_REQUEST_LIST to the last item, items)."""
    t0 = time.perf_counter()
    c.send(c.mav.mission_request_list_encode(1, 1, 0))
    count = c.wait(lambda m: m.get_type() == "MISSION_COUNT", timeout_s, "MISSION_COUNT").count
    got = []
    for seq in range(count):
        c.send(c.mav.mission_request_int_encode(1, 1, seq, 0))
        got.append(c.wait(lambda m, s=seq: m.get_type() == "MISSION_ITEM_INT" and m.seq == s, timeout_s,
                          f"item {seq}"))
    elapsed = time.perf_counter() - t0
    c.send(c.mav.mission_ack_encode(1, 1, 0, 0, 0))
    return elapsed, got


def bench_transfer(n: int, repeat: int, speedup: float) -> tuple[list[float], list[float]]:
    items = mission_items(n)
    v = Vehicle(speedup)
    c = LeanClient(v.port)
    try:
        c.wait(lambda m: m.get_type() == "HEARTBEAT", 10, "HEARTBEAT")
        up_rates, down_rates = [], []
        for _ in range(repeat):
            up_rates.append(n / upload(c, items))
            t, got = download(c)
            down_rates.append(n / t)
            sent = [(it[9], it[10], it[2]) for it in items]
            assert [(m.x, m.y, m.command) for m in got] == sent, "download differs from the upload"
        return up_rates, down_rates
    finally:
        c.close()
        v.stop()


def bench_flight(speedup: float, controller: str) -> dict:
    items = [(k, it.frame, it.command, 1 if k == 0 else 0, 1, it.param1, it.param2, it.param3, it.param4, it.x,
              it.y, it.z, 0) for k, it in enumerate(helix_mission(Helix(), HOME))]
    v = Vehicle(speedup, "--controller", controller)
    c = LeanClient(v.port)
    try:
        c.wait(lambda m: m.get_type() == "HEARTBEAT", 10, "HEARTBEAT")
        upload(c, items)
        ready = (1 << 28) | (1 << 5)  # SYS_STATUS pre-arm check and GPS healthy: the vehicle's GPS fix
        c.wait(lambda m: m.get_type() == "SYS_STATUS" and m.onboard_control_sensors_health & ready == ready, 30,
               "SYS_STATUS ready to arm")
        assert c.command(400, 1).result == 0, "arm refused"
        ack = c.command(300, 0, 0)
        assert ack.result == 0, "MISSION_START refused"
        wall0, sim0 = time.perf_counter(), c.sim_ms
        done = c.wait(lambda m: m.get_type() == "MISSION_CURRENT" and m.mission_state == 5, 600, "COMPLETE")
        wall = time.perf_counter() - wall0
        sim = (c.sim_ms - sim0) / 1000
        return {"speedup": speedup, "wall_s": wall, "sim_s": sim, "rate": sim / wall, "items": done.total,
                "keeps_up": sim / wall >= 0.97 * speedup}
    finally:
        c.close()
        v.stop()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--items", type=int, default=500)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--transfer-speedup", type=float, default=1000.0)
    ap.add_argument("--speedups", default="10,25,40")
    ap.add_argument("--controller", default="pd")
    args = ap.parse_args()

    up, down = bench_transfer(args.items, args.repeat, args.transfer_speedup)
    print(f"mission transfer, {args.items} items, lock step, vehicle at --speedup {args.transfer_speedup:g} "
          f"({args.repeat} runs)")
    for name, rates in (("upload", up), ("download", down)):
        print(f"  {name:8s} {statistics.median(rates):7.0f} items/s median (min {min(rates):.0f}, max "
              f"{max(rates):.0f}); goal >= 2000: {'met' if min(rates) >= 2000 else 'NOT met'}")

    print(f"\ndefault helix mission (Helix(), 203 items), controller {args.controller}: MISSION_START to COMPLETE")
    best = None
    for speedup in (float(s) for s in args.speedups.split(",")):
        r = bench_flight(speedup, args.controller)
        print(f"  speedup {speedup:5g}: {r['wall_s']:6.2f} s wall for {r['sim_s']:.2f} s sim = {r['rate']:.1f}x "
              f"({'keeps up' if r['keeps_up'] else 'falls behind'})")
        if r["keeps_up"]:
            best = speedup if best is None else max(best, speedup)
    print(f"  highest speedup that keeps up: {best:g}" if best is not None else "  no speedup kept up")
    return 0


if __name__ == "__main__":
    sys.exit(main())
