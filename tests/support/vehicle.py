"""Start a real `flightstack run` process on a free loopback port and stop it again."""

from __future__ import annotations

import json
import os
import select
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that is free right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class VehicleProcess:
    """`flightstack run` with the given arguments; `ready` is the line it printed when its links were open."""

    def __init__(self, *args: str, timeout_s: float = 60.0) -> None:
        env = dict(os.environ, PYTHONUNBUFFERED="1", MAVLINK20="1")
        self.proc = subprocess.Popen([sys.executable, "-m", "flightstack", "run", *args], cwd=ROOT, env=env,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + timeout_s
        self.ready = ""
        while time.monotonic() < deadline:
            readable, _, _ = select.select([self.proc.stdout], [], [], max(0.0, deadline - time.monotonic()))
            if not readable:
                break
            line = self.proc.stdout.readline()
            if not line:
                break
            if line.startswith("flightstack ready"):
                self.ready = line.strip()
                return
        if self.proc.poll() is None:
            self.proc.kill()
        _, err = self.proc.communicate(timeout=10)
        self.stop()
        raise RuntimeError(f"vehicle did not start: {err[-2000:]}")

    def counters(self, timeout_s: float = 10.0) -> dict:
        """The vehicle's drop/refusal counters now (SIGUSR1, then its `flightstack counters {json}` line)."""
        self.proc.send_signal(signal.SIGUSR1)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            readable, _, _ = select.select([self.proc.stdout], [], [], max(0.0, deadline - time.monotonic()))
            if not readable:
                break
            line = self.proc.stdout.readline()
            if not line:
                break
            if line.startswith("flightstack counters "):
                return json.loads(line[len("flightstack counters "):])
        raise TimeoutError("the vehicle printed no counters line")

    def alive(self) -> bool:
        """Still running."""
        return self.proc.poll() is None

    def stop(self) -> int:
        """SIGTERM, wait (SIGKILL after 10 s); the exit code."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)
        for stream in (self.proc.stdout, self.proc.stderr):
            if stream:
                stream.close()
        return self.proc.returncode

    def __enter__(self) -> VehicleProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
