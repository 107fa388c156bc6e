"""What a realistic vehicle's telemetry carries besides the estimate (issue 11, item 3): HIGHRES_IMU, SCALED_PRESSURE
and GPS_RAW_INT are the sensors' noisy readings, ESTIMATOR_STATUS the EKF's flags and accuracies, and an estimate
that goes bad in flight (the GPS withheld by SIM_GPS_BLOCK, PX4 SITL's failure injection) lands the vehicle.

In-process vehicles stepped on sim time; the messages are built by the streams exactly as a link sends them.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack import frames
from flightstack.mavlink import dialect
from flightstack.mavlink.streams import (
    ESTIMATOR_ALL,
    ESTIMATOR_ATTITUDE,
    ESTIMATOR_POS_HORIZ_ABS,
    ESTIMATOR_POS_HORIZ_REL,
    HIGHRES_IMU_MAG,
    HIGHRES_IMU_PRESSURE,
    SENSOR_ABS_PRESSURE,
    SENSOR_GPS,
    SENSOR_MAG,
    EstimatorStatusStream,
    GpsRawIntStream,
    HighresImuStream,
    ScaledPressureStream,
    SysStatusStream,
    pressure_hpa,
    take_snapshot,
)
from flightstack.params import ParamStore
from flightstack.realistic import NO_AIDING_TIMEOUT_S
from flightstack.vehicle import Vehicle
from sitl.params import GRAVITY_M_S2
from sitl.sensors import GpsSpec, ImuSpec
from tests.test_vehicle_profiles import TICKS, align_and_arm, field_vehicle, run_for, take_off

pytestmark = pytest.mark.timeout(120)

HOME = (47.397742, 8.545594, 488.0)
PROJECTION = frames.LocalProjection(*HOME)
MAV = dialect.load().MAVLink(None, srcSystem=1, srcComponent=1)


def build(stream_cls, v: Vehicle):
    """One message of stream_cls for the vehicle now (None when the stream sends nothing)."""
    msg = stream_cls(1_000_000).build(MAV, v, take_snapshot(v, PROJECTION))
    return None if msg is None else MAV.decode(bytearray(msg.pack(MAV)))  # as a client receives it (wire rounding)


def sample(v: Vehicle, stream_cls, sim_s: float, every_ticks: int = TICKS) -> list:
    """Messages of stream_cls built after every `every_ticks` physics ticks for sim_s seconds."""
    out = []
    end = v.now_s + sim_s
    while v.now_s < end - 1e-9:
        v.step(every_ticks)
        out.append(build(stream_cls, v))
    return out


def ready_on_the_ground(seed: int = 3) -> Vehicle:
    """A field vehicle standing disarmed with a healthy EKF (default SIM_GPS_FIX_T)."""
    v = Vehicle(ParamStore("robust"), profile="field", seed=seed)
    end = 30.0
    while not (v.estimator_healthy and v.gps_fixed):
        assert v.now_s < end, "EKF not healthy in time"
        v.step(TICKS)
    return v


def test_highres_imu_is_the_imu_s_noisy_reading_not_the_state():
    """GIVEN a field vehicle standing still on the ground, aligned
    WHEN HIGHRES_IMU is sampled every 10 ms for 4 s of sim time
    THEN the gyro's spread per axis is the IMU's configured white noise per sample (within 25 %), the accelerometer
    reads -g on FRD z within 0.1 m/s^2 (at rest), the magnetometer and the barometer fields are flagged updated and
    the pressure is the ISA pressure of home's altitude within the barometer's noise; the seed profile's HIGHRES_IMU
    at rest has an exact zero gyro."""
    v = ready_on_the_ground()
    msgs = sample(v, HighresImuStream, 4.0)
    gyro = np.array([(m.xgyro, m.ygyro, m.zgyro) for m in msgs])
    accel = np.array([(m.xacc, m.yacc, m.zacc) for m in msgs])
    sigma = ImuSpec().gyro_sigma_rad_s
    spread = gyro.std(axis=0)
    print(f"gyro std {spread} rad/s (configured {sigma:.2e}); accel mean {accel.mean(axis=0)}")
    assert np.all(np.abs(spread / sigma - 1.0) < 0.25)
    assert abs(accel[:, 2].mean() + GRAVITY_M_S2) < 0.1
    assert all(m.fields_updated & HIGHRES_IMU_MAG == HIGHRES_IMU_MAG for m in msgs)
    assert all(m.fields_updated & HIGHRES_IMU_PRESSURE == HIGHRES_IMU_PRESSURE for m in msgs)
    pressures = np.array([m.abs_pressure for m in msgs])
    hpa_per_m = pressure_hpa(HOME[2]) - pressure_hpa(HOME[2] + 1.0)
    assert abs(pressures.mean() - pressure_hpa(HOME[2])) < 1.0 * hpa_per_m and pressures.std() > 0.0
    mag = np.linalg.norm([(m.xmag, m.ymag, m.zmag) for m in msgs], axis=1)
    assert np.all((mag > 0.3) & (mag < 0.7))  # gauss: the earth's field plus the sensor's errors

    seed = Vehicle(ParamStore("seed"))
    seed.step(TICKS)
    m = build(HighresImuStream, seed)
    assert (m.xgyro, m.ygyro, m.zgyro) == (0.0, 0.0, 0.0)


def test_gps_raw_int_is_the_receiver_s_late_noisy_solution():
    """GIVEN a field vehicle booted on the ground (SIM_GPS_FIX_T 3 s, the receiver's first fix)
    WHEN GPS_RAW_INT is built every 10 ms of sim time for 12 s
    THEN before the fix it says no fix; after it, a 3D fix whose positions scatter around the standing truth (spread
    0.05 .. 1 m horizontally, each within 1.5 m), change only at the receiver's 10 Hz, are stamped with their
    measurement time (the GPS latency, 110 ms, before the vehicle's time), and report the receiver's accuracies."""
    v = Vehicle(ParamStore("robust"), profile="field", seed=4)
    spec = GpsSpec()
    first = build(GpsRawIntStream, v)
    assert first.fix_type == 1 and first.lat == 0
    fixes, lags = [], []
    end = 12.0
    while v.now_s < end - 1e-9:
        v.step(TICKS)
        m = build(GpsRawIntStream, v)
        if m.fix_type == 3:
            fixes.append(m)
            lags.append(v.now_s - m.time_usec * 1e-6)
        else:
            assert v.now_s < spec.fix_after_s + spec.latency_s + 0.02, f"no fix at {v.now_s:.2f} s"
    assert fixes and v.gps_fixed
    local = np.array([PROJECTION.to_local_int(m.lat, m.lon, m.alt) for m in fixes])
    horizontal = np.linalg.norm(local[:, :2], axis=1)
    distinct = {(m.lat, m.lon, m.alt) for m in fixes}
    print(f"{len(fixes)} fixes, {len(distinct)} distinct; horizontal spread {local[:, :2].std(axis=0)} m, "
          f"max {horizontal.max():.2f} m; lag {min(lags):.3f} .. {max(lags):.3f} s")
    assert 0.05 < float(local[:, :2].std(axis=0).max()) < 1.0 and horizontal.max() < 1.5
    assert abs(len(distinct) - (end - spec.fix_after_s - spec.latency_s) * spec.rate_hz) <= 2
    assert all(spec.latency_s - 1e-6 <= lag <= spec.latency_s + 1.0 / spec.rate_hz + 1e-6 for lag in lags)
    m = fixes[-1]
    assert (m.eph, m.epv, m.h_acc, m.v_acc, m.satellites_visible) == (
        round(spec.hdop * 100), round(spec.vdop * 100), round(spec.h_acc_m * 1000), round(spec.v_acc_m * 1000),
        spec.satellites)


def test_lab_vehicle_reports_the_sensors_it_has():
    """GIVEN a lab vehicle (motion capture and an IMU: no magnetometer, barometer or GPS)
    WHEN SYS_STATUS, HIGHRES_IMU and SCALED_PRESSURE are built
    THEN SYS_STATUS does not list a magnetometer, barometer or GPS as present, HIGHRES_IMU flags only the IMU's
    fields, and SCALED_PRESSURE is not sent."""
    v = Vehicle(ParamStore("robust"), profile="lab", seed=2)
    v.step(TICKS)
    status = build(SysStatusStream, v)
    assert not status.onboard_control_sensors_present & (SENSOR_MAG | SENSOR_ABS_PRESSURE | SENSOR_GPS)
    assert not build(HighresImuStream, v).fields_updated & (HIGHRES_IMU_MAG | HIGHRES_IMU_PRESSURE)
    assert build(ScaledPressureStream, v) is None


def test_estimator_status_follows_the_ekf():
    """GIVEN a field vehicle at boot and the seed profile's vehicle
    WHEN ESTIMATOR_STATUS is built at boot and once the EKF is healthy
    THEN at boot no position solution is flagged (never aided); once healthy attitude, relative and absolute
    horizontal position are, with the filter's own horizontal accuracy (0 < eph < 5 m); the seed profile reports
    every solution valid with zero accuracies."""
    v = Vehicle(ParamStore("robust"), profile="field", seed=5)
    v.step(TICKS)
    boot = build(EstimatorStatusStream, v)
    assert not boot.flags & (ESTIMATOR_POS_HORIZ_REL | ESTIMATOR_POS_HORIZ_ABS)
    while not v.estimator_healthy:
        assert v.now_s < 30.0
        v.step(TICKS)
    good = build(EstimatorStatusStream, v)
    want = ESTIMATOR_ATTITUDE | ESTIMATOR_POS_HORIZ_REL | ESTIMATOR_POS_HORIZ_ABS
    assert good.flags & want == want and 0.0 < good.pos_horiz_accuracy < 5.0
    seed = Vehicle(ParamStore("seed"))
    seed.step(TICKS)
    m = build(EstimatorStatusStream, seed)
    assert m.flags == ESTIMATOR_ALL and m.pos_horiz_accuracy == 0.0


def test_gps_withheld_in_flight_invalidates_the_estimate_and_the_failsafe_lands():
    """GIVEN a field vehicle holding in the air after its takeoff
    WHEN SIM_GPS_BLOCK is set (the receiver's data withheld)
    THEN GPS_RAW_INT says no fix and SYS_STATUS's GPS health clears at once; after EKF2_NOAID_TOUT (5 s) of dead
    reckoning the estimate is invalid, the failsafe switches to Land (STATUSTEXT "Position estimate invalid")
    COM_POS_FS_DELAY (1 s) after that, and the vehicle comes down and disarms on the ground; clearing the block makes
    the estimate valid again."""
    v = field_vehicle(seed=6)
    align_and_arm(v)
    take_off(v)
    run_for(v, 2.0)
    assert v.mode.name == "AUTO.LOITER" and v.estimator_healthy
    blocked_at = v.now_s
    v.params.set("SIM_GPS_BLOCK", 1)
    v.step(TICKS)
    assert build(GpsRawIntStream, v).fix_type == 1
    assert not build(SysStatusStream, v).onboard_control_sensors_health & SENSOR_GPS
    while v.estimator_healthy:
        assert v.now_s - blocked_at < NO_AIDING_TIMEOUT_S + 1.0, "the estimate stayed valid without GPS"
        v.step(TICKS)
    invalid_at = v.now_s
    delay_s = v.param("COM_POS_FS_DELAY")
    while v.mode.name != "AUTO.LAND":
        assert v.now_s - invalid_at < delay_s + 0.1, f"no failsafe: {v.mode.name}"
        v.step(TICKS)
    assert v.now_s - invalid_at >= delay_s - 0.02
    print(f"estimate invalid {invalid_at - blocked_at:.2f} s after the block; Land at {v.now_s - blocked_at:.2f} s")
    assert invalid_at - blocked_at >= NO_AIDING_TIMEOUT_S - 0.2
    assert any("Position estimate invalid" in s.text for s in v.statustexts)
    while v.armed:
        assert v.now_s - invalid_at < 30.0, "did not land"
        v.step(TICKS)
    assert v.truth_x[2] < 0.05
    v.params.set("SIM_GPS_BLOCK", 0)
    end = v.now_s + 5.0
    while not v.estimator_healthy:
        assert v.now_s < end, "the estimate did not recover with GPS back"
        v.step(TICKS)
    assert math.isfinite(v.state_x[0])


def test_regression_an_estimate_just_valid_does_not_flicker_into_the_failsafe():
    """Regression (the warm-up's mission, armed at the first healthy estimate, was landed by the estimate-loss
    failsafe 0.2 s later: the yaw sigma sat at the EKF's 0.05 rad threshold and the flag flickered).
    GIVEN field vehicles of several seeds armed at the first moment the EKF is healthy (default SIM_GPS_FIX_T)
    WHEN they take off and hold for 8 s of sim time
    THEN the estimate stays valid throughout and no failsafe switches mode."""
    for seed in (1, 2, 3):
        v = ready_on_the_ground(seed)
        assert v.arm() is None
        assert v.set_mode("AUTO.TAKEOFF") is None
        end = v.now_s + 8.0
        while v.now_s < end:
            v.step(TICKS)
            assert v.estimator_healthy, f"seed {seed}: estimate invalid at {v.now_s:.2f} s"
        assert v.mode.name in ("AUTO.TAKEOFF", "AUTO.LOITER") and v.armed
        assert not any("Position estimate invalid" in s.text for s in v.statustexts)
