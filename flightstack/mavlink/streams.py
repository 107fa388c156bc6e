"""Telemetry streams: one small class per MAVLink message, rates in one table per link profile.

The base class owns the interval and the schedule (sim time, microseconds); a stream only fills its one
message from a `Snapshot` of the vehicle that is already in MAVLink's frames (NED, FRD, WGS-84). The nine
streams of 30 Hz and more are `CompiledStream`s: their fill is compiled (flightstack.mavlink.compiled), and the
server fills and frames them for every link in one call per I/O tick.
"""

from __future__ import annotations

import functools
import inspect
import math

import numpy as np

from flightstack import frames
from flightstack.estimation.ekf import (
    ST_ATT_GOOD,
    ST_EPH,
    ST_EPV,
    ST_POS_GOOD,
    ST_TR_BARO,
    ST_TR_GPS_POS,
    ST_TR_GPS_VEL,
    ST_TR_MAG,
    ST_TR_MOCAP_ATT,
    ST_TR_MOCAP_POS,
    ST_VEL_GOOD,
)
from flightstack.mavlink import compiled
from flightstack.mavlink.compiled import (  # noqa: F401 - the HIGHRES_IMU figures, re-exported
    HIGHRES_IMU_ACCEL,
    HIGHRES_IMU_GYRO,
    HIGHRES_IMU_MAG,
    HIGHRES_IMU_PRESSURE,
    HIGHRES_IMU_TEMPERATURE,
    MAG_NED_GAUSS,
    SEA_LEVEL_HPA,
    SENSOR_TEMPERATURE_C,
    pressure_hpa,
)
from flightstack.vehicle import Vehicle
from sitl.dynamics import X_OMEGA, X_POS, X_QUAT, X_VEL
from sitl.params import GRAVITY_M_S2
from sitl.sensors import (
    BO_ALT_M,
    GO_FIX_TYPE,
    GO_H_ACC_M,
    GO_HDOP,
    GO_POS,
    GO_S_ACC_M_S,
    GO_SATELLITES,
    GO_TIME,
    GO_V_ACC_M,
    GO_VDOP,
    GO_VEL,
    GPS_FIX_TYPE_3D_FIX,
    GPS_FIX_TYPE_NO_FIX,
    OUT_BARO,
    OUT_GPS,
)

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
#: SYS_STATUS health bits cleared while the estimator (realistic profiles' EKF) is not healthy.
SENSORS_ESTIMATE = SENSOR_AHRS | SENSOR_XY_POSITION_CONTROL | SENSOR_Z_ALTITUDE_CONTROL | SENSOR_PREARM_CHECK
#: SYS_STATUS health before the simulated GPS fix: the GPS present but unhealthy, the pre-arm checks failing.
SENSORS_NOT_READY = SENSORS & ~(SENSOR_GPS | SENSOR_PREARM_CHECK)
# ESTIMATOR_STATUS_FLAGS
ESTIMATOR_ATTITUDE = 1
ESTIMATOR_VELOCITY_HORIZ = 2
ESTIMATOR_VELOCITY_VERT = 4
ESTIMATOR_POS_HORIZ_REL = 8
ESTIMATOR_POS_HORIZ_ABS = 16
ESTIMATOR_POS_VERT_ABS = 32
ESTIMATOR_PRED_POS_HORIZ_REL = 256
ESTIMATOR_PRED_POS_HORIZ_ABS = 512
ESTIMATOR_POSITION = (ESTIMATOR_POS_HORIZ_REL | ESTIMATOR_POS_VERT_ABS | ESTIMATOR_PRED_POS_HORIZ_REL)
ESTIMATOR_GLOBAL = ESTIMATOR_POS_HORIZ_ABS | ESTIMATOR_PRED_POS_HORIZ_ABS
#: What the seed profile's exact state reports: every solution valid.
ESTIMATOR_ALL = (ESTIMATOR_ATTITUDE | ESTIMATOR_VELOCITY_HORIZ | ESTIMATOR_VELOCITY_VERT | ESTIMATOR_POSITION
                 | ESTIMATOR_GLOBAL)


class _lazy:
    """A Snapshot quantity computed on first use, then an instance attribute (functools.cached_property without
    its per-call lock, which on Python 3.11 costs more than most of these quantities)."""

    def __init__(self, fn) -> None:
        self.fn = fn
        self.name = fn.__name__
        self.__doc__ = fn.__doc__

    def __get__(self, obj, owner=None):
        if obj is None:
            return self
        value = obj.__dict__[self.name] = self.fn(obj)
        return value


class Snapshot:
    """The vehicle at one instant in MAVLink's frames, in plain floats (tuples, no numpy per field).

    One snapshot serves every link in one I/O tick (the streams filled in Python: the high-rate ones are
    compiled, flightstack.mavlink.compiled). Attitude, position and velocity are computed at once; the rest on first
    use.
    """

    def __init__(self, vehicle: Vehicle, projection: frames.LocalProjection) -> None:
        self.vehicle = vehicle
        self.projection = projection
        #: The stream messages filled from this snapshot, by message name (None: that stream sent nothing): a fill
        #: reads only the vehicle and the snapshot, so a second link sends the first one's message object.
        self.filled: dict[str, object] = {}
        self.time_us = time_us = vehicle.quad.clock.time_us
        self.time_boot_ms = time_us // 1000
        self.thrust_n = float(vehicle.command[0])
        self.thrust_max_n = vehicle.plant.thrust_max_n
        x = vehicle.state_x.tolist()  # what the autopilot believes: the estimate (the truth on the seed profile)
        #: Local position, NED, m.
        self.position_ned_m = frames.enu_to_ned_xyz(x[X_POS], x[X_POS + 1], x[X_POS + 2])
        #: Velocity, NED, m/s.
        self.velocity_ned_m_s = frames.enu_to_ned_xyz(x[X_VEL], x[X_VEL + 1], x[X_VEL + 2])
        #: Attitude quaternion (w, x, y, z), FRD body to NED.
        self.quat_ned_frd = q = frames.quat_enu_flu_to_ned_frd_wxyz(x[X_QUAT], x[X_QUAT + 1], x[X_QUAT + 2],
                                                                    x[X_QUAT + 3])
        #: Roll, pitch, yaw (ZYX, NED), rad.
        self.euler_ned_rad = euler = frames.euler_ned_from_quat_wxyz(q[0], q[1], q[2], q[3])
        self.roll_rad, self.pitch_rad, self.yaw_rad = euler

    @_lazy
    def home(self) -> tuple[int, int, int]:
        """Home (lat_e7, lon_e7, alt_mm AMSL): the vehicle's home position (DO_SET_HOME moves it)."""
        return self.projection.to_global_int(*self.home_ned_m)

    @_lazy
    def home_ned_m(self) -> tuple[float, float, float]:
        """Home in the local frame, NED, m."""
        h = self.vehicle.home_position_m.tolist()
        return frames.enu_to_ned_xyz(h[0], h[1], h[2])

    @property
    def origin(self) -> tuple[int, int, int]:
        """The local frame's origin (lat_e7, lon_e7, alt_mm AMSL): where the vehicle booted (GPS_GLOBAL_ORIGIN)."""
        return self.projection.home_int

    @_lazy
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

    @_lazy
    def truth(self) -> tuple:
        """The simulated truth (vehicle.truth_x) in MAVLink frames: (position NED m, velocity NED m/s, quaternion
        (w, x, y, z) FRD to NED, body rates FRD rad/s), for HIL_STATE_QUATERNION."""
        x = self.vehicle.truth_x.tolist()
        return (frames.enu_to_ned_xyz(x[X_POS], x[X_POS + 1], x[X_POS + 2]),
                frames.enu_to_ned_xyz(x[X_VEL], x[X_VEL + 1], x[X_VEL + 2]),
                frames.quat_enu_flu_to_ned_frd_wxyz(x[X_QUAT], x[X_QUAT + 1], x[X_QUAT + 2], x[X_QUAT + 3]),
                frames.flu_to_frd_xyz(x[X_OMEGA], x[X_OMEGA + 1], x[X_OMEGA + 2]))

    @_lazy
    def specific_force_frd_m_s2(self) -> tuple[float, float, float]:
        """What an accelerometer measures (thrust / m along the body axis; the ground's push at rest), FRD."""
        v = self.vehicle
        plant = v.plant
        f_up = compiled.specific_force_up_m_s2(self.thrust_n, plant.mass_kg, plant.hover_thrust_n, v.on_ground)
        return frames.flu_to_frd_xyz(0.0, 0.0, f_up)


def take_snapshot(vehicle: Vehicle, projection: frames.LocalProjection) -> Snapshot:
    """The vehicle in MAVLink frames at this instant (partly computed on first use)."""
    return Snapshot(vehicle, projection)


def blank_message(mav, name: str):
    """A new `name` message of the dialect's generated class: required fields zero, the rest the encoder's defaults."""
    encode = getattr(mav, name.lower() + "_encode")
    cls = getattr(mav_enum(mav), f"MAVLink_{name.lower()}_message")
    args = {}
    for pname, param in inspect.signature(encode).parameters.items():
        if param.default is not inspect.Parameter.empty:
            continue
        kind = cls.fieldtypes[cls.fieldnames.index(pname)]
        length = cls.array_lengths[cls.ordered_fieldnames.index(pname)]
        args[pname] = b"" if kind == "char" else [0] * length if length else 0
    return encode(**args)


class Stream:
    """One periodic message. Subclasses set `message` and implement `fill` (set every field, as PX4's streams do).

    Each stream owns one message object of its type and refills it on every `build`. A `fill` that returns False
    has nothing to send now (PX4's streams send HOME_POSITION only once home is set): that slot is skipped.
    """

    message = ""

    def __init__(self, interval_us: int) -> None:
        self.interval_us = int(interval_us)
        self.next_us = 0
        self._msg = None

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

    def blank(self, mav):
        """A new message of this stream's type (required fields zero, the rest the encoder's defaults)."""
        return blank_message(mav, self.message)

    def message_for(self, mav):
        """This stream's own message object (made blank for mav's dialect on first use, then refilled each time)."""
        msg = self._msg
        if msg is None:
            msg = self._msg = self.blank(mav)
        return msg

    def build(self, mav, vehicle: Vehicle, snap: Snapshot):
        """This stream's message filled for snap (a pymavlink message; the same object every time: pack it before
        the next build)."""
        msg = self.message_for(mav)
        if self.fill(msg, vehicle, snap) is False:
            return None
        return msg

    def fill(self, m, vehicle: Vehicle, snap: Snapshot) -> bool | None:
        """Set every field of m (this stream's message) from the vehicle and the snapshot; False: send nothing."""
        raise NotImplementedError


class HeartbeatStream(Stream):
    message = "HEARTBEAT"

    def fill(self, m, vehicle, snap):
        d = mav_enum(m)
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
        m.type = d.MAV_TYPE_QUADROTOR
        m.autopilot = d.MAV_AUTOPILOT_PX4
        m.base_mode = base
        m.custom_mode = vehicle.mode.custom_mode
        m.system_status = status


class SysStatusStream(Stream):
    message = "SYS_STATUS"

    def fill(self, m, vehicle, snap):
        b = vehicle.battery
        present = SENSORS & ~_missing_sensors(vehicle)
        m.onboard_control_sensors_present = m.onboard_control_sensors_enabled = present
        health = SENSORS if vehicle.ready_to_arm else SENSORS_NOT_READY
        if not vehicle.estimator_healthy:  # the EKF not (yet) good: no attitude/position estimate either
            health &= ~SENSORS_ESTIMATE
        if vehicle.gps_blocked:
            health &= ~SENSOR_GPS
        m.onboard_control_sensors_health = health & present
        m.load = 100
        m.voltage_battery = min(int(b.voltage_v * 1000), 65534)
        m.current_battery = min(int(b.current_a * 100), 32767)
        m.battery_remaining = int(round(b.remaining * 100))
        m.drop_rate_comm = m.errors_comm = m.errors_count1 = m.errors_count2 = m.errors_count3 = m.errors_count4 = 0


def _missing_sensors(vehicle: Vehicle) -> int:
    """MAV_SYS_STATUS_SENSOR bits of the sensors the vehicle's profile does not carry (lab: no mag, baro, GPS)."""
    readings = vehicle.sensor_readings
    if readings is None:
        return 0
    suite = readings[0]
    return ((SENSOR_MAG if suite.mag is None else 0) | (SENSOR_ABS_PRESSURE if suite.baro is None else 0)
            | (SENSOR_GPS if suite.gps is None else 0))


class GpsRawIntStream(Stream):
    """The GPS receiver's latest solution (realistic profiles: its noisy, late readings; withheld under
    SIM_GPS_BLOCK); on the seed profile the state through the projection with PX4 SITL's fixed accuracies."""

    message = "GPS_RAW_INT"

    def fill(self, m, vehicle, snap):
        m.time_usec = snap.time_us
        readings = vehicle.sensor_readings
        if readings is not None and readings[0].gps is not None:
            return self._fill_receiver(m, vehicle, snap, readings[1])
        if not vehicle.gps_fixed:
            return self._no_fix(m)
        v = snap.velocity_ned_m_s
        ground = math.hypot(v[0], v[1])
        m.fix_type = GPS_FIX_TYPE_3D_FIX
        m.lat, m.lon, m.alt = snap.global_int
        m.eph, m.epv = 70, 90
        m.vel = int(round(ground * 100))
        m.cog = frames.heading_cdeg(math.atan2(v[1], v[0])) if ground > 0.1 else 65535
        m.satellites_visible = 12

    @staticmethod
    def _no_fix(m) -> None:
        """The receiver is there, searching: no position, accuracy unknown."""
        m.fix_type = GPS_FIX_TYPE_NO_FIX
        m.lat = m.lon = m.alt = 0
        m.eph = m.epv = m.vel = m.cog = 65535
        m.satellites_visible = 0

    def _fill_receiver(self, m, vehicle, snap, out) -> None:
        """From the receiver's reading (sitl.sensors GO_*: world z-up m, m/s), stamped with its measurement time."""
        g = out[OUT_GPS:OUT_GPS + GO_VDOP + 1].tolist()
        if vehicle.gps_blocked or g[GO_FIX_TYPE] < GPS_FIX_TYPE_3D_FIX or not math.isfinite(g[GO_POS]):
            return self._no_fix(m)
        north, east, down = frames.enu_to_ned_xyz(g[GO_POS], g[GO_POS + 1], g[GO_POS + 2])
        vn, ve, vd = frames.enu_to_ned_xyz(g[GO_VEL], g[GO_VEL + 1], g[GO_VEL + 2])
        ground = math.hypot(vn, ve)
        m.time_usec = max(0, int(round(g[GO_TIME] * 1e6)))
        m.fix_type = int(g[GO_FIX_TYPE])
        m.lat, m.lon, m.alt = snap.projection.to_global_int(north, east, down)
        m.eph = min(int(round(g[GO_HDOP] * 100)), 65535)
        m.epv = min(int(round(g[GO_VDOP] * 100)), 65535)
        m.vel = min(int(round(ground * 100)), 65534)
        m.cog = frames.heading_cdeg(math.atan2(ve, vn)) if ground > 0.1 else 65535
        m.satellites_visible = int(g[GO_SATELLITES])
        m.h_acc = int(round(g[GO_H_ACC_M] * 1000))
        m.v_acc = int(round(g[GO_V_ACC_M] * 1000))
        m.vel_acc = int(round(g[GO_S_ACC_M_S] * 1000))


class HomePositionStream(Stream):
    message = "HOME_POSITION"

    def fill(self, m, vehicle, snap):
        if not vehicle.home_set:
            return False
        m.latitude, m.longitude, m.altitude = snap.home
        m.x, m.y, m.z = snap.home_ned_m
        m.q = [1.0, 0.0, 0.0, 0.0]
        m.approach_x = m.approach_y = m.approach_z = 0.0
        m.time_usec = snap.time_us


class GpsGlobalOriginStream(Stream):
    message = "GPS_GLOBAL_ORIGIN"

    def fill(self, m, vehicle, snap):
        if not vehicle.home_set:  # PX4: the EKF's origin is set with the first GPS fix it uses
            return False
        m.latitude, m.longitude, m.altitude = snap.origin
        m.time_usec = snap.time_us


class ExtendedSysStateStream(Stream):
    message = "EXTENDED_SYS_STATE"

    def fill(self, m, vehicle, snap):
        m.vtol_state = 0
        m.landed_state = vehicle.landed_state


class AltitudeStream(Stream):
    message = "ALTITUDE"

    def fill(self, m, vehicle, snap):
        amsl = snap.alt_amsl_mm / 1000.0
        up = -snap.position_ned_m[2]
        m.time_usec = snap.time_us
        m.altitude_monotonic = m.altitude_amsl = amsl
        m.altitude_local = m.altitude_relative = up
        m.altitude_terrain = float("nan")
        m.bottom_clearance = up


class VfrHudStream(Stream):
    message = "VFR_HUD"

    def fill(self, m, vehicle, snap):
        v = snap.velocity_ned_m_s
        ground = math.hypot(v[0], v[1])
        m.airspeed = m.groundspeed = ground
        m.heading = int(round(math.degrees(snap.yaw_rad) % 360.0)) % 360
        m.throttle = int(round(100.0 * max(0.0, min(1.0, snap.thrust_n / snap.thrust_max_n))))
        m.alt = snap.alt_amsl_mm / 1000.0
        m.climb = -v[2]


class BatteryStatusStream(Stream):
    message = "BATTERY_STATUS"

    def fill(self, m, vehicle, snap):
        b = vehicle.battery
        m.id, m.battery_function, m.type, m.temperature = 0, 1, 3, 2500
        m.voltages = [min(int(b.voltage_v * 1000 / b.CELLS), 65534)] * b.CELLS + [65535] * (10 - b.CELLS)
        m.current_battery = min(int(b.current_a * 100), 32767)
        m.current_consumed = int(b.used_mah)
        m.energy_consumed = -1
        m.battery_remaining = int(round(b.remaining * 100))


class ScaledPressureStream(Stream):
    """The barometer: static pressure hPa (realistic profiles: from its noisy altitude reading; without a
    barometer, the lab's, not sent), temperature cdegC."""

    message = "SCALED_PRESSURE"

    def fill(self, m, vehicle, snap):
        readings = vehicle.sensor_readings
        if readings is None:
            alt = snap.alt_amsl_mm / 1000.0
        elif readings[0].baro is None:
            return False
        else:
            alt = snap.projection.home[2] + float(readings[1][OUT_BARO + BO_ALT_M])
        m.time_boot_ms = snap.time_boot_ms
        m.press_abs = pressure_hpa(alt)
        m.press_diff = 0.0
        m.temperature = int(round(SENSOR_TEMPERATURE_C * 100))


class EstimatorStatusStream(Stream):
    """The estimator's solution flags, innovation test ratios and accuracies (the EKF's, realistic profiles); on
    the seed profile the exact state: every solution valid, ratios and accuracies 0."""

    message = "ESTIMATOR_STATUS"

    def fill(self, m, vehicle, snap):
        m.time_usec = snap.time_us
        status = vehicle.estimator_status()
        if status is None:
            m.flags = ESTIMATOR_ALL
            m.vel_ratio = m.pos_horiz_ratio = m.pos_vert_ratio = m.mag_ratio = m.hagl_ratio = m.tas_ratio = 0.0
            m.pos_horiz_accuracy = m.pos_vert_accuracy = 0.0
            return
        st = status.tolist()
        flags = 0
        if st[ST_ATT_GOOD] > 0.5:
            flags |= ESTIMATOR_ATTITUDE
        if st[ST_VEL_GOOD] > 0.5:
            flags |= ESTIMATOR_VELOCITY_HORIZ | ESTIMATOR_VELOCITY_VERT
        if st[ST_POS_GOOD] > 0.5:
            flags |= ESTIMATOR_POSITION | (ESTIMATOR_GLOBAL if vehicle.has_gps else 0)
        m.flags = flags
        gps = vehicle.has_gps
        m.vel_ratio = _ratio(st[ST_TR_GPS_VEL] if gps else st[ST_TR_MOCAP_POS])
        m.pos_horiz_ratio = _ratio(st[ST_TR_GPS_POS] if gps else st[ST_TR_MOCAP_POS])
        m.pos_vert_ratio = _ratio(st[ST_TR_BARO] if gps else st[ST_TR_MOCAP_POS])
        m.mag_ratio = _ratio(st[ST_TR_MAG] if gps else st[ST_TR_MOCAP_ATT])
        m.hagl_ratio = m.tas_ratio = 0.0
        m.pos_horiz_accuracy = st[ST_EPH]
        m.pos_vert_accuracy = st[ST_EPV]


def _ratio(value: float) -> float:
    """A test ratio for the wire: finite (a measurement never fused reports 0)."""
    return value if math.isfinite(value) else 0.0


class SystemTimeStream(Stream):
    message = "SYSTEM_TIME"
    def __init__(self, interval_us: int) -> None:
        super().__init__(interval_us)
        #: Unix time at boot (us), set by the server (MavlinkServer.set_boot_time) from the app's wall-clock read.
        self.boot_unix_us = 0

    def fill(self, m, vehicle, snap):
        m.time_unix_usec = self.boot_unix_us + snap.time_us
        m.time_boot_ms = snap.time_boot_ms


class HilStateQuaternionStream(Stream):
    """The simulated truth (as PX4 SIH sends it to its viewer), off unless a link asks (SET_MESSAGE_INTERVAL): the
    other streams carry the estimate. Position through the home projection, velocity cm/s NED, rates FRD."""

    message = "HIL_STATE_QUATERNION"

    def fill(self, m, vehicle, snap):
        pos, vel, q, rates = snap.truth
        f = snap.specific_force_frd_m_s2
        m.time_usec = snap.time_us
        m.attitude_quaternion = q
        m.rollspeed, m.pitchspeed, m.yawspeed = rates
        m.lat, m.lon, m.alt = snap.projection.to_global_int(*pos)
        m.vx, m.vy, m.vz = (max(-32768, min(32767, int(round(c * 100)))) for c in vel)
        speed = int(round(math.sqrt(vel[0] ** 2 + vel[1] ** 2 + vel[2] ** 2) * 100))
        m.ind_airspeed = m.true_airspeed = min(speed, 65535)
        m.xacc, m.yacc, m.zacc = (max(-32768, min(32767, int(round(c / GRAVITY_M_S2 * 1000)))) for c in f)


class MissionCurrentStream(Stream):
    """Current item, total, mission_state and the plan ids (also sent at once on every change)."""

    message = "MISSION_CURRENT"

    def fill(self, m, vehicle, snap):
        (m.seq, m.total, m.mission_state, m.mission_mode, m.mission_id, m.fence_id,
         m.rally_points_id) = vehicle.mission.current_fields()


class OrbitExecutionStatusStream(Stream):
    """While orbiting (PX4 streams it from its orbit status): the signed radius and the centre, MAV_FRAME_GLOBAL
    (lat / lon degrees * 1e7, altitude m AMSL)."""

    message = "ORBIT_EXECUTION_STATUS"

    def fill(self, m, vehicle, snap):
        status = getattr(vehicle.mode, "status", None) if vehicle.mode.name == "ORBIT" else None
        if status is None:
            return False
        radius_m, centre_m = status
        m.time_usec = snap.time_us
        m.radius = radius_m
        m.frame = frames.MAV_FRAME_GLOBAL
        m.x, m.y, m.z = frames.global_position_of_enu(snap.projection, centre_m)


class CompiledStream(Stream):
    """A stream whose one fill is compiled (flightstack.mavlink.compiled): the server fills and frames it on every
    link in one call per I/O tick, its schedule in a row of the server's array (`bind`); `fill` runs the same
    compiled fill for one message (REQUEST_MESSAGE, a link that signs)."""

    def __init__(self, interval_us: int) -> None:
        self.kind = compiled.KIND_OF[self.message]
        #: (interval us, <= 0: off; next send us)
        self._sched = np.array([int(interval_us), 0], dtype=np.int64)
        self._msg = None

    @property
    def interval_us(self) -> int:
        return int(self._sched[0])

    @interval_us.setter
    def interval_us(self, value: int) -> None:
        self._sched[0] = int(value)

    @property
    def next_us(self) -> int:
        return int(self._sched[1])

    @next_us.setter
    def next_us(self, value: int) -> None:
        self._sched[1] = int(value)

    def bind(self, row: np.ndarray) -> None:
        """Keep the schedule in row (int64, 2) from now on (the server's array, which the compiled call reads)."""
        row[:] = self._sched
        self._sched = row

    def fill(self, m, vehicle, snap):
        set_values(m, compiled.fill_one(self.kind, vehicle, snap.projection))


@functools.cache
def _value_setter(cls):
    return compiled.value_setter(cls)


def set_values(msg, values: np.ndarray) -> None:
    """Set every field of a pymavlink message from its wire-order values (a compiled fill's output)."""
    _value_setter(type(msg))(msg, values)


class AttitudeStream(CompiledStream):
    message = "ATTITUDE"


class AttitudeQuaternionStream(CompiledStream):
    message = "ATTITUDE_QUATERNION"


class LocalPositionNedStream(CompiledStream):
    message = "LOCAL_POSITION_NED"


class GlobalPositionIntStream(CompiledStream):
    message = "GLOBAL_POSITION_INT"


class AttitudeTargetStream(CompiledStream):
    message = "ATTITUDE_TARGET"


class PositionTargetLocalNedStream(CompiledStream):
    message = "POSITION_TARGET_LOCAL_NED"


class ActuatorControlTargetStream(CompiledStream):
    """The inner loop's outputs: controls[0:3] = body torques (N m, FRD), controls[3] = thrust u1 (N)."""

    message = "ACTUATOR_CONTROL_TARGET"


class HighresImuStream(CompiledStream):
    """The IMU, magnetometer and barometer (realistic profiles: their noisy, biased readings, body FRD; fields a
    profile has no sensor for are 0 and not flagged updated); on the seed profile derived from the state."""

    message = "HIGHRES_IMU"


class OdometryStream(CompiledStream):
    """Pose in LOCAL_NED, velocity and rates in BODY_FRD (PX4's convention), covariances unknown."""

    message = "ODOMETRY"


STREAM_CLASSES = {cls.message: cls for cls in (
    MissionCurrentStream, OrbitExecutionStatusStream, OdometryStream,
    HeartbeatStream, SysStatusStream, AttitudeStream, AttitudeQuaternionStream, LocalPositionNedStream,
    GlobalPositionIntStream, GpsRawIntStream, HomePositionStream, GpsGlobalOriginStream, ExtendedSysStateStream,
    AltitudeStream, VfrHudStream, BatteryStatusStream, HighresImuStream, SystemTimeStream, AttitudeTargetStream,
    PositionTargetLocalNedStream, ActuatorControlTargetStream, ScaledPressureStream, EstimatorStatusStream)}

#: Streams of the simulated truth: off on every link until asked (SET_MESSAGE_INTERVAL, REQUEST_MESSAGE), and only
#: on a realistic vehicle profile (on `seed` the telemetry is the truth already, and MAVSDK's ground-truth calls
#: stay unsupported as before). Kept out of STREAM_CLASSES, so the support table lists the seed vehicle's streams.
TRUTH_STREAM_CLASSES = {cls.message: cls for cls in (HilStateQuaternionStream,)}

#: Default rates (Hz) per link profile: PX4's, with PX4 SITL's 50 Hz raises on the GCS link (MAVLINK.md).
RATES_HZ = {
    "normal": {
        "HEARTBEAT": 1, "SYS_STATUS": 1, "ATTITUDE": 50, "ATTITUDE_QUATERNION": 50, "VFR_HUD": 4,
        "GLOBAL_POSITION_INT": 50, "GPS_RAW_INT": 5, "LOCAL_POSITION_NED": 50, "ALTITUDE": 1,
        "EXTENDED_SYS_STATE": 1, "HOME_POSITION": 0.5, "BATTERY_STATUS": 0.5, "GPS_GLOBAL_ORIGIN": 1,
        "ATTITUDE_TARGET": 50, "POSITION_TARGET_LOCAL_NED": 50, "ACTUATOR_CONTROL_TARGET": 50, "SYSTEM_TIME": 1,
        "MISSION_CURRENT": 1, "ORBIT_EXECUTION_STATUS": 2, "ESTIMATOR_STATUS": 0.5,
    },
    "onboard": {
        "HEARTBEAT": 1, "ATTITUDE": 100, "ATTITUDE_QUATERNION": 50, "GLOBAL_POSITION_INT": 50,
        "LOCAL_POSITION_NED": 30, "HIGHRES_IMU": 50, "ALTITUDE": 10, "VFR_HUD": 10, "SYS_STATUS": 5,
        "EXTENDED_SYS_STATE": 5, "HOME_POSITION": 0.5, "SYSTEM_TIME": 1, "BATTERY_STATUS": 0.5, "GPS_RAW_INT": 5,
        "GPS_GLOBAL_ORIGIN": 1, "ATTITUDE_TARGET": 10, "POSITION_TARGET_LOCAL_NED": 10,
        "ACTUATOR_CONTROL_TARGET": 50, "MISSION_CURRENT": 1, "ODOMETRY": 30, "ORBIT_EXECUTION_STATUS": 2,
        "ESTIMATOR_STATUS": 1, "SCALED_PRESSURE": 5,
    },
}


def streams_for(profile: str) -> dict[str, Stream]:
    """Fresh streams of every known message for a link profile (absent from the table: off until asked)."""
    rates = RATES_HZ[profile]
    out = {}
    for name, cls in STREAM_CLASSES.items():
        hz = rates.get(name, 0)
        out[name] = cls(int(round(1e6 / hz)) if hz > 0 else 0)
    for name, cls in TRUTH_STREAM_CLASSES.items():
        out[name] = cls(0)
    return out


def default_interval_us(profile: str, message: str) -> int:
    """The table's interval for a message on a profile (0: off)."""
    hz = RATES_HZ[profile].get(message, 0)
    return int(round(1e6 / hz)) if hz > 0 else 0


def mav_enum(mav):
    """The dialect module of a MAVLink object (for its constants)."""
    return _DIALECT_OF[type(mav)] if type(mav) in _DIALECT_OF else _remember(mav)


_DIALECT_OF: dict = {}


def _remember(mav):
    import sys

    module = sys.modules[type(mav).__module__]
    _DIALECT_OF[type(mav)] = module
    return module
