"""CPU time per simulated second of `flightstack run`'s loop, split into physics/control, telemetry and I/O.

    .venv/bin/python bench/bench_loop_cpu.py [--sim-seconds 30] [--repeats 3] [--speedup X] [--profile N]
        [--vehicle seed|lab|field] [--seed S]

An in-process App with the two default link profiles (GCS link normal, API link onboard), both sending to a
reader in a second process that drains every datagram, armed and taking off (then holding) so the whole loop
works. It runs App.run() itself unpaced (an unbounded speedup: telemetry datagrams flush every
TELEMETRY_FLUSH_WALL_S of wall time, as at any high speedup) and measures process CPU time, which other load
on the machine disturbs less than wall time. Figures per simulated second, best of the repeats:

- physics/control: Vehicle.step (the modes, the compiled chunk loop, the battery, the checks)
- telemetry: MavlinkServer.io without its system calls (streams, snapshot, pymavlink encode + pack, queueing)
- I/O syscalls: poll, recvfrom and sendto
- loop: App.run's own bookkeeping (clock reads, pacing arithmetic)

1000 ms / total is the speedup one core could sustain. `--speedup X` paces the loop at X instead (what the
naps between I/O ticks cost shows up in every part). `--profile N` prints the top N functions by own time
from one cProfile run instead. `--vehicle` picks the vehicle profile (flightstack.profiles) and `--seed` its case.
"""

from __future__ import annotations

import argparse
import cProfile
import multiprocessing as mp
import os
import pstats
import socket
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MAVLINK20", "1")

from flightstack import app as app_module  # noqa: E402
from flightstack.app import App, RunConfig  # noqa: E402
from tests.support.vehicle import free_udp_port  # noqa: E402

#: Simulated seconds run before measuring (take-off transient, first datagrams).
WARMUP_S = 2.0
#: A speedup no loop reaches: App.run never sleeps.
UNPACED = 1e9



def drain(socks: list[socket.socket], stop) -> None:
    """Receive and discard every datagram until stop is set (the reader process)."""
    import select

    while not stop.is_set():
        ready, _, _ = select.select(socks, [], [], 0.1)
        for sock in ready:
            for _ in range(1000):
                try:
                    sock.recv(65535)
                except BlockingIOError:
                    break


class Timed:
    """A callable wrapper adding its CPU time to a bucket."""

    def __init__(self, fn, buckets: dict[str, float], name: str) -> None:
        self.fn = fn
        self.buckets = buckets
        self.name = name

    def __call__(self, *args, **kwargs):
        t0 = time.process_time()
        try:
            return self.fn(*args, **kwargs)
        finally:
            self.buckets[self.name] += time.process_time() - t0


class TimedPoller:
    """Stands in for the server's poll object with a timed poll()."""

    def __init__(self, poller, buckets: dict[str, float]) -> None:
        self.poll = Timed(poller.poll, buckets, "syscalls")


def make_app(ports: tuple[int, int], speedup: float = UNPACED, profile: str = "seed", seed: int = 1) -> App:
    """An App of a vehicle profile and case seed streaming the normal link profile to ports[0] and the onboard one to
    ports[1], armed, taking off (the gains `flightstack run` picks for the profile)."""
    config = RunConfig(speedup=speedup, links=[(f"udpout:127.0.0.1:{ports[0]}", "normal", None),
                                               (f"udpout:127.0.0.1:{ports[1]}", "onboard", None)],
                       profile=profile, seed=seed, gains="tuned" if profile == "seed" else "robust")
    app = App(config)
    while not app.vehicle.ready_to_arm:  # its simulated GPS fix (SIM_GPS_FIX_T), unpaced
        app.vehicle.step(10)
    assert app.vehicle.arm() is None
    assert app.vehicle.set_mode("AUTO.TAKEOFF") is None
    return app


def run_for(app: App, sim_s: float) -> None:
    """App.run() until sim_s more simulated seconds have passed."""
    app.config.duration_s = app.vehicle.now_s + sim_s
    app.run()


def measure(app: App, sim_s: float) -> dict[str, float]:
    """CPU ms per simulated second by part."""
    buckets = {"step": 0.0, "io": 0.0, "syscalls": 0.0}
    vehicle, server = app.vehicle, app.server
    vehicle.step = Timed(type(vehicle).step.__get__(vehicle), buckets, "step")
    server.io = Timed(type(server).io.__get__(server), buckets, "io")
    for ls in server.links:
        link = ls.link
        link._sendto = Timed(type(link)._sendto.__get__(link), buckets, "syscalls")
        link.poll = Timed(type(link).poll.__get__(link), buckets, "syscalls")
    real_poller = server._poller
    server._poller = TimedPoller(real_poller, buckets)
    try:
        t0 = time.process_time()
        run_for(app, sim_s)
        total = time.process_time() - t0
    finally:
        server._poller = real_poller
        for obj in [vehicle, server] + [ls.link for ls in server.links]:
            for name in ("step", "io", "_sendto", "poll"):
                obj.__dict__.pop(name, None)
    scale = 1000.0 / sim_s
    return {"physics/control": buckets["step"] * scale, "telemetry": (buckets["io"] - buckets["syscalls"]) * scale,
            "I/O syscalls": buckets["syscalls"] * scale, "loop": (total - buckets["step"] - buckets["io"]) * scale,
            "total": total * scale}


def main() -> int:
    """Print CPU ms per simulated second by part (best of the repeats), or a profile."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--sim-seconds", type=float, default=30.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--speedup", type=float, default=UNPACED, metavar="X")
    parser.add_argument("--profile", type=int, default=0, metavar="N")
    parser.add_argument("--vehicle", default="seed", help="vehicle profile: seed, lab or field")
    parser.add_argument("--seed", type=int, default=1, help="the realistic profile's case seed")
    args = parser.parse_args()
    ports = (free_udp_port(), free_udp_port())
    socks = []
    for port in ports:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        sock.bind(("127.0.0.1", port))
        sock.setblocking(False)
        socks.append(sock)
    stop = mp.Event()
    reader = mp.Process(target=drain, args=(socks, stop), daemon=True)
    reader.start()
    for sock in socks:
        sock.close()
    app = make_app(ports, args.speedup, args.vehicle, args.seed)
    try:
        run_for(app, WARMUP_S)
        if args.profile:
            profiler = cProfile.Profile()
            profiler.enable()
            run_for(app, args.sim_seconds)
            profiler.disable()
            stats = pstats.Stats(profiler)
            print(f"profile of {args.sim_seconds:g} sim s (cumulative CPU includes the profiler's overhead)")
            stats.sort_stats("tottime").print_stats(args.profile)
            return 0
        runs = [measure(app, args.sim_seconds) for _ in range(max(1, args.repeats))]
    finally:
        app.close()
        stop.set()
        reader.join(timeout=5)
    best = min(runs, key=lambda r: r["total"])
    pacing = "unpaced" if args.speedup >= UNPACED else f"paced at {args.speedup:g}x"
    print(f"CPU ms per simulated second, vehicle {args.vehicle} ({args.sim_seconds:g} sim s, best of {len(runs)}, "
          f"{pacing}; "
          f"telemetry flush every {app_module.TELEMETRY_FLUSH_WALL_S * 1000:g} ms wall)")
    for name, value in best.items():
        print(f"  {name:<16}{value:8.2f}")
    if args.speedup >= UNPACED:
        print(f"  one core sustains {1000.0 / best['total']:.0f}x real time")
    return 0


if __name__ == "__main__":
    sys.exit(main())
