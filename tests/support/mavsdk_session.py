"""A real `flightstack run` process driven by the real MAVSDK (mavsdk 4.x, the native ctypes package).

`mavsdk_session()` starts the vehicle with one onboard-profile link sending to a free loopback port, connects
MAVSDK there, builds the plugins and a `Watch` that keeps the latest telemetry (every subscription consumed by
its own task), and tears everything down explicitly on exit: subscriptions, plugins, MAVSDK, the vehicle
(MAVLINK.md: the native library's shutdown can hang when plugins are left to the garbage collector).

Every wait is bounded and event driven (it wakes on telemetry), and the vehicle's own clock is recovered from
the timestamps of its attitude stream (telemetry.attitude_euler), so a test can generate and measure
trajectories in vehicle time.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections import deque
from dataclasses import dataclass, field

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

from tests.support.vehicle import VehicleProcess, free_udp_port

#: Safety net: the vehicle stops by itself after this many sim seconds, so no orphan outlives a killed test run.
VEHICLE_MAX_SIM_S = 400.0


class VehicleClock:
    """The vehicle's sim time as seen from this process.

    Fed with (vehicle timestamp, local monotonic receive time) pairs of a high-rate timestamped stream; the
    estimate at wall time w is ts_i + speedup * (w - w_i) of the sample with the least delivery delay among
    the last few (the largest offset ts_i - speedup * w_i), so queueing jitter does not leak into it.
    """

    WINDOW = 8

    def __init__(self, speedup: float) -> None:
        self.speedup = speedup
        self._offsets: deque[float] = deque(maxlen=self.WINDOW)
        self.last_stamp_s: float | None = None

    def feed(self, stamp_s: float, wall_s: float) -> None:
        """One timestamped sample (vehicle s) received at wall_s (time.monotonic())."""
        if self.last_stamp_s is not None and stamp_s < self.last_stamp_s - 1.0:
            self._offsets.clear()  # the vehicle restarted its clock: forget the old timeline
        self.last_stamp_s = stamp_s
        self._offsets.append(stamp_s - self.speedup * wall_s)

    @property
    def ready(self) -> bool:
        """True once a timestamped sample arrived."""
        return bool(self._offsets)

    def now(self, wall_s: float | None = None) -> float:
        """Estimated vehicle time (s) at wall_s (default: now)."""
        if not self._offsets:
            raise RuntimeError("no timestamped telemetry yet")
        w = time.monotonic() if wall_s is None else wall_s
        return max(self._offsets) + self.speedup * w


@dataclass
class PositionSample:
    """One position_velocity_ned sample and the vehicle time it was received at."""

    t_s: float
    north_m: float
    east_m: float
    down_m: float
    vn_m_s: float
    ve_m_s: float
    vd_m_s: float

    @property
    def position(self) -> tuple[float, float, float]:
        """(north, east, down), m."""
        return (self.north_m, self.east_m, self.down_m)

    @property
    def speed_m_s(self) -> float:
        """Norm of the velocity, m/s."""
        return math.sqrt(self.vn_m_s ** 2 + self.ve_m_s ** 2 + self.vd_m_s ** 2)


@dataclass
class Watch:
    """Latest telemetry, updated by background tasks; `until()` waits for a condition on it."""

    clock: VehicleClock
    position: PositionSample | None = None
    positions: list[PositionSample] = field(default_factory=list)
    attitudes: list[tuple[float, float, float]] = field(default_factory=list)  # (vehicle t s, roll, pitch deg)
    #: (vehicle t s from the message's own time_usec, north, east, down m): ODOMETRY, recorded like the others
    odometry: list[tuple[float, float, float, float]] = field(default_factory=list)
    recording: bool = False  # while true, every position and attitude sample is appended to the lists
    flight_mode: FlightMode | None = None
    modes_seen: list[FlightMode] = field(default_factory=list)  # every flight mode reported, in order
    armed: bool | None = None
    in_air: bool | None = None
    landed_state: object = None
    health: object = None
    #: every health report as (vehicle t s, or None before the clock is known; the health)
    healths: list[tuple[float | None, object]] = field(default_factory=list)
    status_texts: list[str] = field(default_factory=list)
    roll_deg: float | None = None
    pitch_deg: float | None = None
    yaw_deg: float | None = None
    changed: asyncio.Condition = field(default_factory=asyncio.Condition)

    async def until(self, predicate, timeout_s: float, what: str):
        """Wait (wall s, bounded) until predicate(self) is truthy; its value. AssertionError on timeout."""
        async with self.changed:
            try:
                return await asyncio.wait_for(self.changed.wait_for(lambda: predicate(self)), timeout_s)
            except TimeoutError:
                raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}; last state: "
                                     f"{self.describe()}") from None

    async def for_sim_seconds(self, seconds: float, timeout_s: float) -> list[PositionSample]:
        """Position samples over the next `seconds` of vehicle time (waits on telemetry, bounded)."""
        start = self.clock.now()
        first = len(self.positions)
        self.recording = True
        try:
            await self.until(lambda w: w.position is not None and w.position.t_s >= start + seconds, timeout_s,
                             f"{seconds:g} s of vehicle time")
        finally:
            self.recording = False
        return self.positions[first:]

    def describe(self) -> str:
        """The state in one line, for failure messages."""
        p = self.position
        pos = "none" if p is None else f"t={p.t_s:.2f} ned=({p.north_m:.3f}, {p.east_m:.3f}, {p.down_m:.3f})"
        mode = getattr(self.flight_mode, "name", self.flight_mode)
        return (f"mode={mode} armed={self.armed} in_air={self.in_air} position {pos}; "
                f"last status texts {self.status_texts[-5:]}")

    async def _notify(self) -> None:
        async with self.changed:
            self.changed.notify_all()


@dataclass
class Session:
    """Everything a MAVSDK test talks to."""

    vehicle: VehicleProcess
    mavsdk: Mavsdk
    drone: object
    telemetry: TelemetryAsync
    action: ActionAsync
    param: ParamAsync
    offboard: OffboardAsync
    watch: Watch
    speedup: float


async def _consume(gen, on_item, watch: Watch) -> None:
    async for item in gen:
        on_item(item)
        await watch._notify()


def _start_watch(telemetry: TelemetryAsync, watch: Watch) -> list[asyncio.Task]:
    clock = watch.clock

    def on_attitude(e) -> None:
        clock.feed(e.timestamp_us * 1e-6, time.monotonic())
        watch.roll_deg, watch.pitch_deg, watch.yaw_deg = e.roll_deg, e.pitch_deg, e.yaw_deg
        if watch.recording:
            watch.attitudes.append((e.timestamp_us * 1e-6, e.roll_deg, e.pitch_deg))

    def on_position(pv) -> None:
        wall = time.monotonic()
        if not clock.ready:
            return
        p, v = pv.position, pv.velocity
        sample = PositionSample(clock.now(wall), p.north_m, p.east_m, p.down_m, v.north_m_s, v.east_m_s,
                                v.down_m_s)
        watch.position = sample
        if watch.recording:
            watch.positions.append(sample)

    def on_odometry(o) -> None:
        if watch.recording:
            p = o.position_body
            watch.odometry.append((o.time_usec * 1e-6, p.x_m, p.y_m, p.z_m))

    def setter(name):
        return lambda value: setattr(watch, name, value)

    def on_health(h) -> None:
        watch.health = h
        watch.healths.append((clock.now() if clock.ready else None, h))

    def on_text(t) -> None:
        watch.status_texts.append(t.text)

    def on_mode(mode) -> None:
        watch.flight_mode = mode
        if not watch.modes_seen or watch.modes_seen[-1] != mode:
            watch.modes_seen.append(mode)

    feeds = [
        (telemetry.subscribe_attitude_euler(), on_attitude),
        (telemetry.subscribe_position_velocity_ned(), on_position),
        (telemetry.subscribe_odometry(), on_odometry),
        (telemetry.subscribe_flight_mode(), on_mode),
        (telemetry.subscribe_armed(), setter("armed")),
        (telemetry.subscribe_in_air(), setter("in_air")),
        (telemetry.subscribe_landed_state(), setter("landed_state")),
        (telemetry.subscribe_health(), on_health),
        (telemetry.subscribe_status_text(), on_text),
    ]
    return [asyncio.create_task(_consume(gen, fn, watch)) for gen, fn in feeds]


@contextlib.asynccontextmanager
async def mavsdk_session(speedup: float = 3.0, *vehicle_args: str, connect_timeout_s: float = 15.0):
    """A vehicle process at `speedup` with an onboard link to MAVSDK, connected, plugins built, watch running."""
    port = free_udp_port()
    vehicle = VehicleProcess("--speedup", f"{speedup:g}", "--duration", f"{VEHICLE_MAX_SIM_S:g}",
                             "--mavlink", f"udpout:127.0.0.1:{port},onboard", *vehicle_args)
    tasks: list[asyncio.Task] = []
    plugins: list = []
    try:
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        mavsdk = Mavsdk(cfg)
        try:
            await asyncio.wait_for(mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}"), connect_timeout_s)
            drone = await mavsdk.first_autopilot(timeout_s=connect_timeout_s)
            assert drone is not None, f"MAVSDK found no autopilot on udpin://127.0.0.1:{port} ({vehicle.ready})"
            telemetry, action = TelemetryAsync(drone), ActionAsync(drone)
            param, offboard = ParamAsync(drone), OffboardAsync(drone)
            plugins = [telemetry, action, param, offboard]
            watch = Watch(VehicleClock(speedup))
            tasks = _start_watch(telemetry, watch)
            await watch.until(lambda w: w.clock.ready and w.position is not None and w.armed is not None,
                              connect_timeout_s, "first telemetry")
            yield Session(vehicle, mavsdk, drone, telemetry, action, param, offboard, watch, speedup)
        finally:
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)  # unsubscribes every stream
            for plugin in reversed(plugins):
                plugin.destroy()
            mavsdk.destroy()
    finally:
        vehicle.stop()


def run(coro, timeout_s: float):
    """Run one test scenario in a fresh event loop, bounded in wall time."""
    async def bounded():
        return await asyncio.wait_for(coro, timeout_s)
    return asyncio.run(bounded())


async def await_bounded(awaitable, timeout_s: float, what: str):
    """Await a client call with a wall-clock bound (AssertionError naming `what` on timeout)."""
    try:
        return await asyncio.wait_for(awaitable, timeout_s)
    except TimeoutError:
        raise AssertionError(f"{what} did not return within {timeout_s:g} s") from None
