"""A pytest plugin for users' own tests: start `flightstack run` vehicles on free loopback ports.

Installed with the package (entry point `pytest11: flightstack`), so any test can ask for the fixture::

    def test_my_tool(flightstack_vehicle):
        vehicle = flightstack_vehicle(controller="smc", speedup=10)
        master = mavutil.mavlink_connection(vehicle.mavlink_url)   # pymavlink, the GCS link
        ...                                                       # MAVSDK: vehicle.mavsdk_url (the API link)

`flightstack_vehicle(**options)` starts one vehicle per call, waits for its `flightstack ready` line and returns
a `FlightstackVehicle`. Every vehicle a test started is stopped at its teardown whatever the test did, and a
failing test's report carries each vehicle's output (its stdout and stderr). Options are `flightstack run`'s:
controller, gains, profile, seed, speedup, sysid, home (lat, lon, alt), wind (vx, vy, vz m/s z-up), wind_at_s,
duration_s, signing_key (32 bytes or 64 hex digits), state_dir, count (a fleet: `--count N`, every GCS link to
`gcs_port`, vehicle j's API link to `api_ports[j]`, `mavsdk_urls`, `sysids`), and extra_args for anything else.
Defaults:
`@pytest.mark.flightstack(speedup=5, ...)` on a test or a module sets them for its vehicles, and the command-line
option `--flightstack-speedup X` sets the speedup of every vehicle that does not choose its own.

Links: the GCS link (normal stream profile) sends to `gcs_port` (pymavlink `udpin:127.0.0.1:PORT`, as QGC and
MAVProxy listen on 14550), the API link (onboard profile) to `api_port` (MAVSDK `udpin://127.0.0.1:PORT`, as PX4
SITL's 14540).
"""

from __future__ import annotations

import json
import os
import select
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

#: Wall seconds a vehicle may take to print `ready` (a cold compile cache on a loaded 2-core machine: ~30-90 s).
START_TIMEOUT_S = 300.0
#: Wall seconds stop() waits after SIGTERM before SIGKILL.
STOP_TIMEOUT_S = 10.0
#: Marker that sets the fixture's default options.
MARKER = "flightstack"
#: How much of a vehicle's output a failing test's report shows (characters, the end of it).
REPORT_TAIL_CHARS = 20_000
#: Option names of flightstack_vehicle() and the `flightstack run` flag each becomes.
FLAGS = {"controller": "--controller", "gains": "--gains", "profile": "--profile", "seed": "--seed",
         "speedup": "--speedup", "sysid": "--sysid", "wind_at_s": "--wind-at", "duration_s": "--duration",
         "state_dir": "--state-dir"}


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that is free right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_instances(count: int, start: int = 600, step: int = 37) -> int:
    """A first instance number from which every port of `flightstack run --count count --instance FIRST` (its bind
    ports and API destinations, flightstack.ports) is free right now on 127.0.0.1."""
    from flightstack import ports

    for first in range(start, ports.MAX_INSTANCE - count + 1, step):
        wanted = [p for i in range(first, first + count)
                  for p in [ports.api_dest_port(i)] + [b for _u, _k, b in ports.instance_links(i)]]
        socks = []
        try:
            for port in wanted:
                sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(sock)
                sock.bind(("127.0.0.1", port))
            return first
        except OSError:
            continue
        finally:
            for sock in socks:
                sock.close()
    raise RuntimeError(f"no free range of {count} instances on 127.0.0.1")


class FlightstackVehicle:
    """One running `flightstack run` process with a GCS and an API link on loopback (with `count`, a fleet: every
    vehicle's GCS link sends to gcs_port, vehicle j's API link to api_ports[j], its sysid sysids[j])."""

    def __init__(self, args: list[str], gcs_port: int, api_port: int, sysid: int,
                 timeout_s: float = START_TIMEOUT_S, env: dict[str, str] | None = None,
                 key_file: Path | None = None, api_ports: list[int] | None = None) -> None:
        self.gcs_port = gcs_port
        self.api_port = api_port
        self.sysid = sysid
        #: every vehicle's API destination port (one vehicle: [api_port]) and system id
        self.api_ports = list(api_ports) if api_ports is not None else [api_port]
        self.sysids = [sysid + j for j in range(len(self.api_ports))]
        self.args = args
        self._key_file = key_file
        env = dict(os.environ if env is None else env, PYTHONUNBUFFERED="1")
        env.setdefault("MAVLINK20", "1")
        self._stderr = tempfile.TemporaryFile(mode="w+b")
        self.proc = subprocess.Popen([sys.executable, "-m", "flightstack", "run", *args], env=env,
                                     stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=self._stderr)
        self._pending = b""
        self._stdout: list[str] = []  # every stdout line read so far
        try:
            self.ready = self._line_starting("flightstack ready", timeout_s)
        except TimeoutError:
            self.kill()
            raise RuntimeError(f"flightstack run {' '.join(args)} did not start:\n{self.output()}") from None

    @property
    def pid(self) -> int:
        """The vehicle's process id."""
        return self.proc.pid

    @property
    def mavlink_url(self) -> str:
        """pymavlink's `mavutil.mavlink_connection` URL of the GCS link (the normal stream profile)."""
        return f"udpin:127.0.0.1:{self.gcs_port}"

    @property
    def mavsdk_url(self) -> str:
        """MAVSDK's `System.connect(system_address=...)` URL of the API link (the onboard stream profile)."""
        return f"udpin://127.0.0.1:{self.api_port}"

    @property
    def mavsdk_urls(self) -> list[str]:
        """MAVSDK's URL of every vehicle's API link (a fleet started with count; one vehicle: [mavsdk_url])."""
        return [f"udpin://127.0.0.1:{port}" for port in self.api_ports]

    def _read_available(self, timeout_s: float) -> bool:
        """Read what stdout has within timeout_s (wall s); False at the end of the stream."""
        fd = self.proc.stdout.fileno()
        readable, _, _ = select.select([fd], [], [], max(0.0, timeout_s))
        if not readable:
            return True
        chunk = os.read(fd, 65536)
        if not chunk:
            return False
        self._pending += chunk
        return True

    def _lines(self) -> Iterator[str]:
        while b"\n" in self._pending:
            line, self._pending = self._pending.split(b"\n", 1)
            text = line.decode(errors="replace").rstrip()
            self._stdout.append(text)
            yield text

    def _line_starting(self, prefix: str, timeout_s: float) -> str:
        """The next stdout line starting with prefix (wall timeout_s); TimeoutError when none comes."""
        deadline = time.monotonic() + timeout_s
        while True:
            for text in self._lines():
                if text.startswith(prefix):
                    return text
            left = deadline - time.monotonic()
            if left <= 0 or self.proc.stdout.closed or not self._read_available(left):
                raise TimeoutError(f"the vehicle printed no line starting {prefix!r}")

    def counters(self, timeout_s: float = 10.0) -> dict:
        """The vehicle's counters now (SIGUSR1, then its `flightstack counters {json}` line)."""
        self.proc.send_signal(signal.SIGUSR1)
        line = self._line_starting("flightstack counters ", timeout_s)
        return json.loads(line[len("flightstack counters "):])

    def alive(self) -> bool:
        """The process is still running."""
        return self.proc.poll() is None

    def stop(self) -> int:
        """SIGTERM, wait (SIGKILL after STOP_TIMEOUT_S); the exit code. Safe to call again."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=STOP_TIMEOUT_S)
        self._drain()
        return self.proc.returncode

    def kill(self) -> int:
        """SIGKILL (a crash, as kill -9), wait; the exit code."""
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=STOP_TIMEOUT_S)
        self._drain()
        return self.proc.returncode

    def _drain(self) -> None:
        """After the exit: read the rest of stdout, close it, remove the key file."""
        if self.proc.stdout is not None and not self.proc.stdout.closed:
            while self._read_available(0.0) and self._pending.count(b"\n") < 1_000_000:
                list(self._lines())
            if self._pending:
                self._pending += b"\n"
                list(self._lines())
            self.proc.stdout.close()
        if self._key_file is not None:
            self._key_file.unlink(missing_ok=True)

    def output(self) -> str:
        """What the vehicle printed so far: its stdout lines, then its stderr."""
        if self.proc.stdout is not None and not self.proc.stdout.closed:
            while self._read_available(0.0) and b"\n" in self._pending:
                list(self._lines())
        self._stderr.seek(0)
        err = self._stderr.read().decode(errors="replace")
        return "--- stdout ---\n" + "\n".join(self._stdout) + "\n--- stderr ---\n" + err

    def __enter__(self) -> FlightstackVehicle:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def _key_file(key: bytes | str) -> Path:
    """A private temporary file holding a signing key (32 raw bytes, or 64 hex digits as text)."""
    data = key.encode() if isinstance(key, str) else bytes(key)
    fd, name = tempfile.mkstemp(prefix="flightstack-key-")
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    return Path(name)


def start_vehicle(*, controller: str | None = None, gains: str | None = None, profile: str | None = None,
                  seed: int | None = None, speedup: float | None = None, sysid: int | None = None,
                  home: tuple[float, float, float] | None = None, wind: tuple[float, float, float] | None = None,
                  wind_at_s: float | None = None, duration_s: float | None = None,
                  signing_key: bytes | str | None = None, state_dir: str | os.PathLike | None = None,
                  extra_args: tuple[str, ...] | list[str] = (), timeout_s: float = START_TIMEOUT_S,
                  env: dict[str, str] | None = None, count: int | None = None) -> FlightstackVehicle:
    """Start `flightstack run` with these options on two free loopback ports (count: a fleet of that many, `--count`,
    its GCS links to one free port and its API links on a free instance range); returns once it is ready."""
    gcs_port = free_udp_port()
    api_ports = None
    if count is None:
        api_port = free_udp_port()
        args = ["--mavlink", f"udpout:127.0.0.1:{gcs_port}", "--mavlink", f"udpout:127.0.0.1:{api_port},onboard"]
    else:
        from flightstack import ports

        first = free_instances(int(count))
        api_ports = [ports.api_dest_port(i) for i in range(first, first + int(count))]
        api_port = api_ports[0]
        args = ["--count", str(int(count)), "--instance", str(first), "--gcs-port", str(gcs_port)]
    values = {"controller": controller, "gains": gains, "profile": profile, "seed": seed, "speedup": speedup,
              "sysid": sysid, "wind_at_s": wind_at_s, "duration_s": duration_s, "state_dir": state_dir}
    for name, value in values.items():
        if value is not None:
            args += [FLAGS[name], str(value)]
    if home is not None:
        args += ["--home", ",".join(f"{float(c):.9g}" for c in home)]
    if wind is not None:
        args += ["--wind", ",".join(f"{float(c):g}" for c in wind)]
    key_file = None
    if signing_key is not None:
        key_file = _key_file(signing_key)
        args += ["--signing-key-file", str(key_file)]
    args += [str(a) for a in extra_args]
    try:
        return FlightstackVehicle(args, gcs_port, api_port, sysid if sysid is not None else 1, timeout_s, env,
                                  key_file, api_ports)
    except BaseException:
        if key_file is not None:
            key_file.unlink(missing_ok=True)
        raise


# ------------------------------------------------------------------------------------------------ pytest hooks

_VEHICLES = pytest.StashKey[list]()


def pytest_addoption(parser: pytest.Parser) -> None:
    """--flightstack-speedup: the speedup of every vehicle that does not choose its own."""
    group = parser.getgroup("flightstack")
    group.addoption("--flightstack-speedup", type=float, default=None, dest="flightstack_speedup",
                    help="speedup of the vehicles the flightstack_vehicle fixture starts (default: flightstack "
                         "run's, 1 = real time)")


def pytest_configure(config: pytest.Config) -> None:
    """Declare the marker."""
    config.addinivalue_line("markers", f"{MARKER}(**options): default options of the flightstack_vehicle fixture")


@pytest.fixture
def flightstack_vehicle(request: pytest.FixtureRequest):
    """A factory: flightstack_vehicle(**options) starts a vehicle (see start_vehicle); all stop at teardown."""
    vehicles: list[FlightstackVehicle] = []
    request.node.stash[_VEHICLES] = vehicles
    defaults: dict = {}
    speedup = request.config.getoption("flightstack_speedup")
    if speedup is not None:
        defaults["speedup"] = speedup
    for mark in reversed(list(request.node.iter_markers(MARKER))):  # the closest marker wins
        defaults.update(mark.kwargs)

    def start(**options) -> FlightstackVehicle:
        vehicle = start_vehicle(**{**defaults, **options})
        vehicles.append(vehicle)
        return vehicle

    yield start
    for vehicle in vehicles:
        vehicle.stop()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):
    """A failing test's report gets each of its vehicles' output as a section."""
    outcome = yield
    report = outcome.get_result()
    vehicles = item.stash.get(_VEHICLES, None)
    if not vehicles or not report.failed:
        return
    for k, vehicle in enumerate(vehicles):
        text = vehicle.output()
        report.sections.append((f"flightstack vehicle {k} (pid {vehicle.pid}) output", text[-REPORT_TAIL_CHARS:]))


__all__ = ["FlightstackVehicle", "free_udp_port", "start_vehicle"]
