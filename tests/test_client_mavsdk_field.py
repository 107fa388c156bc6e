"""The real MAVSDK against `flightstack run --profile field` (issue 11): what a MAVSDK app sees of a realistic
vehicle. Its health is all ok only once the EKF is healthy, and its raw GPS and IMU are noisy sensor readings.

The vehicle is deterministic for a seed: the sim time at which the EKF of seed SEED turns healthy is measured on
an in-process vehicle of the same seed and compared with what MAVSDK reports over the link.
"""

from __future__ import annotations

import numpy as np
import pytest

from flightstack.params import ParamStore
from flightstack.realistic import NO_AIDING_TIMEOUT_S
from flightstack.vehicle import Vehicle
from tests.support.mavsdk_session import await_bounded, mavsdk_session, run

pytestmark = pytest.mark.timeout(240)

SEED = 8
SPEEDUP = 3.0
#: The MAVSDK session's estimate of the vehicle's time (ATTITUDE stamps against the wall clock), s.
CLOCK_TOLERANCE_S = 0.3
#: How late MAVSDK's health can show a change: SYS_STATUS at the 1 Hz MAVSDK asks for, plus CLOCK_TOLERANCE_S, s.
HEALTH_PERIOD_S = 1.0 + 2 * CLOCK_TOLERANCE_S
HEALTH_FIELDS = ("is_gyrometer_calibration_ok", "is_accelerometer_calibration_ok", "is_magnetometer_calibration_ok",
                 "is_local_position_ok", "is_global_position_ok", "is_home_position_ok", "is_armable")


def ekf_healthy_at_s(seed: int) -> float:
    """Sim time (s) at which a field vehicle of this seed, standing disarmed, first has a healthy EKF and a fix."""
    v = Vehicle(ParamStore("robust"), profile="field", seed=seed)
    while not (v.estimator_healthy and v.gps_fixed):
        assert v.now_s < 60.0
        v.step(10)
    return v.now_s


def test_mavsdk_sees_health_after_the_ekf_and_noisy_raw_sensors():
    """GIVEN `flightstack run --profile field --seed 8` on MAVSDK's API link
    WHEN MAVSDK watches health, raw_gps and imu while the vehicle stands on the ground
    THEN health is all ok (health_all_ok true) only from the sim time the EKF of that seed turns healthy on (never
    before it), raw_gps positions scatter (distinct fixes, horizontal spread 0.05 .. 1 m for a vehicle that does not
    move) with the receiver's HDOP, and the IMU's gyro at rest is noise, not the state's zero; with the GPS withheld
    (SIM_GPS_BLOCK) it stays armable while the EKF dead-reckons (EKF2_NOAID_TOUT, 5 s) and not after; released, all
    ok again."""
    healthy_s = ekf_healthy_at_s(SEED)

    async def scenario():
        async with mavsdk_session(SPEEDUP, "--profile", "field", "--seed", str(SEED)) as s:
            def all_ok(w) -> bool:
                return w.health is not None and all(getattr(w.health, f) for f in HEALTH_FIELDS)

            await s.watch.until(all_ok, 60, "all health flags")
            assert await await_bounded(s.telemetry.health_all_ok(), 10.0, "health_all_ok")
            gps, imu = [], []

            async def take(gen, out, n):
                async for item in gen:
                    out.append(item)
                    if len(out) >= n:
                        return

            await await_bounded(take(s.telemetry.subscribe_raw_gps(), gps, 30), 60.0, "30 raw_gps samples")
            await await_bounded(take(s.telemetry.subscribe_imu(), imu, 100), 60.0, "100 imu samples")
            healths = list(s.watch.healths)
            # the GPS withheld: the EKF dead-reckons and is valid for NO_AIDING_TIMEOUT_S, then not armable
            await await_bounded(s.param.set_param_int("SIM_GPS_BLOCK", 1), 10.0, "set SIM_GPS_BLOCK")
            blocked_s = s.watch.clock.now()
            await s.watch.until(lambda w: w.health is not None and not w.health.is_armable, 60, "not armable")
            lost_s = s.watch.clock.now()
            await await_bounded(s.param.set_param_int("SIM_GPS_BLOCK", 0), 10.0, "clear SIM_GPS_BLOCK")
            await s.watch.until(all_ok, 60, "all health flags again")
            return healths, gps, imu, lost_s - blocked_s

    healths, gps, imu, dead_reckoned_s = run(scenario(), 200)
    print(f"GPS withheld: not armable after {dead_reckoned_s:.2f} s of vehicle time")
    assert NO_AIDING_TIMEOUT_S - 2 * CLOCK_TOLERANCE_S <= dead_reckoned_s <= NO_AIDING_TIMEOUT_S + HEALTH_PERIOD_S
    first_ok = next(t for t, h in healths if all(getattr(h, f) for f in HEALTH_FIELDS))
    print(f"EKF healthy at {healthy_s:.2f} s (in-process, seed {SEED}); MAVSDK all ok at {first_ok:.2f} s")
    assert first_ok >= healthy_s - CLOCK_TOLERANCE_S
    for t, h in healths:
        if t is not None and t < healthy_s - CLOCK_TOLERANCE_S:
            assert not all(getattr(h, f) for f in HEALTH_FIELDS), f"all ok at {t:.2f} s, before the EKF"
    lat = np.array([g.latitude_deg for g in gps])
    lon = np.array([g.longitude_deg for g in gps])
    north_m = (lat - lat.mean()) * 111_320.0
    east_m = (lon - lon.mean()) * 111_320.0 * np.cos(np.radians(lat.mean()))
    spread = max(float(north_m.std()), float(east_m.std()))
    print(f"raw_gps: {len(set(zip(lat, lon, strict=True)))} distinct of {len(gps)}, spread {spread:.3f} m, "
          f"hdop {gps[-1].hdop}")
    assert len(set(zip(lat, lon, strict=True))) > len(gps) // 2
    assert 0.05 < spread < 1.0 and abs(gps[-1].hdop - 0.7) < 1e-3
    gyro = np.array([(i.angular_velocity_frd.forward_rad_s, i.angular_velocity_frd.right_rad_s,
                      i.angular_velocity_frd.down_rad_s) for i in imu])
    print(f"imu gyro std {gyro.std(axis=0)} rad/s")
    assert np.all(gyro.std(axis=0) > 1e-3)
