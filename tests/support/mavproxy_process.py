"""MAVProxy as a real process scripted through its standard input, and a small independent MAVLink observer.

`MavproxyProcess` starts `python -m MAVProxy.mavproxy --master=udpin:127.0.0.1:PORT` in its own process group
(unbuffered, parameters over PARAM_REQUEST_LIST: `set param_ftp 0`), feeds commands through a pipe and reads
its output on a thread into a bounded buffer; `expect()` waits (bounded) for a line matching a pattern. Closing
kills the whole process group.

`Observer` binds a loopback UDP port that the vehicle sends to on a second link and parses what arrives with
pymavlink's MAVLink 2 `common` dialect (its own parser object: no global pymavlink state is touched), so a test
checks what the vehicle did without trusting the client under test.
"""

from __future__ import annotations

import contextlib
import os
import queue
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import deque
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink2

#: At most this many output lines are kept (older ones are dropped).
MAX_LINES = 5000


class MavproxyProcess:
    """One MAVProxy process connected to the vehicle on a loopback port."""

    def __init__(self, port: int, workdir: Path, *extra_args: str) -> None:
        env = dict(os.environ, PYTHONUNBUFFERED="1", MAVLINK20="1")
        cmd = [sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpin:127.0.0.1:{port}",
               "--cmd", "set param_ftp 0", *extra_args]
        self.proc = subprocess.Popen(cmd, cwd=workdir, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, bufsize=1, start_new_session=True)
        self.lines: deque[str] = deque(maxlen=MAX_LINES)
        self._queue: queue.Queue[str | None] = queue.Queue(maxsize=MAX_LINES)
        self._reader = threading.Thread(target=self._read, name="mavproxy-stdout", daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            line = line.rstrip("\n")
            self.lines.append(line)
            try:
                self._queue.put_nowait(line)
            except queue.Full:  # nobody is reading: the lines stay in `lines` only
                pass
        with contextlib.suppress(queue.Full):
            self._queue.put_nowait(None)  # end of output

    def send(self, command: str) -> None:
        """Type one command line."""
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def expect(self, pattern: str, timeout_s: float, what: str = "") -> re.Match:
        """The first new output line matching `pattern` (regex, searched), within timeout_s wall seconds."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            try:
                line = self._queue.get(timeout=min(left, 0.5))
            except queue.Empty:
                if self.proc.poll() is None or self._reader.is_alive():
                    continue
                line = None  # exited, and its end-of-output marker was lost
            if line is None:
                raise AssertionError(f"MAVProxy exited (code {self.proc.poll()}) before {what or pattern!r}; "
                                     f"output tail: {self.tail()}")
            m = rx.search(line)
            if m:
                return m
        raise AssertionError(f"MAVProxy printed no line matching {pattern!r} ({what}) within {timeout_s:g} s; "
                             f"output tail: {self.tail()}")

    def tail(self, n: int = 25) -> str:
        """The last n output lines, for failure messages."""
        return " | ".join(list(self.lines)[-n:])

    def close(self) -> None:
        """Kill the process group (SIGINT, which MAVProxy handles promptly unlike SIGTERM; then SIGKILL)."""
        for sig, wait_s in ((signal.SIGINT, 3.0), (signal.SIGKILL, 5.0)):
            if self.proc.poll() is not None:
                break
            try:
                os.killpg(self.proc.pid, sig)
            except ProcessLookupError:
                break
            try:
                self.proc.wait(timeout=wait_s)
            except subprocess.TimeoutExpired:
                continue
        try:  # anything MAVProxy left behind in its group
            os.killpg(self.proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        self._reader.join(timeout=2)  # the reader ends at EOF once the group is gone
        for stream in (self.proc.stdin, self.proc.stdout):
            try:
                stream.close()
            except (OSError, ValueError):
                pass

    def __enter__(self) -> MavproxyProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


#: The messages of a mission upload, as `tlog_summary` reports them.
UPLOAD_TYPES = frozenset({"MISSION_COUNT", "MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ITEM", "MISSION_ITEM_INT",
                          "MISSION_ACK", "MISSION_CLEAR_ALL", "MISSION_REQUEST_LIST", "STATUSTEXT"})


def tlog_summary(path: Path, types: frozenset[str] = UPLOAD_TYPES, n: int = 40) -> str:
    """The first n messages of the given types in MAVProxy's telemetry log (both directions), for reports."""
    from pymavlink import mavutil
    if not path.exists():
        return f"(no {path.name})"
    rows = []
    log = mavutil.mavlink_connection(str(path), dialect="common")
    for _ in range(1_000_000):
        m = log.recv_match()
        if m is None:
            break
        if m.get_type() in types and len(rows) < n:
            rows.append(f"{getattr(m, '_timestamp', 0.0):.3f} {m.get_srcSystem()}:{m.get_srcComponent()} {m}")
    log.close()
    return " || ".join(rows) or f"(none of {sorted(types)} in {path.name})"


class Observer:
    """A passive MAVLink 2 endpoint on 127.0.0.1:port (0: any free port, see `.port`); keeps the latest of each type."""

    def __init__(self, port: int = 0, system_id: int = 250, component_id: int = 191) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.port: int = self.sock.getsockname()[1]
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        except OSError:
            pass
        self.sock.settimeout(0.2)
        self.mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.vehicle_addr: tuple[str, int] | None = None
        self.latest: dict[str, object] = {}

    def enable_signing(self, key: bytes) -> None:
        """Sign what the observer sends with `key` and accept only frames signed with it (pymavlink's signing)."""
        self.mav.signing.secret_key = key
        self.mav.signing.sign_outgoing = True
        self.mav.signing.timestamp = int((time.time() - 1420070400) * 100_000)  # 10 us since 2015-01-01

    def _receive(self) -> list:
        try:
            data, addr = self.sock.recvfrom(65535)
        except (TimeoutError, BlockingIOError):
            return []
        return self._parse(data, addr)

    def _parse(self, data: bytes, addr) -> list:
        msgs = [m for m in (self.mav.parse_buffer(data) or []) if not m.get_type().startswith(("BAD", "UNKNOWN"))]
        if msgs:
            self.vehicle_addr = addr
        for m in msgs:
            self.latest[m.get_type()] = m
        return msgs

    def drain(self, limit: int = 100000) -> int:
        """Read (and remember) everything already queued, without waiting; how many datagrams."""
        self.sock.settimeout(0.0)
        try:
            for n in range(limit):
                try:
                    data, addr = self.sock.recvfrom(65535)
                except (BlockingIOError, TimeoutError):
                    return n
                self._parse(data, addr)
            return limit
        finally:
            self.sock.settimeout(0.2)

    def wait(self, predicate, timeout_s: float, what: str):
        """The first message m (received from now on) with predicate(m) true, within timeout_s wall seconds."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for m in self._receive():
                if predicate(m):
                    return m
        raise AssertionError(f"observer: no {what} within {timeout_s:g} s; latest HEARTBEAT "
                             f"{self.latest.get('HEARTBEAT')}, LOCAL_POSITION_NED "
                             f"{self.latest.get('LOCAL_POSITION_NED')}")

    def wait_ready(self, timeout_s: float = 10.0):
        """A SYS_STATUS saying the vehicle is ready to arm (pre-arm check and GPS healthy: its GPS fix, home set),
        the latest one if it already did (readiness is latched), as a user waits before `arm throttle`."""
        want = mavlink2.MAV_SYS_STATUS_PREARM_CHECK | mavlink2.MAV_SYS_STATUS_SENSOR_GPS

        def ready(m) -> bool:
            return m is not None and m.get_type() == "SYS_STATUS" and m.onboard_control_sensors_health & want == want

        if ready(self.latest.get("SYS_STATUS")):
            return self.latest["SYS_STATUS"]
        return self.wait(ready, timeout_s, "SYS_STATUS ready to arm (pre-arm check, GPS fix)")

    def collect(self, kind: str, timeout_s: float, until) -> list:
        """Messages of type `kind` until until(list) is true (bounded by timeout_s wall seconds)."""
        out: list = []
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for m in self._receive():
                if m.get_type() == kind:
                    out.append(m)
                    if until(out):
                        return out
        raise AssertionError(f"observer: {kind} condition not met within {timeout_s:g} s ({len(out)} messages)")

    def send(self, msg) -> None:
        """Send to the vehicle (the address its telemetry comes from)."""
        assert self.vehicle_addr is not None, "observer has heard nothing from the vehicle yet"
        self.sock.sendto(msg.pack(self.mav), self.vehicle_addr)

    def read_param(self, name: str, timeout_s: float = 5.0):
        """The vehicle's PARAM_VALUE for `name` (PARAM_REQUEST_READ by id, retried every 0.5 s)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.send(self.mav.param_request_read_encode(1, 1, name.encode(), -1))
            try:
                return self.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, 0.5,
                                 f"PARAM_VALUE {name}")
            except AssertionError:
                continue
        raise AssertionError(f"observer: the vehicle did not answer PARAM_REQUEST_READ {name} in {timeout_s:g} s")

    def close(self) -> None:
        """Close the socket."""
        self.sock.close()

    def __enter__(self) -> Observer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
