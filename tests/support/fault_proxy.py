"""A seeded loopback fault proxy for tests: a UDP relay between a vehicle and a ground station that loses,
duplicates, reorders and delays datagrams, with the faults set independently in each direction.

Topology (all on 127.0.0.1): the side that sends first (the *client*) sends to `proxy.port`; the proxy forwards
its datagrams from a socket of its own to the fixed *target* port and relays the target's answers back to the
client's last address. `vehicle_side` says which of the two is the vehicle:

- ``vehicle_side="client"``: ``flightstack run --mavlink udpout:127.0.0.1:<proxy.port>`` and a ground station
  listening on the target port (`groundstation fly --connect udpin:127.0.0.1:<target>`), as PX4 SITL -> QGC;
- ``vehicle_side="target"``: a vehicle on ``udpin:127.0.0.1:<target>`` and a client sending to `proxy.port`.

Reproducible: each direction draws its decisions from its own `random.Random` seeded with (seed, direction),
a fixed number of draws per datagram, so the k-th datagram of a direction meets the same fate (dropped, how
many copies, their delays, held back for reordering) in every run with that seed, whatever the timing.
`FaultModel` is that decision sequence on its own (pure, for checking).

One thread, `select` with a timeout, every queue bounded (MAX_QUEUED datagrams; beyond that a datagram is
dropped and counted as `overflow`); `stop()` joins the thread and closes both sockets.
"""

from __future__ import annotations

import heapq
import random
import select
import socket
import threading
import time
from dataclasses import asdict, dataclass

#: The longest delay a direction may be given (wall s).
MAX_DELAY_S = 5.0
#: A datagram held back for reordering goes out after the next one of its direction, or after this long (wall s).
REORDER_MAX_HOLD_S = 0.2
#: Datagrams waiting in the proxy (delayed or held) at most; more are dropped (counted as overflow).
MAX_QUEUED = 20_000
#: Datagrams read from one socket per loop iteration at most.
MAX_READS_PER_TICK = 256
#: The select timeout when nothing is due (wall s): how quickly stop() is noticed.
IDLE_POLL_S = 0.05
MAX_DATAGRAM_BYTES = 65535
#: Random numbers drawn per datagram (loss, duplicate, reorder, a delay per copy): fixed, for reproducibility.
DRAWS_PER_DATAGRAM = 5
DIRECTIONS = ("to_vehicle", "to_gs")


@dataclass(frozen=True)
class Faults:
    """What happens to the datagrams of one direction: probabilities per datagram, delays in wall seconds.

    Each datagram is lost with `loss`; a kept one is sent twice with `duplicate`; each copy waits a delay drawn
    uniformly from [delay_min_s, delay_max_s] (jitter, which reorders by itself); with `reorder` a kept datagram
    is additionally held back until the next datagram of its direction has been sent."""

    loss: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    delay_min_s: float = 0.0
    delay_max_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate", "reorder"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"{name} must be a probability in [0, 1], not {p!r}")
        if not 0.0 <= self.delay_min_s <= self.delay_max_s <= MAX_DELAY_S:
            raise ValueError(f"need 0 <= delay_min_s <= delay_max_s <= {MAX_DELAY_S} s, "
                             f"not {self.delay_min_s!r}, {self.delay_max_s!r}")


@dataclass(frozen=True)
class Decision:
    """The fate of one datagram: dropped, or sent once per delay in `delays_s` (wall s), maybe held back."""

    dropped: bool
    delays_s: tuple[float, ...]
    held: bool


class FaultModel:
    """The seeded decision sequence of one direction."""

    def __init__(self, faults: Faults, seed: int, direction: str) -> None:
        self.faults = faults
        self.rng = random.Random(f"fault-proxy/{seed}/{direction}")  # str seeds hash the same in every process

    def next(self) -> Decision:
        """The decision for the next datagram of this direction (always DRAWS_PER_DATAGRAM draws)."""
        f = self.faults
        u_loss, u_dup, u_reorder, u_delay1, u_delay2 = (self.rng.random() for _ in range(DRAWS_PER_DATAGRAM))
        if u_loss < f.loss:
            return Decision(True, (), False)
        span = f.delay_max_s - f.delay_min_s
        delays = (f.delay_min_s + span * u_delay1,)
        if u_dup < f.duplicate:
            delays += (f.delay_min_s + span * u_delay2,)
        return Decision(False, delays, u_reorder < f.reorder)


@dataclass
class DirectionStats:
    """Counters of one direction."""

    received: int = 0
    dropped: int = 0
    duplicated: int = 0
    reordered: int = 0
    sent: int = 0
    overflow: int = 0
    send_errors: int = 0


class FaultProxy:
    """A UDP relay on 127.0.0.1 between a vehicle and a ground station with seeded faults in each direction."""

    def __init__(self, target_port: int, vehicle_side: str = "client", to_vehicle: Faults | None = None,
                 to_gs: Faults | None = None, seed: int = 0) -> None:
        if vehicle_side not in ("client", "target"):
            raise ValueError("vehicle_side must be 'client' or 'target'")
        self.vehicle_side = vehicle_side
        self.faults = {"to_vehicle": to_vehicle or Faults(), "to_gs": to_gs or Faults()}
        self.target = ("127.0.0.1", target_port)
        self.client: tuple[str, int] | None = None
        self.listen = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.upstream = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for sock in (self.listen, self.upstream):
            sock.bind(("127.0.0.1", 0))
            sock.setblocking(False)
            try:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
            except OSError:
                pass
        self._lock = threading.Lock()
        self._queue: list[tuple[float, int, bytes, str]] = []  # (due wall s, order, data, direction)
        self._held: dict[str, list[tuple[float, bytes, tuple[float, ...]]]] = {d: [] for d in DIRECTIONS}
        self._order = 0
        self.reseed(seed)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"fault-proxy-{self.port}", daemon=True)

    # ----- set-up -----
    @property
    def port(self) -> int:
        """The port the client (the side that sends first) sends to."""
        return self.listen.getsockname()[1]

    def reseed(self, seed: int) -> None:
        """Start both directions' decision sequences afresh from `seed` and zero the counters (queued datagrams
        still go out)."""
        with self._lock:
            self.seed = seed
            self.models = {d: FaultModel(self.faults[d], seed, d) for d in DIRECTIONS}
            self.stats = {d: DirectionStats() for d in DIRECTIONS}

    def start(self) -> FaultProxy:
        """Run the relay thread."""
        self._thread.start()
        return self

    def stop(self) -> None:
        """End the thread and close the sockets (what is still queued is dropped)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5)
        self.listen.close()
        self.upstream.close()

    def __enter__(self) -> FaultProxy:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ----- the relay -----
    def _direction(self, from_client: bool) -> str:
        vehicle_sends = from_client == (self.vehicle_side == "client")
        return "to_gs" if vehicle_sends else "to_vehicle"

    def _run(self) -> None:
        socks = [self.listen, self.upstream]
        while not self._stop.is_set():
            now = time.monotonic()
            wait = IDLE_POLL_S
            if self._queue:
                wait = min(wait, max(0.0, self._queue[0][0] - now))
            try:
                ready, _, _ = select.select(socks, [], [], wait)
            except (OSError, ValueError):
                return  # closed under us
            for sock in ready:
                self._read(sock)
            self._release_stale_holds(time.monotonic())
            self._send_due(time.monotonic())

    def _read(self, sock: socket.socket) -> None:
        from_client = sock is self.listen
        for _ in range(MAX_READS_PER_TICK):
            try:
                data, addr = sock.recvfrom(MAX_DATAGRAM_BYTES)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                continue  # e.g. ECONNREFUSED reported for an earlier send
            if from_client:
                self.client = addr
            elif addr != self.target:
                continue  # only the target talks to the upstream socket
            self._admit(data, self._direction(from_client))

    def _admit(self, data: bytes, direction: str) -> None:
        with self._lock:
            stats = self.stats[direction]
            decision = self.models[direction].next()
        stats.received += 1
        if decision.dropped:
            stats.dropped += 1
            return
        if len(decision.delays_s) > 1:
            stats.duplicated += 1
        now = time.monotonic()
        held = self._held[direction]
        if decision.held:
            stats.reordered += 1
            held.append((now, data, decision.delays_s))
            return
        self._schedule(now, data, decision.delays_s, direction)
        if held:
            # the held datagrams go out right after this one: each no earlier than its own delay
            last_due = now + max(decision.delays_s)
            for since, old, delays in held:
                self._schedule(since, old, tuple(max(since + d, last_due) - since for d in delays), direction)
            held.clear()

    def _schedule(self, since: float, data: bytes, delays: tuple[float, ...], direction: str) -> None:
        for delay in delays:
            if len(self._queue) >= MAX_QUEUED:
                self.stats[direction].overflow += 1
                continue
            self._order += 1
            heapq.heappush(self._queue, (since + delay, self._order, data, direction))

    def _release_stale_holds(self, now: float) -> None:
        for direction, held in self._held.items():
            if held and now - held[0][0] >= REORDER_MAX_HOLD_S:
                for since, data, delays in held:
                    self._schedule(since, data, delays, direction)
                held.clear()

    def _send_due(self, now: float) -> None:
        queue = self._queue
        for _ in range(MAX_QUEUED):
            if not queue or queue[0][0] > now:
                return
            _, _, data, direction = heapq.heappop(queue)
            stats = self.stats[direction]
            to_client = direction == ("to_gs" if self.vehicle_side == "target" else "to_vehicle")
            if to_client and self.client is None:
                stats.send_errors += 1
                continue
            stats.sent += 1  # counted before the send, so whoever holds the datagram sees it counted
            try:
                if to_client:
                    self.listen.sendto(data, self.client)
                else:
                    self.upstream.sendto(data, self.target)
            except OSError:
                stats.sent -= 1
                stats.send_errors += 1

    def counters(self) -> dict[str, dict[str, int]]:
        """Both directions' counters, by direction name."""
        with self._lock:
            return {d: asdict(s) for d, s in self.stats.items()}
