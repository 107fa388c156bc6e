"""The one place where the simulator's z-up world meets MAVLink's NED; nothing else in the project flips signs.

Conventions
-----------
World frames
    Simulator world (``sitl``): ENU, x = east, y = north, z = up (metres, m/s, m/s^2).
    MAVLink / PX4 local frame (``LOCAL_POSITION_NED`` ...): NED, north = y_enu, east = x_enu, down = -z_enu.
    Both directions of the map are the same matrix ``M = [[0, 1, 0], [1, 0, 0], [0, 0, -1]]`` (a proper rotation,
    180 deg about the horizontal axis halfway between north and east), so ``M @ M = I``.

Body frames
    Simulator body: FLU, x forward, y left, z up along the thrust.
    MAVLink / PX4 body: FRD, ``(x, -y, -z)`` of FLU, i.e. ``F = diag(1, -1, -1)`` (180 deg about forward).
    Body rates, torques and forces convert with ``F``: a FLU yaw rate +r (nose to the left) is FRD yaw rate -r.

Attitude
    Quaternions are ``(w, x, y, z)`` numpy arrays that rotate body vectors into the world frame, as in
    ``sitl.rotation``. ``q_ned_frd = q_NED<-ENU * q_enu_flu * q_FLU<-FRD`` (rotation matrices
    ``R_ned_frd = M @ R_enu_flu @ F``). Outputs are unit quaternions with ``w >= 0``.
    MAVLink Euler angles (``ATTITUDE``) are aerospace ZYX: ``R = Rz(yaw) Ry(pitch) Rx(roll)`` of the NED/FRD
    quaternion; roll > 0 is right wing down, pitch > 0 nose up, yaw > 0 clockwise from north seen from above.
    The simulator's Euler set is ZXY (``sitl.rotation``): its theta > 0 is nose DOWN, its phi > 0 is right wing down.

Heading
    ENU yaw is the heading of the body x axis measured counter-clockwise from east; NED yaw is measured clockwise
    from north: ``yaw_ned = pi/2 - yaw_enu``, wrapped to [-pi, pi). For a vehicle tilted about only one of its
    axes ENU yaw equals the ZXY psi of ``sitl.rotation``; with both roll and pitch it does not (ZXY psi is the
    heading of the body y axis minus 90 deg), so convert attitudes through the quaternion, not through psi.

Global positions
    ``LocalProjection`` is PX4's azimuthal equidistant projection (``MapProjection`` in ``src/lib/geo/geo.cpp``)
    on a sphere of radius ``CONSTANTS_RADIUS_OF_EARTH`` = 6371000 m around a home (lat, lon in degrees, alt AMSL
    metres); ``down = alt_home - alt``. It is computed in double precision throughout (PX4 keeps x, y in float).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "CONSTANTS_RADIUS_OF_EARTH",
    "GLOBAL_FRAMES",
    "GlobalTargetError",
    "LocalProjection",
    "global_command_to_enu",
    "global_frame_altitude",
    "global_position_of_enu",
    "heading_cdeg",
    "enu_to_ned",
    "body_rates_frd_to_flu",
    "enu_to_ned_xyz",
    "euler_zxy_from_euler_ned",
    "euler_zxy_from_quat_ned_frd",
    "sticks_to_world_xy",
    "yaw_rate_ned_to_enu",
    "euler_ned_from_quat",
    "euler_ned_from_quat_wxyz",
    "flu_to_frd",
    "flu_to_frd_xyz",
    "frd_to_flu",
    "ned_to_enu",
    "quat_enu_flu_to_ned_frd",
    "quat_enu_flu_to_ned_frd_wxyz",
    "quat_from_euler_ned",
    "quat_ned_frd_to_enu_flu",
    "reproject",
    "round_half_away_float",
    "wrap_pi",
    "wrap_pi_float",
    "yaw_enu_to_ned",
    "yaw_ned_to_enu",
]

CONSTANTS_RADIUS_OF_EARTH = 6371000.0  # m, PX4 src/lib/geo/geo.h

_SQRT_HALF = math.sqrt(0.5)
# q_NED<-ENU: 180 deg about (1, 1, 0)/sqrt(2); it is its own inverse as a rotation.
_Q_NED_ENU = np.array([0.0, _SQRT_HALF, _SQRT_HALF, 0.0])
# q_FLU<-FRD: 180 deg about body x; also its own inverse as a rotation.
_Q_FLU_FRD = np.array([0.0, 1.0, 0.0, 0.0])
# PX4 matrix::Euler: within this distance (rad) of pitch = +-90 deg, roll is set to 0 and yaw takes all of it.
_GIMBAL_LOCK_RAD = 1.0e-3


# ---------------------------------------------------------------------------------------------------------------
# Vectors
# ---------------------------------------------------------------------------------------------------------------


def _as_vectors(v: np.ndarray) -> np.ndarray:
    arr = np.asarray(v, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != 3:
        raise ValueError(f"expected vectors of shape (3,) or (N, 3), got {arr.shape}")
    return arr


def enu_to_ned(v: np.ndarray) -> np.ndarray:
    """World vector(s) (3,) or (N, 3) from ENU (east, north, up) to NED (north, east, down); any unit."""
    a = _as_vectors(v)
    if a.ndim == 1:
        return np.array((a[1], a[0], -a[2]))
    return np.stack([a[..., 1], a[..., 0], -a[..., 2]], axis=-1)


def ned_to_enu(v: np.ndarray) -> np.ndarray:
    """World vector(s) (3,) or (N, 3) from NED (north, east, down) to ENU (east, north, up); any unit."""
    a = _as_vectors(v)
    if a.ndim == 1:
        return np.array((a[1], a[0], -a[2]))
    return np.stack([a[..., 1], a[..., 0], -a[..., 2]], axis=-1)


def flu_to_frd(v: np.ndarray) -> np.ndarray:
    """Body vector(s) (3,) or (N, 3) (rates rad/s, torques N m, forces N) from FLU to FRD: (x, -y, -z)."""
    a = _as_vectors(v)
    if a.ndim == 1:
        return np.array((a[0], -a[1], -a[2]))
    return np.stack([a[..., 0], -a[..., 1], -a[..., 2]], axis=-1)


def enu_to_ned_xyz(x: float, y: float, z: float) -> tuple[float, float, float]:
    """enu_to_ned of one world vector in plain floats (east, north, up) -> (north, east, down)."""
    return y, x, -z


def flu_to_frd_xyz(x: float, y: float, z: float) -> tuple[float, float, float]:
    """flu_to_frd of one body vector in plain floats: (x, -y, -z)."""
    return x, -y, -z


def frd_to_flu(v: np.ndarray) -> np.ndarray:
    """Body vector(s) (3,) or (N, 3) (rates rad/s, torques N m, forces N) from FRD to FLU: (x, -y, -z)."""
    a = _as_vectors(v)
    if a.ndim == 1:
        return np.array((a[0], -a[1], -a[2]))
    return np.stack([a[..., 0], -a[..., 1], -a[..., 2]], axis=-1)


# ---------------------------------------------------------------------------------------------------------------
# Quaternions and Euler angles
# ---------------------------------------------------------------------------------------------------------------


def _as_quats(q: np.ndarray) -> np.ndarray:
    arr = np.asarray(q, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != 4:
        raise ValueError(f"expected quaternions (w, x, y, z) of shape (4,) or (N, 4), got {arr.shape}")
    return arr


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of (w, x, y, z) quaternions, broadcast over leading axes."""
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def _canonical(q: np.ndarray) -> np.ndarray:
    """Unit quaternion(s) with w >= 0; raises ValueError on a zero or non-finite quaternion."""
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if not np.all(np.isfinite(norm)) or np.any(norm < 1.0e-12):
        raise ValueError("quaternion must be finite and non-zero")
    out = q / norm
    return np.where(out[..., :1] < 0.0, -out, out)


def _convert_one(q: np.ndarray) -> np.ndarray:
    """q_NED<-ENU * q * q_FLU<-FRD for one quaternion, as an array."""
    return np.array(quat_enu_flu_to_ned_frd_wxyz(*(float(c) for c in q)))


def quat_enu_flu_to_ned_frd_wxyz(w: float, x: float, y: float, z: float) -> tuple[float, float, float, float]:
    """quat_enu_flu_to_ned_frd of one quaternion in plain floats (w, x, y, z) (the hot path of the telemetry)."""
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(n) or n < 1.0e-12:
        raise ValueError("quaternion must be finite and non-zero")
    h = _SQRT_HALF / n
    # p = (0, h, h, 0) * q, then p * (0, 1, 0, 0) = (-p_x, p_w, p_z, -p_y)
    pw = -h * (x + y)
    px = h * (w + z)
    py = h * (w - z)
    pz = h * (y - x)
    if -px < 0.0:
        return px, -pw, -pz, py
    return -px, pw, pz, -py


def quat_enu_flu_to_ned_frd(q: np.ndarray) -> np.ndarray:
    """Attitude (w, x, y, z), (4,) or (N, 4): simulator FLU-body-to-ENU into MAVLink FRD-body-to-NED, w >= 0."""
    arr = np.asarray(q, dtype=float)
    if arr.shape == (4,):
        return _convert_one(arr)
    return _canonical(_quat_mul(_quat_mul(_Q_NED_ENU, _as_quats(q)), _Q_FLU_FRD))


def quat_ned_frd_to_enu_flu(q: np.ndarray) -> np.ndarray:
    """Attitude (w, x, y, z), (4,) or (N, 4): MAVLink FRD-body-to-NED into simulator FLU-body-to-ENU, w >= 0."""
    # Both fixed rotations are 180 deg turns, so each is its own inverse (up to the sign _canonical removes).
    return _canonical(_quat_mul(_quat_mul(_Q_NED_ENU, _as_quats(q)), _Q_FLU_FRD))


def wrap_pi_float(angle_rad: float) -> float:
    """One angle in rad wrapped to [-pi, pi) (plain float arithmetic; flightstack.mavlink.compiled compiles it)."""
    wrapped = (angle_rad + math.pi) % (2.0 * math.pi) - math.pi
    return wrapped - 2.0 * math.pi if wrapped >= math.pi else wrapped


def wrap_pi(angle_rad: float | np.ndarray) -> float | np.ndarray:
    """Angle(s) in rad wrapped to [-pi, pi)."""
    if isinstance(angle_rad, float):
        return wrap_pi_float(angle_rad)
    wrapped = np.mod(np.asarray(angle_rad, dtype=float) + math.pi, 2.0 * math.pi) - math.pi
    # np.mod can round up to exactly 2 pi for tiny negative inputs; keep the half-open interval.
    wrapped = np.where(wrapped >= math.pi, wrapped - 2.0 * math.pi, wrapped)
    return float(wrapped) if wrapped.ndim == 0 else wrapped


def _euler_one(q: np.ndarray) -> tuple[float, float, float]:
    """euler_ned_from_quat for one quaternion array."""
    return euler_ned_from_quat_wxyz(*(float(c) for c in q))


def euler_ned_from_quat_wxyz(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """euler_ned_from_quat of one FRD-to-NED quaternion in plain floats (w, x, y, z): (roll, pitch, yaw) rad."""
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(n) or n < 1.0e-12:
        raise ValueError("quaternion must be finite and non-zero")
    w, x, y, z = w / n, x / n, y / n, z / n
    r20 = 2.0 * (x * z - w * y)
    pitch = math.asin(max(-1.0, min(1.0, -r20)))
    if abs(pitch - 0.5 * math.pi) < _GIMBAL_LOCK_RAD:
        roll, yaw = 0.0, math.atan2(2.0 * (y * z - w * x), 2.0 * (x * z + w * y))
    elif abs(pitch + 0.5 * math.pi) < _GIMBAL_LOCK_RAD:
        roll, yaw = 0.0, math.atan2(-2.0 * (y * z - w * x), -2.0 * (x * z + w * y))
    else:
        roll = math.atan2(2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y))
        yaw = math.atan2(2.0 * (x * y + w * z), 1.0 - 2.0 * (y * y + z * z))
    yaw = (yaw + math.pi) % (2.0 * math.pi) - math.pi
    if yaw >= math.pi:
        yaw -= 2.0 * math.pi
    return roll, pitch, yaw


def euler_ned_from_quat(q_ned_frd: np.ndarray) -> tuple[float, float, float] | tuple[np.ndarray, ...]:
    """Aerospace ZYX (roll, pitch, yaw) in rad of an FRD-to-NED quaternion, as in MAVLink ATTITUDE; yaw in [-pi, pi)."""
    arr = np.asarray(q_ned_frd, dtype=float)
    if arr.shape == (4,):
        return _euler_one(arr)
    q = _canonical(_as_quats(q_ned_frd))
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    r00 = 1.0 - 2.0 * (y * y + z * z)
    r10 = 2.0 * (x * y + w * z)
    r20 = 2.0 * (x * z - w * y)
    r21 = 2.0 * (y * z + w * x)
    r22 = 1.0 - 2.0 * (x * x + y * y)
    r02 = 2.0 * (x * z + w * y)
    r12 = 2.0 * (y * z - w * x)
    pitch = np.arcsin(np.clip(-r20, -1.0, 1.0))
    # Same gimbal-lock handling as PX4 matrix::Euler(const Dcm &): roll = 0 there, yaw absorbs the rotation.
    up = np.abs(pitch - 0.5 * math.pi) < _GIMBAL_LOCK_RAD
    down = np.abs(pitch + 0.5 * math.pi) < _GIMBAL_LOCK_RAD
    roll = np.where(up | down, 0.0, np.arctan2(r21, r22))
    yaw = np.where(up, np.arctan2(r12, r02), np.where(down, np.arctan2(-r12, -r02), np.arctan2(r10, r00)))
    yaw = np.asarray(wrap_pi(yaw))
    if roll.ndim == 0:
        return float(roll), float(pitch), float(yaw)
    return roll, pitch, yaw


def quat_from_euler_ned(
    roll_rad: float | np.ndarray, pitch_rad: float | np.ndarray, yaw_rad: float | np.ndarray
) -> np.ndarray:
    """FRD-to-NED quaternion (w, x, y, z), w >= 0, of aerospace ZYX angles in rad: Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = np.cos(0.5 * np.asarray(roll_rad, dtype=float)), np.sin(0.5 * np.asarray(roll_rad, dtype=float))
    cp, sp = np.cos(0.5 * np.asarray(pitch_rad, dtype=float)), np.sin(0.5 * np.asarray(pitch_rad, dtype=float))
    cy, sy = np.cos(0.5 * np.asarray(yaw_rad, dtype=float)), np.sin(0.5 * np.asarray(yaw_rad, dtype=float))
    q = np.stack(
        np.broadcast_arrays(
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ),
        axis=-1,
    )
    return _canonical(q)


def heading_cdeg(yaw_rad: float) -> int:
    """A NED heading in rad as MAVLink's centidegrees in [0, 36000) (GLOBAL_POSITION_INT.hdg, GPS_RAW_INT.cog)."""
    return int(round(math.degrees(yaw_rad) % 360.0 * 100)) % 36000


def yaw_enu_to_ned(yaw_enu_rad: float | np.ndarray) -> float | np.ndarray:
    """NED heading in rad (clockwise from north) of an ENU heading (counter-clockwise from east), in [-pi, pi)."""
    if isinstance(yaw_enu_rad, float):
        return wrap_pi_float(0.5 * math.pi - yaw_enu_rad)
    return wrap_pi(0.5 * math.pi - np.asarray(yaw_enu_rad, dtype=float))


def yaw_ned_to_enu(yaw_ned_rad: float | np.ndarray) -> float | np.ndarray:
    """ENU heading in rad (counter-clockwise from east) of a NED heading (clockwise from north), in [-pi, pi)."""
    return wrap_pi(0.5 * math.pi - np.asarray(yaw_ned_rad, dtype=float))


def yaw_rate_ned_to_enu(yaw_rate_ned_rad_s: float) -> float:
    """ENU yaw rate (counter-clockwise seen from above, rad/s) of a NED one (clockwise): its negative."""
    return -float(yaw_rate_ned_rad_s)


def body_rates_frd_to_flu(p_rad_s: float, q_rad_s: float, r_rad_s: float) -> tuple[float, float, float]:
    """Body rates (rad/s) of the FRD body (MAVLink) in the simulator's FLU body: F = diag(1, -1, -1)."""
    return float(p_rad_s), -float(q_rad_s), -float(r_rad_s)


def euler_zxy_from_quat_ned_frd(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """The simulator's ZXY angles (phi, theta, psi; rad, ENU/FLU, ``sitl.rotation``) of an FRD-to-NED quaternion
    (w, x, y, z) as MAVLink sends it (SET_ATTITUDE_TARGET.q); ValueError if it is not finite or zero."""
    from sitl.rotation import quat_to_euler_zxy

    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(n) or n < 1.0e-12:
        raise ValueError("quaternion must be finite and non-zero")
    q = quat_ned_frd_to_enu_flu(np.array([w, x, y, z]) / n)
    phi, theta, psi = quat_to_euler_zxy(float(q[0]), float(q[1]), float(q[2]), float(q[3]))
    return float(phi), float(theta), float(psi)


def euler_zxy_from_euler_ned(roll_rad: float, pitch_rad: float, yaw_rad: float) -> tuple[float, float, float]:
    """The simulator's ZXY angles (rad) of MAVLink aerospace ZYX angles (roll, pitch, yaw; rad, NED/FRD)."""
    q = quat_from_euler_ned(roll_rad, pitch_rad, yaw_rad)
    return euler_zxy_from_quat_ned_frd(float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def sticks_to_world_xy(forward: float, right: float, yaw_enu_rad: float) -> tuple[float, float]:
    """World ENU (east, north) components of a horizontal vector given along the heading (forward, to the right;
    any unit) of a vehicle with ENU heading yaw_enu_rad (the stick frame of PX4's Position mode)."""
    c, s = math.cos(yaw_enu_rad), math.sin(yaw_enu_rad)
    # forward = (c, s), right = (s, -c) in ENU
    return forward * c + right * s, forward * s - right * c


# ---------------------------------------------------------------------------------------------------------------
# Global <-> local (PX4 MapProjection)
# ---------------------------------------------------------------------------------------------------------------


def round_half_away_float(x: float) -> float:
    """The nearest integer of a float as a float, halves away from zero (unlike Python's round-half-even)."""
    return math.copysign(math.floor(abs(x) + 0.5), x)


def _round_half_away(x: float) -> int:
    """Nearest integer of a finite float, halves away from zero (unlike Python's round-half-even)."""
    if not math.isfinite(x):
        raise ValueError(f"cannot convert {x!r} to an integer field")
    return int(round_half_away_float(x))


def reproject(lat0_rad: float, lon0_rad: float, sin_lat0: float, cos_lat0: float, alt0_m: float, north_m: float,
              east_m: float, down_m: float) -> tuple[float, float, float]:
    """PX4 MapProjection::reproject of a local NED position (m) around a reference (LocalProjection.packed): global
    (lat_deg, lon_deg wrapped to [-180, 180), alt_m AMSL), plain floats (flightstack.mavlink.compiled compiles it)."""
    x = north_m / CONSTANTS_RADIUS_OF_EARTH
    y = east_m / CONSTANTS_RADIUS_OF_EARTH
    c = math.hypot(x, y)
    if c > 0.0:
        sin_c, cos_c = math.sin(c), math.cos(c)
        lat = math.asin(max(-1.0, min(1.0, cos_c * sin_lat0 + x * sin_c * cos_lat0 / c)))
        lon = lon0_rad + math.atan2(y * sin_c, c * cos_lat0 * cos_c - x * sin_lat0 * sin_c)
    else:
        lat, lon = lat0_rad, lon0_rad
    lon_deg = math.degrees(lon)
    if lon_deg >= 180.0 or lon_deg < -180.0:
        lon_deg = (lon_deg + 180.0) % 360.0 - 180.0
    return math.degrees(lat), lon_deg, alt0_m - down_m


class LocalProjection:
    """PX4's azimuthal equidistant map projection around a home: global (deg, deg, m AMSL) <-> local NED (m)."""

    def __init__(self, lat_deg: float, lon_deg: float, alt_m: float) -> None:
        """Reference at home latitude/longitude in degrees and altitude in metres AMSL; ValueError if invalid."""
        lat_deg, lon_deg, alt_m = float(lat_deg), float(lon_deg), float(alt_m)
        if not (math.isfinite(lat_deg) and math.isfinite(lon_deg) and math.isfinite(alt_m)):
            raise ValueError(f"home must be finite, got ({lat_deg}, {lon_deg}, {alt_m})")
        if abs(lat_deg) > 90.0:
            raise ValueError(f"home latitude {lat_deg} deg outside [-90, 90]")
        if abs(lon_deg) > 180.0:
            raise ValueError(f"home longitude {lon_deg} deg outside [-180, 180]")
        self.lat0_deg = lat_deg
        self.lon0_deg = lon_deg
        self.alt0_m = alt_m
        self._lat0 = math.radians(lat_deg)
        self._lon0 = math.radians(lon_deg)
        self._sin_lat0 = math.sin(self._lat0)
        self._cos_lat0 = math.cos(self._lat0)

    def __repr__(self) -> str:
        return f"LocalProjection(lat_deg={self.lat0_deg!r}, lon_deg={self.lon0_deg!r}, alt_m={self.alt0_m!r})"

    @property
    def home_int(self) -> tuple[int, int, int]:
        """Home as MAVLink integers (lat_e7, lon_e7, alt_mm AMSL)."""
        cached = getattr(self, "_home_int", None)
        if cached is None:
            cached = self._home_int = self.to_global_int(0.0, 0.0, 0.0)
        return cached

    @property
    def home(self) -> tuple[float, float, float]:
        """Home (lat_deg, lon_deg, alt_m AMSL)."""
        return self.lat0_deg, self.lon0_deg, self.alt0_m

    def to_local(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        """Local NED (north_m, east_m, down_m) of a global position (deg, deg, m AMSL): PX4 MapProjection::project."""
        lat = np.radians(np.asarray(lat_deg, dtype=float))
        dlon = np.radians(np.asarray(lon_deg, dtype=float)) - self._lon0
        sin_lat, cos_lat, cos_dlon = np.sin(lat), np.cos(lat), np.cos(dlon)
        c = np.arccos(np.clip(self._sin_lat0 * sin_lat + self._cos_lat0 * cos_lat * cos_dlon, -1.0, 1.0))
        sin_c = np.sin(c)
        k = np.where(np.abs(c) > 0.0, c / np.where(sin_c == 0.0, 1.0, sin_c), 1.0)
        north = k * (self._cos_lat0 * sin_lat - self._sin_lat0 * cos_lat * cos_dlon) * CONSTANTS_RADIUS_OF_EARTH
        east = k * cos_lat * np.sin(dlon) * CONSTANTS_RADIUS_OF_EARTH
        down = self.alt0_m - np.asarray(alt_m, dtype=float)
        return _scalars(north, east, down)

    def to_global(self, north_m: float, east_m: float, down_m: float) -> tuple[float, float, float]:
        """Global (lat_deg, lon_deg, alt_m AMSL) of a local NED position in metres: PX4 MapProjection::reproject."""
        if all(isinstance(v, (float, int)) for v in (north_m, east_m, down_m)):
            return self._to_global_one(float(north_m), float(east_m), float(down_m))
        x = np.asarray(north_m, dtype=float) / CONSTANTS_RADIUS_OF_EARTH
        y = np.asarray(east_m, dtype=float) / CONSTANTS_RADIUS_OF_EARTH
        c = np.hypot(x, y)
        sin_c, cos_c = np.sin(c), np.cos(c)
        safe_c = np.where(c > 0.0, c, 1.0)
        lat = np.arcsin(np.clip(cos_c * self._sin_lat0 + x * sin_c * self._cos_lat0 / safe_c, -1.0, 1.0))
        lon = self._lon0 + np.arctan2(y * sin_c, c * self._cos_lat0 * cos_c - x * self._sin_lat0 * sin_c)
        lat = np.where(c > 0.0, lat, self._lat0)
        lon = np.where(c > 0.0, lon, self._lon0)
        # PX4 leaves the longitude unwrapped; wrap to [-180, 180) so it always fits MAVLink's int32 lon * 1e7.
        lon_deg = np.degrees(lon)
        lon_deg = np.where((lon_deg >= 180.0) | (lon_deg < -180.0), np.mod(lon_deg + 180.0, 360.0) - 180.0, lon_deg)
        alt = self.alt0_m - np.asarray(down_m, dtype=float)
        return _scalars(np.degrees(lat), lon_deg, alt)

    @property
    def packed(self) -> tuple[float, float, float, float, float]:
        """(lat0 rad, lon0 rad, sin lat0, cos lat0, alt0 m AMSL): the reference as `reproject` takes it."""
        return self._lat0, self._lon0, self._sin_lat0, self._cos_lat0, self.alt0_m

    def _to_global_one(self, north_m: float, east_m: float, down_m: float) -> tuple[float, float, float]:
        """to_global for Python floats (the telemetry's hot path)."""
        return reproject(self._lat0, self._lon0, self._sin_lat0, self._cos_lat0, self.alt0_m, north_m, east_m, down_m)

    def to_global_int(self, north_m: float, east_m: float, down_m: float) -> tuple[int, int, int]:
        """Global (lat_e7, lon_e7, alt_mm AMSL) integers of a local NED position in metres, rounded to nearest."""
        lat_deg, lon_deg, alt_m = self._to_global_one(float(north_m), float(east_m), float(down_m))
        return _round_half_away(lat_deg * 1e7), _round_half_away(lon_deg * 1e7), _round_half_away(alt_m * 1e3)

    def to_local_int(self, lat_e7: int, lon_e7: int, alt_mm: int) -> tuple[float, float, float]:
        """Local NED (north_m, east_m, down_m) of MAVLink integer fields (lat * 1e7, lon * 1e7, alt mm AMSL)."""
        return self.to_local(int(lat_e7) / 1e7, int(lon_e7) / 1e7, int(alt_mm) / 1e3)


def _scalars(*arrays: np.ndarray) -> tuple:
    """Python floats for 0-d results, arrays otherwise."""
    return tuple(float(a) if np.ndim(a) == 0 else np.asarray(a) for a in arrays)


# ---------------------------------------------------------------------------------------------------------------
# Global targets of commands and setpoints (MAV_FRAME)
# ---------------------------------------------------------------------------------------------------------------

#: MAV_FRAME values (MAVLink common.xml) of the global frames.
MAV_FRAME_GLOBAL = 0
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_FRAME_GLOBAL_INT = 5
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
MAV_FRAME_GLOBAL_TERRAIN_ALT = 10
MAV_FRAME_GLOBAL_TERRAIN_ALT_INT = 11
#: Altitude reference of each global frame: metres AMSL, above home, or above the terrain.
ALT_AMSL, ALT_RELATIVE, ALT_TERRAIN = "amsl", "relative", "terrain"
GLOBAL_FRAMES: dict[int, str] = {
    MAV_FRAME_GLOBAL: ALT_AMSL, MAV_FRAME_GLOBAL_INT: ALT_AMSL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT: ALT_RELATIVE, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: ALT_RELATIVE,
    MAV_FRAME_GLOBAL_TERRAIN_ALT: ALT_TERRAIN, MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: ALT_TERRAIN,
}
#: An integer field of COMMAND_INT left unset (the spec's "INT32_MAX: use the current value").
INT32_UNSET = 2**31 - 1
#: |latitude| and |longitude| bounds in degrees * 1e7.
LAT_E7_MAX = 900_000_000
LON_E7_MAX = 1_800_000_000


class GlobalTargetError(ValueError):
    """A global target that cannot be used: unsupported frame, or a coordinate out of range or not finite."""


def global_frame_altitude(frame: int) -> str | None:
    """The altitude reference (ALT_AMSL, ALT_RELATIVE, ALT_TERRAIN) of a MAV_FRAME, None if it is not global."""
    return GLOBAL_FRAMES.get(int(frame))


def global_command_to_enu(projection: LocalProjection, frame: int, lat_e7: float, lon_e7: float, alt_m: float,
                          here_enu_m, home_enu_m) -> np.ndarray:
    """World z-up position (m, relative to the local origin) of a global target: lat / lon in degrees * 1e7 (unset:
    NaN or INT32_UNSET, both together), alt in m AMSL or above home by `frame` (unset: NaN). Unset fields keep
    here_enu_m's coordinates; home_enu_m (world z-up, m) is the home whose altitude relative frames refer to.
    GlobalTargetError for a non-global or terrain frame and for a latitude / longitude out of range."""
    kind = global_frame_altitude(frame)
    if kind is None:
        raise GlobalTargetError(f"frame {frame} is not a global frame")
    if kind == ALT_TERRAIN:
        raise GlobalTargetError("terrain altitude frames need a terrain estimate")
    here = np.asarray(here_enu_m, dtype=float)
    home = np.asarray(home_enu_m, dtype=float)
    out = here.copy()
    lat_unset = not math.isfinite(lat_e7) or lat_e7 == INT32_UNSET
    lon_unset = not math.isfinite(lon_e7) or lon_e7 == INT32_UNSET
    if lat_unset != lon_unset:
        raise GlobalTargetError("latitude and longitude must be given together")
    if not lat_unset:
        if abs(lat_e7) > LAT_E7_MAX or abs(lon_e7) > LON_E7_MAX:
            raise GlobalTargetError(f"lat/lon {lat_e7:g}, {lon_e7:g} (deg * 1e7) out of range")
        north, east, _ = projection.to_local(float(lat_e7) * 1e-7, float(lon_e7) * 1e-7, projection.alt0_m)
        out[0], out[1] = east, north
    if math.isfinite(alt_m):
        if kind == ALT_AMSL:
            out[2] = float(alt_m) - projection.alt0_m
        else:
            out[2] = float(alt_m) + float(home[2])
    elif not math.isnan(alt_m):
        raise GlobalTargetError(f"altitude {alt_m} is not finite")
    return out


def global_position_of_enu(projection: LocalProjection, position_enu_m) -> tuple[int, int, float]:
    """(lat_e7, lon_e7, alt m AMSL) of a world z-up position (m, relative to the local origin)."""
    p = np.asarray(position_enu_m, dtype=float)
    lat_e7, lon_e7, alt_mm = projection.to_global_int(float(p[1]), float(p[0]), float(-p[2]))
    return lat_e7, lon_e7, alt_mm / 1000.0
