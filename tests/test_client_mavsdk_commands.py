"""Issue 15 with the real MAVSDK (mavsdk 4.x) against a real `flightstack run` process on loopback: goto_location,
do_orbit, set_home + Return, kill in flight, reboot, and offboard global position setpoints.

Each test starts its own vehicle through `tests.support.mavsdk_session` (one onboard link, sped up) and waits on
MAVSDK's telemetry, bounded in wall time; figures are measured on MAVSDK's local NED positions in vehicle time.
Global targets are built from the vehicle's default home with flightstack.frames.LocalProjection (PX4's
projection), so a target `north_m` / `east_m` from home is the NED point MAVSDK's position telemetry must reach.
"""

from __future__ import annotations

import math

import pytest
from mavsdk.asyncio.plugins.action import ActionError, OrbitYawBehavior
from mavsdk.asyncio.plugins.offboard import PositionGlobalYaw
from mavsdk.asyncio.plugins.telemetry import FlightMode

from flightstack.app import DEFAULT_HOME
from flightstack.frames import LocalProjection
from tests.support.mavsdk_session import Session, await_bounded, mavsdk_session, run

#: Vehicle speedup of these tests (MAVSDK's command timeouts are wall time; 10x leaves them ample margin).
SPEEDUP = 10.0
#: Wall-clock bound of one MAVSDK call (a command is retried by MAVSDK for at most ~1.5 s).
CALL_S = 10.0
#: Takeoff altitude of the flights (m above home; MIS_TAKEOFF_ALT).
TAKEOFF_ALT_M = 5.0
#: goto_location must end this close to its target (m, 3-D), the issue's figure.
GOTO_TOLERANCE_M = 0.3
#: An orbit's measured radius may differ from the commanded one by this fraction, the issue's figure.
ORBIT_RADIUS_TOLERANCE = 0.10
#: Standing still: slower than this (m/s).
STILL_M_S = 0.05
#: Wall-clock bound of a wait for a flight phase (s).
PHASE_S = 30.0

#: Reads of the cached home after set_home (one per 0.2 s of vehicle time; HOME_POSITION goes out at once).
HOME_POLLS = 20

PROJECTION = LocalProjection(*DEFAULT_HOME)
pytestmark = pytest.mark.timeout(120)


def global_of(north_m: float, east_m: float) -> tuple[float, float]:
    """(lat_deg, lon_deg) of a point north_m / east_m (m) from the default home."""
    lat_deg, lon_deg, _ = PROJECTION.to_global(north_m, east_m, 0.0)
    return lat_deg, lon_deg


def distance_m(sample, north_m: float, east_m: float, down_m: float) -> float:
    """3-D distance (m) of a position sample from a NED point."""
    return math.dist(sample.position, (north_m, east_m, down_m))


async def take_off(s: Session, altitude_m: float = TAKEOFF_ALT_M) -> None:
    """Wait for armable, arm, take off to altitude_m (m above home) and wait for Hold there, nearly still."""
    await s.watch.until(lambda w: w.health is not None and w.health.is_armable, 15, "health: armable")
    await await_bounded(s.param.set_param_float("MIS_TAKEOFF_ALT", altitude_m), CALL_S, "set MIS_TAKEOFF_ALT")
    await await_bounded(s.action.arm(), CALL_S, "arm")
    await await_bounded(s.action.takeoff(), CALL_S, "takeoff")

    def holding(w) -> bool:
        p = w.position
        return w.flight_mode == FlightMode.HOLD and abs(-p.down_m - altitude_m) < 0.1 and p.speed_m_s < STILL_M_S

    await s.watch.until(holding, PHASE_S, f"Hold at {altitude_m} m after takeoff")


def test_goto_location_reaches_the_point_and_holds():
    """GIVEN a vehicle holding at 5 m
    WHEN MAVSDK's action.goto_location sends a point 15 m north, 10 m east, 8 m above home (AMSL altitude, yaw 90
    deg; MAVSDK: DO_REPOSITION by COMMAND_INT in a global frame with CHANGE_MODE)
    THEN it succeeds (was UNSUPPORTED), the vehicle flies there in Hold and comes to rest within 0.3 m of it."""
    north_m, east_m, alt_m = 15.0, 10.0, 8.0

    async def scenario():
        async with mavsdk_session(SPEEDUP) as s:
            await take_off(s)
            lat, lon = global_of(north_m, east_m)
            await await_bounded(s.action.goto_location(lat, lon, DEFAULT_HOME[2] + alt_m, 90.0), CALL_S, "goto")

            def arrived(w) -> bool:
                p = w.position
                return distance_m(p, north_m, east_m, -alt_m) < GOTO_TOLERANCE_M and p.speed_m_s < STILL_M_S

            await s.watch.until(arrived, PHASE_S, "at the goto point, still")
            settled = await s.watch.for_sim_seconds(2.0, PHASE_S)
            error_m = max(distance_m(p, north_m, east_m, -alt_m) for p in settled)
            print(f"goto_location: error at rest {error_m * 1000:.1f} mm")
            assert error_m < GOTO_TOLERANCE_M
            assert s.watch.flight_mode == FlightMode.HOLD
            assert s.watch.yaw_deg == pytest.approx(90.0, abs=2.0)

    run(scenario(), 100)


def test_do_orbit_flies_a_circle_of_the_radius_around_the_centre():
    """GIVEN a vehicle holding at 5 m
    WHEN MAVSDK's action.do_orbit asks for radius 6 m, 2 m/s, front to centre, around a point 6 m north of the
    vehicle at 7 m above home
    THEN it succeeds (was UNSUPPORTED), HEARTBEAT leaves Hold (PX4's Orbit: POSCTL / POSCTL_ORBIT, which MAVSDK
    shows as POSCTL), and over one full period on the circle every sample is within 10 % of 6 m from the centre
    at 7 m, moving at about 2 m/s, with the nose towards the centre."""
    radius_m, speed_m_s, centre_north_m, alt_m = 6.0, 2.0, 6.0, 7.0
    period_s = 2 * math.pi * radius_m / speed_m_s

    async def scenario():
        async with mavsdk_session(SPEEDUP) as s:
            await take_off(s)
            lat, lon = global_of(centre_north_m, 0.0)
            await await_bounded(s.action.do_orbit(radius_m, speed_m_s, OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER,
                                                  lat, lon, DEFAULT_HOME[2] + alt_m), CALL_S, "do_orbit")
            await s.watch.until(lambda w: w.flight_mode == FlightMode.POSCTL, PHASE_S, "Orbit (POSCTL) mode")
            await s.watch.until(lambda w: abs(-w.position.down_m - alt_m) < 0.05 and w.position.speed_m_s > 0.95
                                * speed_m_s, PHASE_S, "on the circle at full speed")
            samples = await s.watch.for_sim_seconds(period_s, PHASE_S)
            radii = [math.hypot(p.north_m - centre_north_m, p.east_m) for p in samples]
            worst = max(abs(r - radius_m) for r in radii) / radius_m
            print(f"do_orbit: radius {min(radii):.3f}..{max(radii):.3f} m for {radius_m} m ({worst:.2%} worst), "
                  f"{len(samples)} samples")
            assert len(samples) > 10
            assert worst < ORBIT_RADIUS_TOLERANCE
            assert all(abs(-p.down_m - alt_m) < 0.2 for p in samples)
            assert all(abs(p.speed_m_s - speed_m_s) < 0.2 * speed_m_s for p in samples)
            # it went all the way round: the bearing from the centre covered more than 300 deg
            bearings = [math.degrees(math.atan2(p.east_m, p.north_m - centre_north_m)) for p in samples]
            swept = sum(abs((b - a + 180.0) % 360.0 - 180.0) for a, b in zip(bearings, bearings[1:], strict=False))
            assert swept > 300.0
            last = samples[-1]
            to_centre = math.degrees(math.atan2(-last.east_m, centre_north_m - last.north_m))
            assert abs((s.watch.yaw_deg - to_centre + 180.0) % 360.0 - 180.0) < 10.0

    run(scenario(), 100)


def test_set_home_moves_home_and_return_goes_there():
    """GIVEN a vehicle flown 12 m north, 4 m east of where it booted, then holding
    WHEN MAVSDK's action.set_home(use_current_location=True) is sent, the vehicle flies back over the boot point
    and is told to return
    THEN set_home succeeds, telemetry.home() (HOME_POSITION) moves to the new point, and Return lands the vehicle
    there (within 0.3 m horizontally), not at the boot point."""
    north_m, east_m = 12.0, 4.0

    async def scenario():
        async with mavsdk_session(SPEEDUP) as s:
            await take_off(s)
            lat, lon = global_of(north_m, east_m)
            await await_bounded(s.action.goto_location(lat, lon, DEFAULT_HOME[2] + TAKEOFF_ALT_M, 0.0), CALL_S,
                                "goto")
            await s.watch.until(lambda w: distance_m(w.position, north_m, east_m, -TAKEOFF_ALT_M) < 0.1
                                and w.position.speed_m_s < STILL_M_S, PHASE_S, "at the new home")
            await await_bounded(s.action.set_home(True, math.nan, math.nan, math.nan), CALL_S, "set_home")

            async def home_moved() -> bool:
                home = await await_bounded(s.telemetry.home(), CALL_S, "home")
                return math.isclose(home.latitude_deg, lat, abs_tol=2e-7) and math.isclose(home.longitude_deg, lon,
                                                                                            abs_tol=2e-7)
            for _ in range(HOME_POLLS):  # MAVSDK caches home: read it once per 0.2 s of vehicle time
                if await home_moved():
                    break
                await s.watch.for_sim_seconds(0.2, PHASE_S)
            else:
                raise AssertionError("telemetry.home() did not move to the new home")
            home_lat, home_lon = global_of(0.0, 0.0)
            await await_bounded(s.action.goto_location(home_lat, home_lon, DEFAULT_HOME[2] + TAKEOFF_ALT_M, 0.0),
                                CALL_S, "goto the boot point")
            await s.watch.until(lambda w: distance_m(w.position, 0.0, 0.0, -TAKEOFF_ALT_M) < 0.2, PHASE_S,
                                "over the boot point")
            await await_bounded(s.param.set_param_float("RTL_RETURN_ALT", TAKEOFF_ALT_M), CALL_S, "RTL_RETURN_ALT")
            await await_bounded(s.action.return_to_launch(), CALL_S, "return")
            await s.watch.until(lambda w: w.armed is False, 60, "landed and disarmed after Return")
            p = s.watch.position
            print(f"set_home: Return landed {math.hypot(p.north_m - north_m, p.east_m - east_m) * 1000:.1f} mm "
                  "from the new home")
            assert math.hypot(p.north_m - north_m, p.east_m - east_m) < 0.3
            assert -p.down_m < 0.1

    run(scenario(), 110)


def test_kill_in_flight_stops_the_motors_and_the_vehicle_falls():
    """GIVEN a vehicle holding at 5 m
    WHEN MAVSDK's action.kill (ARM_DISARM param1 0, param2 21196) is sent, and before that a plain disarm
    THEN the plain disarm is refused (not landed), the kill succeeds: armed goes false at once and the vehicle
    falls to the ground (faster than any landing: > 3 m/s down) and lies there, disarmed."""

    async def scenario():
        async with mavsdk_session(SPEEDUP) as s:
            await take_off(s)
            with pytest.raises(ActionError):
                await await_bounded(s.action.disarm(), CALL_S, "disarm in flight")
            assert s.watch.armed is True
            s.watch.recording = True
            await await_bounded(s.action.kill(), CALL_S, "kill")
            await s.watch.until(lambda w: w.armed is False, 5, "disarmed by the kill")
            await s.watch.until(lambda w: -w.position.down_m < 0.05 and w.position.speed_m_s < STILL_M_S, PHASE_S,
                                "on the ground, still")
            s.watch.recording = False
            fastest_down_m_s = max(p.vd_m_s for p in s.watch.positions)
            print(f"kill: fastest descent {fastest_down_m_s:.2f} m/s")
            assert fastest_down_m_s > 3.0
            assert s.watch.armed is False

    run(scenario(), 100)


def test_reboot_restarts_the_vehicle_and_keeps_its_parameters():
    """GIVEN a vehicle on the ground with MIS_TAKEOFF_ALT set to 4.5, armed
    WHEN MAVSDK's action.reboot is sent while armed, then after disarming again
    THEN the first is refused (PX4: not while armed); the second succeeds, the process keeps running and MAVSDK
    stays connected: the vehicle's clock starts again from 0 (ATTITUDE time stamps), it is not armable until its
    GPS fix again, then armable, and MIS_TAKEOFF_ALT is still 4.5 (PX4 SITL keeps its parameters)."""

    async def scenario():
        async with mavsdk_session(SPEEDUP) as s:
            await s.watch.until(lambda w: w.health is not None and w.health.is_armable, 15, "armable")
            await await_bounded(s.param.set_param_float("MIS_TAKEOFF_ALT", 4.5), CALL_S, "set MIS_TAKEOFF_ALT")
            await await_bounded(s.action.arm(), CALL_S, "arm")
            with pytest.raises(ActionError):
                await await_bounded(s.action.reboot(), CALL_S, "reboot while armed")
            await await_bounded(s.action.disarm(), CALL_S, "disarm")
            await s.watch.until(lambda w: w.armed is False, 5, "disarmed")
            await s.watch.until(lambda w: w.clock.last_stamp_s > 5.0, PHASE_S, "vehicle time past 5 s")
            before_s = s.watch.clock.last_stamp_s
            await await_bounded(s.action.reboot(), CALL_S, "reboot")
            await s.watch.until(lambda w: w.clock.last_stamp_s < 2.0, PHASE_S, "the clock restarted")
            assert s.watch.clock.last_stamp_s < before_s
            await s.watch.until(lambda w: w.health is not None and not w.health.is_armable, PHASE_S,
                                "not armable before the new GPS fix")
            await s.watch.until(lambda w: w.health is not None and w.health.is_armable, PHASE_S, "armable again")
            assert await await_bounded(s.param.get_param_float("MIS_TAKEOFF_ALT"), CALL_S, "re-read") == 4.5
            assert s.vehicle.alive()

    run(scenario(), 100)


def test_offboard_global_position_setpoint_is_flown():
    """GIVEN a vehicle holding at 5 m
    WHEN MAVSDK streams offboard.set_position_global (SET_POSITION_TARGET_GLOBAL_INT) for a point 8 m south, 6 m
    west, 6 m above home (REL_HOME), starts offboard, then the same point at 9 m AMSL-referenced
    THEN offboard starts (HEARTBEAT OFFBOARD) and the vehicle comes to rest within 0.1 m of each target."""
    north_m, east_m = -8.0, -6.0

    async def scenario():
        async with mavsdk_session(SPEEDUP) as s:
            await take_off(s)
            lat, lon = global_of(north_m, east_m)
            rel = PositionGlobalYaw(lat, lon, 6.0, 0.0, PositionGlobalYaw.AltitudeType.REL_HOME)
            await await_bounded(s.offboard.set_position_global(rel), CALL_S, "set_position_global")
            await await_bounded(s.offboard.start(), CALL_S, "offboard start")
            await s.watch.until(lambda w: w.flight_mode == FlightMode.OFFBOARD, 10, "OFFBOARD")
            await s.watch.until(lambda w: distance_m(w.position, north_m, east_m, -6.0) < 0.1
                                and w.position.speed_m_s < STILL_M_S, PHASE_S, "at the relative-altitude target")
            amsl = PositionGlobalYaw(lat, lon, DEFAULT_HOME[2] + 9.0, 0.0, PositionGlobalYaw.AltitudeType.AMSL)
            await await_bounded(s.offboard.set_position_global(amsl), CALL_S, "set_position_global AMSL")
            await s.watch.until(lambda w: distance_m(w.position, north_m, east_m, -9.0) < 0.1
                                and w.position.speed_m_s < STILL_M_S, PHASE_S, "at the AMSL target")
            await await_bounded(s.offboard.stop(), CALL_S, "offboard stop")

    run(scenario(), 100)
