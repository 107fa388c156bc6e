"""A seeded lossy UDP relay on loopback, for tests: drops a fraction of the datagrams in each direction.

vehicle (udpout to relay.vehicle_side_port) <-> relay <-> ground station (udpin on gs_port)
"""

from __future__ import annotations

import random
import select
import socket
import threading


class LossyRelay:
    """Forward datagrams between a vehicle and a ground station, dropping `loss` of them each way (seeded)."""

    def __init__(self, gs_port: int, loss: float = 0.1, seed: int = 1) -> None:
        self.rng = random.Random(seed)
        self.loss = loss
        self.gs_addr = ("127.0.0.1", gs_port)
        self.from_vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.from_vehicle.bind(("127.0.0.1", 0))
        self.to_gs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.to_gs.bind(("127.0.0.1", 0))
        self.vehicle_addr = None
        self.dropped = [0, 0]
        self.forwarded = [0, 0]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    @property
    def vehicle_side_port(self) -> int:
        """The port the vehicle should send to."""
        return self.from_vehicle.getsockname()[1]

    def start(self) -> LossyRelay:
        self._thread.start()
        return self

    def _run(self) -> None:
        socks = [self.from_vehicle, self.to_gs]
        while not self._stop.is_set():
            ready, _, _ = select.select(socks, [], [], 0.05)
            for sock in ready:
                try:
                    data, addr = sock.recvfrom(65535)
                except OSError:
                    continue
                up = sock is self.from_vehicle
                if up:
                    self.vehicle_addr = addr
                k = 0 if up else 1
                if self.rng.random() < self.loss:
                    self.dropped[k] += 1
                    continue
                self.forwarded[k] += 1
                try:
                    if up:
                        self.to_gs.sendto(data, self.gs_addr)
                    elif self.vehicle_addr is not None:
                        self.from_vehicle.sendto(data, self.vehicle_addr)
                except OSError:
                    pass

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.from_vehicle.close()
        self.to_gs.close()

    def __enter__(self) -> LossyRelay:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
