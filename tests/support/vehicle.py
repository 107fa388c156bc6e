"""Start a real `flightstack run` process on a free loopback port and stop it again."""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

from flightstack.testing import free_udp_port  # noqa: F401 - one definition, the plugin's; re-exported

ROOT = Path(__file__).resolve().parents[2]




class VehicleProcess:
    """`flightstack run` with the given arguments; `ready` is the line it printed when its links were open."""

    def __init__(self, *args: str, timeout_s: float = 300.0, env: dict[str, str] | None = None) -> None:
        # the bound on the start covers a cold compile cache on a loaded 2-core machine (~20-60 s of kernels)
        env = dict(os.environ if env is None else env, PYTHONUNBUFFERED="1", MAVLINK20="1")
        env.pop("PYTHONDONTWRITEBYTECODE", None)  # let the vehicle cache its bytecode: ~0.2 s less per start
        self.proc = subprocess.Popen([sys.executable, "-m", "flightstack", "run", *args], cwd=ROOT, env=env,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self._pending = b""  # stdout bytes read but not yet split into lines
        self.stderr_text = ""  # what the vehicle wrote on stderr, read by stop()
        try:
            self.ready = self._line_starting("flightstack ready", timeout_s)
            return
        except TimeoutError:
            pass
        if self.proc.poll() is None:
            self.proc.kill()
        _, err = self.proc.communicate(timeout=10)
        self.stop()
        raise RuntimeError(f"vehicle did not start: {err[-2000:]}")

    def _line_starting(self, prefix: str, timeout_s: float) -> str:
        """The next stdout line starting with prefix (others are skipped); TimeoutError when none comes in time.
        Reads the pipe's file descriptor directly, so no line can hide in a Python buffer from select()."""
        deadline = time.monotonic() + timeout_s
        fd = self.proc.stdout.fileno()
        for _ in range(100_000):
            while b"\n" in self._pending:
                line, self._pending = self._pending.split(b"\n", 1)
                text = line.decode(errors="replace").strip()
                if text.startswith(prefix):
                    return text
            readable, _, _ = select.select([fd], [], [], max(0.0, deadline - time.monotonic()))
            if not readable:
                break
            chunk = os.read(fd, 65536)
            if not chunk:
                break
            self._pending += chunk
        raise TimeoutError(f"the vehicle printed no line starting {prefix!r}")

    def counters(self, timeout_s: float = 10.0) -> dict:
        """The vehicle's drop/refusal counters now (SIGUSR1, then its `flightstack counters {json}` line)."""
        self.proc.send_signal(signal.SIGUSR1)
        return json.loads(self._line_starting("flightstack counters ", timeout_s)[len("flightstack counters "):])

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
        if self.proc.stderr and not self.proc.stderr.closed:
            try:
                self.stderr_text = self.proc.stderr.read()
            except (OSError, ValueError):
                pass
        for stream in (self.proc.stdout, self.proc.stderr):
            if stream:
                stream.close()
        return self.proc.returncode

    def __enter__(self) -> VehicleProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
