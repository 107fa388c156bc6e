"""A malformed-datagram flood at the vehicle's GCS link during a mission flight (issue 6).

1,000 datagrams per second of the vehicle's clock (its time_boot_ms as the test's client last saw it; at
--speedup 1 that is a wall second while the vehicle keeps up), from their own socket, to the same udpin port
the real ground station uses: random bytes, truncated frames, bit-flipped frames, frames with a wrong CRC,
0-byte datagrams and 65,507-byte datagrams (the largest UDP payload; random bytes, or wrong-CRC frames back to
back). The frames are copies of what would change the vehicle if it ever acted on one (DISARM, RTL, LAND, a
PARAM_SET, MISSION_CLEAR_ALL, a new MISSION_COUNT, SET_MODE, MISSION_SET_CURRENT, an offboard setpoint), sent
with the ground station's own system and component ids. The pool is seeded, and every datagram in it was
checked with a fresh pymavlink parser to hold no valid frame at all, so "nothing from the junk is executed" is
exact. HEARTBEAT carries no time: each one is stamped (MavClient) with the vehicle's time_boot_ms of the
message just before it, which is how the gaps are measured in sim time.
"""

from __future__ import annotations

import random
import socket
import threading
import time

import pytest
from support.mavclient import GCS_COMPID, GCS_SYSID, PARAM_REAL32, MavClient, mavlink, mode_name, running_vehicle
from support.mission_gcs import NAV_LAND, NAV_TAKEOFF, MissionGcs, keys, waypoint

from flightstack.mavlink import dialect as dialect_module

pytestmark = pytest.mark.timeout(180)

D = dialect_module.load()
RATE_HZ = 1000
POOL = 1200
MAX_UDP_PAYLOAD = 65_507
KINDS = ("random", "truncated", "bit_flipped", "bad_crc", "empty", "max_size")
#: The vehicle's heartbeat is 1 Hz of sim time; no gap may exceed this (sim s).
MAX_HEARTBEAT_GAP_S = 1.5
MAVLINK2_HEADER = 10
MISSION = [waypoint(0, 0, 3.0, command=NAV_TAKEOFF), waypoint(4, 0, 3.0), waypoint(4, 4, 3.5), waypoint(0, 4, 3.0),
           waypoint(0, 0, 3.0), waypoint(0, 0, 0.0, command=NAV_LAND)]


def dangerous_frames() -> list[bytes]:
    """Valid MAVLink 2 frames (from the real GCS's ids) that would each change the flight if acted upon."""
    mav = D.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
    msgs = [mav.command_long_encode(1, 1, D.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0),
            mav.command_long_encode(1, 1, D.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0, 0, 0, 0),
            mav.command_long_encode(1, 1, D.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0),
            mav.command_long_encode(1, 1, D.MAV_CMD_DO_SET_MODE, 0, 1, 3, 0, 0, 0, 0, 0),
            mav.param_set_encode(1, 1, b"MIS_TAKEOFF_ALT", 9.0, PARAM_REAL32),
            mav.param_set_encode(1, 1, b"MPC_XY_CRUISE", 3.0, PARAM_REAL32),
            mav.mission_clear_all_encode(1, 1, 0),
            mav.mission_count_encode(1, 1, 3, 0, 0),
            mav.set_mode_encode(1, 1, (3 << 16)),
            mav.mission_set_current_encode(1, 1, 0),
            mav.set_position_target_local_ned_encode(0, 1, 1, 1, 0x9F8, 50.0, 50.0, -20.0, 0, 0, 0, 0, 0, 0, 0, 0)]
    return [bytes(m.pack(mav)) for m in msgs]


def make_junk(rng: random.Random, kind: str, frames: list[bytes]) -> bytes:
    """One malformed datagram of the given kind."""
    frame = bytearray(rng.choice(frames))
    if kind == "random":
        return rng.randbytes(rng.randint(1, 300))
    if kind == "truncated":
        return bytes(frame[:rng.randint(1, len(frame) - 1)])
    if kind == "bit_flipped":  # 1-3 bits of payload or CRC: CRC-16/MCRF4XX detects every such error
        for bit in rng.sample(range(MAVLINK2_HEADER * 8, len(frame) * 8), rng.randint(1, 3)):
            frame[bit // 8] ^= 1 << (bit % 8)
        return bytes(frame)
    if kind == "bad_crc":
        frame[-2] ^= rng.randint(1, 255)
        frame[-1] ^= rng.randint(0, 255)
        return bytes(frame)
    if kind == "empty":
        return b""
    if rng.random() < 0.5:
        return rng.randbytes(MAX_UDP_PAYLOAD)
    frame[-1] ^= 0xA5
    return (bytes(frame) * (MAX_UDP_PAYLOAD // len(frame) + 1))[:MAX_UDP_PAYLOAD]


def holds_a_valid_frame(data: bytes) -> bool:
    parser = D.MAVLink(None)
    parser.robust_parsing = True
    msgs = parser.parse_buffer(data) or []
    return any(m.get_type() != "BAD_DATA" and not m.get_type().startswith("UNKNOWN") for m in msgs)


def junk_pool(seed: int = 6, size: int = POOL) -> list[bytes]:
    """`size` malformed datagrams, the kinds in turn, none holding a valid frame (seeded)."""
    rng = random.Random(seed)
    frames = dangerous_frames()
    pool = []
    for k in range(size):
        for _ in range(100):
            data = make_junk(rng, KINDS[k % len(KINDS)], frames)
            if not holds_a_valid_frame(data):
                pool.append(data)
                break
    assert len(pool) == size
    return pool


class Flood:
    """Sends the pool round and round to a port at RATE_HZ of the vehicle's clock from a thread, until stopped.
    `clock()` is the vehicle's newest time stamp (ms) the test has seen, or None (e.g. right after a drain): the
    flood is paced by the vehicle's time, so a machine that slows the vehicle down slows the flood too, and a
    thread that was starved of CPU catches up (at most RATE_HZ datagrams at once)."""

    def __init__(self, port: int, pool: list[bytes], clock) -> None:
        self.addr = ("127.0.0.1", port)
        self.pool = pool
        self.clock = clock
        self.sent = 0
        self.sim_span_s = 0.0  # the vehicle time the flood has covered so far
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 22)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        start_ms = None
        while not self._stop.is_set():
            now_ms = self.clock()
            if now_ms is None:
                self._stop.wait(0.001)
                continue
            if start_ms is None:
                start_ms = now_ms
            self.sim_span_s = max(self.sim_span_s, (now_ms - start_ms) / 1000.0)
            due = int(self.sim_span_s * RATE_HZ)
            for _ in range(min(due - self.sent, RATE_HZ)):  # at most a second's worth at once
                try:
                    self.sock.sendto(self.pool[self.sent % len(self.pool)], self.addr)
                except OSError:
                    pass  # e.g. the kernel's buffer is full: that datagram is lost, the flood goes on
                self.sent += 1
            self._stop.wait(0.001)  # pacing to the rate, not synchronisation

    def __enter__(self) -> Flood:
        self.started_s = time.monotonic()  # the wall duration is only printed
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.duration_s = time.monotonic() - self.started_s
        self.sock.close()


def test_the_pool_is_malformed_and_covers_every_kind():
    """GIVEN the seeded pool THEN it holds each kind (0-byte and 65,507-byte datagrams included) and not one
    datagram in it parses to a valid message."""
    pool = junk_pool(size=60)
    assert b"" in pool and any(len(d) == MAX_UDP_PAYLOAD for d in pool)
    assert len({len(d) for d in pool}) > 20
    assert not any(holds_a_valid_frame(d) for d in pool)


def test_a_malformed_flood_during_a_mission_changes_nothing():
    """GIVEN a vehicle with an accepted 6-item mission WHEN it flies it at --speedup 1 while 1,000 malformed
    datagrams per second of its clock hit its GCS link THEN the process stays up, every item is reached and the
    flight ends landed and disarmed, no HEARTBEAT gap exceeds 1.5 s of sim time, the modes and arming are only
    those the real ground station asked for, the parameters and the mission are unchanged, no handler raised,
    at least 90 % of 1,000 datagrams per sim second of the flight were sent, and the link's drop counters (bad
    and incomplete frames) rose by about what was sent."""
    pool = junk_pool()
    with running_vehicle(speedup=1) as (proc, port):
        client = MavClient(port)
        try:
            client.connect()
            gcs = MissionGcs(client)
            assert gcs.upload(MISSION).ack.type == 0
            cruise = client.param_read("MPC_XY_CRUISE").param_value
            client.wait_ready()
            before = proc.counters()["links"]
            ack = client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            assert ack.result == mavlink.MAV_RESULT_ACCEPTED
            heartbeats, modes, reached = [], [], set()
            with Flood(port, pool, lambda: client.sim_ms) as flood:
                ack = client.command(mavlink.MAV_CMD_MISSION_START, 0, 0)
                assert ack.result == mavlink.MAV_RESULT_ACCEPTED
                for msg in client.messages(120.0):
                    kind = msg.get_type()
                    if kind == "HEARTBEAT":
                        heartbeats.append(msg.sim_ms)
                        state = (mode_name(msg.custom_mode), bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED))
                        if not modes or modes[-1] != state:
                            modes.append(state)
                        if not state[1] and len(modes) > 1:
                            break  # landed and disarmed
                    elif kind == "MISSION_ITEM_REACHED":
                        reached.add(msg.seq)
            assert proc.alive(), "the vehicle died in the flood"
            after = proc.counters()
            assert client.param_read("MIS_TAKEOFF_ALT").param_value == 2.5
            assert client.param_read("MPC_XY_CRUISE").param_value == cruise
            assert gcs.keys() == keys(MISSION), "the mission changed"
        finally:
            client.close()
    assert reached == set(range(len(MISSION))), f"items reached: {sorted(reached)}; modes {modes}; " \
        f"{len(heartbeats)} heartbeats; sim {after['sim_time_s']} s; {flood.sent} sent; {after['links']}"
    assert modes[0] == ("AUTO.MISSION", True) and modes[-1][1] is False, modes
    assert {m for m, _ in modes} <= {"AUTO.MISSION", "AUTO.LOITER", "AUTO.LAND"}, modes
    assert [armed for _, armed in modes].count(True) == 1, f"armed twice: {modes}"
    gaps = [(b - a) / 1000 for a, b in zip(heartbeats, heartbeats[1:], strict=False)]
    assert len(gaps) >= 8 and max(gaps) <= MAX_HEARTBEAT_GAP_S, f"heartbeat gaps {gaps} s sim"
    assert after["server"]["handler_errors"] == 0
    link, = after["links"].values()
    old, = before.values()
    delivered = link["datagrams"] - old["datagrams"]
    # the flood ran at its rate over the whole flight, in the vehicle's time (the HEARTBEATs' stamps), and most
    # of it reached the vehicle (the kernel drops what overflows its buffer)
    flight_s = (heartbeats[-1] - heartbeats[0]) / 1000.0
    assert flood.sent >= 0.9 * RATE_HZ * flight_s, (flood.sent, flight_s, flood.sim_span_s)
    assert delivered >= 0.5 * flood.sent, (flood.sent, delivered)
    assert link["dropped_bad"] - old["dropped_bad"] >= delivered / 2
    assert link["dropped_oversize"] - old["dropped_oversize"] >= delivered / len(KINDS) / 2
    assert link["dropped_incomplete"] - old["dropped_incomplete"] >= delivered / len(KINDS) / 2
    assert link["dropped_peer_limit"] == old["dropped_peer_limit"]
    print(f"\nflood: {flood.sent} datagrams in {flood.sim_span_s:.1f} s of vehicle time, {flood.duration_s:.1f} s "
          f"wall ({delivered} read by the vehicle), "
          f"max heartbeat gap {max(gaps):.3f} s sim; link {link}")
