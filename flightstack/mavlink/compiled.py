"""The high-rate telemetry streams compiled: their fills and MAVLink 2 frames in one numba call per I/O tick.

At PX4's default rates the two links of one vehicle send ~790 frames per simulated second, ~730 of them from the
nine streams of 30 Hz and more (KINDS). Filled and framed one by one in Python they cost more CPU than the
realistic vehicle's physics, estimator and control together. Here each of those streams has one fill, a numba
function of the vehicle's arrays (`TelemetryInputs`) that writes the message's values in wire order, and one
call per I/O tick (`run_links`) fills the streams due on every link and frames them as pymavlink does (payload
by each field's wire type, trailing zeros stripped, header, CRC-16/MCRF4XX with the message's CRC extra): bytes
ready to be queued. A link that signs, speaks MAVLink 1 or has nobody to send to gets the values only (or just
the schedule kept), and the server builds pymavlink messages from them (`message_values`).

The fills are the only implementation of these streams (`CompiledStream.fill` runs the same compiled fill for a
single message: REQUEST_MESSAGE, a signed link). tests/test_compiled_telemetry.py checks every frame against
pymavlink's framing of the same values, the wire order against pymavlink's, and the fills against the
definitions of each field. The frame conversions are frames.py's own functions, compiled here.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from flightstack import frames
from flightstack.control.common import tilt_from_acceleration
from flightstack.reference.layout import (
    A_BODY_RATE,
    A_EULER,
    A_RATE_ONLY,
    A_SIZE,
    R_ACC,
    R_POS,
    R_VEL,
    R_YAW,
    R_YAW_RATE,
)
from sitl.dynamics import O_OMEGA, X_POS, X_QUAT, X_VEL
from sitl.params import GRAVITY_M_S2
from sitl.rotation import euler_zxy_to_quat
from sitl.sensors import BO_ALT_M, IO_ACCEL, IO_GYRO, MO_FIELD, OUT_BARO, OUT_IMU, OUT_MAG

# frames.py's scalar conversions, compiled from the same source (one definition of each convention)
_quat_ned_frd = njit(cache=True)(frames.quat_enu_flu_to_ned_frd_wxyz)
_euler_ned = njit(cache=True)(frames.euler_ned_from_quat_wxyz)
_reproject = njit(cache=True)(frames.reproject)
_round_half_away = njit(cache=True)(frames.round_half_away_float)
_wrap_pi = njit(cache=True)(frames.wrap_pi_float)
_heading_cdeg = njit(cache=True)(frames.heading_cdeg)

#: Earth magnetic field used for HIGHRES_IMU on the seed profile (no magnetometer model), gauss, NED (roughly Zurich).
MAG_NED_GAUSS = (0.21, 0.01, 0.42)
#: ISA sea-level pressure, hPa.
SEA_LEVEL_HPA = 1013.25
#: Temperature the simulated IMU and barometer report, deg C.
SENSOR_TEMPERATURE_C = 25.0
# HIGHRES_IMU fields_updated bits (HIGHRES_IMU_UPDATED_FLAGS)
HIGHRES_IMU_ACCEL = 0x7
HIGHRES_IMU_GYRO = 0x38
HIGHRES_IMU_MAG = 0x1C0
HIGHRES_IMU_PRESSURE = 0x200 | 0x400 | 0x800  # abs_pressure, diff_pressure, pressure_alt
HIGHRES_IMU_TEMPERATURE = 0x1000
HIGHRES_IMU_ALL = (HIGHRES_IMU_ACCEL | HIGHRES_IMU_GYRO | HIGHRES_IMU_MAG | HIGHRES_IMU_PRESSURE
                   | HIGHRES_IMU_TEMPERATURE)
#: ATTITUDE_TARGET type_mask of a body-rate setpoint (ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE).
ATTITUDE_IGNORE = 128
#: MAV_FRAME_LOCAL_NED (POSITION_TARGET_LOCAL_NED, ODOMETRY's pose).
FRAME_LOCAL_NED = 1
#: MAV_FRAME_BODY_FRD (ODOMETRY's velocity and rates).
FRAME_BODY_FRD = 12
#: ODOMETRY's quality: 100 %, the estimate is what the vehicle flies on.
ODOMETRY_QUALITY = 100


def pressure_hpa(alt_amsl_m: float) -> float:
    """ISA static pressure (hPa) at an altitude above mean sea level (m), below 11 km."""
    return SEA_LEVEL_HPA * (1.0 - 2.25577e-5 * alt_amsl_m) ** 5.25588


def specific_force_up_m_s2(thrust_n: float, mass_kg: float, hover_thrust_n: float, on_ground: bool) -> float:
    """What an accelerometer measures along the body's up axis (m/s^2): thrust / m, or the ground's push at rest."""
    if on_ground and thrust_n < hover_thrust_n:
        return GRAVITY_M_S2
    return thrust_n / mass_kg


_pressure_hpa = njit(cache=True)(pressure_hpa)
_specific_force_up = njit(cache=True)(specific_force_up_m_s2)

# ----- the inputs: one float64 array of scalars beside the vehicle's own arrays -----
SC_TIME_US = 0  # the vehicle's clock, us
SC_THRUST_MAX_N = 1  # the plant's collective thrust limit, N
SC_AREF = 2  # 1: the inner loop flies an attitude setpoint (the aref array), 0: the position reference
SC_SENSORS = 3  # -1: no sensor models (seed: derived from the state), else the SENSOR_* bits of the profile's
SC_MASS_KG = 4  # the plant's mass, kg
SC_HOVER_N = 5  # the plant's hover thrust, N
SC_ON_GROUND = 6  # 1: the truth rests on the ground
SC_PROJECTION = 7  # 5: frames.LocalProjection.packed (lat0 rad, lon0 rad, sin lat0, cos lat0, alt0 m AMSL)
SC_SIZE = SC_PROJECTION + 5
SENSOR_IMU = 1
SENSOR_MAG = 2
SENSOR_BARO = 4

# ----- the compiled streams (kind = index into KINDS) -----
K_ATTITUDE = 0
K_ATTITUDE_QUATERNION = 1
K_LOCAL_POSITION_NED = 2
K_GLOBAL_POSITION_INT = 3
K_ATTITUDE_TARGET = 4
K_POSITION_TARGET_LOCAL_NED = 5
K_ACTUATOR_CONTROL_TARGET = 6
K_HIGHRES_IMU = 7
K_ODOMETRY = 8
#: The message of each kind, and the wire order (pymavlink's ordered_fieldnames) its fill writes.
KINDS = {
    "ATTITUDE": ("time_boot_ms", "roll", "pitch", "yaw", "rollspeed", "pitchspeed", "yawspeed"),
    "ATTITUDE_QUATERNION": ("time_boot_ms", "q1", "q2", "q3", "q4", "rollspeed", "pitchspeed", "yawspeed",
                            "repr_offset_q"),
    "LOCAL_POSITION_NED": ("time_boot_ms", "x", "y", "z", "vx", "vy", "vz"),
    "GLOBAL_POSITION_INT": ("time_boot_ms", "lat", "lon", "alt", "relative_alt", "vx", "vy", "vz", "hdg"),
    "ATTITUDE_TARGET": ("time_boot_ms", "q", "body_roll_rate", "body_pitch_rate", "body_yaw_rate", "thrust",
                        "type_mask"),
    "POSITION_TARGET_LOCAL_NED": ("time_boot_ms", "x", "y", "z", "vx", "vy", "vz", "afx", "afy", "afz", "yaw",
                                  "yaw_rate", "type_mask", "coordinate_frame"),
    "ACTUATOR_CONTROL_TARGET": ("time_usec", "controls", "group_mlx"),
    "HIGHRES_IMU": ("time_usec", "xacc", "yacc", "zacc", "xgyro", "ygyro", "zgyro", "xmag", "ymag", "zmag",
                    "abs_pressure", "diff_pressure", "pressure_alt", "temperature", "fields_updated", "id"),
    "ODOMETRY": ("time_usec", "x", "y", "z", "q", "vx", "vy", "vz", "rollspeed", "pitchspeed", "yawspeed",
                 "pose_covariance", "velocity_covariance", "frame_id", "child_frame_id", "reset_counter",
                 "estimator_type", "quality"),
}
KIND_OF = {name: k for k, name in enumerate(KINDS)}
KINDS_BY_INDEX = tuple(KINDS)
#: Values of the longest message (ODOMETRY: 4 + 8 + 42 + 5 + 6 = 65 wire values, arrays expanded).
MAX_VALUES = 72

# ----- wire types (struct format characters of pymavlink's unpackers) -----
T_F32, T_F64, T_U8, T_I8, T_U16, T_I16, T_U32, T_I32, T_U64, T_I64 = range(10)
_TYPE_OF_FORMAT = {"f": T_F32, "d": T_F64, "B": T_U8, "c": T_U8, "b": T_I8, "H": T_U16, "h": T_I16, "I": T_U32,
                   "i": T_I32, "Q": T_U64, "q": T_I64}
# layout rows: L_COUNT values, L_MSGID, L_CRC_EXTRA, then one wire type per value
L_COUNT = 0
L_MSGID = 1
L_CRC_EXTRA = 2
L_TYPES = 3
# link header rows (int64): the next sequence number, ids, what to do, and what the last run produced
H_SEQ = 0
H_SYSID = 1
H_COMPID = 2
H_MODE = 3
H_COUNT = 4  # messages the last run filled on the link
H_BYTES = 5  # bytes of frames it wrote (MODE_FRAMES)
H_SIZE = 6
MODE_FRAMES = 0  # fill and frame (an unsigned MAVLink 2 link)
MODE_VALUES = 1  # fill only: the server frames them through pymavlink (signing, MAVLink 1)
MODE_SCHEDULE = 2  # only keep the schedule (nobody to send to: nothing is packed, as UdpLink.send_all)
#: MAVLink 2's start byte, header length (start byte included) and checksum length.
STX_V2 = 0xFD
HEADER_BYTES = 10
CRC_BYTES = 2
#: Frame bytes one link may write per run: every kind once, at its longest (ODOMETRY: 232 payload bytes).
OUT_BYTES = 4096
#: A schedule entry that is never due (no stream on).
NEVER_US = np.iinfo(np.int64).max


def wire_types(cls) -> list[int]:
    """The wire type (T_*) of every value of a pymavlink message class, arrays expanded, in wire order."""
    out = []
    count = ""
    for ch in cls.unpacker.format.lstrip("<"):
        if ch.isdigit():
            count += ch
            continue
        out.extend([_TYPE_OF_FORMAT[ch]] * (int(count) if count else 1))
        count = ""
    return out


def message_class(dialect, name: str):
    """pymavlink's generated class of a message."""
    return getattr(dialect, f"MAVLink_{name.lower()}_message")


def layouts(dialect) -> np.ndarray:
    """The layout row of every kind (L_*): value count, message id, CRC extra, wire types."""
    out = np.zeros((len(KINDS), L_TYPES + MAX_VALUES), dtype=np.int64)
    for k, name in enumerate(KINDS):
        cls = message_class(dialect, name)
        types = wire_types(cls)
        out[k, L_COUNT] = len(types)
        out[k, L_MSGID] = cls.id
        out[k, L_CRC_EXTRA] = cls.crc_extra
        out[k, L_TYPES:L_TYPES + len(types)] = types
    return out


def value_setter(cls):
    """A function (message, values) setting every field of a pymavlink message from its wire-order values (ints
    as int, floats as float, arrays as lists): the message another framer packs to the same bytes."""
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    types = wire_types(cls)
    plan = []
    start = 0
    for name in cls.ordered_fieldnames:
        length = lengths[name]
        is_int = types[start] not in (T_F32, T_F64)
        plan.append((name, start, length, is_int))
        start += max(length, 1)

    def set_values(msg, values) -> None:
        v = values.tolist()
        for name, first, length, is_int in plan:
            if length:
                part = v[first:first + length]
                setattr(msg, name, [int(c) for c in part] if is_int else part)
            else:
                setattr(msg, name, int(v[first]) if is_int else v[first])
    return set_values


# ----- the fills (each writes its kind's values in KINDS order; numbers in the message's own units) -----


@njit(cache=True)
def _quat(x):
    """The estimate's attitude as MAVLink's (w, x, y, z) FRD body to NED."""
    return _quat_ned_frd(x[X_QUAT], x[X_QUAT + 1], x[X_QUAT + 2], x[X_QUAT + 3])


@njit(cache=True)
def _rates_frd(obs, v, i):
    """Body rates FRD rad/s into v[i:i + 3] (obs: the inner loop's observation, FLU)."""
    v[i] = obs[O_OMEGA]
    v[i + 1] = -obs[O_OMEGA + 1]
    v[i + 2] = -obs[O_OMEGA + 2]


@njit(cache=True)
def _ned_to_frd_row(q, row, n, e, d):
    """Row `row` of the rotation taking NED vectors into the FRD body (the transpose of quat_to_rotmat of q, NED
    FRD attitude) applied to (n, e, d), summed from 0.0 as the telemetry always did (never -0)."""
    w, x, y, z = q
    if row == 0:
        r0, r1, r2 = 1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + w * z), 2.0 * (x * z - w * y)
    elif row == 1:
        r0, r1, r2 = 2.0 * (x * y - w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z + w * x)
    else:
        r0, r1, r2 = 2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)
    return 0.0 + r0 * n + r1 * e + r2 * d


@njit(cache=True)
def _global_int(scal, north, east, down):
    """(lat_e7, lon_e7, alt_mm AMSL) as floats of a local NED position (m) through the home projection."""
    p = SC_PROJECTION
    lat, lon, alt = _reproject(scal[p], scal[p + 1], scal[p + 2], scal[p + 3], scal[p + 4], north, east, down)
    return _round_half_away(lat * 1e7), _round_half_away(lon * 1e7), _round_half_away(alt * 1e3)


@njit(cache=True)
def fill(kind, scal, x, obs, cmd, ref, aref, home, sens, v):
    """Write the values of stream `kind` (K_*) into v, in wire order: from the scalars (SC_*), the estimate x
    (sitl.dynamics X_*: world z-up, body FLU), the observation obs (O_*), the command [u1 N, tau N m FLU], the
    reference ref (R_*), the attitude setpoint aref (A_*, used when scal[SC_AREF]), home (world z-up, m) and the
    sensor readings sens (sitl.sensors OUT_*)."""
    t_us = scal[SC_TIME_US]
    t_ms = t_us // 1000.0
    if kind == K_ATTITUDE:
        q = _quat(x)
        roll, pitch, yaw = _euler_ned(q[0], q[1], q[2], q[3])
        v[0] = t_ms
        v[1] = roll
        v[2] = pitch
        v[3] = yaw
        _rates_frd(obs, v, 4)
    elif kind == K_ATTITUDE_QUATERNION:
        q = _quat(x)
        v[0] = t_ms
        for i in range(4):
            v[1 + i] = q[i]
            v[8 + i] = 0.0  # repr_offset_q: none
        _rates_frd(obs, v, 5)
    elif kind == K_LOCAL_POSITION_NED:
        v[0] = t_ms
        v[1] = x[X_POS + 1]
        v[2] = x[X_POS]
        v[3] = -x[X_POS + 2]
        v[4] = x[X_VEL + 1]
        v[5] = x[X_VEL]
        v[6] = -x[X_VEL + 2]
    elif kind == K_GLOBAL_POSITION_INT:
        q = _quat(x)
        _, _, yaw = _euler_ned(q[0], q[1], q[2], q[3])
        down = -x[X_POS + 2]
        lat, lon, alt = _global_int(scal, x[X_POS + 1], x[X_POS], down)
        v[0] = t_ms
        v[1] = lat
        v[2] = lon
        v[3] = alt
        v[4] = round((-home[2] - down) * 1000)  # above home, mm
        v[5] = round(x[X_VEL + 1] * 100)
        v[6] = round(x[X_VEL] * 100)
        v[7] = round(-x[X_VEL + 2] * 100)
        v[8] = _heading_cdeg(yaw)
    elif kind == K_ATTITUDE_TARGET:
        v[0] = t_ms
        if scal[SC_AREF] > 0.5:  # the inner loop flown directly (SET_ATTITUDE_TARGET, stick modes): its setpoint
            qz = euler_zxy_to_quat(aref[A_EULER], aref[A_EULER + 1], aref[A_EULER + 2])
            v[5] = aref[A_BODY_RATE]
            v[6] = -aref[A_BODY_RATE + 1]
            v[7] = -aref[A_BODY_RATE + 2]
            v[9] = ATTITUDE_IGNORE if aref[A_RATE_ONLY] > 0.5 else 0
        else:  # the attitude that points the thrust along the reference acceleration
            yaw = ref[R_YAW]
            phi, theta = tilt_from_acceleration(ref[R_ACC], ref[R_ACC + 1], ref[R_ACC + 2], yaw, GRAVITY_M_S2, True)
            qz = euler_zxy_to_quat(phi, theta, yaw)
            v[5] = 0.0
            v[6] = 0.0
            v[7] = -ref[R_YAW_RATE]
            v[9] = 0
        q = _quat_ned_frd(qz[0], qz[1], qz[2], qz[3])
        for i in range(4):
            v[1 + i] = q[i]
        v[8] = max(0.0, min(1.0, cmd[0] / scal[SC_THRUST_MAX_N]))
    elif kind == K_POSITION_TARGET_LOCAL_NED:
        v[0] = t_ms
        for i, base in enumerate((R_POS, R_VEL, R_ACC)):
            v[1 + 3 * i] = ref[base + 1]
            v[2 + 3 * i] = ref[base]
            v[3 + 3 * i] = -ref[base + 2]
        v[10] = _wrap_pi(0.5 * math.pi - ref[R_YAW])
        v[11] = -ref[R_YAW_RATE]
        v[12] = 0  # type_mask: every field valid
        v[13] = FRAME_LOCAL_NED
    elif kind == K_ACTUATOR_CONTROL_TARGET:
        v[0] = t_us
        v[1] = cmd[1]  # controls[0:3]: body torques N m FRD, controls[3]: u1 N
        v[2] = -cmd[2]
        v[3] = -cmd[3]
        v[4] = cmd[0]
        for i in range(5, 9):
            v[i] = 0.0
        v[9] = 0  # group_mlx
    elif kind == K_HIGHRES_IMU:
        _highres_imu(scal, x, obs, cmd, sens, v)
    elif kind == K_ODOMETRY:
        q = _quat(x)
        vn, ve, vd = x[X_VEL + 1], x[X_VEL], -x[X_VEL + 2]
        v[0] = t_us
        v[1] = x[X_POS + 1]
        v[2] = x[X_POS]
        v[3] = -x[X_POS + 2]
        for i in range(4):
            v[4 + i] = q[i]
        for row in range(3):
            v[8 + row] = _ned_to_frd_row(q, row, vn, ve, vd)
        _rates_frd(obs, v, 11)
        for i in range(14, 56):  # covariances unknown: NaN first, as PX4 sends without an estimate of them
            v[i] = 0.0
        v[14] = math.nan
        v[35] = math.nan
        v[56] = FRAME_LOCAL_NED
        v[57] = FRAME_BODY_FRD
        v[58] = 0  # reset_counter
        v[59] = 0  # estimator_type
        v[60] = ODOMETRY_QUALITY


@njit(cache=True)
def _highres_imu(scal, x, obs, cmd, sens, v):
    """HIGHRES_IMU: the IMU, magnetometer and barometer (realistic profiles: their noisy, biased readings, body FRD;
    fields a profile has no sensor for are 0 and not flagged updated); on the seed profile from the state."""
    v[0] = scal[SC_TIME_US]
    v[11] = 0.0  # diff_pressure
    v[13] = SENSOR_TEMPERATURE_C
    v[15] = 0  # id
    sensors = scal[SC_SENSORS]
    if sensors < 0.0:
        f_up = _specific_force_up(cmd[0], scal[SC_MASS_KG], scal[SC_HOVER_N], scal[SC_ON_GROUND] > 0.5)
        v[1] = 0.0
        v[2] = -0.0
        v[3] = -f_up
        _rates_frd(obs, v, 4)
        q = _quat(x)
        for row in range(3):
            v[7 + row] = _ned_to_frd_row(q, row, MAG_NED_GAUSS[0], MAG_NED_GAUSS[1], MAG_NED_GAUSS[2])
        alt = _global_int(scal, x[X_POS + 1], x[X_POS], -x[X_POS + 2])[2] / 1000.0  # GLOBAL_POSITION_INT's, m
        v[10] = _pressure_hpa(alt)
        v[12] = alt
        v[14] = HIGHRES_IMU_ALL
        return
    bits = int(sensors)
    updated = HIGHRES_IMU_TEMPERATURE
    for i in range(1, 11):
        v[i] = 0.0
    v[12] = 0.0
    if bits & SENSOR_IMU:
        v[1] = sens[OUT_IMU + IO_ACCEL]
        v[2] = -sens[OUT_IMU + IO_ACCEL + 1]
        v[3] = -sens[OUT_IMU + IO_ACCEL + 2]
        v[4] = sens[OUT_IMU + IO_GYRO]
        v[5] = -sens[OUT_IMU + IO_GYRO + 1]
        v[6] = -sens[OUT_IMU + IO_GYRO + 2]
        updated |= HIGHRES_IMU_ACCEL | HIGHRES_IMU_GYRO
    if bits & SENSOR_MAG:
        v[7] = sens[OUT_MAG + MO_FIELD]
        v[8] = -sens[OUT_MAG + MO_FIELD + 1]
        v[9] = -sens[OUT_MAG + MO_FIELD + 2]
        updated |= HIGHRES_IMU_MAG
    if bits & SENSOR_BARO:
        alt = scal[SC_PROJECTION + 4] + sens[OUT_BARO + BO_ALT_M]
        v[10] = _pressure_hpa(alt)
        v[12] = alt
        updated |= HIGHRES_IMU_PRESSURE
    v[14] = updated


# ----- framing -----


@njit(cache=True)
def _crc_byte(crc, b):
    """CRC-16/MCRF4XX (X.25) of one more byte."""
    tmp = b ^ (crc & 0xFF)
    tmp = (tmp ^ (tmp << 4)) & 0xFF
    return ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF


@njit(cache=True)
def encode(layout, v, seq, sysid, compid, out, pos, f32, f64):
    """Append the MAVLink 2 frame (unsigned) of values v with layout row `layout` (L_*) to out at pos; the new end.
    f32, f64: one-element scratch arrays (their bytes give the floats' bit patterns)."""
    p = pos + HEADER_BYTES
    b32 = f32.view(np.uint32)
    b64 = f64.view(np.uint64)
    for i in range(layout[L_COUNT]):
        t = layout[L_TYPES + i]
        if t == T_F32:
            f32[0] = v[i]
            bits = np.int64(b32[0])
            size = 4
        elif t == T_F64:
            f64[0] = v[i]
            bits = np.int64(b64[0])
            size = 8
        else:
            bits = np.int64(v[i])
            size = 1 if t <= T_I8 else 2 if t <= T_I16 else 4 if t <= T_I32 else 8
        for j in range(size):
            out[p] = (bits >> (8 * j)) & 0xFF
            p += 1
    n = p - pos - HEADER_BYTES
    while n > 1 and out[pos + HEADER_BYTES + n - 1] == 0:  # MAVLink 2 drops the payload's trailing zeros
        n -= 1
    msgid = layout[L_MSGID]
    out[pos] = STX_V2
    out[pos + 1] = n
    out[pos + 2] = 0  # incompat flags: unsigned
    out[pos + 3] = 0
    out[pos + 4] = seq
    out[pos + 5] = sysid
    out[pos + 6] = compid
    out[pos + 7] = msgid & 0xFF
    out[pos + 8] = (msgid >> 8) & 0xFF
    out[pos + 9] = (msgid >> 16) & 0xFF
    end = pos + HEADER_BYTES + n
    crc = 0xFFFF
    for i in range(pos + 1, end):
        crc = _crc_byte(crc, out[i])
    crc = _crc_byte(crc, layout[L_CRC_EXTRA])
    out[end] = crc & 0xFF
    out[end + 1] = crc >> 8
    return end + CRC_BYTES


@njit(cache=True)
def run_links(now_us, scal, x, obs, cmd, ref, aref, home, sens, layout, sched, hdr, vals, out, due, ends):
    """Every compiled stream of every link due at now_us (us): rescheduled (PX4's phase kept, missed slots
    skipped), filled into vals[link, kind] and, on a MODE_FRAMES link, framed into out[link] (ends: each frame's
    end; hdr's sequence advanced); due[link, :count] the kinds in the order sent. sched[link, kind] = (interval
    us, <= 0 off; next send us). Returns the earliest next send time of any stream that is on (us)."""
    f32 = np.zeros(1, np.float32)
    f64 = np.zeros(1, np.float64)
    earliest = NEVER_US
    for lk in range(sched.shape[0]):
        mode = hdr[lk, H_MODE]
        seq = hdr[lk, H_SEQ]
        pos = 0
        count = 0
        for k in range(sched.shape[1]):
            interval = sched[lk, k, 0]
            if interval <= 0:
                continue
            nxt = sched[lk, k, 1]
            if now_us >= nxt:
                nxt += interval
                if nxt <= now_us:
                    nxt = now_us + interval
                sched[lk, k, 1] = nxt
                if mode != MODE_SCHEDULE:
                    fill(k, scal, x, obs, cmd, ref, aref, home, sens, vals[lk, k])
                    if mode == MODE_FRAMES:
                        pos = encode(layout[k], vals[lk, k], seq, hdr[lk, H_SYSID], hdr[lk, H_COMPID], out[lk], pos,
                                     f32, f64)
                        seq = (seq + 1) & 0xFF
                        ends[lk, count] = pos
                    due[lk, count] = k
                    count += 1
            if nxt < earliest:
                earliest = nxt
        hdr[lk, H_SEQ] = seq
        hdr[lk, H_COUNT] = count
        hdr[lk, H_BYTES] = pos
    return earliest


class TelemetryInputs:
    """What the compiled fills read of one vehicle at one instant: the scalars (SC_*) and the vehicle's arrays."""

    def __init__(self, projection: frames.LocalProjection) -> None:
        self.scal = np.zeros(SC_SIZE)
        self.scal[SC_PROJECTION:SC_PROJECTION + 5] = projection.packed
        self._no_aref = np.zeros(A_SIZE)
        self._no_sensors = np.zeros(1)
        self._plant = None  # the plant parameters the scalars hold
        self.arrays: tuple = ()

    def gather(self, vehicle) -> tuple:
        """Refresh from the vehicle now; (scal, x, obs, cmd, ref, aref, home, sens) as `fill` takes them."""
        scal = self.scal
        plant = vehicle.plant
        if plant is not self._plant:  # a new vehicle, or SIM_DRAG replaced the plant's parameters
            self._plant = plant
            scal[SC_THRUST_MAX_N] = plant.thrust_max_n
            scal[SC_MASS_KG] = plant.mass_kg
            scal[SC_HOVER_N] = plant.hover_thrust_n
        readings = vehicle.sensor_readings
        if readings is None:
            scal[SC_SENSORS] = -1.0
            sens = self._no_sensors
        else:
            suite, sens = readings
            scal[SC_SENSORS] = ((SENSOR_IMU if suite.imu is not None else 0) | (SENSOR_MAG if suite.mag is not None
                                else 0) | (SENSOR_BARO if suite.baro is not None else 0))
        scal[SC_TIME_US] = vehicle.quad.clock.time_us
        scal[SC_ON_GROUND] = 1.0 if vehicle.on_ground else 0.0
        aref = vehicle.active_aref
        scal[SC_AREF] = 0.0 if aref is None else 1.0
        self.arrays = (scal, vehicle.state_x, vehicle.obs, vehicle.command, vehicle.ref,
                       self._no_aref if aref is None else aref, vehicle.home_position_m, sens)
        return self.arrays


def _link_arrays(n: int) -> tuple:
    """run_links' per-link arrays for n links: (sched, hdr, vals, out, due, ends), zeroed."""
    kinds = len(KINDS)
    return (np.zeros((n, kinds, 2), dtype=np.int64), np.zeros((n, H_SIZE), dtype=np.int64),
            np.zeros((n, kinds, MAX_VALUES)), np.zeros((n, OUT_BYTES), dtype=np.uint8),
            np.zeros((n, kinds), dtype=np.int64), np.zeros((n, kinds), dtype=np.int64))


class CompiledTelemetry:
    """The compiled streams of one server's links: their schedules (bound to each link's CompiledStream objects),
    the output buffers, and the per-tick call (`run`, then `emit` per link, before anything else is packed on it)."""

    def __init__(self, links: list, projection: frames.LocalProjection, dialect) -> None:
        """links: the server's LinkState objects (`.link` a UdpLink, `.streams` by message name)."""
        self.links = links
        self.layout = layouts(dialect)
        self.sched, self.hdr, self.vals, self.out, self.due, self.ends = _link_arrays(len(links))
        self.inputs = TelemetryInputs(projection)
        #: the earliest next send time (us) of any compiled stream on any link: no call before it
        self.next_due_us = 0
        for i, ls in enumerate(links):
            for name, k in KIND_OF.items():
                ls.streams[name].bind(self.sched[i, k])

    def run(self, vehicle, now_us: int) -> bool:
        """Fill (and frame, on a link that frames itself) every compiled stream due at now_us; False if none was."""
        if now_us < self.next_due_us:
            return False
        hdr = self.hdr
        for i, ls in enumerate(self.links):
            link = ls.link
            mav = link.mav
            row = hdr[i]
            if not link.destinations():
                row[H_MODE] = MODE_SCHEDULE
            else:
                row[H_MODE] = MODE_FRAMES if link.packer.frames_itself else MODE_VALUES
                row[H_SEQ] = mav.seq
                row[H_SYSID] = mav.srcSystem
                row[H_COMPID] = mav.srcComponent
        self.next_due_us = run_links(now_us, *self.inputs.gather(vehicle), self.layout, self.sched, hdr, self.vals,
                                     self.out, self.due, self.ends)
        return True

    def emit(self, index: int, ls, set_values) -> None:
        """Queue what the last run filled for link `index` (ls): its frames, or pymavlink messages built by
        set_values(message, values) from its values (framed, and signed, by the link)."""
        row = self.hdr[index]
        count = int(row[H_COUNT])
        if not count:
            return
        link = ls.link
        if row[H_MODE] == MODE_FRAMES:
            link.send_frames(self.out[index, :row[H_BYTES]].tobytes(), self.ends[index, :count].tolist())
            link.mav.seq = int(row[H_SEQ])
            return
        msgs = []
        for k in self.due[index, :count].tolist():
            msg = ls.streams[KINDS_BY_INDEX[k]].message_for(link.mav)
            set_values(msg, self.vals[index, k])
            msgs.append(msg)
        link.send_all(msgs)


def warm_up(vehicle, projection: frames.LocalProjection, dialect) -> None:
    """Compile (or load from the cache) run_links, every fill and the encoder: one run of every kind on a scratch
    link that frames and one that only fills (flightstack.warmup, before the ready line)."""
    sched, hdr, vals, out, due, ends = _link_arrays(2)
    sched[:, :, 0] = 1  # every kind on, due now
    hdr[1, H_MODE] = MODE_VALUES
    run_links(0, *TelemetryInputs(projection).gather(vehicle), layouts(dialect), sched, hdr, vals, out, due, ends)


def fill_one(kind: int, vehicle, projection: frames.LocalProjection) -> np.ndarray:
    """The wire-order values of one stream of `kind` for the vehicle now (the compiled fill, called once)."""
    values = np.zeros(MAX_VALUES)
    fill(kind, *TelemetryInputs(projection).gather(vehicle), values)
    return values


__all__ = ["KINDS", "KIND_OF", "MAX_VALUES", "CompiledTelemetry", "TelemetryInputs", "encode", "fill", "fill_one",
           "layouts", "message_class", "pressure_hpa", "run_links", "specific_force_up_m_s2", "value_setter",
           "warm_up", "wire_types"]
