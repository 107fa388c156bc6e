"""Telemetry streams: one small class per MAVLink message, rates in one table per link profile.

The base class owns the interval and the schedule (sim time, microseconds); a stream only fills its one
message from a `Snapshot` of the vehicle that is already in MAVLink's frames (NED, FRD, WGS-84).
"""

from __future__ import annotations

import math
from functools import cached_property

import numpy as np

from flightstack import frames
from flightstack.control.common import tilt_from_acceleration
from flightstack.reference.layout import R_ACC, R_POS, R_VEL, R_YAW, R_YAW_RATE
from flightstack.vehicle import Vehicle
from sitl.dynamics import O_OMEGA, X_QUAT
from sitl.params import GRAVITY_M_S2
from sitl.rotation import euler_zxy_to_quat

# MAV_SYS_STATUS_SENSOR bits
SENSOR_GYRO = 1 << 0
SENSOR_ACCEL = 1 << 1
SENSOR_MAG = 1 << 2
SENSOR_ABS_PRESSURE = 1 << 3
SENSOR_GPS = 1 << 5
SENSOR_ANGULAR_RATE_CONTROL = 1 << 10
SENSOR_ATTITUDE_STABILIZATION = 1 << 11
SENSOR_YAW_POSITION = 1 << 12
SENSOR_Z_ALTITUDE_CONTROL = 1 << 13
SENSOR_XY_POSITION_CONTROL = 1 << 14
SENSOR_MOTOR_OUTPUTS = 1 << 15
SENSOR_GEOFENCE = 1 << 20
SENSOR_AHRS = 1 << 21
SENSOR_BATTERY = 1 << 25
SENSOR_PREARM_CHECK = 1 << 28
SENSORS = (SENSOR_GYRO | SENSOR_ACCEL | SENSOR_MAG | SENSOR_ABS_PRESSURE | SENSOR_GPS | SENSOR_ANGULAR_RATE_CONTROL
           | SENSOR_ATTITUDE_STABILIZATION | SENSOR_YAW_POSITION | SENSOR_Z_ALTITUDE_CONTROL
           | SENSOR_XY_POSITION_CONTROL | SENSOR_MOTOR_OUTPUTS | SENSOR_GEOFENCE | SENSOR_AHRS | SENSOR_BATTERY
           | SENSOR_PREARM_CHECK)

#: Earth magnetic field used for HIGHRES_IMU, gauss, NED (roughly Zurich).
MAG_NED_GAUSS = np.array([0.21, 0.01, 0.42])
SEA_LEVEL_HPA = 1013.25


class Snapshot:
    """The vehicle at one instant in MAVLink's frames; each quantity is computed on first use (per I/O tick)."""

    def __init__(self, vehicle: Vehicle, projection: frames.LocalProjection) -> None:
        self.vehicle = vehicle
        self.projection = projection
        self.time_us = vehicle.quad.clock.time_us
        self.time_boot_ms = self.time_us // 1000
        self.home = projection.home_int
        self.thrust_n = float(vehicle.command[0])
        self.thrust_max_n = vehicle.plant.thrust_max_n

    @cached_property
    def position_ned_m(self) -> list[float]:
        """Local position, NED, m."""
        return frames.enu_to_ned(self.vehicle.position_m).tolist()

    @cached_property
    def velocity_ned_m_s(self) -> list[float]:
        """Velocity, NED, m/s."""
        return frames.enu_to_ned(self.vehicle.velocity_m_s).tolist()

    @cached_property
    def quat_ned_frd(self) -> list[float]:
        """Attitude quaternion (w, x, y, z), FRD body to NED."""
        return frames.quat_enu_flu_to_ned_frd(self.vehicle.quad.x[X_QUAT:X_QUAT + 4]).tolist()

    @cached_property
    def euler_ned_rad(self) -> tuple[float, float, float]:
        """Roll, pitch, yaw (ZYX, NED), rad."""
        return frames.euler_ned_from_quat(np.asarray(self.quat_ned_frd))

    @property
    def roll_rad(self) -> float:
        return self.euler_ned_rad[0]

    @property
    def pitch_rad(self) -> float:
        return self.euler_ned_rad[1]

    @property
    def yaw_rad(self) -> float:
        return self.euler_ned_rad[2]

    @cached_property
    def rates_frd_rad_s(self) -> list[float]:
        """Body rates, FRD, rad/s."""
        return frames.flu_to_frd(self.vehicle.obs[O_OMEGA:O_OMEGA + 3]).tolist()

    @cached_property
    def global_int(self) -> tuple[int, int, int]:
        """(lat_e7, lon_e7, alt_mm AMSL) through the home projection."""
        north, east, down = self.position_ned_m
        return self.projection.to_global_int(north, east, down)

    @property
    def lat_e7(self) -> int:
        return self.global_int[0]

    @property
    def lon_e7(self) -> int:
        return self.global_int[1]

    @property
    def alt_amsl_mm(self) -> int:
        return self.global_int[2]

    @cached_property
    def ref_position_ned_m(self) -> list[float]:
        """The reference position the inner loop tracks, NED, m."""
        return frames.enu_to_ned(self.vehicle.ref[R_POS:R_POS + 3]).tolist()

    @cached_property
    def ref_velocity_ned_m_s(self) -> list[float]:
        return frames.enu_to_ned(self.vehicle.ref[R_VEL:R_VEL + 3]).tolist()

    @cached_property
    def ref_accel_ned_m_s2(self) -> list[float]:
        return frames.enu_to_ned(self.vehicle.ref[R_ACC:R_ACC + 3]).tolist()

    @cached_property
    def ref_yaw_ned_rad(self) -> float:
        return float(frames.yaw_enu_to_ned(float(self.vehicle.ref[R_YAW])))

    @property
    def ref_yaw_rate_ned_rad_s(self) -> float:
        return -float(self.vehicle.ref[R_YAW_RATE])

    @cached_property
    def target_quat_ned_frd(self) -> list[float]:
        """Attitude that points the thrust along the reference acceleration, (w, x, y, z) FRD to NED."""
        ref = self.vehicle.ref
        yaw = float(ref[R_YAW])
        phi_c, theta_c = tilt_from_acceleration(float(ref[R_ACC]), float(ref[R_ACC + 1]), float(ref[R_ACC + 2]), yaw,
                                                GRAVITY_M_S2, True)
        return frames.quat_enu_flu_to_ned_frd(np.array(euler_zxy_to_quat(phi_c, theta_c, yaw))).tolist()

    @cached_property
    def torque_frd_n_m(self) -> list[float]:
        """The inner loop's body torques, FRD, N m."""
        return frames.flu_to_frd(self.vehicle.command[1:4]).tolist()

    @cached_property
    def specific_force_frd_m_s2(self) -> np.ndarray:
        """What an accelerometer measures (thrust / m along the body axis; the ground's push at rest), FRD."""
        v = self.vehicle
        f_body = np.array([0.0, 0.0, v.command[0] / v.plant.mass_kg])
        if v.on_ground and v.command[0] < v.plant.hover_thrust_n:
            f_body = np.array([0.0, 0.0, GRAVITY_M_S2])
        return frames.flu_to_frd(f_body)


def take_snapshot(vehicle: Vehicle, projection: frames.LocalProjection) -> Snapshot:
    """The vehicle in MAVLink frames at this instant (lazy)."""
    return Snapshot(vehicle, projection)


class Stream:
    """One periodic message. Subclasses set `message` and implement `build`."""

    message = ""

    def __init__(self, interval_us: int) -> None:
        self.interval_us = int(interval_us)
        self.next_us = 0

    def set_interval(self, interval_us: int, now_us: int) -> None:
        """Change the interval (0 or less: off)."""
        self.interval_us = int(interval_us)
        self.next_us = now_us

    def due(self, now_us: int) -> bool:
        """True (and rescheduled) when the stream should send at now_us."""
        if self.interval_us <= 0 or now_us < self.next_us:
            return False
        # keep the phase; skip missed slots rather than bursting after a pause
        self.next_us += self.interval_us
        if self.next_us <= now_us:
            self.next_us = now_us + self.interval_us
        return True

    def build(self, mav, vehicle: Vehicle, snap: Snapshot):
        """The message to send (a pymavlink message object), or None."""
        raise NotImplementedError


class HeartbeatStream(Stream):
    message = "HEARTBEAT"

    def build(self, mav, vehicle, snap):
        d = mav_enum(mav)
        base = d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if vehicle.armed:
            base |= d.MAV_MODE_FLAG_SAFETY_ARMED
        if vehicle.mode.main_mode in (4, 6):
            base |= d.MAV_MODE_FLAG_AUTO_ENABLED | d.MAV_MODE_FLAG_GUIDED_ENABLED | d.MAV_MODE_FLAG_STABILIZE_ENABLED
        else:
            base |= d.MAV_MODE_FLAG_STABILIZE_ENABLED | d.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if vehicle.terminated:
            status = d.MAV_STATE_FLIGHT_TERMINATION
        elif vehicle.armed:
            status = d.MAV_STATE_CRITICAL if vehicle.failsafe else d.MAV_STATE_ACTIVE
        else:
            status = d.MAV_STATE_STANDBY
        return mav.heartbeat_encode(d.MAV_TYPE_QUADROTOR, d.MAV_AUTOPILOT_PX4, base, vehicle.mode.custom_mode, status)


class SysStatusStream(Stream):
    message = "SYS_STATUS"

    def build(self, mav, vehicle, snap):
        b = vehicle.battery
        return mav.sys_status_encode(SENSORS, SENSORS, SENSORS, 100, int(b.voltage_v * 1000),
                                     int(b.current_a * 100), int(round(b.remaining * 100)), 0, 0, 0, 0, 0, 0)


class AttitudeStream(Stream):
    message = "ATTITUDE"

    def build(self, mav, vehicle, snap):
        r = snap.rates_frd_rad_s
        roll, pitch, yaw = snap.euler_ned_rad
        return mav.attitude_encode(snap.time_boot_ms, roll, pitch, yaw, r[0], r[1], r[2])


class AttitudeQuaternionStream(Stream):
    message = "ATTITUDE_QUATERNION"

    def build(self, mav, vehicle, snap):
        q = snap.quat_ned_frd
        r = snap.rates_frd_rad_s
        return mav.attitude_quaternion_encode(snap.time_boot_ms, float(q[0]), float(q[1]), float(q[2]),
                                              float(q[3]), float(r[0]), float(r[1]), float(r[2]))


class LocalPositionNedStream(Stream):
    message = "LOCAL_POSITION_NED"

    def build(self, mav, vehicle, snap):
        p, v = snap.position_ned_m, snap.velocity_ned_m_s
        return mav.local_position_ned_encode(snap.time_boot_ms, float(p[0]), float(p[1]), float(p[2]),
                                             float(v[0]), float(v[1]), float(v[2]))


def _heading_cdeg(yaw_rad: float) -> int:
    return int(round(math.degrees(yaw_rad) % 360.0 * 100)) % 36000


class GlobalPositionIntStream(Stream):
    message = "GLOBAL_POSITION_INT"

    def build(self, mav, vehicle, snap):
        v = snap.velocity_ned_m_s
        rel_mm = int(round(-snap.position_ned_m[2] * 1000))
        return mav.global_position_int_encode(snap.time_boot_ms, snap.lat_e7, snap.lon_e7, snap.alt_amsl_mm, rel_mm,
                                              int(round(v[0] * 100)), int(round(v[1] * 100)),
                                              int(round(v[2] * 100)), _heading_cdeg(snap.yaw_rad))


class GpsRawIntStream(Stream):
    message = "GPS_RAW_INT"

    def build(self, mav, vehicle, snap):
        v = snap.velocity_ned_m_s
        ground = math.hypot(v[0], v[1])
        cog = _heading_cdeg(math.atan2(v[1], v[0])) if ground > 0.1 else 65535
        return mav.gps_raw_int_encode(snap.time_us, 3, snap.lat_e7, snap.lon_e7, snap.alt_amsl_mm, 70, 90,
                                      int(round(ground * 100)), cog, 12)


class HomePositionStream(Stream):
    message = "HOME_POSITION"

    def build(self, mav, vehicle, snap):
        lat, lon, alt = snap.home
        return mav.home_position_encode(lat, lon, alt, 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
                                        snap.time_us)


class GpsGlobalOriginStream(Stream):
    message = "GPS_GLOBAL_ORIGIN"

    def build(self, mav, vehicle, snap):
        lat, lon, alt = snap.home
        return mav.gps_global_origin_encode(lat, lon, alt, snap.time_us)


class ExtendedSysStateStream(Stream):
    message = "EXTENDED_SYS_STATE"

    def build(self, mav, vehicle, snap):
        return mav.extended_sys_state_encode(0, vehicle.landed_state)


class AltitudeStream(Stream):
    message = "ALTITUDE"

    def build(self, mav, vehicle, snap):
        amsl = snap.alt_amsl_mm / 1000.0
        up = float(-snap.position_ned_m[2])
        return mav.altitude_encode(snap.time_us, amsl, amsl, up, up, float("nan"), up)


class VfrHudStream(Stream):
    message = "VFR_HUD"

    def build(self, mav, vehicle, snap):
        v = snap.velocity_ned_m_s
        ground = float(math.hypot(v[0], v[1]))
        throttle = int(round(100.0 * max(0.0, min(1.0, snap.thrust_n / snap.thrust_max_n))))
        heading = int(round(math.degrees(snap.yaw_rad) % 360.0)) % 360
        return mav.vfr_hud_encode(ground, ground, heading, throttle, snap.alt_amsl_mm / 1000.0, float(-v[2]))


class BatteryStatusStream(Stream):
    message = "BATTERY_STATUS"

    def build(self, mav, vehicle, snap):
        b = vehicle.battery
        cells = [int(b.voltage_v * 1000 / b.CELLS)] * b.CELLS + [65535] * (10 - b.CELLS)
        return mav.battery_status_encode(0, 1, 3, 2500, cells, int(b.current_a * 100), int(b.used_mah), -1,
                                         int(round(b.remaining * 100)))


class HighresImuStream(Stream):
    message = "HIGHRES_IMU"

    def build(self, mav, vehicle, snap):
        acc = snap.specific_force_frd_m_s2  # what an accelerometer reads: at rest -g along FRD z
        w = snap.rates_frd_rad_s
        rot = quat_to_matrix(np.asarray(snap.quat_ned_frd))
        mag = rot.T @ MAG_NED_GAUSS
        alt = snap.alt_amsl_mm / 1000.0
        pressure = SEA_LEVEL_HPA * (1.0 - 2.25577e-5 * alt) ** 5.25588
        return mav.highres_imu_encode(snap.time_us, float(acc[0]), float(acc[1]), float(acc[2]), float(w[0]),
                                      float(w[1]), float(w[2]), float(mag[0]), float(mag[1]), float(mag[2]),
                                      pressure, 0.0, alt, 25.0, 0x1FFF)


class SystemTimeStream(Stream):
    message = "SYSTEM_TIME"
    #: Unix time at boot (us), set by the app from one wall-clock read at start-up.
    boot_unix_us = 0

    def build(self, mav, vehicle, snap):
        return mav.system_time_encode(self.boot_unix_us + snap.time_us, snap.time_boot_ms)


class AttitudeTargetStream(Stream):
    message = "ATTITUDE_TARGET"

    def build(self, mav, vehicle, snap):
        q = snap.target_quat_ned_frd
        thrust = max(0.0, min(1.0, snap.thrust_n / snap.thrust_max_n))
        return mav.attitude_target_encode(snap.time_boot_ms, 0, [float(c) for c in q], 0.0, 0.0,
                                          snap.ref_yaw_rate_ned_rad_s, thrust)


class PositionTargetLocalNedStream(Stream):
    message = "POSITION_TARGET_LOCAL_NED"

    def build(self, mav, vehicle, snap):
        p, v, a = snap.ref_position_ned_m, snap.ref_velocity_ned_m_s, snap.ref_accel_ned_m_s2
        return mav.position_target_local_ned_encode(snap.time_boot_ms, 1, 0, float(p[0]), float(p[1]), float(p[2]),
                                                    float(v[0]), float(v[1]), float(v[2]), float(a[0]),
                                                    float(a[1]), float(a[2]), snap.ref_yaw_ned_rad,
                                                    snap.ref_yaw_rate_ned_rad_s)


class ActuatorControlTargetStream(Stream):
    """The inner loop's outputs: controls[0:3] = body torques (N m, FRD), controls[3] = thrust u1 (N)."""

    message = "ACTUATOR_CONTROL_TARGET"

    def build(self, mav, vehicle, snap):
        t = snap.torque_frd_n_m
        return mav.actuator_control_target_encode(snap.time_us, 0, [float(t[0]), float(t[1]), float(t[2]),
                                                                    snap.thrust_n, 0.0, 0.0, 0.0, 0.0])


class OdometryStream(Stream):
    """Pose in LOCAL_NED, velocity and rates in BODY_FRD (PX4's convention), covariances unknown."""

    message = "ODOMETRY"

    def build(self, mav, vehicle, snap):
        p = snap.position_ned_m
        q = snap.quat_ned_frd
        v_body = quat_to_matrix(np.asarray(q)).T @ np.asarray(snap.velocity_ned_m_s)
        r = snap.rates_frd_rad_s
        unknown = [float("nan")] + [0.0] * 20
        return mav.odometry_encode(snap.time_us, 1, 12, p[0], p[1], p[2], q, float(v_body[0]), float(v_body[1]),
                                   float(v_body[2]), r[0], r[1], r[2], unknown, unknown, 0, 0, 100)


class MissionCurrentStream(Stream):
    """Current item, total, mission_state and the plan ids (also sent at once on every change)."""

    message = "MISSION_CURRENT"

    def build(self, mav, vehicle, snap):
        return mav.mission_current_encode(*vehicle.mission.current_fields())


STREAM_CLASSES = {cls.message: cls for cls in (
    MissionCurrentStream, OdometryStream,
    HeartbeatStream, SysStatusStream, AttitudeStream, AttitudeQuaternionStream, LocalPositionNedStream,
    GlobalPositionIntStream, GpsRawIntStream, HomePositionStream, GpsGlobalOriginStream, ExtendedSysStateStream,
    AltitudeStream, VfrHudStream, BatteryStatusStream, HighresImuStream, SystemTimeStream, AttitudeTargetStream,
    PositionTargetLocalNedStream, ActuatorControlTargetStream)}

#: Default rates (Hz) per link profile: PX4's, with PX4 SITL's 50 Hz raises on the GCS link (MAVLINK.md).
RATES_HZ = {
    "normal": {
        "HEARTBEAT": 1, "SYS_STATUS": 1, "ATTITUDE": 50, "ATTITUDE_QUATERNION": 50, "VFR_HUD": 4,
        "GLOBAL_POSITION_INT": 50, "GPS_RAW_INT": 5, "LOCAL_POSITION_NED": 50, "ALTITUDE": 1,
        "EXTENDED_SYS_STATE": 1, "HOME_POSITION": 0.5, "BATTERY_STATUS": 0.5, "GPS_GLOBAL_ORIGIN": 1,
        "ATTITUDE_TARGET": 50, "POSITION_TARGET_LOCAL_NED": 50, "ACTUATOR_CONTROL_TARGET": 50, "SYSTEM_TIME": 1,
        "MISSION_CURRENT": 1,
    },
    "onboard": {
        "HEARTBEAT": 1, "ATTITUDE": 100, "ATTITUDE_QUATERNION": 50, "GLOBAL_POSITION_INT": 50,
        "LOCAL_POSITION_NED": 30, "HIGHRES_IMU": 50, "ALTITUDE": 10, "VFR_HUD": 10, "SYS_STATUS": 5,
        "EXTENDED_SYS_STATE": 5, "HOME_POSITION": 0.5, "SYSTEM_TIME": 1, "BATTERY_STATUS": 0.5, "GPS_RAW_INT": 5,
        "GPS_GLOBAL_ORIGIN": 1, "ATTITUDE_TARGET": 10, "POSITION_TARGET_LOCAL_NED": 10,
        "ACTUATOR_CONTROL_TARGET": 50, "MISSION_CURRENT": 1, "ODOMETRY": 30,
    },
}


def streams_for(profile: str) -> dict[str, Stream]:
    """Fresh streams of every known message for a link profile (absent from the table: off until asked)."""
    rates = RATES_HZ[profile]
    out = {}
    for name, cls in STREAM_CLASSES.items():
        hz = rates.get(name, 0)
        out[name] = cls(int(round(1e6 / hz)) if hz > 0 else 0)
    return out


def default_interval_us(profile: str, message: str) -> int:
    """The table's interval for a message on a profile (0: off)."""
    hz = RATES_HZ[profile].get(message, 0)
    return int(round(1e6 / hz)) if hz > 0 else 0


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion (w, x, y, z)."""
    from sitl.rotation import quat_to_rotmat

    out = np.zeros((3, 3))
    quat_to_rotmat(float(q[0]), float(q[1]), float(q[2]), float(q[3]), out)
    return out


def mav_enum(mav):
    """The dialect module of a MAVLink object (for its constants)."""
    return _DIALECT_OF[type(mav)] if type(mav) in _DIALECT_OF else _remember(mav)


_DIALECT_OF: dict = {}


def _remember(mav):
    import sys

    module = sys.modules[type(mav).__module__]
    _DIALECT_OF[type(mav)] = module
    return module
