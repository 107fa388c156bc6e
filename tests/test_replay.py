"""`groundstation replay --web`: the Rerun web viewer served on 127.0.0.1 unless --bind says otherwise.

The served test serves a small real log with the rerun-sdk's own viewer binary (no browser), reads the listening
sockets of the viewer's processes from /proc, fetches the page on 127.0.0.1 and stops it with SIGTERM.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import urllib.request
from pathlib import Path

import pytest

from flightstack.reference.helix import Helix
from groundstation.cli import REPLAY_BIND, main, replay_url
from groundstation.recorder import FlightRecorder

pytestmark = pytest.mark.timeout(120)

ROOT = Path(__file__).resolve().parents[1]
#: TCP state LISTEN in /proc/net/tcp.
_LISTEN = "0A"


def free_tcp_ports(n: int) -> list[int]:
    """n distinct free TCP ports on 127.0.0.1 (all held open together while picked)."""
    socks = [socket.socket(socket.AF_INET, socket.SOCK_STREAM) for _ in range(n)]
    try:
        for s in socks:
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


@pytest.fixture(scope="module")
def log(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("replay") / "flight.rrd"
    FlightRecorder(path, Helix(), controller="pd", via="mission").close()
    return path


@pytest.mark.parametrize("argv, message", [
    (["--web", "--bind", "localhost"], "--bind must be an IP address"),
    (["--web", "--bind", "127.0.0.1.5"], "--bind must be an IP address"),
    (["--web", "--web-port", "0"], "--web-port must be a TCP port 1-65535"),
    (["--web", "--grpc-port", "70000"], "--grpc-port must be a TCP port 1-65535"),
    (["--web", "--web-port", "9000", "--grpc-port", "9000"], "must differ"),
    (["--bind", "0.0.0.0"], "only with --web"),
])
def test_bad_replay_options_are_one_line_and_exit_2(log, capsys, argv, message):
    """GIVEN a bad --bind / port option WHEN replay runs THEN one error line, exit 2, and no viewer started."""
    assert main(["replay", *argv, str(log)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("groundstation: error: ") and message in err, err


def test_the_default_bind_is_loopback_and_the_url_says_so():
    assert REPLAY_BIND == "127.0.0.1"
    assert replay_url("127.0.0.1", 9090, 9876) == "http://127.0.0.1:9090/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9876%2Fproxy"
    assert replay_url("0.0.0.0", 1, 2).startswith("http://127.0.0.1:1/")  # a wildcard bind is reached on loopback
    assert replay_url("::", 1, 2).startswith("http://[::1]:1/")


def _descendants(pid: int) -> set[int]:
    """Every process below `pid` (by /proc/*/stat parent ids)."""
    parents: dict[int, int] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            parents[int(entry.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    found, frontier = set(), {pid}
    while frontier:
        frontier = {p for p, parent in parents.items() if parent in frontier} - found
        found |= frontier
    return found


def _listening(pids: set[int]) -> list[tuple[str, int]]:
    """(local address hex as in /proc/net/tcp*, port) of the TCP sockets in LISTEN that the processes hold."""
    inodes = set()
    for pid in pids:
        try:
            for fd in Path(f"/proc/{pid}/fd").iterdir():
                try:
                    target = os.readlink(fd)
                except OSError:
                    continue
                if target.startswith("socket:["):
                    inodes.add(target[8:-1])
        except OSError:
            continue
    out = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            fields = line.split()
            if fields[3] == _LISTEN and fields[9] in inodes:
                address, port = fields[1].split(":")
                out.append((address, int(port, 16)))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_the_web_viewer_listens_on_loopback_only_and_stops_with_its_process_group(log):
    """GIVEN a log WHEN `replay --web` serves it with default --bind THEN once it says it is serving, the viewer's
    processes listen on the web and gRPC ports on 127.0.0.1 and on nothing else (no 0.0.0.0, no ::), the page
    answers on 127.0.0.1, and SIGTERM to replay stops every process it started (exit 130)."""
    web, grpc = free_tcp_ports(2)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "groundstation", "replay", "--web", "--web-port", str(web),
                             "--grpc-port", str(grpc), str(log)], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True, env=env, start_new_session=True)
    started: set[int] = set()
    try:
        ready = threading.Event()
        lines: list[str] = []

        def read() -> None:
            for line in proc.stdout:
                lines.append(line)
                if line.startswith("serving the web viewer"):
                    ready.set()

        threading.Thread(target=read, daemon=True).start()
        assert ready.wait(60), f"replay did not say it was serving: {lines}"
        assert replay_url("127.0.0.1", web, grpc) in lines[-1]
        started = _descendants(proc.pid)
        sockets = _listening(started)
        assert {port for _, port in sockets} >= {web, grpc}, sockets
        assert {address for address, _ in sockets} == {"0100007F"}, sockets  # 127.0.0.1, nothing else
        with urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=10) as page:
            assert page.status == 200
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 130
        assert not [pid for pid in started if _alive(pid)], "the viewer's processes outlived replay"
    finally:
        for pid in {proc.pid} | started:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
        proc.wait(timeout=10)
