"""Many vehicles in real time: `flightstack run --count N` read by one reader process on this machine.

    .venv/bin/python bench/bench_swarm.py [--counts 10,50,100] [--speedup 1] [--wall-seconds 60] [--profile seed]

For each N, `flightstack run --count N --speedup S` starts (its defaults: one process per core); one reader
process binds the GCS port 14550 and every vehicle's API destination port (flightstack.ports.instance_links) and
counts, per vehicle and link, every frame of every message with its time_boot_ms where it has one. After a
settling time it measures over the window, per vehicle: its sim clock against the wall clock (ATTITUDE's
time_boot_ms; goal >= 0.97 x S), and every stream of the link's rate table at >= 1 Hz in sim time (goal within
10 %); for all: the fleet's CPU (all its processes, Linux /proc) and resident memory, and the wall time from the
start to the one ready line (goal <= 30 s). A figure that needs a non-default option says so beside it.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


from flightstack import ports  # noqa: E402
from flightstack.mavlink.streams import RATES_HZ  # noqa: E402
from tests.support.procstat import children, process_stat  # noqa: E402

os.environ.setdefault("MAVLINK20", "1")

ATTITUDE_ID = 30
#: The reader lets the fleet settle this long (wall s) after the ready line before its window opens.
SETTLE_S = 5.0
#: A rate is kept within this fraction of its table rate, the clock at this fraction of the speedup or better.
RATE_TOLERANCE = 0.10
CLOCK_FRACTION = 0.97
#: Goals of the issue: all ready within this many wall s; all of them in this much memory (bytes).
READY_GOAL_S = 30.0
MEMORY_GOAL_B = 4 * 2**30
#: Streams that are sent only in some states (orbiting; a barometer on the profile; home set; a mission): their
#: table rate is not expected of a vehicle idling on the ground.
CONDITIONAL = frozenset({"ORBIT_EXECUTION_STATUS", "SCALED_PRESSURE", "HOME_POSITION", "GPS_GLOBAL_ORIGIN",
                         "MISSION_CURRENT"})


def message_ids() -> dict[str, int]:
    """Message name -> id of every stream in the rate tables (pymavlink's generated dialect)."""
    from flightstack.mavlink import dialect

    d = dialect.load()
    names = {name for table in RATES_HZ.values() for name in table}
    return {name: getattr(d, f"MAVLINK_MSG_ID_{name}") for name in names if hasattr(d, f"MAVLINK_MSG_ID_{name}")}


def reader(count: int, window_s: float, go, queue) -> None:
    """Bind the fleet's destinations; once `go` is set, count frames per (link, sysid, msgid) over window_s."""
    import select

    dests = [ports.GCS_DEST_PORT] + [ports.api_dest_port(i) for i in range(count)]
    socks = []
    for port in dests:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        sock.bind(("127.0.0.1", port))
        sock.setblocking(False)
        socks.append(sock)
    kind = {s.fileno(): ("normal" if k == 0 else "onboard") for k, s in enumerate(socks)}
    by_fd = {s.fileno(): s for s in socks}
    poller = select.poll()
    for s in socks:
        poller.register(s, select.POLLIN)
    counts: dict[tuple[str, int, int], int] = {}
    clock: dict[tuple[str, int], list] = {}  # (link, sysid) -> [first wall, first boot ms, last wall, last boot ms]
    start = None
    end = None
    while True:
        now = time.monotonic()
        if start is None and go.is_set():
            start = now + SETTLE_S
            end = start + window_s
        if end is not None and now >= end:
            break
        for fd, _ in poller.poll(20):
            sock = by_fd[fd]
            link = kind[fd]
            while True:
                try:
                    data = sock.recv(65535)
                except BlockingIOError:
                    break
                if start is None or time.monotonic() < start:
                    continue
                now = time.monotonic()
                i = 0
                n = len(data)
                while i + 12 <= n and data[i] == 0xFD:
                    length = data[i + 1]
                    sysid = data[i + 5]
                    msgid = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
                    key = (link, sysid, msgid)
                    counts[key] = counts.get(key, 0) + 1
                    if msgid == ATTITUDE_ID and length >= 4:
                        boot = struct.unpack_from("<I", data, i + 10)[0]
                        c = clock.get((link, sysid))
                        if c is None:
                            clock[(link, sysid)] = [now, boot, now, boot]
                        else:
                            c[2], c[3] = now, boot
                    i += 12 + length + (13 if data[i + 2] & 1 else 0)
    for s in socks:
        s.close()
    queue.put((counts, clock))


def fleet_pids(root: int) -> list[int]:
    """The process and its children (Linux /proc)."""
    return [root, *children(root)]


def cpu_and_rss(pids: list[int]) -> tuple[float, int]:
    """Summed user + system CPU seconds and resident bytes of the processes."""
    stats = [s for s in map(process_stat, pids) if s is not None]
    return sum(cpu for cpu, _ in stats), sum(rss for _, rss in stats)


def measure(count: int, speedup: float, wall_s: float, extra: list[str]) -> dict:
    """One fleet of `count` vehicles: the figures."""
    ids = message_ids()
    queue = mp.Queue()
    go = mp.Event()
    r = mp.Process(target=reader, args=(count, wall_s, go, queue))
    r.start()
    time.sleep(0.5)  # the reader's sockets bound before the fleet sends (a bench, not a test)
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "flightstack", "run", "--count", str(count), "--speedup",
                             str(speedup), *extra], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                            text=True)
    try:
        line = proc.stdout.readline()
        ready_s = time.monotonic() - t0
        if not line.startswith("flightstack ready:"):
            raise RuntimeError(f"the fleet did not start: {line!r}")
        go.set()
        time.sleep(SETTLE_S)
        pids = fleet_pids(proc.pid)
        cpu0, _ = cpu_and_rss(pids)
        w0 = time.monotonic()
        counts, clock = queue.get(timeout=wall_s + 60)
        cpu1, rss = cpu_and_rss(pids)
        w1 = time.monotonic()
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)
        proc.stdout.close()
        r.join(timeout=10)
    ratios = []
    worst_rate = (0.0, "")
    bad_rates = 0
    for i in range(count):
        sysid = 1 + i
        for link in ("normal", "onboard"):
            c = clock.get((link, sysid))
            if c is None or c[2] <= c[0]:
                ratios.append(0.0)
                bad_rates += 1
                continue
            sim_span = (c[3] - c[1]) / 1000.0
            ratios.append(sim_span / (c[2] - c[0]) / speedup)
            for name, hz in RATES_HZ[link].items():
                if hz < 1.0 or name not in ids or name in CONDITIONAL:
                    continue
                got = counts.get((link, sysid, ids[name]), 0) / sim_span if sim_span > 0 else 0.0
                error = abs(got - hz) / hz
                if error > worst_rate[0]:
                    worst_rate = (error, f"sysid {sysid} {link} {name} {got:.1f}/{hz:g} Hz")
                bad_rates += error > RATE_TOLERANCE
    return {"count": count, "speedup": speedup, "ready_s": ready_s, "min_clock_ratio": min(ratios),
            "median_clock_ratio": sorted(ratios)[len(ratios) // 2], "bad_rates": bad_rates,
            "worst_rate": worst_rate, "cpu_cores": (cpu1 - cpu0) / (w1 - w0), "rss_mb": rss / 2**20,
            "processes": len(pids)}


def yardstick() -> float:
    """Wall ms of a fixed pure-Python loop (to compare machines)."""
    t = time.perf_counter()
    s = 0
    for k in range(2_000_000):
        s += k * k % 7
    return (time.perf_counter() - t) * 1000.0


def main() -> int:
    """One line per count; exit 1 if a goal was missed."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--counts", default="10,50,100")
    parser.add_argument("--speedup", type=float, default=1.0)
    parser.add_argument("--wall-seconds", type=float, default=60.0)
    parser.add_argument("--profile", default="seed")
    args = parser.parse_args()
    print(f"yardstick (pure-Python loop): {yardstick():.0f} ms", flush=True)
    ok = True
    for text in args.counts.split(","):
        m = measure(int(text), args.speedup, args.wall_seconds, ["--profile", args.profile])
        keeps = m["min_clock_ratio"] >= CLOCK_FRACTION and m["bad_rates"] == 0
        goals = keeps and m["ready_s"] <= READY_GOAL_S and m["rss_mb"] * 2**20 <= MEMORY_GOAL_B
        ok &= goals
        print(f"N={m['count']:4d} at {m['speedup']:g}x: ready in {m['ready_s']:5.1f} s, clock min "
              f"{m['min_clock_ratio']:.3f} median {m['median_clock_ratio']:.3f} of the speedup, streams off by "
              f">10 %: {m['bad_rates']} (worst {m['worst_rate'][0] * 100:.1f} %: {m['worst_rate'][1]}), CPU "
              f"{m['cpu_cores']:.2f} cores, RSS {m['rss_mb']:.0f} MB in {m['processes']} processes: "
              f"{'keeps up' if keeps else 'FALLS BEHIND'}", flush=True)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
