"""The loopback fault proxy itself: seeded decisions, what it delivers, its counters, both directions."""

from __future__ import annotations

import collections
import contextlib
import socket
import time

import pytest
from support.fault_proxy import DIRECTIONS, FaultModel, FaultProxy, Faults

pytestmark = pytest.mark.timeout(60)

LOSSY = Faults(loss=0.10, duplicate=0.05, reorder=0.05, delay_min_s=0.0, delay_max_s=0.02)


def decisions(faults: Faults, seed: int, direction: str, n: int) -> list:
    model = FaultModel(faults, seed, direction)
    return [model.next() for _ in range(n)]


def test_same_seed_same_decisions_other_seed_other_decisions():
    """GIVEN two fault models with the same seed and direction WHEN each decides 2,000 datagrams THEN they
    decide the same; another seed or the other direction gives another sequence."""
    a = decisions(LOSSY, 5, "to_gs", 2000)
    assert a == decisions(LOSSY, 5, "to_gs", 2000)
    assert a != decisions(LOSSY, 6, "to_gs", 2000)
    assert a != decisions(LOSSY, 5, "to_vehicle", 2000)


def test_decision_rates_follow_the_settings():
    """GIVEN 10% loss, 5% duplication, 5% reordering, 0-20 ms delay WHEN 20,000 datagrams are decided THEN
    the fractions are near the settings and every delay lies in the range."""
    ds = decisions(LOSSY, 1, "to_vehicle", 20_000)
    kept = [d for d in ds if not d.dropped]
    assert 0.09 < 1 - len(kept) / len(ds) < 0.11
    assert 0.04 < sum(len(d.delays_s) == 2 for d in kept) / len(kept) < 0.06
    assert 0.04 < sum(d.held for d in kept) / len(kept) < 0.06
    assert all(0.0 <= t <= 0.02 for d in kept for t in d.delays_s)
    assert all(d.delays_s == () and not d.held for d in ds if d.dropped)


@pytest.mark.parametrize("bad", [dict(loss=1.5), dict(duplicate=-0.1), dict(delay_min_s=0.2, delay_max_s=0.1),
                                 dict(delay_max_s=60.0)])
def test_bad_settings_are_refused(bad):
    with pytest.raises(ValueError):
        Faults(**bad)


class Ends:
    """A client socket sending to the proxy and a target socket behind it."""

    def __init__(self) -> None:
        self.target = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.target.bind(("127.0.0.1", 0))
        self.client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.client.bind(("127.0.0.1", 0))
        for s in (self.target, self.client):
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)

    @property
    def target_port(self) -> int:
        return self.target.getsockname()[1]

    def close(self) -> None:
        self.target.close()
        self.client.close()


def receive(sock: socket.socket, expected: int, timeout_s: float = 10.0) -> tuple[list[int], tuple]:
    """Numbered datagrams read until `expected` came or timeout_s passed (wall); (numbers, last sender)."""
    sock.settimeout(0.1)
    got, sender = [], None
    deadline = time.monotonic() + timeout_s
    while len(got) < expected and time.monotonic() < deadline:
        try:
            data, sender = sock.recvfrom(100)
        except TimeoutError:
            continue
        got.append(int(data))
    return got, sender


def expected_copies(faults: Faults, seed: int, direction: str, n: int) -> collections.Counter:
    return collections.Counter({k: len(d.delays_s) for k, d in enumerate(decisions(faults, seed, direction, n))
                                if not d.dropped})


def send_numbered(sock: socket.socket, addr, n: int) -> None:
    for k in range(n):
        sock.sendto(str(k).encode(), addr)


@pytest.mark.parametrize("seed", [3, 4])
def test_the_proxy_delivers_exactly_what_the_seed_decides_in_both_directions(seed):
    """400 numbered datagrams each way through a proxy with different faults per direction: the multiset of
    datagrams that arrive is the one the seeded model predicts for that direction (lost ones missing,
    duplicated ones twice), jitter and holds reorder them, and the counters say the same."""
    other = Faults(loss=0.2, duplicate=0.1, delay_max_s=0.01)
    ends = Ends()
    n = 400
    try:
        with FaultProxy(ends.target_port, vehicle_side="client", to_gs=LOSSY, to_vehicle=other, seed=seed) as proxy:
            up = expected_copies(LOSSY, seed, "to_gs", n)
            send_numbered(ends.client, ("127.0.0.1", proxy.port), n)
            got_up, relay_addr = receive(ends.target, sum(up.values()))
            down = expected_copies(other, seed, "to_vehicle", n)
            send_numbered(ends.target, relay_addr, n)
            got_down, _ = receive(ends.client, sum(down.values()))
            counters = proxy.counters()
    finally:
        ends.close()
    assert collections.Counter(got_up) == up
    assert collections.Counter(got_down) == down
    assert got_up != sorted(got_up), "jitter and holds should reorder"
    for direction, expect in (("to_gs", up), ("to_vehicle", down)):
        c = counters[direction]
        assert c["received"] == n and c["dropped"] == n - len(expect) and c["sent"] == sum(expect.values())
        assert c["duplicated"] == sum(v == 2 for v in expect.values()) and c["overflow"] == c["send_errors"] == 0
    held = sum(d.held for d in decisions(LOSSY, seed, "to_gs", n) if not d.dropped)
    assert counters["to_gs"]["reordered"] == held > 0


def test_vehicle_as_target_maps_the_directions():
    """With the vehicle behind the proxy (vehicle_side='target'), what the client sends is 'to_vehicle'."""
    ends = Ends()
    try:
        with FaultProxy(ends.target_port, vehicle_side="target", to_vehicle=Faults(loss=1.0), seed=1) as proxy:
            send_numbered(ends.client, ("127.0.0.1", proxy.port), 20)
            deadline = time.monotonic() + 10.0
            while proxy.counters()["to_vehicle"]["received"] < 20 and time.monotonic() < deadline:
                ends.target.settimeout(0.01)
                with contextlib.suppress(TimeoutError):
                    raise AssertionError(f"a datagram got through: {ends.target.recvfrom(100)}")
            counters = proxy.counters()
    finally:
        ends.close()
    assert set(counters) == set(DIRECTIONS)
    assert counters["to_vehicle"]["received"] == counters["to_vehicle"]["dropped"] == 20
    assert counters["to_gs"]["received"] == 0


def test_without_faults_everything_arrives_in_order():
    ends = Ends()
    try:
        with FaultProxy(ends.target_port, seed=9) as proxy:
            send_numbered(ends.client, ("127.0.0.1", proxy.port), 200)
            got, _ = receive(ends.target, 200)
    finally:
        ends.close()
    assert got == list(range(200))


def test_reseed_restarts_the_decision_sequence():
    """After reseed(s) the next datagrams meet the fates of a fresh model seeded s."""
    ends = Ends()
    faults = Faults(loss=0.5)
    try:
        with FaultProxy(ends.target_port, to_gs=faults, seed=1) as proxy:
            send_numbered(ends.client, ("127.0.0.1", proxy.port), 50)
            receive(ends.target, sum(expected_copies(faults, 1, "to_gs", 50).values()))
            proxy.reseed(2)
            expect = expected_copies(faults, 2, "to_gs", 100)
            send_numbered(ends.client, ("127.0.0.1", proxy.port), 100)
            got, _ = receive(ends.target, sum(expect.values()))
    finally:
        ends.close()
    assert collections.Counter(got) == expect
