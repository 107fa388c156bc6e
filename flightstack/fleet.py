"""`flightstack run --count N`: N vehicles in as few processes as there are cores, each process one paced loop.

Instance i (0..N-1) is what `flightstack run --instance i` is: its own sysid (the base sysid + i), parameters,
modes, mission, failsafes, state directory (DIR/i) and links, on the ports of `instance_links` (PX4's
multi-vehicle layout where it has no collision). Homes lie on a square grid around the given home, `spacing_m`
apart, so no two vehicles share a point. A realistic profile's instance i flies case seed + i.

One process (`Fleet`) hosts a slice of the instances: one poll over every socket of every vehicle, one sleep
for all of them, and per I/O tick each vehicle stepped and served in turn. Every vehicle's sim clock advances
in lock-step with the process's; a reboot restarts one vehicle's clock, a shutdown command ends that vehicle
only. `run_fleet` starts one such process per core (this process's children), prints one `ready` line naming
every link once all have said ready, forwards SIGTERM / SIGINT / SIGUSR1 to them and relays their stdout.
"""

from __future__ import annotations

import math
import os
import select
import signal
import subprocess
import sys
import threading
import time
from dataclasses import replace

from flightstack import frames
from flightstack.app import (
    IO_TICKS,
    MAX_LAG_S,
    MAX_WAIT_WALL_S,
    PACE_AHEAD_WALL_S,
    TELEMETRY_FLUSH_WALL_S,
    App,
    ExitReason,
    LoopSignals,
    RunConfig,
    serve,
)
from flightstack.mavlink.server import POWER_SHUTDOWN
from flightstack.ports import GCS_DEST_PORT, instance_links

#: The most vehicles one command starts: MAVLink's vehicle system ids are 1-250.
MAX_COUNT = 250
#: Default distance between neighbouring homes on the grid (m).
DEFAULT_SPACING_M = 5.0
#: Wall seconds the children may take to say ready (a cold cache compiles for ~30 s, a loaded machine slower).
READY_TIMEOUT_S = 300.0


def check_ports(count: int, first_instance: int = 0) -> None:
    """Bind and release every port a fleet of `count` from `first_instance` binds (OSError naming the first that
    is taken)."""
    import socket

    for instance in range(first_instance, first_instance + count):
        for _url, _profile, port in instance_links(instance):
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                sock.bind(("127.0.0.1", port))
            except OSError as exc:
                raise OSError(f"--count {count}: port {port} of instance {instance} cannot be bound "
                              f"({exc.strerror or exc})") from None
            finally:
                sock.close()


def grid_offset_m(instance: int, count: int, spacing_m: float) -> tuple[float, float]:
    """(north_m, east_m) of instance i's home on a square grid of `count` homes centred on the fleet's home."""
    side = math.ceil(math.sqrt(count))
    row, col = divmod(instance, side)
    rows = math.ceil(count / side)
    return ((row - (rows - 1) / 2.0) * spacing_m, (col - (side - 1) / 2.0) * spacing_m)


def instance_config(base: RunConfig, index: int, count: int, spacing_m: float,
                    gcs_port: int = GCS_DEST_PORT) -> RunConfig:
    """Vehicle `index` (0..count-1) of a fleet built from the command's options (`base`, whose instance is the
    first one's): instance base.instance + index (ports), sysid base.system_id + index, its home on the grid, case
    seed base.seed + index, state directory DIR/index."""
    north_m, east_m = grid_offset_m(index, count, spacing_m)
    home = frames.LocalProjection(*base.home).to_global(north_m, east_m, 0.0)
    instance = base.instance + index
    state_dir = None if base.state_dir is None else os.path.join(base.state_dir, str(index))
    return replace(base, instance=instance, links=instance_links(instance, gcs_port=gcs_port),
                   system_id=base.system_id + index,
                   home=tuple(float(v) for v in home), seed=base.seed + index, state_dir=state_dir)


class Fleet(LoopSignals):
    """Many vehicles (each an App: vehicle, links, server, state) in one process on one paced loop."""

    def __init__(self, configs: list[RunConfig]) -> None:
        self.apps: list[App] = []
        try:
            for config in configs:
                try:
                    self.apps.append(App(config))
                except (OSError, ValueError) as exc:
                    raise type(exc)(f"instance {config.instance} (sysid {config.system_id}): {exc}") from None
        except Exception:
            self.close(save=False)
            raise
        self.speedup = configs[0].speedup
        self.duration_s = configs[0].duration_s
        self._poller = select.poll()
        self._owner: dict[int, App] = {}
        for app in self.apps:
            for fd in app.server.fds:
                self._poller.register(fd, select.POLLIN)
                self._owner[fd] = app
        self.live: list[App] = list(self.apps)
        self._stop = False
        self._warming = False
        self._counters_requested = False
        #: the longest wall-clock gap between two loop iterations (s), as App.max_loop_gap_s
        self.max_loop_gap_s = 0.0

    def warm_up(self) -> None:
        """Compile or load every kernel once for all the vehicles (they share the profile and gain set)."""
        self._warming = True
        try:
            self.apps[0].warm_up()
        finally:
            self._warming = False

    def print_counters(self) -> None:
        """One `flightstack counters {json}` line per vehicle (with its `sysid` and `instance`)."""
        self._counters_requested = False
        for app in self.apps:
            app.max_loop_gap_s = self.max_loop_gap_s
            app.print_counters(extra={"sysid": app.config.system_id, "instance": app.config.instance,
                                           "running": app in self.live})

    def flush_state(self) -> None:
        """Save what every vehicle's state directory has pending."""
        for app in self.apps:
            app.flush_state()

    def describe(self) -> str:
        """One `ready` line naming every vehicle's links."""
        return describe_fleet([app.describe_links() for app in self.apps], self.apps[0].config)

    def close(self, save: bool = True) -> None:
        """Close every vehicle's sockets and state."""
        for app in self.apps:
            app.close(save=save)

    def _end_vehicle(self, app: App) -> None:
        """A shutdown command ended one vehicle: its sockets close, the others fly on."""
        for fd in app.server.fds:
            self._poller.unregister(fd)
            del self._owner[fd]
        app.close()
        self.live.remove(app)
        print(f"flightstack: sysid {app.config.system_id} shut down", file=sys.stderr, flush=True)

    def _power(self, app: App) -> None:
        request, app.server.power_request = app.server.power_request, None
        if request == POWER_SHUTDOWN:
            self._end_vehicle(app)
        else:
            app.reboot()

    def run(self) -> ExitReason:
        """The paced loop of every vehicle until a signal, the duration (sim s of the fleet's clock) or every
        vehicle shut down."""
        dt = self.apps[0].vehicle.quad.dt_s
        speedup = self.speedup
        ahead_s = PACE_AHEAD_WALL_S * speedup
        ticks = 0  # the fleet's clock in physics ticks (a rebooted vehicle's own clock restarts at 0)
        wall0 = time.monotonic()
        sim0 = 0.0
        last_flush = wall0
        last_iteration = wall0
        poll = self._poller.poll
        owner = self._owner
        while not self._stop:
            if not self.live:
                return ExitReason.SHUTDOWN
            now_wall = time.monotonic()
            gap_s = now_wall - last_iteration
            if gap_s > self.max_loop_gap_s:
                self.max_loop_gap_s = gap_s
            last_iteration = now_wall
            now_s = ticks * dt
            if self.duration_s is not None and now_s >= self.duration_s:
                return ExitReason.DURATION
            target = sim0 + (now_wall - wall0) * speedup
            if target - now_s > MAX_LAG_S * speedup:
                wall0, sim0, target = now_wall, now_s, now_s  # cannot keep up: forget the debt
            if now_s + IO_TICKS * dt > target + ahead_s + 1e-9:
                # wait on every socket at once: a request is answered as it arrives
                timeout_s = min(MAX_WAIT_WALL_S, max(0.0, (now_s + IO_TICKS * dt - target) / speedup))
                ready = poll(timeout_s * 1000.0)
                if ready:
                    self._answer(ready, owner)
                continue
            for app in self.live:
                app.vehicle.step(IO_TICKS)
            ticks += IO_TICKS
            now_wall = time.monotonic()
            flush = now_wall - last_flush >= TELEMETRY_FLUSH_WALL_S
            if flush:
                last_flush = now_wall
            for app in list(self.live):
                app.server.io(flush)
                if app.state is not None:
                    app.state.flush()
                if app.server.power_request is not None:
                    self._power(app)
            if self._counters_requested:
                self.print_counters()
        return ExitReason.SIGNAL

    def _answer(self, ready: list[tuple[int, int]], owner: dict[int, App]) -> None:
        """Hand each vehicle's server the ready sockets that are its own."""
        by_app: dict[int, tuple[App, list]] = {}
        for event in ready:
            app = owner.get(event[0])
            if app is not None:
                by_app.setdefault(id(app), (app, []))[1].append(event)
        for app, events in by_app.values():
            app.server.answer(events)
            if app.state is not None and app.state.unsaved:
                app.state.flush()  # as App: an acknowledged PARAM_SET is on disk before the next request
            if app.server.power_request is not None:
                self._power(app)


def describe_fleet(link_descriptions: list[str], config: RunConfig) -> str:
    """The fleet's one ready line: the shared options, then every vehicle's links (`sysid S: ...`)."""
    profile = "" if config.profile == "seed" else f" profile {config.profile}"
    return "flightstack ready: {} vehicles controller {} gains {} speedup {:g}{}; links {}".format(
        len(link_descriptions), config.controller, config.gains, config.speedup, profile,
        "; ".join(link_descriptions))


def run_part(configs: list[RunConfig]) -> int:
    """One fleet process: start, say ready (one line), loop, close; exit code 0."""
    fleet = Fleet(configs)
    reason = serve(fleet)
    print(f"flightstack stopped ({reason.value}): {len(fleet.apps)} vehicles", file=sys.stderr, flush=True)
    return 0


def partition(count: int, processes: int) -> list[range]:
    """The instances of each process: `processes` contiguous slices of 0..count-1, as equal as they can be."""
    return [range(k * count // processes, (k + 1) * count // processes) for k in range(processes)]


def _die_with_parent() -> None:
    """In a child before exec: SIGTERM it when the parent dies (Linux prctl PR_SET_PDEATHSIG; elsewhere nothing)."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # 1 = PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def run_fleet(part_command: list[str], count: int, processes: int) -> int:
    """Start `processes` fleet processes (`part_command` + their slice `START:STOP`), print one ready line when
    all are ready, relay their stdout, forward signals, and wait for them; 0, or 2 if one failed to start."""
    children: list[subprocess.Popen] = []
    stopping = threading.Event()

    def forward(signum, _frame):
        if signum != getattr(signal, "SIGUSR1", None):
            stopping.set()
        for child in children:
            if child.poll() is None:
                child.send_signal(signum)

    signal.signal(signal.SIGTERM, forward)
    signal.signal(signal.SIGINT, forward)
    if hasattr(signal, "SIGUSR1"):
        signal.signal(signal.SIGUSR1, forward)
    slices = [s for s in partition(count, processes) if len(s)]
    for part in slices:
        children.append(subprocess.Popen(part_command + [f"{part.start}:{part.stop}"], stdout=subprocess.PIPE,
                                         text=True, bufsize=1, preexec_fn=_die_with_parent))
    ready_lines: list[str | None] = [None] * len(children)
    got_ready = threading.Event()

    def relay(k: int, child: subprocess.Popen) -> None:
        for line in child.stdout:
            if ready_lines[k] is None and line.startswith("flightstack ready: "):
                ready_lines[k] = line.rstrip("\n")
                if all(r is not None for r in ready_lines):
                    got_ready.set()
                continue
            sys.stdout.write(line)
            sys.stdout.flush()

    threads = [threading.Thread(target=relay, args=(k, c), daemon=True) for k, c in enumerate(children)]
    for t in threads:
        t.start()
    deadline = time.monotonic() + READY_TIMEOUT_S
    failed = False
    while not got_ready.is_set():
        if stopping.is_set() or any(c.poll() is not None for c in children) or time.monotonic() > deadline:
            failed = not stopping.is_set()
            break
        got_ready.wait(0.1)
    if got_ready.is_set():
        parts = [line.split("; links ", 1)[1] for line in ready_lines]
        head = ready_lines[0].split("; links ", 1)[0].split(" vehicles ", 1)[1]
        print(f"flightstack ready: {count} vehicles {head}; links {'; '.join(parts)}", flush=True)
    else:
        for child in children:
            if child.poll() is None:
                child.send_signal(signal.SIGTERM)
    codes = []
    for child in children:
        while True:
            try:
                codes.append(child.wait(timeout=0.2))
                break
            except subprocess.TimeoutExpired:
                continue
    for t in threads:
        t.join(timeout=5.0)
    if failed:
        bad = next((c for c in codes if c), 2)
        if bad and not any(codes):
            print("flightstack: error: the vehicles did not all say ready in time", file=sys.stderr, flush=True)
        return 2
    return 0
