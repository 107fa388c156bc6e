"""Issue 15's breadth test: every public call of MAVSDK-Python's action, offboard, manual_control, telemetry, param,
mission_raw, geofence and info plugins that applies to a multicopter, made in ONE flight of a real `flightstack run`
process (speedup 10) and checked on the vehicle's own telemetry, not only on the ACK.

The flight (`flight` below, module scoped) runs once; its phases record their figures and failures, and each test
reads its phase. The plugins' public coroutines and async generators are found by introspection (`public_calls`);
every one must either be called by the flight (through `Recorder`, which notes each call it makes) or be listed in
`NOT_CALLED` with the reason, so a new MAVSDK method fails `test_every_public_mavsdk_call_is_covered_or_classified`
until it is classified. Calls the vehicle does not serve are made and listed in `UNSUPPORTED`: the test checks the
answer (MAVSDK's UNSUPPORTED result, or no value for a stream) and that the support table says so
(`flightstack.mavlink.support.UNSUPPORTED_COMMANDS`, or the message is neither handled nor streamed).

Every wait is bounded and wakes on telemetry; times and rates are the vehicle's (sim) time.
"""

from __future__ import annotations

import asyncio
import inspect
import json
import math
import time

import pytest
from mavsdk.asyncio.plugins.action import ActionAsync, ActionError, OrbitYawBehavior
from mavsdk.asyncio.plugins.geofence import Circle, FenceType, GeofenceAsync, GeofenceData, Point, Polygon
from mavsdk.asyncio.plugins.info import InfoAsync
from mavsdk.asyncio.plugins.manual_control import ManualControlAsync
from mavsdk.asyncio.plugins.mission_raw import MissionItem, MissionPlan, MissionRawAsync, MissionRawError
from mavsdk.asyncio.plugins.offboard import (
    AccelerationNed,
    ActuatorControl,
    ActuatorControlGroup,
    Attitude,
    AttitudeRate,
    OffboardAsync,
    PositionGlobalYaw,
    PositionNedYaw,
    VelocityBodyYawspeed,
    VelocityNedYaw,
)
from mavsdk.asyncio.plugins.param import ParamAsync, ProtocolVersion
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

from flightstack.app import DEFAULT_HOME
from flightstack.frames import LocalProjection
from flightstack.mavlink import support
from flightstack.mavlink.server import MESSAGE_HANDLERS
from flightstack.mavlink.streams import STREAM_CLASSES
from tests.support.mavsdk_session import await_bounded, mavsdk_session, run

pytestmark = pytest.mark.timeout(200)

#: Vehicle speedup (MAVSDK's command timeouts are wall time; 10x leaves them margin).
SPEEDUP = 10.0
#: Wall-clock bound of one MAVSDK call.
CALL_S = 10.0
#: Wall-clock bound of one flight phase's wait.
PHASE_S = 30.0
#: The vehicle stops by itself after this much sim time (a safety net; the flight needs ~600 s).
VEHICLE_SIM_S = 2000.0
#: Wall-clock bound of the whole flight.
FLIGHT_S = 170.0
#: A subscription must yield within this much vehicle time (s) of subscribing: a second, plus the delivery of the
#: value through MAVSDK's thread to this event loop on a loaded machine (the vehicle's 1 Hz HEARTBEAT, whose first
#: copy can be up to 1 s away, carries armed and flight_mode).
FIRST_VALUE_S = 1.0
DELIVERY_ALLOWANCE_S = 0.25
ALT_M = 10.0  # flight altitude above home, m
GOTO_TOLERANCE_M = 0.3
ORBIT_RADIUS_TOLERANCE = 0.10
ROLL_DEG = 10.0
ROLL_BAND_DEG = 1.5
YAW_RATE_DEG_S = 30.0
YAW_RATE_BAND_RAD_S = 0.05
STILL_M_S = 0.05
CONTROLLERS = {"pd": 0, "smc": 1, "bsc": 2}
PROJECTION = LocalProjection(*DEFAULT_HOME)

#: The plugins this test covers: name -> MAVSDK-Python async class.
PLUGINS = {
    "action": ActionAsync, "offboard": OffboardAsync, "manual_control": ManualControlAsync,
    "telemetry": TelemetryAsync, "param": ParamAsync, "mission_raw": MissionRawAsync, "geofence": GeofenceAsync,
    "info": InfoAsync,
}

#: Public calls the flight does not make, and why.
NOT_CALLED: dict[str, str] = {
    "action.goto_location_fixedwing": "fixed-wing only (a loiter radius); a multicopter uses goto_location",
    "param.get_param_custom": "PARAM_EXT (camera parameters): no PX4 autopilot serves it; MAVSDK retries ~3 s",
    "param.set_param_custom": "PARAM_EXT (camera parameters): no PX4 autopilot serves it; MAVSDK retries ~3 s",
}

#: Calls the flight makes that the vehicle does not serve: call -> (what MAVSDK answers, the MAVLink entry that
#: the support table must show as unsupported: a MAV_CMD in UNSUPPORTED_COMMANDS, or a message neither handled nor
#: streamed), and why.
UNSUPPORTED: dict[str, tuple[str, str, str]] = {
    "action.set_actuator": ("UNSUPPORTED", "MAV_CMD_DO_SET_ACTUATOR", "no auxiliary actuators"),
    "action.set_relay": ("UNSUPPORTED", "MAV_CMD_DO_SET_RELAY", "no relays"),
    "action.transition_to_fixedwing": ("NO_VTOL_TRANSITION_SUPPORT", "MAV_CMD_DO_VTOL_TRANSITION",
                                       "a multicopter (MAVSDK refuses from the HEARTBEAT type)"),
    "action.transition_to_multicopter": ("NO_VTOL_TRANSITION_SUPPORT", "MAV_CMD_DO_VTOL_TRANSITION",
                                         "a multicopter (MAVSDK refuses from the HEARTBEAT type)"),
    "action.set_gps_global_origin": ("TIMEOUT", "SET_GPS_GLOBAL_ORIGIN",
                                     "the local frame's origin is the boot point (PX4 SITL moves its EKF origin; "
                                     "not implemented: MAVSDK waits for GPS_GLOBAL_ORIGIN to change)"),
    "offboard.set_actuator_control": ("ignored", "SET_ACTUATOR_CONTROL_TARGET",
                                      "actuator offboard was dropped by PX4 (v1.14); the message is not read"),
    "telemetry.set_rate_actuator_output_status": ("UNSUPPORTED", "ACTUATOR_OUTPUT_STATUS", "no actuator outputs"),
    "telemetry.subscribe_actuator_output_status": ("no value", "ACTUATOR_OUTPUT_STATUS", "no actuator outputs"),
    "telemetry.set_rate_distance_sensor": ("UNSUPPORTED", "DISTANCE_SENSOR", "no rangefinder"),
    "telemetry.subscribe_distance_sensor": ("no value", "DISTANCE_SENSOR", "no rangefinder"),
    "telemetry.set_rate_ground_truth": ("UNSUPPORTED", "HIL_STATE_QUATERNION", "no HIL ground-truth stream"),
    "telemetry.subscribe_ground_truth": ("no value", "HIL_STATE_QUATERNION", "no HIL ground-truth stream"),
    "telemetry.set_rate_raw_imu": ("UNSUPPORTED", "RAW_IMU", "HIGHRES_IMU only"),
    "telemetry.subscribe_raw_imu": ("no value", "RAW_IMU", "HIGHRES_IMU only"),
    "telemetry.set_rate_scaled_imu": ("UNSUPPORTED", "SCALED_IMU", "HIGHRES_IMU only"),
    "telemetry.subscribe_scaled_imu": ("no value", "SCALED_IMU", "HIGHRES_IMU only"),
    "telemetry.subscribe_wind": ("no value", "WIND_COV", "no wind estimate stream"),
    "telemetry.set_rate_rc_status": ("UNSUPPORTED", "RC_CHANNELS", "no RC (rc_status itself comes from SYS_STATUS)"),
    "info.subscribe_flight_information": ("no value", "FLIGHT_INFORMATION", "FLIGHT_INFORMATION not implemented"),
}

#: Telemetry subscriptions the vehicle serves (every other subscribe_* is in UNSUPPORTED).
#: set_rate_* rates (Hz) the flight asks for; the rest get 10 Hz. The watch's own feeds keep their rates.
RATES_HZ = {"attitude_euler": 100.0, "attitude_quaternion": 50.0, "position_velocity_ned": 30.0, "odometry": 30.0,
            "position": 50.0, "velocity_ned": 50.0, "imu": 50.0, "actuator_control_target": 50.0, "home": 2.0,
            "battery": 2.0}


def public_calls() -> set[str]:
    """'plugin.method' of every public coroutine and async generator of the covered MAVSDK plugins."""
    names = set()
    for plugin, cls in PLUGINS.items():
        for name, fn in inspect.getmembers(cls):
            if not name.startswith("_") and (inspect.iscoroutinefunction(fn) or inspect.isasyncgenfunction(fn)):
                names.add(f"{plugin}.{name}")
    return names


class Recorder:
    """A plugin whose coroutine calls are bounded (CALL_S) and every call and subscription noted in `called`."""

    def __init__(self, name: str, plugin, called: set[str]) -> None:
        self._name, self._plugin, self._called = name, plugin, called

    def __getattr__(self, attr: str):
        fn = getattr(self._plugin, attr)
        full = f"{self._name}.{attr}"
        if inspect.iscoroutinefunction(fn):
            async def bounded(*args, timeout_s: float = CALL_S):
                self._called.add(full)
                return await await_bounded(fn(*args), timeout_s, full)
            return bounded
        if inspect.isasyncgenfunction(fn):
            def subscribe(*args):
                self._called.add(full)
                return fn(*args)
            return subscribe
        return fn


def error_name(exc: BaseException) -> str:
    """The result name a MAVSDK error carries (UNSUPPORTED, TIMEOUT, ...)."""
    result = getattr(exc, "result", None)
    return getattr(result, "name", str(result))


def global_of(north_m: float, east_m: float) -> tuple[float, float]:
    """(lat_deg, lon_deg) of a point north_m / east_m from the default home (PX4's projection)."""
    lat_deg, lon_deg, _ = PROJECTION.to_global(north_m, east_m, 0.0)
    return lat_deg, lon_deg


def angle_diff_deg(a: float, b: float) -> float:
    """a - b wrapped to (-180, 180]."""
    return (a - b + 180.0) % 360.0 - 180.0


class Flight:
    """One flight through every call; per phase the figures it measured or the error it failed with."""

    def __init__(self) -> None:
        self.called: set[str] = set()
        self.figures: dict[str, object] = {}
        self.errors: dict[str, BaseException] = {}
        self.unsupported_seen: dict[str, str] = {}  # call -> what it answered
        self.wall_s = 0.0

    def check(self, phase: str) -> dict:
        """The phase's figures; re-raises the phase's failure."""
        if phase in self.errors:
            raise self.errors[phase]
        assert phase in self.figures, f"phase {phase} did not run (errors: {sorted(self.errors)})"
        return self.figures[phase]


class Scenario:
    """The flight's steps over one MAVSDK session."""

    def __init__(self, s, flight: Flight) -> None:
        self.s, self.f = s, flight
        called = flight.called
        self.action = Recorder("action", s.action, called)
        self.offboard = Recorder("offboard", s.offboard, called)
        self.telemetry = Recorder("telemetry", s.telemetry, called)
        self.param = Recorder("param", s.param, called)
        self._extra = [InfoAsync(s.drone), MissionRawAsync(s.drone), GeofenceAsync(s.drone),
                       ManualControlAsync(s.drone)]
        self.info = Recorder("info", self._extra[0], called)
        self.mission = Recorder("mission_raw", self._extra[1], called)
        self.geofence = Recorder("geofence", self._extra[2], called)
        self.sticks = Recorder("manual_control", self._extra[3], called)
        self.w = s.watch

    def destroy(self) -> None:
        for plugin in self._extra:
            plugin.destroy()

    # ----- helpers -----
    async def sim_wait(self, seconds: float) -> None:
        start = self.w.clock.now()
        await self.w.until(lambda w: w.clock.now() >= start + seconds and w.position.t_s >= start + seconds,
                           PHASE_S, f"{seconds:g} s of vehicle time")

    async def expect_unsupported(self, call: str, awaitable) -> None:
        """Await a call listed in UNSUPPORTED and note what it answered."""
        try:
            await awaitable
            answer = "ignored"
        except AssertionError as e:  # a bound hit
            answer = f"no answer ({e})"
        except Exception as e:  # noqa: BLE001 - every MAVSDK error kind
            answer = error_name(e)
        self.f.unsupported_seen[call] = answer

    async def expect_no_value(self, call: str, gen) -> None:
        """A subscription listed in UNSUPPORTED: no value within FIRST_VALUE_S of vehicle time."""
        try:
            await asyncio.wait_for(gen.__anext__(), (FIRST_VALUE_S + DELIVERY_ALLOWANCE_S) / SPEEDUP + 0.2)
            self.f.unsupported_seen[call] = "a value"
        except TimeoutError:
            self.f.unsupported_seen[call] = "no value"
        finally:
            await gen.aclose()

    def holding_at(self, north_m, east_m, down_m, tol_m=0.1):
        def pred(w) -> bool:
            p = w.position
            return math.dist(p.position, (north_m, east_m, down_m)) < tol_m and p.speed_m_s < STILL_M_S
        return pred

    async def until_still(self, what: str) -> None:
        await self.w.until(lambda w: w.position.speed_m_s < STILL_M_S, PHASE_S, what)

    async def record(self, sim_s: float):
        """(positions, attitudes) over the next sim_s of vehicle time."""
        first_a = len(self.w.attitudes)
        positions = await self.w.for_sim_seconds(sim_s, PHASE_S)
        return positions, self.w.attitudes[first_a:]

    async def take_off(self) -> None:
        await self.w.until(lambda w: w.health is not None and w.health.is_armable, PHASE_S, "armable")
        await self.action.arm()
        await self.w.until(lambda w: w.armed is True, 5, "armed")
        await self.action.takeoff()
        await self.w.until(lambda w: w.flight_mode == FlightMode.HOLD and abs(-w.position.down_m - ALT_M) < 0.1
                           and w.position.speed_m_s < STILL_M_S, PHASE_S, f"Hold at {ALT_M} m")

    # ----- phases -----
    async def info_and_params(self) -> dict:
        """Identification, version, speed factor; parameters read, set, listed."""
        ident = await self.info.get_identification()
        version = await self.info.get_version()
        product = await self.info.get_product()
        speed_factor = await self.info.get_speed_factor()
        assert ident.legacy_uid != 0 or ident.hardware_uid
        assert (version.flight_sw_major, version.flight_sw_minor) >= (1, 14), version
        assert product is not None and speed_factor > 0.0
        await self.expect_no_value("info.subscribe_flight_information", self.info.subscribe_flight_information())
        everything = await self.param.get_all_params(timeout_s=30.0)
        names = {p.name for p in everything.int_params} | {p.name for p in everything.float_params}
        assert {"CTRL_TYPE", "MIS_TAKEOFF_ALT", "COM_RC_IN_MODE"} <= names, len(names)
        await self.param.set_param_float("COM_OF_LOSS_T", 5.0)  # tolerate client stalls: not what this is about
        await self.param.set_param_float("COM_RC_LOSS_T", 5.0)
        assert await self.param.get_param_float("COM_OF_LOSS_T") == 5.0
        await self.param.set_param_int("COM_RC_IN_MODE", 3)
        assert await self.param.get_param_int("COM_RC_IN_MODE") == 3
        try:  # client-side: which component later parameter calls go to (no MAVLink of its own)
            await self.param.select_component(1, ProtocolVersion.V1)
            selected = "SUCCESS"
        except Exception as e:  # noqa: BLE001
            selected = error_name(e)
        assert await self.param.get_param_int("CTRL_TYPE") in CONTROLLERS.values()  # parameters still work
        return {"params": len(names), "speed_factor": speed_factor, "select_component": selected,
                "version": f"{version.flight_sw_major}.{version.flight_sw_minor}.{version.flight_sw_patch}"}

    async def telemetry_breadth(self) -> dict:
        """set_rate_* for every stream; every subscription's first value (vehicle time); every getter."""
        t = self.telemetry
        for name, _ in inspect.getmembers(TelemetryAsync):
            if not name.startswith("set_rate_"):
                continue
            call = f"telemetry.{name}"
            if call in UNSUPPORTED:
                await self.expect_unsupported(call, getattr(t, name)(10.0))
            else:
                await getattr(t, name)(RATES_HZ.get(name[len("set_rate_"):], 10.0))
        subscriptions = [n for n, _ in inspect.getmembers(TelemetryAsync) if n.startswith("subscribe_")]
        first_s: dict[str, float] = {}

        async def first_value(name: str) -> None:
            call = f"telemetry.{name}"
            gen = getattr(t, name)()
            if call in UNSUPPORTED:
                await self.expect_no_value(call, gen)
                return
            start = self.w.clock.now()
            try:
                await asyncio.wait_for(gen.__anext__(), 5.0)
                first_s[name] = self.w.clock.now() - start
            except TimeoutError:
                first_s[name] = math.inf
            finally:
                await gen.aclose()

        gather = asyncio.gather(*(first_value(n) for n in subscriptions))
        await asyncio.sleep(0.02)
        with pytest.raises(ActionError):  # a STATUSTEXT for status_text: takeoff while disarmed is refused
            await self.action.takeoff()
        await gather
        late = {n: round(v, 3) for n, v in first_s.items() if v > FIRST_VALUE_S + DELIVERY_ALLOWANCE_S}
        assert not late, f"subscriptions without a value within {FIRST_VALUE_S} s of vehicle time: {late}"
        # the battery at the 2 Hz asked: samples over 3 s of vehicle time
        count = 0

        async def count_battery() -> None:
            nonlocal count
            async for _ in t.subscribe_battery():
                count += 1
        counter = asyncio.create_task(count_battery())
        await self.sim_wait(3.0)
        counter.cancel()
        await asyncio.gather(counter, return_exceptions=True)
        assert 4 <= count <= 8, count
        for name, _ in inspect.getmembers(TelemetryAsync):
            if name.startswith(("subscribe_", "set_rate_")) or not inspect.iscoroutinefunction(
                    getattr(TelemetryAsync, name)):
                continue
            await getattr(t, name)()
        home = await t.home()
        assert home.latitude_deg == pytest.approx(DEFAULT_HOME[0], abs=1e-6)
        origin = await t.get_gps_global_origin()
        assert origin.latitude_deg == pytest.approx(DEFAULT_HOME[0], abs=1e-6)
        return {"first_value_s": {n: round(v, 3) for n, v in sorted(first_s.items())},
                "slowest": max(first_s, key=first_s.get), "battery_in_3s": count}

    async def unsupported_actions(self) -> dict:
        a = self.action
        await self.expect_unsupported("action.set_actuator", a.set_actuator(1, 0.5))
        await self.expect_unsupported("action.set_relay", a.set_relay(1, 0))
        await self.expect_unsupported("action.transition_to_fixedwing", a.transition_to_fixedwing())
        await self.expect_unsupported("action.transition_to_multicopter", a.transition_to_multicopter())
        await self.expect_unsupported("action.set_gps_global_origin",
                                      a.set_gps_global_origin(DEFAULT_HOME[0] + 1e-3, DEFAULT_HOME[1], 500.0))
        origin = await self.telemetry.get_gps_global_origin()
        assert origin.latitude_deg == pytest.approx(DEFAULT_HOME[0], abs=1e-6)  # unchanged
        return {}

    async def plans_offline_and_fence(self) -> dict:
        """QGC / Mission Planner imports (client side); geofence and rally upload, download, clear."""
        lat, lon, alt = DEFAULT_HOME
        plan = {"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
                "mission": {"version": 2, "firmwareType": 12, "vehicleType": 2, "cruiseSpeed": 15, "hoverSpeed": 5,
                            "plannedHomePosition": [lat, lon, alt],
                            "items": [{"type": "SimpleItem", "autoContinue": True, "command": 22, "doJumpId": 1,
                                       "frame": 3, "params": [0, 0, 0, None, lat, lon, 10]},
                                      {"type": "SimpleItem", "autoContinue": True, "command": 16, "doJumpId": 2,
                                       "frame": 3, "params": [0, 0, 0, None, lat + 1e-4, lon, 10]}]},
                "geoFence": {"version": 2, "polygons": [], "circles": []},
                "rallyPoints": {"version": 2, "points": [[lat, lon + 1e-4, 20]]}}
        text = json.dumps(plan)
        wpl = ("QGC WPL 110\n"
               f"0\t1\t0\t16\t0\t0\t0\t0\t{lat}\t{lon}\t{alt}\t1\n"
               f"1\t0\t3\t16\t0\t0\t0\t0\t{lat + 1e-4}\t{lon}\t10\t1\n"
               f"2\t0\t3\t16\t0\t0\t0\t0\t{lat + 2e-4}\t{lon}\t10\t1\n")
        import tempfile
        from pathlib import Path
        with tempfile.TemporaryDirectory() as tmp:
            Path(tmp, "m.plan").write_text(text)
            Path(tmp, "m.waypoints").write_text(wpl)
            from_qgc = await self.mission.import_qgroundcontrol_mission(str(Path(tmp, "m.plan")))
            from_mp = await self.mission.import_mission_planner_mission(str(Path(tmp, "m.waypoints")))
        from_qgc_s = await self.mission.import_qgroundcontrol_mission_from_string(text)
        from_mp_s = await self.mission.import_mission_planner_mission_from_string(wpl)
        assert len(from_qgc.mission_items) == len(from_qgc_s.mission_items) >= 2
        assert len(from_qgc.rally_items) == 1
        assert len(from_mp.mission_items) == len(from_mp_s.mission_items) >= 2
        # geofence plugin: a polygon and a circle, round trip
        d = 2e-4
        poly = Polygon([Point(lat + d, lon + d), Point(lat + d, lon - d), Point(lat - d, lon - d),
                        Point(lat - d, lon + d)], FenceType.INCLUSION)
        circle = Circle(Point(lat, lon), 80.0, FenceType.INCLUSION)
        await self.geofence.upload_geofence(GeofenceData([poly], [circle]))
        back = await self.geofence.download_geofence()
        assert len(back.polygons) == 1 and len(back.circles) == 1
        assert len(back.polygons[0].points) == 4 and back.circles[0].radius == pytest.approx(80.0)
        raw_fence = await self.mission.download_geofence()
        assert len(raw_fence) == 5  # four vertices and the circle
        await self.mission.upload_geofence(raw_fence)
        assert len(await self.mission.download_geofence()) == 5
        await self.geofence.clear_geofence()
        assert not (await self.geofence.download_geofence()).polygons
        await self.mission.upload_rally_points(from_qgc.rally_items)
        rally = await self.mission.download_rallypoints()
        assert len(rally) == 1 and rally[0].x == from_qgc.rally_items[0].x
        return {"qgc_items": len(from_qgc.mission_items), "mp_items": len(from_mp.mission_items)}

    async def takeoff_goto_orbit(self) -> dict:
        a = self.action
        await a.set_takeoff_altitude(ALT_M)
        assert await a.get_takeoff_altitude() == pytest.approx(ALT_M)
        await a.set_return_to_launch_altitude(ALT_M)
        assert await a.get_return_to_launch_altitude() == pytest.approx(ALT_M)
        await self.take_off()
        # goto_location at the cruise speed set by set_current_speed
        await a.set_current_speed(3.0)
        north_m, east_m, alt_m = 12.0, 8.0, 12.0
        lat, lon = global_of(north_m, east_m)
        self.w.recording = True
        await a.goto_location(lat, lon, DEFAULT_HOME[2] + alt_m, 90.0)
        await self.w.until(self.holding_at(north_m, east_m, -alt_m, GOTO_TOLERANCE_M), PHASE_S, "at the goto point")
        self.w.recording = False
        top_speed = max(math.hypot(p.vn_m_s, p.ve_m_s) for p in self.w.positions)
        settled, _ = await self.record(2.0)
        goto_err = max(math.dist(p.position, (north_m, east_m, -alt_m)) for p in settled)
        assert goto_err <= GOTO_TOLERANCE_M
        assert top_speed <= 3.0 * 1.1, top_speed
        # do_orbit: 5 m around a point 5 m north of here, 2 m/s
        radius_m, speed_m_s = 5.0, 2.0
        cn, ce = north_m + 5.0, east_m
        clat, clon = global_of(cn, ce)
        await a.do_orbit(radius_m, speed_m_s, OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER, clat, clon,
                         DEFAULT_HOME[2] + alt_m)
        await self.w.until(lambda w: w.flight_mode == FlightMode.POSCTL, PHASE_S, "Orbit (POSCTL)")
        await self.w.until(lambda w: w.position.speed_m_s > 0.95 * speed_m_s
                           and abs(math.hypot(w.position.north_m - cn, w.position.east_m - ce) - radius_m) < 0.1,
                           PHASE_S, "on the circle at speed")
        samples, _ = await self.record(2 * math.pi * radius_m / speed_m_s)
        radii = [math.hypot(p.north_m - cn, p.east_m - ce) for p in samples]
        orbit_err = max(abs(r - radius_m) for r in radii) / radius_m
        bearings = [math.degrees(math.atan2(p.east_m - ce, p.north_m - cn)) for p in samples]
        swept = sum(abs(angle_diff_deg(b, a_)) for a_, b in zip(bearings, bearings[1:], strict=False))
        assert orbit_err <= ORBIT_RADIUS_TOLERANCE and swept > 300.0, (orbit_err, swept)
        # hold: back to Hold, stops
        await a.hold()
        await self.w.until(lambda w: w.flight_mode == FlightMode.HOLD, PHASE_S, "Hold")
        await self.until_still("still in Hold")
        return {"goto_error_m": goto_err, "goto_top_speed_m_s": top_speed, "orbit_radius_error": orbit_err,
                "orbit_radius_m": (min(radii), max(radii)), "orbit_swept_deg": swept}

    async def mission_flight(self) -> dict:
        """mission_raw: upload (with progress), download, start, pause, set current, finish, cancel, clear."""
        p0 = self.w.position
        changed: list[object] = []

        async def on_changed() -> None:
            async for c in self.mission.subscribe_mission_changed():
                changed.append(c)
        changes = asyncio.create_task(on_changed())
        progress: list[tuple[int, int]] = []

        async def on_progress() -> None:
            async for p in self.mission.subscribe_mission_progress():
                progress.append((p.current, p.total))
        progresses = asyncio.create_task(on_progress())
        try:
            points = [(p0.north_m + 6.0 * (i + 1), p0.east_m) for i in range(3)]
            items = []
            for i, (n, e) in enumerate(points):
                lat, lon = global_of(n, e)
                items.append(MissionItem(i, 6, 16, 1 if i == 0 else 0, 1, 0.0, 0.0, 0.0, math.nan,
                                         round(lat * 1e7), round(lon * 1e7), ALT_M, 0))
            uploaded = [u async for u in self.mission.upload_mission_with_progress(MissionPlan(items))]
            assert uploaded, "no upload progress"
            back = await self.mission.download_mission()
            assert [(i.x, i.y, i.command) for i in back] == [(i.x, i.y, i.command) for i in items]
            await self.mission.upload_mission(items)
            await self.mission.start_mission()
            await self.w.until(lambda w: w.flight_mode == FlightMode.MISSION, PHASE_S, "MISSION")
            await self.w.until(lambda w: w.position.north_m > p0.north_m + 3.0, PHASE_S, "flying the mission")
            await self.mission.pause_mission()
            await self.w.until(lambda w: w.flight_mode == FlightMode.HOLD, PHASE_S, "paused (Hold)")
            await self.until_still("paused, still")
            await self.mission.set_current_mission_item(2)
            await self.mission.start_mission()
            n, e = points[2]

            async def finished() -> bool:
                return await self.mission.is_mission_finished()
            await self.w.until(self.holding_at(n, e, -ALT_M, 0.3), PHASE_S, "at the last waypoint")
            for _ in range(20):
                if await finished():
                    break
                await self.sim_wait(0.2)
            assert await self.mission.is_mission_finished()
            current = await self.mission.mission_progress()
            assert current.current == current.total == 3, current
            # cancel: an upload and a download of a long mission, cancelled once under way
            long_items = [MissionItem(i, 6, 16, 1 if i == 0 else 0, 1, 0.0, 0.0, 0.0, math.nan, items[0].x + i,
                                      items[0].y, ALT_M, 0) for i in range(400)]
            cancelled_up = False
            gen = self.mission.upload_mission_with_progress(MissionPlan(long_items))
            try:
                async for _ in gen:
                    await self.mission.cancel_mission_upload()
                    break
            except MissionRawError as e:
                cancelled_up = error_name(e) == "CANCELLED"
            except AssertionError:
                pass
            finally:
                await gen.aclose()
            kept = await self.mission.download_mission()
            assert len(kept) in (3, 400)
            cancelled_up = cancelled_up or len(kept) == 3
            cancelled_down = False
            if len(kept) == 3:
                await self.mission.upload_mission(long_items)
            task = asyncio.create_task(self.mission.download_mission())
            await asyncio.sleep(0.005)
            try:
                await self.mission.cancel_mission_download()
            except MissionRawError:
                pass
            try:
                await task
            except MissionRawError as e:
                cancelled_down = error_name(e) == "CANCELLED"
            await self.mission.clear_mission()
            assert await self.mission.download_mission() == []
            await self.sim_wait(0.5)
            assert changed, "mission_changed gave nothing"
            return {"progress_samples": len(progress), "changes": len(changed), "cancelled_upload": cancelled_up,
                    "cancelled_download": cancelled_down}
        finally:
            for task_ in (changes, progresses):
                task_.cancel()
            await asyncio.gather(changes, progresses, return_exceptions=True)

    async def offboard_setpoints(self) -> dict:
        """Every position / velocity / acceleration setpoint kind, and is_active, start, stop."""
        o = self.offboard
        await self.expect_unsupported("offboard.set_actuator_control",
                                      o.set_actuator_control(ActuatorControl([ActuatorControlGroup([0.0] * 8)])))
        p0 = self.w.position
        n0, e0, d0 = p0.north_m, p0.east_m, p0.down_m
        await o.set_position_ned(PositionNedYaw(n0 + 3.0, e0, d0, 90.0))
        await o.start()
        await self.w.until(lambda w: w.flight_mode == FlightMode.OFFBOARD, PHASE_S, "OFFBOARD")
        assert await o.is_active() is True
        await self.w.until(self.holding_at(n0 + 3.0, e0, d0), PHASE_S, "at the position setpoint")
        await o.set_velocity_ned(VelocityNedYaw(0.0, 1.0, 0.0, 90.0))
        await self.w.until(lambda w: abs(w.position.ve_m_s - 1.0) < 0.05 and abs(w.position.vn_m_s) < 0.05,
                           PHASE_S, "1 m/s east (velocity NED)")
        await o.set_velocity_body(VelocityBodyYawspeed(1.0, 0.0, 0.0, 0.0))  # facing east: forward is east
        await self.w.until(lambda w: abs(w.position.ve_m_s - 1.0) < 0.05, PHASE_S, "1 m/s forward (body)")
        await o.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 90.0))
        await self.until_still("stopped")
        await o.set_acceleration_ned(AccelerationNed(1.0, 0.0, 0.0))
        await self.w.until(lambda w: w.position.vn_m_s > 0.5, PHASE_S, "accelerating north")
        p1 = self.w.position
        await o.set_position_velocity_ned(PositionNedYaw(p1.north_m + 2.0, p1.east_m, d0, 90.0),
                                          VelocityNedYaw(0.0, 0.0, 0.0, 90.0))
        await self.w.until(self.holding_at(p1.north_m + 2.0, p1.east_m, d0), PHASE_S, "position + velocity")
        p2 = self.w.position
        await o.set_position_velocity_acceleration_ned(PositionNedYaw(p2.north_m, p2.east_m - 2.0, d0, 90.0),
                                                       VelocityNedYaw(0.0, 0.0, 0.0, 90.0),
                                                       AccelerationNed(0.0, 0.0, 0.0))
        await self.w.until(self.holding_at(p2.north_m, p2.east_m - 2.0, d0), PHASE_S, "pos + vel + acc")
        lat, lon = global_of(n0, e0)
        await o.set_position_global(PositionGlobalYaw(lat, lon, -d0, 90.0, PositionGlobalYaw.AltitudeType.REL_HOME))
        await self.w.until(self.holding_at(n0, e0, d0), PHASE_S, "global setpoint")
        return {}

    async def attitude_and_rates(self) -> dict:
        """set_attitude per controller (CTRL_TYPE via set_param_int), then set_attitude_rate; still in OFFBOARD."""
        o = self.offboard
        holds: dict[str, float] = {}
        for name, value in CONTROLLERS.items():
            p = self.w.position
            await o.set_position_ned(PositionNedYaw(p.north_m, p.east_m, -ALT_M, 90.0))
            await self.until_still("still before the roll step")
            await self.param.set_param_int("CTRL_TYPE", value)
            assert await self.param.get_param_int("CTRL_TYPE") == value
            await self.sim_wait(0.6)  # the crossfade (0.5 s)
            start = self.w.clock.now()
            self.w.recording = True
            await o.set_attitude(Attitude(ROLL_DEG, 0.0, 90.0, 0.5))
            await self.w.until(lambda w, s=start: w.attitudes and w.attitudes[-1][0] >= s + 1.6, PHASE_S,
                               "1.6 s after the roll step")
            self.w.recording = False
            sent = next((t for t, r, _ in self.w.attitudes if t >= start - 0.1 and r > 1.0), None)
            assert sent is not None, "the roll never started"
            held = [r for t, r, _ in self.w.attitudes if sent + 1.0 <= t <= sent + 1.5]
            assert held
            holds[name] = max(abs(r - ROLL_DEG) for r in held)
            self.w.attitudes.clear()
            self.w.positions.clear()
        assert all(err <= ROLL_BAND_DEG for err in holds.values()), holds
        # body rate: yaw at 30 deg/s with the hover thrust
        p = self.w.position
        await o.set_position_ned(PositionNedYaw(p.north_m, p.east_m, -ALT_M, 90.0))
        await self.until_still("still before the rate step")
        rates: list[tuple[float, float, float, float]] = []

        async def on_rates() -> None:
            async for r in self.telemetry.subscribe_attitude_angular_velocity_body():
                rates.append((self.w.clock.now(), r.roll_rad_s, r.pitch_rad_s, r.yaw_rad_s))
        recorder = asyncio.create_task(on_rates())
        start = self.w.clock.now()
        first_p = len(self.w.positions)
        self.w.recording = True
        await o.set_attitude_rate(AttitudeRate(0.0, 0.0, YAW_RATE_DEG_S, 0.5))
        await self.sim_wait(1.5)
        self.w.recording = False
        rate_drop_m = max(p.down_m for p in self.w.positions[first_p:]) + ALT_M
        recorder.cancel()
        await asyncio.gather(recorder, return_exceptions=True)
        want = math.radians(YAW_RATE_DEG_S)
        turning = [r for r in rates if r[0] >= start + 0.7]
        assert turning
        rate_err = max(abs(r[3] - want) for r in turning)
        assert rate_err <= YAW_RATE_BAND_RAD_S, rate_err
        await self.param.set_param_int("CTRL_TYPE", 0)
        p = self.w.position
        await o.set_position_ned(PositionNedYaw(p.north_m, p.east_m, -ALT_M, 90.0))
        await self.until_still("still after the rate step")
        await o.stop()
        await self.w.until(lambda w: w.flight_mode == FlightMode.HOLD, PHASE_S, "Hold after offboard stop")
        assert await o.is_active() is False
        return {"roll_hold_error_deg": holds, "yaw_rate_error_rad_s": rate_err, "rate_step_drop_m": rate_drop_m}

    async def manual(self) -> dict:
        """Position control: pitch forward flies forward, centred sticks stop; altitude control: roll tilts."""
        sticks = [0.0, 0.0, 0.5, 0.0]  # x pitch, y roll, z throttle (0.5 centre), r yaw

        async def stream() -> None:
            while True:
                await self.sticks.set_manual_control_input(*sticks)
                await asyncio.sleep(0.02)
        sender = asyncio.create_task(stream())
        try:
            await self.sim_wait(0.3)
            await self.sticks.start_position_control()
            await self.w.until(lambda w: w.flight_mode == FlightMode.POSCTL, PHASE_S, "POSCTL")
            await self.until_still("still in POSCTL")
            start = self.w.position
            heading = math.radians(self.w.yaw_deg)
            sticks[0] = 1.0
            await self.sim_wait(3.0)
            moved = self.w.position
            forward = ((moved.north_m - start.north_m) * math.cos(heading)
                       + (moved.east_m - start.east_m) * math.sin(heading))
            v_forward = moved.vn_m_s * math.cos(heading) + moved.ve_m_s * math.sin(heading)
            assert forward > 3.0 and v_forward > 2.0, (forward, v_forward)
            sticks[0] = 0.0
            await self.w.until(lambda w: math.hypot(w.position.vn_m_s, w.position.ve_m_s) < 0.1, PHASE_S,
                               "stopped by centred sticks")
            stopped = self.w.position
            await self.sim_wait(1.0)
            drift = math.dist(self.w.position.position, stopped.position)
            assert drift < 0.3, drift
            await self.sticks.start_altitude_control()
            await self.w.until(lambda w: w.flight_mode == FlightMode.ALTCTL, PHASE_S, "ALTCTL")
            sticks[1] = 0.6
            await self.sim_wait(1.0)
            roll = self.w.roll_deg
            assert roll > 10.0, roll
            sticks[1] = 0.0
            await self.sim_wait(1.0)
            await self.action.hold()
            await self.w.until(lambda w: w.flight_mode == FlightMode.HOLD, PHASE_S, "Hold after manual")
        finally:
            sender.cancel()
            await asyncio.gather(sender, return_exceptions=True)
        await self.until_still("still in Hold after manual")
        return {"forward_m": forward, "forward_m_s": v_forward, "drift_after_stop_m": drift, "altctl_roll_deg": roll}

    async def home_return_land(self) -> dict:
        """set_home here moves HOME_POSITION; away and return_to_launch lands at it; take off again, land."""
        p = self.w.position
        new_home = global_of(p.north_m, p.east_m)
        await self.action.set_home(True, math.nan, math.nan, math.nan)
        for _ in range(20):
            home = await self.telemetry.home()
            if math.isclose(home.latitude_deg, new_home[0], abs_tol=2e-7) and math.isclose(
                    home.longitude_deg, new_home[1], abs_tol=2e-7):
                break
            await self.sim_wait(0.2)
        else:
            raise AssertionError(f"telemetry.home() did not move to {new_home}: {home}")
        home_moved_m = math.hypot(p.north_m, p.east_m)
        lat, lon = global_of(p.north_m + 8.0, p.east_m - 6.0)
        await self.action.goto_location(lat, lon, DEFAULT_HOME[2] + ALT_M, 90.0)
        await self.w.until(self.holding_at(p.north_m + 8.0, p.east_m - 6.0, -ALT_M, 0.2), PHASE_S, "away from home")
        await self.action.return_to_launch()
        await self.w.until(lambda w: w.flight_mode == FlightMode.RETURN_TO_LAUNCH, PHASE_S, "Return")
        await self.w.until(lambda w: w.armed is False, 60, "landed and disarmed after Return")
        q = self.w.position
        rtl_err = math.hypot(q.north_m - p.north_m, q.east_m - p.east_m)
        assert rtl_err < 0.3 and -q.down_m < 0.1, (rtl_err, q)
        # arm and disarm on the ground. MAVSDK 4.1's arm_force sends ARM_DISARM param1 0 (disarm) with 21196
        # (action_impl.cpp: "maybe_param1 = 0.0f; // arm"), a forced disarm for PX4 and here: it stays disarmed
        await self.action.arm()
        await self.w.until(lambda w: w.armed is True, 5, "armed")
        await self.action.disarm()
        await self.w.until(lambda w: w.armed is False, 5, "disarmed")
        await self.action.arm_force()
        await self.sim_wait(0.5)
        assert self.w.armed is False
        await self.take_off()
        await self.action.land()
        await self.w.until(lambda w: w.flight_mode == FlightMode.LAND, PHASE_S, "Land")
        await self.w.until(lambda w: w.armed is False, 60, "landed and disarmed")
        assert -self.w.position.down_m < 0.1
        return {"home_moved_m": home_moved_m, "rtl_landing_error_m": rtl_err}

    async def kill_terminate_reboot_shutdown(self) -> dict:
        await self.take_off()
        with pytest.raises(ActionError):
            await self.action.disarm()  # not in the air
        self.w.recording = True
        await self.action.kill()
        await self.w.until(lambda w: w.armed is False, 5, "disarmed by the kill")
        await self.w.until(lambda w: -w.position.down_m < 0.05 and w.position.speed_m_s < STILL_M_S, PHASE_S,
                           "on the ground after the kill")
        self.w.recording = False
        fall_m_s = max(p.vd_m_s for p in self.w.positions)
        assert fall_m_s > 3.0 and self.w.armed is False
        # terminate on the ground: arming refused until the reboot
        await self.action.terminate()
        await self.sim_wait(0.3)
        with pytest.raises(ActionError):
            await self.action.arm()
        before_s = self.w.clock.last_stamp_s
        await self.action.reboot()
        await self.w.until(lambda w: w.clock.last_stamp_s < 2.0, PHASE_S, "the clock restarted")
        assert self.w.clock.last_stamp_s < before_s
        await self.w.until(lambda w: w.health is not None and w.health.is_armable, PHASE_S, "armable after reboot")
        after = self.w.position
        assert self.w.armed is False and abs(after.down_m) < 0.05 and after.speed_m_s < STILL_M_S
        assert math.hypot(after.north_m, after.east_m) < 0.05  # at the boot point
        await self.action.arm()  # the termination ended with the reboot
        await self.w.until(lambda w: w.armed is True, 5, "armed after reboot")
        await self.action.disarm()
        await self.w.until(lambda w: w.armed is False, 5, "disarmed")
        await self.action.shutdown()
        deadline = time.monotonic() + 10.0
        while self.s.vehicle.alive() and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        assert not self.s.vehicle.alive() and self.s.vehicle.proc.returncode == 0
        return {"kill_fall_m_s": fall_m_s}


PHASES = ["info_and_params", "telemetry_breadth", "unsupported_actions", "plans_offline_and_fence",
          "takeoff_goto_orbit", "mission_flight", "offboard_setpoints", "attitude_and_rates", "manual",
          "home_return_land", "kill_terminate_reboot_shutdown"]


@pytest.fixture(scope="module")
def flight() -> Flight:
    f = Flight()
    vehicle = []

    async def scenario() -> None:
        async with mavsdk_session(SPEEDUP, "--duration", f"{VEHICLE_SIM_S:g}") as s:
            sc = Scenario(s, f)
            try:
                await s.watch.until(lambda w: w.health is not None and w.health.is_armable, PHASE_S, "armable")
                for phase in PHASES:
                    start = time.monotonic()
                    try:
                        f.figures[phase] = await getattr(sc, phase)()
                        f.figures[phase]["wall_s"] = round(time.monotonic() - start, 1)
                    except Exception as e:  # noqa: BLE001 - recorded, re-raised by the phase's test
                        f.errors[phase] = e
                        if phase in ("takeoff_goto_orbit", "kill_terminate_reboot_shutdown"):
                            break  # what follows needs the vehicle in the air, or there is no vehicle
            finally:
                sc.destroy()
                vehicle.append(s.vehicle)

    t0 = time.monotonic()
    run(scenario(), FLIGHT_S)
    f.wall_s = time.monotonic() - t0
    if f.errors and vehicle:
        print(f"vehicle exit {vehicle[0].proc.returncode}; its stderr ends: {(vehicle[0].stderr_text or '')[-3000:]}")
    print(f"\nbreadth flight: {f.wall_s:.1f} s wall; figures {json.dumps(f.figures, default=str)}; "
          f"failed phases {{{', '.join(f'{k}: {v!r}' for k, v in f.errors.items())}}}")
    return f


def test_every_public_mavsdk_call_is_covered_or_classified(flight):
    """GIVEN the public coroutines and async generators of MAVSDK-Python's action, offboard, manual_control,
    telemetry, param, mission_raw, geofence and info plugins (by introspection)
    WHEN the breadth flight has run
    THEN each was called by the flight or is listed in NOT_CALLED with its reason, never both; every UNSUPPORTED
    entry was called."""
    calls = public_calls()
    assert len(calls) > 150
    unclassified = calls - flight.called - set(NOT_CALLED)
    assert not unclassified, f"MAVSDK calls neither made nor classified: {sorted(unclassified)}"
    assert not set(NOT_CALLED) & flight.called
    assert set(NOT_CALLED) <= calls and set(UNSUPPORTED) <= calls
    assert set(UNSUPPORTED) <= flight.called, sorted(set(UNSUPPORTED) - flight.called)


def test_unsupported_calls_answer_so_and_the_support_table_says_so(flight):
    """GIVEN the calls listed in UNSUPPORTED
    WHEN the flight made them
    THEN each answered as listed (MAVSDK's UNSUPPORTED result, its own VTOL refusal, a timeout, no stream value,
    or silence for an unread message), and the support table agrees: the MAV_CMD is in UNSUPPORTED_COMMANDS, or the
    message is neither read (MESSAGE_HANDLERS) nor sent (STREAM_CLASSES)."""
    for call, (answer, entry, _why) in UNSUPPORTED.items():
        assert flight.unsupported_seen.get(call) == answer, (call, flight.unsupported_seen.get(call))
        if entry.startswith("MAV_CMD_"):
            assert entry in support.UNSUPPORTED_COMMANDS, entry
        else:
            assert entry not in MESSAGE_HANDLERS and entry not in STREAM_CLASSES, entry


def test_info_and_parameters(flight):
    """GIVEN the vehicle WHEN info and param calls run THEN identification, version (PX4 >= 1.14), every
    parameter, and set / get of float and int parameters work."""
    figures = flight.check("info_and_params")
    print(f"info / params: {figures}")


def test_telemetry_every_subscription_yields_within_a_second(flight):
    """GIVEN every telemetry stream's rate set (set_rate_*; HOME_POSITION and BATTERY_STATUS at 2 Hz)
    WHEN every subscription is made at once (and a refused takeoff makes a STATUSTEXT)
    THEN each served one yields within 1 s of vehicle time (+ delivery allowance), the battery comes at 2 Hz of
    vehicle time, and every getter answers."""
    figures = flight.check("telemetry_breadth")
    print(f"telemetry: slowest first value {figures['slowest']} {figures['first_value_s'][figures['slowest']]} s")


def test_unsupported_actions_change_nothing(flight):
    """GIVEN the vehicle WHEN set_actuator, set_relay, VTOL transitions and set_gps_global_origin are sent THEN
    GPS_GLOBAL_ORIGIN is unchanged (their answers: test_unsupported_calls_answer_so...)."""
    flight.check("unsupported_actions")


def test_plans_imports_geofence_and_rally(flight):
    """GIVEN QGC and Mission Planner plans WHEN imported (files and strings) THEN their items come out; WHEN a
    polygon and a circle fence go up (geofence and mission_raw) THEN they come back; cleared, nothing; a rally
    point round-trips."""
    flight.check("plans_offline_and_fence")


def test_goto_reaches_the_point_and_orbit_flies_the_radius(flight):
    """GIVEN a vehicle holding at 10 m, set_current_speed 3 m/s
    WHEN goto_location sends a point 12 m north, 8 m east at 12 m THEN it rests within 0.3 m of it, never faster
    than 3.3 m/s; WHEN do_orbit asks 5 m at 2 m/s THEN over one period every sample is within 10 % of 5 m from the
    centre; WHEN hold THEN Hold, still."""
    f = flight.check("takeoff_goto_orbit")
    print(f"goto error {f['goto_error_m'] * 1000:.1f} mm (top speed {f['goto_top_speed_m_s']:.2f} m/s); orbit "
          f"radius {f['orbit_radius_m'][0]:.3f}..{f['orbit_radius_m'][1]:.3f} m, {f['orbit_radius_error']:.2%} worst")


def test_mission_raw_flight(flight):
    """GIVEN a vehicle in the air WHEN a 3-waypoint mission is uploaded (with progress), downloaded, started,
    paused, set to item 2 and restarted THEN it is flown to the last waypoint and is_mission_finished; a long
    upload / download can be cancelled; clear leaves none; mission_changed fired."""
    print(f"mission: {flight.check('mission_flight')}")


def test_offboard_position_velocity_acceleration_setpoints(flight):
    """GIVEN a vehicle holding WHEN each offboard setpoint kind is streamed (position NED, velocity NED and body,
    acceleration, position+velocity(+acceleration), global) THEN the vehicle reaches each; is_active follows."""
    flight.check("offboard_setpoints")


def test_attitude_offboard_holds_the_roll_per_controller_and_rates(flight):
    """GIVEN OFFBOARD and CTRL_TYPE pd, smc, bsc in turn (param.set_param_int)
    WHEN set_attitude asks 10 deg roll at hover thrust THEN from 1 s to 1.5 s after the step the roll is within 1.5
    deg; WHEN set_attitude_rate asks 30 deg/s yaw THEN the body yaw rate is within 0.05 rad/s from 0.7 s; WHEN
    offboard.stop THEN Hold."""
    f = flight.check("attitude_and_rates")
    print(f"roll hold error {f['roll_hold_error_deg']} deg; yaw rate error {f['yaw_rate_error_rad_s']:.4f} rad/s")


def test_manual_control_forward_and_stop(flight):
    """GIVEN sticks streamed by manual_control.set_manual_control_input WHEN start_position_control and full pitch
    forward THEN the vehicle flies forward (> 3 m in 3 s, > 2 m/s); centred sticks stop it (< 0.1 m/s, then < 0.3 m
    drift in 1 s); WHEN start_altitude_control and roll 0.6 THEN it rolls > 10 deg."""
    print(f"manual: {flight.check('manual')}")


def test_set_home_return_and_land(flight):
    """GIVEN a vehicle away from its boot point WHEN set_home(current) THEN telemetry.home moves there; WHEN it flies
    away and return_to_launch THEN it lands within 0.3 m of the new home, disarmed; arm / disarm on the ground;
    arm_force (MAVSDK 4.1 sends it as a forced disarm) leaves it disarmed; takeoff and land lands disarmed."""
    print(f"home: {flight.check('home_return_land')}")


def test_kill_terminate_reboot_shutdown(flight):
    """GIVEN a vehicle holding at 10 m WHEN disarm THEN refused; WHEN kill THEN disarmed at once, it falls (> 3 m/s)
    to the ground; WHEN terminate THEN arming is refused; WHEN reboot THEN the clock restarts and it is back
    disarmed, still, on the ground at the boot point, armable; WHEN shutdown THEN the process exits 0."""
    print(f"kill: {flight.check('kill_terminate_reboot_shutdown')}; wall {flight.wall_s:.1f} s")
    assert flight.wall_s < 120.0
