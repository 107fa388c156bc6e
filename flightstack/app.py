"""`flightstack run`: one process, one thread, one fixed-step loop on the simulation clock.

Each physics tick (1 kHz) the vehicle steps; every IO_TICKS ticks the MAVLink server drains its sockets and
sends the telemetry that is due. Pacing against wall time (`--speedup`) waits on the sockets between ticks
(answering what arrives at once) and never changes what a tick does. The only wall-clock reads are here, in the
pacing and the boot time stamp. All one-time work (compiling, lazy imports) is done before the ready line
(`App.warm_up`); the longest gap between two loop iterations after it is in the counters (`max_loop_gap_ms`).

With a state directory (`RunConfig.state_dir`, flightstack.state) the parameters and plans come from it and
are saved back: the plans when accepted, the parameters at most once per I/O tick after a change. The options
--controller, --gains and --sysid (CTRL_TYPE, the gain set, MAV_SYS_ID) override the stored values only when
given on the command line (`RunConfig.given`); otherwise the stored value wins, then the default.
"""

from __future__ import annotations

import enum
import gc
import json
import signal
import sys
import time
from dataclasses import dataclass, field

from flightstack import frames, warmup
from flightstack.mavlink import dialect as dialect_module
from flightstack.mavlink.link import PEER_TIMEOUT_S, LinkUrl, UdpLink
from flightstack.mavlink.server import POWER_REBOOT, POWER_SHUTDOWN, MavlinkServer
from flightstack.params import ParamStore
from flightstack.ports import instance_links
from flightstack.state import VehicleState
from flightstack.vehicle import CONTROLLER_ORDER, Vehicle
from sitl import WindField

#: MAVLink I/O every this many physics ticks (10 ms at 1 kHz: 100 Hz, the fastest default stream).
IO_TICKS = 10
#: Telemetry frames are sent at least this often (wall s); in between they share datagrams (fast speedups).
TELEMETRY_FLUSH_WALL_S = 0.002
#: The loop may run this far (wall s) ahead of the wall clock before it sleeps: fewer, longer naps (each wake-up
#: costs far more CPU than it sleeps away at tens of x), telemetry at most this much early in wall time.
PACE_AHEAD_WALL_S = 0.001
#: The longest the loop waits on its sockets in one go (wall s); a datagram ends the wait at once.
MAX_WAIT_WALL_S = 0.002
#: While datagrams come in a burst (each within this many wall s of the one before: a lock-step client in a
#: mission or parameter transfer, whose next request follows a reply within a fraction of a millisecond), the
#: loop polls its sockets without sleeping for this long after each: waking a sleeping process costs more than
#: that on a virtual machine. Streams (setpoints, heartbeats: tens of ms apart) and idle links cost no CPU.
SPIN_AFTER_RX_WALL_S = 0.002
#: For SPIN_AFTER_RX_WALL_S after a reply, while the loop is behind the wall clock (a high speedup the machine
#: cannot keep), the loop answers first and steps the physics at least this often (wall s): every I/O tick
#: stepped in between is telemetry a lock-step client must read before its next reply. The vehicle flies slower
#: than asked while the exchange lasts; what it does per sim tick is unchanged.
ANSWER_FIRST_WALL_S = 0.002
#: When the loop falls behind the wall clock by more than this (wall s), it stops trying to catch up.
MAX_LAG_S = 0.25
#: PX4 SITL's default home (Zurich, as in PX4's sitl_gazebo worlds).
DEFAULT_HOME = (47.397742, 8.545594, 488.0)


class ExitReason(enum.Enum):
    """Why the run loop ended."""

    SIGNAL = "signal"
    DURATION = "duration"
    SHUTDOWN = "shutdown"  # MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN param1 2: PX4 SITL ends its process


@dataclass
class RunConfig:
    """Everything `flightstack run` needs."""

    controller: str = "pd"
    gains: str = "tuned"
    speedup: float = 1.0
    links: list[tuple[str, str, int | None]] = field(default_factory=list)  # (url, profile, bind port)
    instance: int = 0
    system_id: int = 1
    home: tuple[float, float, float] = DEFAULT_HOME
    wind: WindField = field(default_factory=WindField.none)
    duration_s: float | None = None
    rate_hz: float = 1000.0
    signing_key: bytes | None = None  # MAVLink 2 signing enforced on every link when set (never logged)
    state_dir: str | None = None  # where parameters and plans persist; None: nothing is written
    profile: str = "seed"  # vehicle profile (flightstack.profiles): seed (the thesis's ideal model), lab, field
    seed: int = 1  # the case of a realistic profile (plant draw, every noise stream); same seed, same flight
    given: frozenset[str] = frozenset()  # options given on the command line: "controller", "gains", "sysid"


def default_links(instance: int) -> list[tuple[str, str, int | None]]:
    """Instance N's links (flightstack.ports): GCS 18570+N -> 14550 (normal), API 14580+N -> 14540+N (onboard),
    PX4 SITL's layout except where it collides (instance 10 and from 40 on the API link sends elsewhere)."""
    return instance_links(instance)


class LoopSignals:
    """The signal handlers of a paced loop (App, flightstack.fleet.Fleet): they set `_stop`, `_counters_requested`."""

    _stop = False
    _warming = False
    _counters_requested = False

    def stop(self, *_args) -> None:
        """Ask the loop to end (signal handler); during the warm-up, end the process at once (exit code 0)."""
        self._stop = True
        if self._warming:
            raise SystemExit(0)

    def request_counters(self, *_args) -> None:
        """Ask the loop to print its counters at the next I/O tick (SIGUSR1 handler)."""
        self._counters_requested = True


class App(LoopSignals):
    """The emulator process: vehicle, links, server and the paced loop."""

    def __init__(self, config: RunConfig) -> None:
        self.config = config
        options = {"controller": ("CTRL_TYPE", CONTROLLER_ORDER.index(config.controller)),
                   "sysid": ("MAV_SYS_ID", config.system_id)}
        self.state: VehicleState | None = None
        if config.state_dir is None:
            self.params = ParamStore(config.gains)
            self.params.update(dict(options.values()))
        else:
            self.state = VehicleState(config.state_dir)
            given = dict(value for option, value in options.items() if option in config.given)
            try:
                self.params = self.state.load_params(config.gains, "gains" in config.given, given)
            except Exception:
                self.state.close()
                raise
            config.gains = self.params.gain_set
            config.controller = CONTROLLER_ORDER[int(self.params.get("CTRL_TYPE"))]
            config.system_id = int(self.params.get("MAV_SYS_ID"))
        self.projection = frames.LocalProjection(*config.home)
        self.vehicle = self._new_vehicle()
        dialect = dialect_module.load()
        specs = config.links or default_links(config.instance)
        self.links: list[UdpLink] = []
        try:
            for url, profile, bind_port in specs:
                self.links.append(UdpLink(LinkUrl.parse(url), dialect, config.system_id, 1, profile, bind_port))
        except Exception:
            self.close(save=False)
            raise
        boot_unix_s = time.time()
        key = config.signing_key  # --signing-key-file wins over a key a SETUP_SIGNING stored
        if key is None and self.state is not None:
            try:
                key = self.state.load_signing_key()
            except Exception:
                self.close(save=False)
                raise
        self.server = MavlinkServer(self.vehicle, self.params, self.links, self.projection, config.system_id, 1,
                                    time_scale=config.speedup, signing_key=key, boot_unix_s=boot_unix_s,
                                    on_signing_key=self.state.save_signing_key if self.state else None)
        if self.state is not None:
            self.state.report = self._report_state
            self.state.attach_missions(self.server.missions)
        for link in self.links:
            link.peer_timeout_s = PEER_TIMEOUT_S * max(1.0, config.speedup)  # 10 s of the peer's (wall) time
        self._stop = False
        self._warming = False
        self._counters_requested = False
        #: the longest wall-clock gap between two loop iterations since the loop started (s): a stall shows here
        self.max_loop_gap_s = 0.0
        #: the CPU time this process used during that longest gap (s): near zero, the machine was busy elsewhere
        self.max_loop_gap_cpu_s = 0.0

    def _new_vehicle(self) -> Vehicle:
        """A vehicle booted on the ground at the local origin, of the configured profile and seed."""
        c = self.config
        return Vehicle(self.params, wind=c.wind, rate_hz=c.rate_hz, profile=c.profile, seed=c.seed)

    def warm_up(self) -> None:
        """Compile or load every kernel the vehicle can reach, before ready (saying so on a cold cache)."""
        cold = warmup.is_cold(self.config.profile)
        if cold:
            print(f"flightstack: compiling (first run after an install or edit, ~{warmup.COLD_ESTIMATE_S} s)",
                  file=sys.stderr, flush=True)
        self._warming = True
        try:
            took_s = warmup.warm_up(self.config.gains, self.projection, self.config.profile, self.config.seed)
        finally:
            self._warming = False
        if cold:
            print(f"flightstack: compiled in {took_s:.1f} s", file=sys.stderr, flush=True)
        gc.collect()
        gc.freeze()  # what exists now is never scanned again: no long collection of the start-up objects later

    def reboot(self) -> None:
        """A power cycle of the autopilot (PREFLIGHT_REBOOT_SHUTDOWN 1), the process and its links staying up: a new
        vehicle disarmed on the ground at the local origin, its clock and boot time at 0, waiting for the GPS fix
        again; the parameters as stored (PX4 SITL keeps them in its parameter file; with --state-dir they are
        saved first) and the plans the vehicle holds (on disk too with --state-dir) handed to it."""
        self.flush_state()
        self.vehicle.close()
        self.vehicle = self._new_vehicle()
        self.server.replace_vehicle(self.vehicle)
        self.server.set_boot_time(time.time())
        print("flightstack: rebooted", file=sys.stderr, flush=True)

    def flush_state(self) -> None:
        """Save what the state directory has pending (nothing without one)."""
        if self.state is not None:
            self.state.flush()

    def _report_state(self, text: str) -> None:
        print(f"flightstack: {text}", file=sys.stderr, flush=True)
        self.vehicle.say(text[:50], 4)

    def print_counters(self, extra: dict | None = None) -> None:
        """One stdout line `flightstack counters {json}`: what every link and handler dropped or refused (with the
        `extra` keys, a fleet's sysid and instance)."""
        self._counters_requested = False
        report = dict(self.server.counters(), **(extra or {}), sim_time_s=round(self.vehicle.now_s, 6),
                      max_loop_gap_ms=round(self.max_loop_gap_s * 1000.0, 3),
                      max_loop_gap_cpu_ms=round(self.max_loop_gap_cpu_s * 1000.0, 3))
        if self.state is not None:
            report["state"] = dict(self.state.saves)  # saves done and failed
        print("flightstack counters " + json.dumps(report, sort_keys=True), flush=True)

    def close(self, save: bool = True) -> None:
        """Close every socket and release the state directory (saving pending parameters if save)."""
        for link in self.links:
            link.close()
        if self.state is not None:
            if save:
                self.state.flush()
            self.state.close()

    def describe_links(self) -> str:
        """`sysid S: profile:mode:host:port (local P), ...`: this vehicle's links (a fleet's ready line)."""
        return f"sysid {self.config.system_id}: " + ", ".join(self._link_parts())

    def _link_parts(self) -> list[str]:
        return [f"{lk.profile}:{lk.url.mode}:{lk.url.host}:{lk.url.port} (local {lk.local_port})"
                for lk in self.links]

    def describe(self) -> str:
        """One line naming the links, for the log and for tests to wait on."""
        parts = self._link_parts()
        profile = "" if self.config.profile == "seed" else f" profile {self.config.profile} seed {self.config.seed}"
        return "flightstack ready: sysid {} controller {} gains {} speedup {:g} signing {}{}; links {}".format(
            self.config.system_id, self.config.controller, self.config.gains, self.config.speedup,
            "on" if self.server.signing.enabled else "off", profile, ", ".join(parts))

    def run(self) -> ExitReason:
        """The paced loop until a signal, the duration (sim s) or a shutdown command; a reboot command restarts the
        vehicle inside it (App.reboot)."""
        while True:
            reason = self._run_vehicle()
            if reason is not None:
                return reason
            self.reboot()

    def _run_vehicle(self) -> ExitReason | None:
        """The paced loop of one boot of the vehicle; None when a reboot was commanded."""
        vehicle = self.vehicle
        dt = vehicle.quad.dt_s
        speedup = self.config.speedup
        wall0 = time.monotonic()
        sim0 = vehicle.now_s
        last_flush = wall0
        duration_s = self.config.duration_s
        ahead_s = PACE_AHEAD_WALL_S * speedup  # sim s
        server = self.server
        state = self.state
        last_iteration = wall0
        last_rx_wall = -1.0  # wall s of the last datagram a wait found
        burst = False  # it came within SPIN_AFTER_RX_WALL_S of the one before
        last_answer_wall = -1.0  # wall s of the last reply a wait sent
        last_step_wall = wall0  # wall s of the last physics step
        last_cpu = time.process_time()
        while not self._stop:
            now_wall = time.monotonic()
            cpu = time.process_time()
            gap_s = now_wall - last_iteration
            if gap_s > self.max_loop_gap_s:
                self.max_loop_gap_s = gap_s
                self.max_loop_gap_cpu_s = cpu - last_cpu
            last_iteration = now_wall
            last_cpu = cpu
            now_s = vehicle.now_s
            if duration_s is not None and now_s >= duration_s:
                return ExitReason.DURATION
            target = sim0 + (now_wall - wall0) * speedup
            if target - now_s > MAX_LAG_S * speedup:
                # we cannot keep up: forget the debt instead of racing to repay it
                wall0 = now_wall
                sim0 = now_s
                target = sim0
            ahead = now_s + IO_TICKS * dt > target + ahead_s + 1e-9
            answering = (now_wall - last_answer_wall < SPIN_AFTER_RX_WALL_S
                         and now_wall - last_step_wall < ANSWER_FIRST_WALL_S)
            if ahead or answering:
                # wait on the sockets, not in a sleep: a request is answered as it arrives
                if answering or (burst and now_wall - last_rx_wall < SPIN_AFTER_RX_WALL_S):
                    got = server.wait(0.0)
                else:
                    got = server.wait(min(MAX_WAIT_WALL_S, max(0.0, (now_s + IO_TICKS * dt - target) / speedup)))
                if got and state is not None and state.unsaved:
                    # a PARAM_SET a wait answered is saved now, before the next request can be answered: else a
                    # lock-step client's next set, answered by the next I/O tick, would share its save, and a kill -9
                    # before that save lose two acknowledged sets (test_kill_9_at_random_moments_never_tears_the_state
                    # failed so once the loop answered faster)
                    state.flush()
                if got:
                    rx_wall = time.monotonic()
                    burst = rx_wall - last_rx_wall < SPIN_AFTER_RX_WALL_S
                    last_rx_wall = rx_wall
                    if server.answered:
                        last_answer_wall = rx_wall
                if server.power_request is not None:
                    break
                continue
            vehicle.step(IO_TICKS)
            last_step_wall = time.monotonic()
            now_wall = time.monotonic()
            flush = now_wall - last_flush >= TELEMETRY_FLUSH_WALL_S
            if flush:
                last_flush = now_wall
            server.io(flush)
            if server.answered:
                last_answer_wall = now_wall
            if self.state is not None:
                self.state.flush()
            if self._counters_requested:
                self.print_counters()
            if server.power_request is not None:
                break
        if self._stop:
            return ExitReason.SIGNAL
        request, server.power_request = server.power_request, None
        if request == POWER_SHUTDOWN:
            return ExitReason.SHUTDOWN
        assert request == POWER_REBOOT
        return None


def serve(loop) -> ExitReason:
    """Start, announce, loop and close a paced loop (an App, or a fleet.Fleet of them): the signal handlers, the
    warm-up and the start's own saves before the ready line, the counters after the loop; why it ended."""
    signal.signal(signal.SIGTERM, loop.stop)
    signal.signal(signal.SIGINT, loop.stop)
    if hasattr(signal, "SIGUSR1"):
        signal.signal(signal.SIGUSR1, loop.request_counters)
    try:
        loop.warm_up()
        loop.flush_state()  # a save the start itself needs happens before ready, not in the loop's first tick
    except BaseException:
        loop.close(save=False)
        raise
    print(loop.describe(), flush=True)
    try:
        reason = loop.run()
    finally:
        loop.close()
    loop.print_counters()
    return reason


def run_main(config: RunConfig) -> int:
    """Start, announce, loop, close; exit code 0."""
    app = App(config)
    reason = serve(app)
    print(f"flightstack stopped ({reason.value}) at sim {app.vehicle.now_s:.3f} s", file=sys.stderr, flush=True)
    return 0
