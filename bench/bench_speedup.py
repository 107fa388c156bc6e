"""Highest speedup at which `flightstack run` keeps its sim-time rates with both links streaming.

    .venv/bin/python bench/bench_speedup.py [--speedups 10,25,50,75,100,150] [--sim-seconds 20] [--profile field]

For each speedup a fresh vehicle runs with a GCS link (normal profile) and an API link (onboard profile), both
sending to one reader in a second process that receives every datagram and walks every frame header (message
id, and time_boot_ms of ATTITUDE): two processes for the two cores. The reader arms the vehicle and starts a
takeoff through the GCS link, as a ground station does (from the port the link sends to, so the vehicle gains
no extra destination), and checks both COMMAND_ACKs; the whole loop then works. A speedup "keeps up" when the
vehicle's clock advanced at >= 97% of the asked rate over the window and the ATTITUDE stream arrived at its
table rate (normal 50 Hz, onboard 100 Hz) within 3% in sim time.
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

from tests.support.procstat import process_stat  # noqa: E402
from tests.support.vehicle import free_udp_port  # noqa: E402

os.environ.setdefault("MAVLINK20", "1")

ATTITUDE_ID = 30
COMMAND_ACK_ID = 77
SYS_STATUS_ID = 1
#: SYS_STATUS health bits of readiness: MAV_SYS_STATUS_PREARM_CHECK | MAV_SYS_STATUS_SENSOR_GPS (the GPS fix; only
#: where the vehicle has a GPS: the lab profile's does not, and its present bits say so).
READY_BITS = (1 << 28) | (1 << 5)
MAV_RESULT_ACCEPTED = 0
#: Wall seconds a vehicle may take to start (a loaded machine loads numba's caches slowly).
STARTUP_S = 60.0
#: The reader samples the vehicle's CPU time (Linux /proc) this often, wall s.
CPU_SAMPLE_S = 0.02



def commands() -> bytes:
    """One datagram: a GCS HEARTBEAT, arm (400) and takeoff (22, NaN: MIS_TAKEOFF_ALT), packed by pymavlink."""
    from flightstack.mavlink import dialect

    mav = dialect.load().MAVLink(None, srcSystem=255, srcComponent=190)
    msgs = [mav.heartbeat_encode(6, 8, 0, 0, 0), mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0),
            mav.command_long_encode(1, 1, 22, 0, *[float("nan")] * 7)]
    return b"".join(m.pack(mav) for m in msgs)


def cpu_seconds(pid: int) -> float | None:
    """User + system CPU time of a process (Linux /proc), or None."""
    stat = process_stat(pid)
    return None if stat is None else stat[0]


def reader(ports: tuple[int, int], wall_s: float, queue, vehicle_pid) -> None:
    """One process reading both links for wall_s seconds from the first GCS SYS_STATUS saying ready to arm (when
    it sends the arm and takeoff commands back): frames per link, (wall, time_boot_ms) of ATTITUDE, the COMMAND_ACK
    results and (wall, CPU s) samples of the vehicle process."""
    import select

    socks = []
    for port in ports:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        sock.bind(("127.0.0.1", port))
        sock.setblocking(False)
        socks.append(sock)
    frames = [0, 0]
    stamps: list[list] = [[], []]
    acks: list[tuple[int, int]] = []
    cpu: list[tuple[float, float]] = []
    to_send = commands()
    end = time.monotonic() + STARTUP_S  # until the first datagram; then wall_s from it
    next_cpu = 0.0
    while time.monotonic() < end:
        ready, _, _ = select.select(socks, [], [], CPU_SAMPLE_S)
        now = time.monotonic()
        if not to_send and now >= next_cpu:
            used = cpu_seconds(vehicle_pid.value)
            if used is not None:
                cpu.append((now, used))
            next_cpu = now + CPU_SAMPLE_S
        for sock in ready:
            k = socks.index(sock)
            while True:
                try:
                    data, addr = sock.recvfrom(65535)
                except BlockingIOError:
                    break
                now = time.monotonic()
                ready_to_arm = False
                i = 0
                while i + 12 <= len(data) and data[i] == 0xFD:
                    length = data[i + 1]
                    msgid = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
                    if msgid == ATTITUDE_ID and length >= 4:
                        stamps[k].append((now, struct.unpack_from("<I", data, i + 10)[0]))
                    elif msgid == COMMAND_ACK_ID and length >= 3:
                        acks.append(struct.unpack_from("<HB", data + bytes(3), i + 10))
                    elif msgid == SYS_STATUS_ID and length >= 12:
                        present, _, health = struct.unpack_from("<III", data + bytes(12), i + 10)
                        wanted = READY_BITS & present
                        ready_to_arm = health & wanted == wanted and health & wanted & (1 << 28) != 0
                    frames[k] += 1
                    i += 12 + length + (13 if data[i + 2] & 1 else 0)
                if to_send and k == 0 and ready_to_arm:
                    sock.sendto(to_send, addr)
                    to_send = b""
                    end = now + wall_s
    for sock in socks:
        sock.close()
    queue.put((list(zip(frames, stamps, strict=True)), acks, cpu))


def measure(speedup: float, sim_seconds: float, vehicle_args: tuple[str, ...] = ()) -> dict:
    """Run one speedup (vehicle_args: more `flightstack run` options, e.g. a profile); the figures."""
    gcs, api = free_udp_port(), free_udp_port()
    wall_s = max(sim_seconds / speedup, 3.0)
    queue = mp.Queue()
    vehicle_pid = mp.Value("i", 0)
    readers = [mp.Process(target=reader, args=((gcs, api), wall_s + 1.0, queue, vehicle_pid))]
    for r in readers:
        r.start()
    proc = subprocess.Popen([sys.executable, "-m", "flightstack", "run", "--speedup", str(speedup),
                             "--mavlink", f"udpout:127.0.0.1:{gcs}", "--mavlink", f"udpout:127.0.0.1:{api},onboard",
                             *vehicle_args],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    vehicle_pid.value = proc.pid
    try:
        proc.stdout.readline()
        results, acks, cpu = queue.get(timeout=wall_s + STARTUP_S + 10)
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)
        proc.stdout.close()
        for r in readers:
            r.join(timeout=10)
    out = {"speedup": speedup, "frames": 0, "rate_ok": True,
           "flying": sorted(acks) == [(22, MAV_RESULT_ACCEPTED), (400, MAV_RESULT_ACCEPTED)]}
    achieved = []
    for (frames, stamps), expected_hz in zip(results, (50.0, 100.0), strict=True):
        out["frames"] += frames
        window = stamps[len(stamps) // 5:]  # skip the start-up and the commands
        if len(window) < 10:
            return {**out, "keeps_up": False}
        sim_span = (window[-1][1] - window[0][1]) / 1000.0
        wall_span = window[-1][0] - window[0][0]
        rate = (len(window) - 1) / sim_span if sim_span > 0 else 0.0
        out[f"attitude_{int(expected_hz)}hz"] = rate
        out["rate_ok"] = out["rate_ok"] and abs(rate - expected_hz) <= 0.03 * expected_hz
        achieved.append(sim_span / wall_span if wall_span > 0 else 0.0)
        out["frames_per_wall_s"] = out.get("frames_per_wall_s", 0.0) + frames / max(wall_span, 1e-9)
    out["achieved_speedup"] = min(achieved)
    out["cpu_ms_per_sim_s"] = cpu_per_sim_second(cpu, window)
    out["keeps_up"] = bool(out["rate_ok"]) and out["flying"] and out["achieved_speedup"] >= 0.97 * speedup
    return out


def cpu_per_sim_second(cpu: list[tuple[float, float]], window: list[tuple[float, int]]) -> float | None:
    """The vehicle's CPU ms per simulated second over an ATTITUDE window [(wall, time_boot_ms)], or None."""
    inside = [c for c in cpu if window[0][0] <= c[0] <= window[-1][0]]
    if len(inside) < 2:
        return None
    (w0, c0), (w1, c1) = inside[0], inside[-1]
    # the sim time at the two samples, from the window's own wall -> sim map (linear)
    span_w = window[-1][0] - window[0][0]
    span_s = (window[-1][1] - window[0][1]) / 1000.0
    sim = span_s * (w1 - w0) / span_w if span_w > 0 else 0.0
    return 1000.0 * (c1 - c0) / sim if sim > 0 else None


def main() -> int:
    """Print one line per speedup and the highest that keeps up."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--speedups", default="10,25,50,75,100,150")
    parser.add_argument("--sim-seconds", type=float, default=20.0)
    parser.add_argument("--profile", default="seed", help="vehicle profile: seed, lab or field")
    parser.add_argument("--seed", type=int, default=1, help="the realistic profile's case seed")
    args = parser.parse_args()
    best = None
    vehicle_args = ("--profile", args.profile, "--seed", str(args.seed))
    print(f"profile {args.profile} (seed {args.seed})", flush=True)
    for text in args.speedups.split(","):
        r = measure(float(text), args.sim_seconds, vehicle_args)
        print(f"speedup {r['speedup']:6g}: achieved {r.get('achieved_speedup', 0):7.1f}x, ATTITUDE "
              f"{r.get('attitude_50hz', 0):6.2f} Hz (normal), {r.get('attitude_100hz', 0):6.2f} Hz (onboard), "
              f"{r.get('frames_per_wall_s', 0):8.0f} frames/s, armed+takeoff acked: {r['flying']}, "
              f"vehicle CPU {r.get('cpu_ms_per_sim_s') or float('nan'):5.2f} ms per sim s, keeps up: {r['keeps_up']}",
              flush=True)
        if r["keeps_up"]:
            best = r["speedup"]
    print(f"highest speedup that keeps up: {best}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
