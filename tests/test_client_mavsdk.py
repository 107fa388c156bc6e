"""The real MAVSDK (mavsdk 4.x, native library) against a real `flightstack run` process on loopback.

Each test starts its own vehicle (`--mavlink udpout:127.0.0.1:PORT,onboard`, sped up) and connects MAVSDK with
`udpin://127.0.0.1:PORT`, as a MAVSDK app talks to PX4 SITL's API link. Waits are event driven on MAVSDK's
telemetry and bounded in wall time; the vehicle's clock comes from its ATTITUDE timestamps, so trajectories are
generated and measured in vehicle time. Every test is written GIVEN / WHEN / THEN.
"""

from __future__ import annotations

import asyncio
import math

import numpy as np
import pytest
from mavsdk.asyncio.plugins.offboard import AccelerationNed, PositionNedYaw, VelocityNedYaw
from mavsdk.asyncio.plugins.param import ParamError, ParamResult
from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState

from flightstack.reference.helix import Helix
from flightstack.reference.layout import R_ACC, R_POS, R_VEL
from tests.support.mavsdk_session import Session, await_bounded, mavsdk_session, run

SPEEDUP = 3.0
#: SIM_GPS_FIX_T's default: the vehicle's simulated GPS fix and home, s of vehicle time after boot.
GPS_FIX_S = 3.0
#: Wall-clock bound of one MAVSDK call (a command is retried by MAVSDK for at most ~1.5 s).
CALL_S = 10.0

pytestmark = pytest.mark.timeout(90)


def enu_to_ned(v) -> tuple[float, float, float]:
    """The seed's z-up world (x east, y north, z up) to NED (x north, y east, z down)."""
    return (float(v[1]), float(v[0]), float(-v[2]))


def max_tilt_deg(attitudes) -> float:
    """Largest |roll| or |pitch| (deg) of recorded (t, roll, pitch) samples."""
    return max((max(abs(r), abs(p)) for _, r, p in attitudes), default=0.0)


async def wait_armable(s: Session) -> None:
    await s.watch.until(lambda w: w.health is not None and w.health.is_armable, 15, "health: armable")


async def take_off(s: Session, altitude_m: float) -> None:
    """Arm, take off to altitude_m (MIS_TAKEOFF_ALT) and wait for Hold there, nearly still."""
    await wait_armable(s)
    await await_bounded(s.param.set_param_float("MIS_TAKEOFF_ALT", altitude_m), CALL_S, "set MIS_TAKEOFF_ALT")
    await await_bounded(s.action.arm(), CALL_S, "arm")
    await await_bounded(s.action.takeoff(), CALL_S, "takeoff")

    def holding(w) -> bool:
        p = w.position
        return (w.flight_mode == FlightMode.HOLD and abs(-p.down_m - altitude_m) < 0.1 and p.speed_m_s < 0.05)

    await s.watch.until(holding, 30, f"Hold at {altitude_m} m after takeoff")


# ---------------------------------------------------------------------------------------------------------------


def test_health_all_ok():
    """GIVEN a vehicle on the ground just started
    WHEN MAVSDK connects and reads telemetry.health()
    THEN every health flag becomes true (gyro, accel and mag calibration, local and global position, home
    position, armable) and health_all_ok() is true: SYS_STATUS carries the sensor/pre-arm bits and
    HOME_POSITION is answered; not before the simulated GPS fix (SIM_GPS_FIX_T, 3 s of vehicle time): a health
    MAVSDK reported before it says not armable, without home."""

    async def scenario():
        async with mavsdk_session(SPEEDUP) as s:
            fields = ("is_gyrometer_calibration_ok", "is_accelerometer_calibration_ok",
                      "is_magnetometer_calibration_ok", "is_local_position_ok", "is_global_position_ok",
                      "is_home_position_ok", "is_armable")

            def all_ok(w) -> bool:
                return w.health is not None and all(getattr(w.health, f) for f in fields)

            try:
                await s.watch.until(all_ok, 15, "all health flags")
            except AssertionError:
                h = s.watch.health
                bad = [f for f in fields if h is None or not getattr(h, f)]
                raise AssertionError(f"MAVSDK health not ok: {bad} false ({h})") from None
            assert await await_bounded(s.telemetry.health_all_ok(), CALL_S, "health_all_ok")
            # the vehicle's time as MAVSDK's telemetry tells it (ATTITUDE stamps and the wall clock): +-0.3 s
            first_ok = next(t for t, h in s.watch.healths if all(getattr(h, f) for f in fields))
            assert first_ok is None or first_ok >= GPS_FIX_S - 0.3, f"all ok at {first_ok:.2f} s, before the fix"
            for t, h in s.watch.healths:
                if t is not None and t < GPS_FIX_S - 0.3:
                    assert not h.is_armable and not h.is_home_position_ok, f"at {t:.2f} s: {h}"

    run(scenario(), 60)


def test_parameters_read_and_set():
    """GIVEN a connected vehicle
    WHEN MAVSDK reads MIS_TAKEOFF_ALT as a float and SYS_AUTOSTART as an int, then sets MIS_TAKEOFF_ALT to 3.0
    THEN the reads give PX4's defaults (2.5 m; a non-zero airframe id), the set succeeds and reads back 3.0
    (also through action.get_takeoff_altitude()), and asking for MIS_TAKEOFF_ALT as an int fails with
    WRONG_TYPE: the vehicle keeps PX4's parameter types (REAL32 / INT32)."""

    async def scenario():
        async with mavsdk_session(SPEEDUP) as s:
            alt = await await_bounded(s.param.get_param_float("MIS_TAKEOFF_ALT"), CALL_S, "get MIS_TAKEOFF_ALT")
            assert alt == pytest.approx(2.5)
            autostart = await await_bounded(s.param.get_param_int("SYS_AUTOSTART"), CALL_S, "get SYS_AUTOSTART")
            assert isinstance(autostart, int) and autostart != 0
            assert autostart == 10016  # PX4 SITL's airframe id, read as an int (int32 carried bit-for-bit)

            await await_bounded(s.param.set_param_float("MIS_TAKEOFF_ALT", 3.0), CALL_S, "set MIS_TAKEOFF_ALT")
            assert await await_bounded(s.param.get_param_float("MIS_TAKEOFF_ALT"), CALL_S, "re-read") == 3.0
            assert await await_bounded(s.action.get_takeoff_altitude(), CALL_S, "takeoff altitude") == 3.0

            with pytest.raises(ParamError) as err:
                await await_bounded(s.param.get_param_int("MIS_TAKEOFF_ALT"), CALL_S, "get float as int")
            assert err.value.result == ParamResult.WRONG_TYPE

    run(scenario(), 60)


def test_arm_and_disarm_on_the_ground():
    """GIVEN a healthy vehicle on the ground
    WHEN MAVSDK arms it and then disarms it
    THEN both commands succeed and the HEARTBEAT's armed flag (telemetry.armed) follows: true, then false;
    the vehicle stays on the ground meanwhile."""

    async def scenario():
        async with mavsdk_session(SPEEDUP) as s:
            await wait_armable(s)
            assert s.watch.armed is False
            await await_bounded(s.action.arm(), CALL_S, "arm")
            await s.watch.until(lambda w: w.armed is True, 10, "armed")
            assert s.watch.landed_state == LandedState.ON_GROUND
            await await_bounded(s.action.disarm(), CALL_S, "disarm")
            await s.watch.until(lambda w: w.armed is False, 10, "disarmed")
            assert abs(s.watch.position.down_m) < 0.05

    run(scenario(), 60)


def test_takeoff_reaches_takeoff_altitude_then_holds():
    """GIVEN an armed vehicle on the ground and MIS_TAKEOFF_ALT = 3.0 m
    WHEN MAVSDK sends action.takeoff() (NAV_TAKEOFF with every parameter NaN)
    THEN the vehicle reports TAKEOFF, climbs vertically to 3.0 m (within 0.1 m, no overshoot over 0.15 m, no
    horizontal drift over 0.05 m), switches to HOLD by itself, is in the air, and holds 3.0 m (within 0.05 m,
    tilt under 5 deg) over the next 2 s of vehicle time."""

    async def scenario():
        async with mavsdk_session(SPEEDUP) as s:
            await wait_armable(s)
            await await_bounded(s.param.set_param_float("MIS_TAKEOFF_ALT", 3.0), CALL_S, "set MIS_TAKEOFF_ALT")
            await await_bounded(s.action.arm(), CALL_S, "arm")
            s.watch.modes_seen.clear()
            s.watch.recording = True
            await await_bounded(s.action.takeoff(), CALL_S, "takeoff")

            def done(w) -> bool:
                p = w.position
                return (FlightMode.TAKEOFF in w.modes_seen and w.flight_mode == FlightMode.HOLD
                        and abs(-p.down_m - 3.0) < 0.1 and p.speed_m_s < 0.05)

            await s.watch.until(done, 30, "TAKEOFF, then HOLD at 3.0 m")
            s.watch.recording = False
            track = s.watch.positions
            assert max(-p.down_m for p in track) < 3.15, "overshoot above the takeoff altitude"
            assert max(math.hypot(p.north_m, p.east_m) for p in track) < 0.05, "drifted sideways in the climb"
            await s.watch.until(lambda w: w.in_air is True, 5, "in_air")
            assert s.watch.armed is True
            s.watch.attitudes.clear()
            held = await s.watch.for_sim_seconds(2.0, 20)
            assert max(abs(-p.down_m - 3.0) for p in held) < 0.05, "did not hold the takeoff altitude"
            assert max_tilt_deg(s.watch.attitudes) < 5.0
            assert s.watch.flight_mode == FlightMode.HOLD

    run(scenario(), 60)


# Regression (was an xfail): BUG: Takeoff->Hold at the PX4 default MIS_TAKEOFF_ALT 2.5 m: HoldMode.on_activation's
#  stop_segment gets a  residual climb of ~1 mm/s, builds a 0.7 ms QuinticSegment (jerk ~1e4 m/s^3, snap ~4e7 m/s^4 at
#  t=0), and the  chunked loop (Vehicle.step(10)) Taylor-extrapolates that reference over 10 ms: thru
def test_takeoff_to_the_default_altitude_switches_to_hold_smoothly():
    """GIVEN an armed vehicle on the ground with PX4's default MIS_TAKEOFF_ALT (2.5 m)
    WHEN MAVSDK sends action.takeoff()
    THEN the vehicle climbs to 2.5 m and, when the takeoff completes and it switches to HOLD, stays there: once it
    has reached 2.4 m it never goes below 2.4 m again, and it never tilts by more than 10 deg (3 s after HOLD)."""

    async def scenario():
        async with mavsdk_session(SPEEDUP) as s:
            await wait_armable(s)
            alt = await await_bounded(s.param.get_param_float("MIS_TAKEOFF_ALT"), CALL_S, "get MIS_TAKEOFF_ALT")
            assert alt == pytest.approx(2.5)
            await await_bounded(s.action.arm(), CALL_S, "arm")
            s.watch.modes_seen.clear()
            s.watch.recording = True
            await await_bounded(s.action.takeoff(), CALL_S, "takeoff")
            await s.watch.until(lambda w: FlightMode.TAKEOFF in w.modes_seen and w.flight_mode == FlightMode.HOLD,
                                30, "TAKEOFF, then HOLD")
            after = await s.watch.for_sim_seconds(3.0, 20)
            s.watch.recording = False
            track = s.watch.positions
            first = next(i for i, p in enumerate(track) if -p.down_m >= alt - 0.1)
            lowest = min(-p.down_m for p in track[first:])
            assert after, "no samples after HOLD"
            assert lowest >= alt - 0.1, f"fell to {lowest:.2f} m after reaching the takeoff altitude"
            tilt = max_tilt_deg(s.watch.attitudes)
            assert tilt < 10.0, f"tilted {tilt:.0f} deg around the takeoff -> hold switch"

    run(scenario(), 60)


def test_hold_stops_a_climb_and_holds_position():
    """GIVEN a vehicle climbing in TAKEOFF towards MIS_TAKEOFF_ALT = 3.0 m
    WHEN MAVSDK sends action.hold() as it passes 1.0 m
    THEN the command succeeds, the vehicle reports HOLD, brakes and stops well below the takeoff altitude
    (under 2.4 m), and then holds its position: over 3 s of vehicle time it moves less than 0.05 m."""

    async def scenario():
        async with mavsdk_session(SPEEDUP) as s:
            await wait_armable(s)
            await await_bounded(s.param.set_param_float("MIS_TAKEOFF_ALT", 3.0), CALL_S, "set MIS_TAKEOFF_ALT")
            await await_bounded(s.action.arm(), CALL_S, "arm")
            await await_bounded(s.action.takeoff(), CALL_S, "takeoff")
            await s.watch.until(lambda w: -w.position.down_m > 1.0, 20, "climb through 1.0 m")
            await await_bounded(s.action.hold(), CALL_S, "hold")
            await s.watch.until(lambda w: w.flight_mode == FlightMode.HOLD and w.position.speed_m_s < 0.03, 20,
                                "HOLD and stopped")
            stopped = s.watch.position
            assert 1.0 < -stopped.down_m < 2.4, f"did not stop the climb (stopped at {-stopped.down_m:.2f} m)"
            held = await s.watch.for_sim_seconds(3.0, 20)
            assert len(held) > 30
            worst = max(math.dist(p.position, stopped.position) for p in held)
            assert worst < 0.05, f"moved {worst:.3f} m while holding"
            assert s.watch.flight_mode == FlightMode.HOLD

    run(scenario(), 60)


def test_land_touches_down_and_disarms_by_itself():
    """GIVEN a vehicle hovering in HOLD at 3.0 m
    WHEN MAVSDK sends action.land() and nothing else
    THEN the vehicle reports LAND, descends over the same point (within 0.1 m horizontally), touches down
    (in_air false, landed state ON_GROUND) and disarms by itself (COM_DISARM_LAND)."""

    async def scenario():
        async with mavsdk_session(SPEEDUP) as s:
            await take_off(s, 3.0)
            hover = s.watch.position
            s.watch.modes_seen.clear()
            s.watch.recording = True
            await await_bounded(s.action.land(), CALL_S, "land")
            await s.watch.until(lambda w: FlightMode.LAND in w.modes_seen, 10, "LAND mode")
            await s.watch.until(lambda w: w.in_air is False, 30, "in_air false")
            await s.watch.until(lambda w: w.armed is False, 20, "disarmed by itself")
            s.watch.recording = False
            assert s.watch.landed_state == LandedState.ON_GROUND
            assert abs(s.watch.position.down_m) < 0.05
            drift = max(math.hypot(p.north_m - hover.north_m, p.east_m - hover.east_m) for p in s.watch.positions)
            assert drift < 0.1, f"drifted {drift:.3f} m sideways while landing"

    run(scenario(), 60)


def test_offboard_position_flies_to_a_point_holds_it_and_stops():
    """GIVEN a vehicle hovering in HOLD at 3.0 m
    WHEN MAVSDK starts offboard with a position setpoint at the current position, then sets the position
    setpoint (N 2.0, E -1.5, D -3.5), and finally calls offboard.stop()
    THEN offboard starts (mode OFFBOARD, is_active), the vehicle flies to the point (within 0.05 m) and holds it
    over 3 s of vehicle time (every sample within 0.05 m), and stop() puts it in HOLD where it stays (0.1 m)."""

    async def scenario():
        async with mavsdk_session(SPEEDUP) as s:
            await take_off(s, 3.0)
            here = s.watch.position
            yaw = s.watch.yaw_deg
            await await_bounded(s.offboard.set_position_ned(PositionNedYaw(here.north_m, here.east_m, here.down_m,
                                                                           yaw)), CALL_S, "first setpoint")
            await await_bounded(s.offboard.start(), CALL_S, "offboard start")
            await s.watch.until(lambda w: w.flight_mode == FlightMode.OFFBOARD, 10, "OFFBOARD mode")
            assert await await_bounded(s.offboard.is_active(), CALL_S, "is_active")

            target = (2.0, -1.5, -3.5)
            await await_bounded(s.offboard.set_position_ned(PositionNedYaw(*target, yaw)), CALL_S, "setpoint")
            await s.watch.until(lambda w: math.dist(w.position.position, target) < 0.05 and
                                w.position.speed_m_s < 0.05, 30, f"arrival at {target}")
            held = await s.watch.for_sim_seconds(3.0, 20)
            assert len(held) > 30
            worst = max(math.dist(p.position, target) for p in held)
            assert worst < 0.05, f"left the offboard point by {worst:.3f} m"
            assert s.watch.flight_mode == FlightMode.OFFBOARD

            await await_bounded(s.offboard.stop(), CALL_S, "offboard stop")
            await s.watch.until(lambda w: w.flight_mode == FlightMode.HOLD, 10, "HOLD after offboard stop")
            after = await s.watch.for_sim_seconds(2.0, 20)
            worst = max(math.dist(p.position, target) for p in after)
            assert worst < 0.1, f"moved {worst:.3f} m after offboard stop"

    run(scenario(), 60)


# Regression (was an xfail): BUG: no ODOMETRY (331) on the onboard link: PX4 streams it at 30 Hz there (MAVLINK.md
#  onboard rates) and  MAVSDK's telemetry.odometry() never updates; SET_MESSAGE_INTERVAL 331 is answered UNSUPPORTED
def test_odometry_is_streamed_on_the_onboard_link():
    """GIVEN a vehicle on the ground connected over an onboard-profile link (PX4's API link)
    WHEN MAVSDK subscribes to telemetry.odometry()
    THEN samples arrive without asking (PX4 onboard default: ODOMETRY 30 Hz) with a vehicle timestamp and the
    pose of a vehicle on the ground at home (|z| < 0.1 m)."""

    async def scenario():
        async with mavsdk_session(SPEEDUP) as s:
            gen = s.telemetry.subscribe_odometry()
            try:
                odo = await asyncio.wait_for(anext(gen), 10.0)  # a hang guard: ODOMETRY is 30 Hz of vehicle time
            except TimeoutError:
                raise AssertionError("no odometry sample in 10 s of wall time (30 s of vehicle time)") from None
            finally:
                await gen.aclose()
            assert odo.time_usec > 0
            assert abs(odo.position_body.z_m) < 0.1

    run(scenario(), 60)


# ----- the key figure: a helix streamed as position + velocity + acceleration setpoints -------------------------

HELIX = Helix(radius_m=2.0, period_s=20.0, climb_m_s=0.1, z0_m=1.0, duration_s=25.0, ramp_s=5.0)
SETPOINT_HZ = 25.0  # vehicle time
SETTLE_S = 5.0
TRACK_TOLERANCE_M = 0.05


def helix_ned(t_s: float) -> tuple[tuple[float, float, float], ...]:
    """Position, velocity and acceleration of HELIX at helix time t_s, in NED."""
    r = HELIX.evaluate(t_s)
    return enu_to_ned(r[R_POS:R_POS + 3]), enu_to_ned(r[R_VEL:R_VEL + 3]), enu_to_ned(r[R_ACC:R_ACC + 3])


def test_offboard_helix_is_tracked_within_5_cm():
    """GIVEN a vehicle (tuned gains, no wind) taken off to 1 m and flown in offboard to the helix start (R, 0)
    at z0 = 1 m (NED: north 0, east 2, down -1)
    WHEN MAVSDK streams the helix R = 2 m, period 20 s, climb 0.1 m/s (started from rest with a 5 s ramp) as
    position + velocity + acceleration setpoints (set_position_velocity_acceleration_ned) at 25 Hz of vehicle
    time for 25 s of vehicle time, the helix evaluated at the vehicle's own time
    THEN after a 5 s settling period every ODOMETRY position (stamped with the vehicle's time) lies within 0.05 m
    of the helix at that vehicle time, the mode stays OFFBOARD throughout, and offboard.stop() ends in HOLD."""

    async def scenario():
        async with mavsdk_session(SPEEDUP) as s:
            w = s.watch
            await take_off(s, 1.0)
            (n0, e0, d0), _, _ = helix_ned(0.0)
            yaw = math.degrees(math.pi / 2 - HELIX.yaw_rad)  # the helix heading (ENU) as a NED yaw
            await await_bounded(s.offboard.set_position_ned(PositionNedYaw(n0, e0, d0, yaw)), CALL_S, "setpoint")
            await await_bounded(s.offboard.start(), CALL_S, "offboard start")
            await w.until(lambda w: w.flight_mode == FlightMode.OFFBOARD, 10, "OFFBOARD mode")
            await w.until(lambda w: math.dist(w.position.position, (n0, e0, d0)) < 0.01 and
                          w.position.speed_m_s < 0.02, 30, "arrival at the helix start")

            t0 = w.clock.now()
            w.modes_seen.clear()
            w.positions.clear()
            w.odometry.clear()
            w.recording = True
            sent = 0
            next_t = 0.0
            bound = int(HELIX.duration_s * SETPOINT_HZ * 2) + 10
            for _ in range(bound):  # paced by telemetry arrivals (vehicle clock), never by sleeping
                due = t0 + next_t
                await w.until(lambda w, due=due: w.clock.now() >= due, 5, "the vehicle clock to advance")
                t = w.clock.now() - t0
                if t > HELIX.duration_s:
                    break
                p, v, a = helix_ned(t)
                await await_bounded(s.offboard.set_position_velocity_acceleration_ned(
                    PositionNedYaw(*p, yaw), VelocityNedYaw(*v, yaw), AccelerationNed(*a)), CALL_S, "setpoint")
                sent += 1
                next_t += 1.0 / SETPOINT_HZ
                if next_t < t:  # fell behind: keep the phase, skip the missed slots
                    next_t = t + 1.0 / SETPOINT_HZ
            else:
                raise AssertionError("helix streaming loop did not finish")
            w.recording = False
            rate = sent / HELIX.duration_s
            assert 20.0 <= rate <= 50.0, f"streamed {rate:.1f} setpoints per vehicle second"
            assert w.modes_seen in ([], [FlightMode.OFFBOARD]), f"left OFFBOARD: {w.modes_seen}"

            # ODOMETRY carries the vehicle's own time stamp: the error is measured at the vehicle time of each
            # sample (position_velocity_ned has none, and a late callback once showed 81 mm that was not there)
            errors = np.array([math.dist((n, e, d), helix_ned(t_s - t0)[0]) for t_s, n, e, d in w.odometry
                               if SETTLE_S <= t_s - t0 <= HELIX.duration_s])
            assert errors.size > 0.8 * 30 * (HELIX.duration_s - SETTLE_S), "too few ODOMETRY samples"
            worst, rms = float(errors.max()), float(np.sqrt(np.mean(errors ** 2)))
            print(f"helix tracking over {errors.size} samples: max {worst * 1000:.1f} mm, RMS {rms * 1000:.1f} mm, "
                  f"{rate:.1f} setpoints/s (vehicle time), speedup {SPEEDUP:g}")
            if worst >= TRACK_TOLERANCE_M:  # what a failure needs to be understood: when, and the vehicle's loop
                times = [t_s - t0 for t_s, *_ in w.odometry if SETTLE_S <= t_s - t0 <= HELIX.duration_s]
                k = int(np.argmax(errors))
                counters = s.vehicle.counters()
                worst_at = f"at {times[k]:.2f} s; errors around it (mm) {np.round(errors[max(0, k - 5):k + 5] * 1000)}"
                worst_at += f"; vehicle max_loop_gap_ms {counters.get('max_loop_gap_ms')}"
            else:
                worst_at = ""
            assert worst < TRACK_TOLERANCE_M, f"helix tracking error max {worst:.3f} m (RMS {rms:.3f} m) {worst_at}"

            await await_bounded(s.offboard.stop(), CALL_S, "offboard stop")
            await w.until(lambda w: w.flight_mode == FlightMode.HOLD, 10, "HOLD after offboard stop")

    run(scenario(), 80)
