"""Sensor models of the simulated quadrotor: IMU, magnetometer, barometer, GPS and motion capture.

Frames and units: the seed's world is ENU, z up (x east, y north, metres); the body is FLU (x forward, y left,
z up along the thrust); quaternions (w, x, y, z) rotate body vectors into the world (sitl.dynamics layout X_*).
Magnetic fields are in gauss (as MAVLink's HIGHRES_IMU carries them), altitudes in metres up.

Every figure is declared once, in the spec dataclasses below, with its unit and source. The anchor is PX4's
built-in simulator SIH (``src/modules/simulation/simulator_sih/sih.cpp``, ``reconstruct_sensors_signals``:
barometer altitude sigma 0.14 m, GPS position sigma 0.2 m horizontal / 0.5 m vertical, GPS velocity sigma
0.06 / 0.077 / 0.158 m/s N/E/D, GPS fix figures eph 0.9 m, epv 1.78 m, hdop 0.7, vdop 1.1, SIH_GPS_USED 10,
magnetometer at 50 Hz, barometer at 20 Hz); the IMU's densities come from the Bosch BMI088 data sheet
(BST-BMI088-DS001, the IMU of Pixhawk 6C/6X-class flight controllers) and its bias walks from the IMU model
PX4's Gazebo SITL used (RotorS ``gazebo_imu_plugin.h``, ADIS16448 defaults), since the data sheet gives no
random walk.

One kernel (numba, allocation-free) ticks the whole suite; each sensor samples only on its own ticks: a
sensor of rate f takes a sample at the first call with t >= n / f (n = 0, 1, ...), so at a 1 kHz loop a
120 Hz sensor averages 120 Hz with one tick of jitter, like an asynchronous real one. A new reading is written
into the sensor's block of the `out` array and flagged in the returned mask; readings persist until the next
one. GPS and motion capture deliver a measurement taken at t at t + latency (a small ring buffer in the state
array); their time stamp (`*_TIME` in `out`) is the measurement time, not the delivery time. An absent
sensor (spec block all zero) costs one comparison. A suite is five float64/uint64 arrays:

    spec  (SPEC_SIZE, float64)   SensorSuite.packed(): the blocks ImuSpec / MagSpec / ... .packed() at SP_*
    state (STATE_SIZE, float64)  schedules, biases, ring buffers, at ST_*
    rng   (RNG_SIZE, uint64)     one sitl.noise generator per sensor, at R_* (so one sensor's rate or
                                 presence never shifts another's noise)
    out   (OUT_SIZE, float64)    the latest readings, at OUT_* (times NaN until the first reading)
    rot   (3, 3, float64)        scratch for the attitude matrix

``suite_step(spec, state, rng, out, rot, x, dx, t_s, g_m_s2)`` ticks all five and returns a bit mask of the
sensors that produced a reading (NEW_*); ``suite_init(spec, state, rng, out)`` (re)initialises a suite whose
rng is seeded (``SensorSuite.arrays(seed)`` does both). ``dx`` is the state derivative
(``sitl.dynamics.derivative``) at the same instant: the accelerometer measures the specific force
f_b = R^T (a_world + g e_z), so +g on body z at rest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np
from numba import njit

from sitl.dynamics import X_OMEGA, X_POS, X_QUAT, X_VEL
from sitl.noise import NOISE_STATE_SIZE, gauss, noise_seed
from sitl.rotation import quat_to_rotmat

_DEG = math.pi / 180.0
_G0 = 9.80665  # standard gravity, m/s^2 (converts the data sheet's g and micro-g)

#: Slack (s) when comparing a sim time against a sample's due time (well below the 1 us clock resolution).
TIME_EPS_S = 1e-9

# ------------------------------------------------------------------------------------------------ layouts
# IMU spec block (ImuSpec.packed())
IS_ENABLED = 0
IS_RATE_HZ = 1
IS_GYRO_DENSITY = 2  # rad/s/sqrt(Hz)
IS_GYRO_WALK = 3  # rad/s^2/sqrt(Hz) (= rad/s per sqrt(s))
IS_GYRO_BIAS0_SIGMA = 4  # rad/s
IS_ACCEL_DENSITY = 5  # m/s^2/sqrt(Hz)
IS_ACCEL_WALK = 6  # m/s^3/sqrt(Hz)
IS_ACCEL_BIAS0_SIGMA = 7  # m/s^2
IS_GYRO_OFFSET = 8  # 3, rad/s, constant part of the gyro bias
IS_ACCEL_OFFSET = 11  # 3, m/s^2, constant part of the accelerometer bias
IS_SIZE = 14

# magnetometer spec block
MS_ENABLED = 0
MS_RATE_HZ = 1
MS_FIELD = 2  # 3, world ENU, gauss
MS_NOISE = 5  # 3, per body axis, gauss
MS_OFFSET = 8  # 3, body, gauss (hard iron)
MS_SIZE = 11

# barometer spec block
BS_ENABLED = 0
BS_RATE_HZ = 1
BS_NOISE_M = 2
BS_BIAS_WALK = 3  # m/sqrt(s)
BS_BIAS0_SIGMA_M = 4
BS_OFFSET_M = 5
BS_SIZE = 6

# GPS spec block
GS_ENABLED = 0
GS_RATE_HZ = 1
GS_LATENCY_S = 2
GS_FIX_AFTER_S = 3
GS_POS_SIGMA_H = 4  # m, per horizontal axis
GS_POS_SIGMA_V = 5  # m
GS_VEL_SIGMA_H = 6  # m/s, per horizontal axis
GS_VEL_SIGMA_V = 7  # m/s
GS_H_ACC_M = 8  # reported horizontal accuracy (eph), m
GS_V_ACC_M = 9  # reported vertical accuracy (epv), m
GS_S_ACC_M_S = 10  # reported speed accuracy, m/s
GS_HDOP = 11
GS_VDOP = 12
GS_SATELLITES = 13
GS_SIZE = 14

# motion-capture spec block
CS_ENABLED = 0
CS_RATE_HZ = 1
CS_DELAY_S = 2
CS_POS_SIGMA_M = 3  # per world axis
CS_ATT_SIGMA_RAD = 4  # per body axis (small rotation)
CS_SIZE = 5

# Ring buffers of delayed sensors: slots of [t_meas, payload...]
RING_CAPACITY = 16
GPS_SLOT = 7  # t, pos 3, vel 3
MOCAP_SLOT = 8  # t, pos 3, quat 4

# state blocks
IST_NEXT_T = 0
IST_GYRO_BIAS = 1  # 3, random part, rad/s
IST_ACCEL_BIAS = 4  # 3, random part, m/s^2
IST_SIZE = 7
MST_NEXT_T = 0
MST_SIZE = 1
BST_NEXT_T = 0
BST_BIAS_M = 1
BST_SIZE = 2
# the delayed sensors' (GPS, mocap) common block: schedule, ring head index, ring fill, ring slots
RST_NEXT_T = 0
RST_HEAD = 1
RST_COUNT = 2
RST_RING = 3
GST_NEXT_T, GST_HEAD, GST_COUNT, GST_RING = RST_NEXT_T, RST_HEAD, RST_COUNT, RST_RING
GST_SIZE = GST_RING + RING_CAPACITY * GPS_SLOT
CST_NEXT_T, CST_HEAD, CST_COUNT, CST_RING = RST_NEXT_T, RST_HEAD, RST_COUNT, RST_RING
CST_SIZE = CST_RING + RING_CAPACITY * MOCAP_SLOT

# output blocks
IO_TIME = 0
IO_GYRO = 1  # 3, body FLU, rad/s
IO_ACCEL = 4  # 3, body FLU specific force, m/s^2
IO_SIZE = 7
MO_TIME = 0
MO_FIELD = 1  # 3, body FLU, gauss
MO_SIZE = 4
BO_TIME = 0
BO_ALT_M = 1  # altitude above the world origin, z up, m
BO_SIZE = 2
GO_TIME = 0  # measurement time, s
GO_POS = 1  # 3, world ENU, m (NaN without a fix)
GO_VEL = 4  # 3, world ENU, m/s (NaN without a fix)
GO_FIX_TYPE = 7  # MAVLink GPS_FIX_TYPE: 1 no fix, 3 3D fix
GO_SATELLITES = 8
GO_H_ACC_M = 9
GO_V_ACC_M = 10
GO_S_ACC_M_S = 11
GO_HDOP = 12
GO_VDOP = 13
GO_SIZE = 14
CO_TIME = 0  # measurement time, s
CO_POS = 1  # 3, world ENU, m
CO_QUAT = 4  # 4, (w, x, y, z) body to world
CO_SIZE = 8

#: MAVLink GPS_FIX_TYPE values the GPS reports.
GPS_FIX_TYPE_NO_FIX = 1
GPS_FIX_TYPE_3D_FIX = 3
#: What the receiver reports without a fix (PX4 sensor_gps_sim's no-fix figures: eph, epv, s_variance, dop 100).
GPS_NO_FIX_ACCURACY = 100.0

# suite layouts: block offsets
SP_IMU = 0
SP_MAG = SP_IMU + IS_SIZE
SP_BARO = SP_MAG + MS_SIZE
SP_GPS = SP_BARO + BS_SIZE
SP_MOCAP = SP_GPS + GS_SIZE
SPEC_SIZE = SP_MOCAP + CS_SIZE
ST_IMU = 0
ST_MAG = ST_IMU + IST_SIZE
ST_BARO = ST_MAG + MST_SIZE
ST_GPS = ST_BARO + BST_SIZE
ST_MOCAP = ST_GPS + GST_SIZE
STATE_SIZE = ST_MOCAP + CST_SIZE
OUT_IMU = 0
OUT_MAG = OUT_IMU + IO_SIZE
OUT_BARO = OUT_MAG + MO_SIZE
OUT_GPS = OUT_BARO + BO_SIZE
OUT_MOCAP = OUT_GPS + GO_SIZE
OUT_SIZE = OUT_MOCAP + CO_SIZE
R_IMU = 0
R_MAG = R_IMU + NOISE_STATE_SIZE
R_BARO = R_MAG + NOISE_STATE_SIZE
R_GPS = R_BARO + NOISE_STATE_SIZE
R_MOCAP = R_GPS + NOISE_STATE_SIZE
RNG_SIZE = R_MOCAP + NOISE_STATE_SIZE

#: Noise stream ids (sitl.noise.noise_seed) of the sensors; a vehicle's streams are vehicle * STREAMS_PER_VEHICLE + id.
STREAM_IMU = 1
STREAM_MAG = 2
STREAM_BARO = 3
STREAM_GPS = 4
STREAM_MOCAP = 5
STREAMS_PER_VEHICLE = 64

#: suite_step's bit mask of new readings
NEW_IMU = 1
NEW_MAG = 2
NEW_BARO = 4
NEW_GPS = 8
NEW_MOCAP = 16


# ------------------------------------------------------------------------------------------------- specs
def _check(cls_name: str, obj: object, positive: tuple[str, ...] = (), signed: tuple[str, ...] = ()) -> None:
    """ValueError unless every numeric field of obj is finite, > 0 for `positive`, >= 0 unless in `signed`."""
    for f in fields(obj):  # type: ignore[arg-type]
        value = getattr(obj, f.name)
        if isinstance(value, tuple) and len(value) != 3:
            raise ValueError(f"{cls_name}.{f.name} needs three components")
        for v in value if isinstance(value, tuple) else (value,):
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise ValueError(f"{cls_name}.{f.name} must be a number")
            if not math.isfinite(v):
                raise ValueError(f"{cls_name}.{f.name} must be finite")
            if f.name in positive and v <= 0:
                raise ValueError(f"{cls_name}.{f.name} must be > 0")
            if f.name not in signed and v < 0:
                raise ValueError(f"{cls_name}.{f.name} must be >= 0")


@dataclass(frozen=True)
class ImuSpec:
    """Gyroscope + accelerometer: white noise, a seeded initial bias and a bias random walk, at its own rate."""

    #: Sample rate, Hz. The sim's 1 kHz step; the BMI088 gyro's output data rates include 1000 and 2000 Hz.
    rate_hz: float = 1000.0
    #: Gyro rate noise density, rad/s/sqrt(Hz): 0.014 deg/s/sqrt(Hz), BMI088 data sheet (BST-BMI088-DS001), typ.
    gyro_noise_density_rad_s_rthz: float = 0.014 * _DEG
    #: Gyro bias random walk, rad/s^2/sqrt(Hz): 4 deg/h/sqrt(h) x 2 = 3.88e-5, RotorS / PX4 Gazebo IMU plugin
    #: default (kDefaultAdisGyroscopeRandomWalk, ADIS16448); the BMI088 sheet gives only a 2 deg/h instability.
    gyro_bias_walk_rad_s2_rthz: float = 2.0 * 4.0 / 3600.0 * _DEG
    #: Sigma of the gyro's turn-on bias, rad/s: 0.5 deg/s, RotorS default (kDefaultAdisGyroscopeTurnOnBiasSigma),
    #: half the BMI088's typical +-1 deg/s zero-rate offset.
    gyro_initial_bias_sigma_rad_s: float = 0.5 * _DEG
    #: Accelerometer noise density, m/s^2/sqrt(Hz): 175 ug/sqrt(Hz), BMI088 data sheet, typ.
    accel_noise_density_m_s2_rthz: float = 175e-6 * _G0
    #: Accelerometer bias random walk, m/s^3/sqrt(Hz): 6e-3, RotorS / PX4 Gazebo IMU plugin default
    #: (kDefaultAdisAccelerometerRandomWalk, ADIS16448).
    accel_bias_walk_m_s3_rthz: float = 2.0 * 3.0e-3
    #: Sigma of the accelerometer's turn-on bias, m/s^2: 20 mg, RotorS default
    #: (kDefaultAdisAccelerometerTurnOnBiasSigma), the BMI088's typical +-20 mg zero-g offset.
    accel_initial_bias_sigma_m_s2: float = 20e-3 * 9.8
    #: Constant gyro bias added to the drawn one, body FLU, rad/s (a test or scenario knob; none by default).
    gyro_offset_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: Constant accelerometer bias added to the drawn one, body FLU, m/s^2 (none by default).
    accel_offset_m_s2: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        _check("ImuSpec", self, positive=("rate_hz",), signed=("gyro_offset_rad_s", "accel_offset_m_s2"))

    @property
    def gyro_sigma_rad_s(self) -> float:
        """Standard deviation of one gyro sample's white noise, rad/s (density / sqrt(1 / rate))."""
        return self.gyro_noise_density_rad_s_rthz * math.sqrt(self.rate_hz)

    @property
    def accel_sigma_m_s2(self) -> float:
        """Standard deviation of one accelerometer sample's white noise, m/s^2."""
        return self.accel_noise_density_m_s2_rthz * math.sqrt(self.rate_hz)

    def packed(self) -> np.ndarray:
        """The block the IMU kernel reads (layout IS_*)."""
        p = np.zeros(IS_SIZE)
        p[IS_ENABLED] = 1.0
        p[IS_RATE_HZ] = self.rate_hz
        p[IS_GYRO_DENSITY] = self.gyro_noise_density_rad_s_rthz
        p[IS_GYRO_WALK] = self.gyro_bias_walk_rad_s2_rthz
        p[IS_GYRO_BIAS0_SIGMA] = self.gyro_initial_bias_sigma_rad_s
        p[IS_ACCEL_DENSITY] = self.accel_noise_density_m_s2_rthz
        p[IS_ACCEL_WALK] = self.accel_bias_walk_m_s3_rthz
        p[IS_ACCEL_BIAS0_SIGMA] = self.accel_initial_bias_sigma_m_s2
        p[IS_GYRO_OFFSET:IS_GYRO_OFFSET + 3] = self.gyro_offset_rad_s
        p[IS_ACCEL_OFFSET:IS_ACCEL_OFFSET + 3] = self.accel_offset_m_s2
        return p


#: Earth's field at PX4's default home (47.397742 N, 8.545594 E, 488 m; Zurich), world ENU, gauss: WMM2025 at
#: epoch 2026.0 (NOAA/BGS World Magnetic Model, evaluated with pygeomag 1.1.0): north 21523 nT, east 1334 nT,
#: down 43290 nT; declination +3.5 deg, inclination 63.5 deg, intensity 48364 nT.
ZURICH_FIELD_ENU_GAUSS = (0.01334, 0.21523, -0.43290)


@dataclass(frozen=True)
class MagSpec:
    """Magnetometer: the body-frame view of a fixed world field, plus a hard-iron offset and white noise."""

    #: Sample rate, Hz: PX4 SIH publishes its magnetometer at 50 Hz.
    rate_hz: float = 50.0
    #: The world field, ENU, gauss (Zurich, WMM2025: see ZURICH_FIELD_ENU_GAUSS).
    field_gauss: tuple[float, float, float] = ZURICH_FIELD_ENU_GAUSS
    #: White noise sigma per body axis, gauss: 2 mG, the Honeywell HMC5883L's noise floor (data sheet, "Noise
    #: Floor" 2 milli-gauss, standard deviation of 100 readings). PX4 SIH uses a far noisier 0.02/0.02/0.03 G.
    noise_gauss: tuple[float, float, float] = (0.002, 0.002, 0.002)
    #: Hard-iron offset, body FLU, gauss (calibrated away by default, as after PX4's compass calibration).
    offset_gauss: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        _check("MagSpec", self, positive=("rate_hz",), signed=("field_gauss", "offset_gauss"))

    def packed(self) -> np.ndarray:
        """The block the magnetometer kernel reads (layout MS_*)."""
        p = np.zeros(MS_SIZE)
        p[MS_ENABLED] = 1.0
        p[MS_RATE_HZ] = self.rate_hz
        p[MS_FIELD:MS_FIELD + 3] = self.field_gauss
        p[MS_NOISE:MS_NOISE + 3] = self.noise_gauss
        p[MS_OFFSET:MS_OFFSET + 3] = self.offset_gauss
        return p


@dataclass(frozen=True)
class BaroSpec:
    """Barometric altimeter: altitude (z up) + white noise + a seeded initial bias walking slowly + an offset."""

    #: Sample rate, Hz: PX4 SIH and sensor_baro_sim publish the barometer at 20 Hz.
    rate_hz: float = 20.0
    #: White noise sigma of the altitude, m: PX4 SIH (generate_wgn() * 0.14f).
    noise_m: float = 0.14
    #: Bias random walk, m/sqrt(s): 0.01, chosen so the drift reaches ~0.6 m in an hour, the Bosch BMP388's
    #: relative accuracy (+-0.08 hPa, about +-0.66 m; BMP388 data sheet) (an assumption, not a measured walk).
    bias_walk_m_rts: float = 0.01
    #: Sigma of the initial bias, m (0: PX4 takes the baro height at boot as its reference anyway).
    initial_bias_sigma_m: float = 0.0
    #: Constant offset, m (SIH_BARO_OFFSET's role; 0 by default).
    offset_m: float = 0.0

    def __post_init__(self) -> None:
        _check("BaroSpec", self, positive=("rate_hz",), signed=("offset_m",))

    def packed(self) -> np.ndarray:
        """The block the barometer kernel reads (layout BS_*)."""
        p = np.zeros(BS_SIZE)
        p[BS_ENABLED] = 1.0
        p[BS_RATE_HZ] = self.rate_hz
        p[BS_NOISE_M] = self.noise_m
        p[BS_BIAS_WALK] = self.bias_walk_m_rts
        p[BS_BIAS0_SIGMA_M] = self.initial_bias_sigma_m
        p[BS_OFFSET_M] = self.offset_m
        return p


@dataclass(frozen=True)
class GpsSpec:
    """GNSS receiver: noisy position and velocity at its own rate, delivered late, with no fix for a while."""

    #: Navigation rate, Hz: 10 Hz, the u-blox NEO-M8N's maximum with concurrent GNSS (NEO-M8 data sheet,
    #: "max navigation update rate"); PX4's u-blox driver asks for 10 Hz when it can.
    rate_hz: float = 10.0
    #: Delivery latency, s: PX4's EKF2_GPS_DELAY default, 110 ms.
    latency_s: float = 0.110
    #: Sim time of the first fix, s: the project's SIM_GPS_FIX_T default (PX4 SITL readiness); a u-blox M8's hot
    #: start is ~1 s, its cold start ~26 s (NEO-M8 data sheet).
    fix_after_s: float = 3.0
    #: Position noise sigma per horizontal axis, m: PX4 SIH (0.2 m on latitude and longitude).
    position_sigma_h_m: float = 0.2
    #: Position noise sigma, vertical, m: PX4 SIH (0.5 m).
    position_sigma_v_m: float = 0.5
    #: Velocity noise sigma per horizontal axis, m/s: PX4 SIH's 0.06 (N) / 0.077 (E), rounded to 0.07.
    velocity_sigma_h_m_s: float = 0.07
    #: Velocity noise sigma, vertical, m/s: PX4 SIH's 0.158 (D), rounded.
    velocity_sigma_v_m_s: float = 0.16
    #: Reported horizontal accuracy with a fix (eph), m: PX4 SIH gps_fix() 0.9.
    h_acc_m: float = 0.9
    #: Reported vertical accuracy with a fix (epv), m: PX4 SIH 1.78.
    v_acc_m: float = 1.78
    #: Reported speed accuracy with a fix, m/s: PX4 sensor_gps_sim s_variance_m_s 0.4.
    s_acc_m_s: float = 0.4
    #: Reported HDOP with a fix: PX4 SIH 0.7.
    hdop: float = 0.7
    #: Reported VDOP with a fix: PX4 SIH 1.1.
    vdop: float = 1.1
    #: Satellites used with a fix: PX4 SIH_GPS_USED default 10.
    satellites: int = 10

    def __post_init__(self) -> None:
        _check("GpsSpec", self, positive=("rate_hz",))
        if self.latency_s * self.rate_hz + 2 > RING_CAPACITY:
            raise ValueError(f"GpsSpec: latency_s * rate_hz must stay below {RING_CAPACITY - 2} pending samples")

    def packed(self) -> np.ndarray:
        """The block the GPS kernel reads (layout GS_*)."""
        p = np.zeros(GS_SIZE)
        p[GS_ENABLED] = 1.0
        p[GS_RATE_HZ] = self.rate_hz
        p[GS_LATENCY_S] = self.latency_s
        p[GS_FIX_AFTER_S] = self.fix_after_s
        p[GS_POS_SIGMA_H] = self.position_sigma_h_m
        p[GS_POS_SIGMA_V] = self.position_sigma_v_m
        p[GS_VEL_SIGMA_H] = self.velocity_sigma_h_m_s
        p[GS_VEL_SIGMA_V] = self.velocity_sigma_v_m_s
        p[GS_H_ACC_M] = self.h_acc_m
        p[GS_V_ACC_M] = self.v_acc_m
        p[GS_S_ACC_M_S] = self.s_acc_m_s
        p[GS_HDOP] = self.hdop
        p[GS_VDOP] = self.vdop
        p[GS_SATELLITES] = self.satellites
        return p


@dataclass(frozen=True)
class MocapSpec:
    """Motion capture: position and attitude in the world (lab) frame with sub-mm / mrad noise, a little late."""

    #: Frame rate, Hz: 200 Hz, the rate of the Qualisys latency test at ETH Zurich's Sensory-Motor Systems lab
    #: (Qualisys news, "Real-time latency tests of a Qualisys system", 10-camera Oqus 300 at 200 Hz).
    rate_hz: float = 200.0
    #: Delay from exposure to delivery, s: 6-7 ms measured in that test; OptiTrack quotes ~3-5 ms camera+solve
    #: latency for PrimeX cameras at 240 Hz (NatNet "Latency Measurements" page).
    delay_s: float = 0.007
    #: Position noise sigma per axis, m: 1 mm, a conservative rigid-body jitter (OptiTrack PrimeX 13 specifies
    #: +-0.20 mm 3D accuracy per marker).
    position_sigma_m: float = 0.001
    #: Attitude noise sigma per axis, rad: 3 mrad, ~0.2 mm marker noise over the ~5 cm marker radius of a
    #: 0.18 kg quadrotor with four markers (0.2 mm / (50 mm * sqrt(2))), rounded up.
    attitude_sigma_rad: float = 0.003

    def __post_init__(self) -> None:
        _check("MocapSpec", self, positive=("rate_hz",))
        if self.delay_s * self.rate_hz + 2 > RING_CAPACITY:
            raise ValueError(f"MocapSpec: delay_s * rate_hz must stay below {RING_CAPACITY - 2} pending samples")

    def packed(self) -> np.ndarray:
        """The block the motion-capture kernel reads (layout CS_*)."""
        p = np.zeros(CS_SIZE)
        p[CS_ENABLED] = 1.0
        p[CS_RATE_HZ] = self.rate_hz
        p[CS_DELAY_S] = self.delay_s
        p[CS_POS_SIGMA_M] = self.position_sigma_m
        p[CS_ATT_SIGMA_RAD] = self.attitude_sigma_rad
        return p


# ----------------------------------------------------------------------------------------------- kernels
@njit(cache=True, inline="always")
def _due(next_t: float, t: float) -> bool:
    """True when sim time t (s) has reached a sample's due time next_t (s)."""
    return t + TIME_EPS_S >= next_t


@njit(cache=True, inline="always")
def _next_due(t: float, rate_hz: float) -> float:
    """Due time (s) of the first nominal sample n / rate_hz strictly after a sample taken at t (s)."""
    return (math.floor((t + TIME_EPS_S) * rate_hz) + 1.0) / rate_hz


@njit(cache=True, inline="always")
def _perturb(qw: float, qx: float, qy: float, qz: float, ex: float, ey: float,
             ez: float) -> tuple[float, float, float, float]:
    """q (x) exp(e / 2): the unit quaternion q rotated by the small body-frame rotation vector e (rad), w >= 0."""
    angle = math.sqrt(ex * ex + ey * ey + ez * ez)
    pw = math.cos(0.5 * angle)
    s = math.sin(0.5 * angle) / angle if angle > 1e-12 else 0.5
    px = s * ex
    py = s * ey
    pz = s * ez
    rw = qw * pw - qx * px - qy * py - qz * pz  # Hamilton product q (x) p
    rx = qw * px + qx * pw + qy * pz - qz * py
    ry = qw * py - qx * pz + qy * pw + qz * px
    rz = qw * pz + qx * py - qy * px + qz * pw
    norm = math.copysign(math.sqrt(rw * rw + rx * rx + ry * ry + rz * rz), rw)
    return rw / norm, rx / norm, ry / norm, rz / norm


@njit(cache=True)
def suite_init(spec: np.ndarray, state: np.ndarray, rng: np.ndarray, out: np.ndarray) -> None:
    """Initialise every sensor's state and output block: turn-on biases drawn from the (seeded) rng, first
    samples due at t = 0, rings empty, readings NaN."""
    for i in range(STATE_SIZE):
        state[i] = 0.0
    for i in range(OUT_SIZE):
        out[i] = np.nan
    for i in range(6):  # gyro x, y, z then accel x, y, z (IST_GYRO_BIAS + 3 == IST_ACCEL_BIAS)
        sigma = spec[SP_IMU + (IS_GYRO_BIAS0_SIGMA if i < 3 else IS_ACCEL_BIAS0_SIGMA)]
        state[ST_IMU + IST_GYRO_BIAS + i] = sigma * gauss(rng, R_IMU)
    state[ST_BARO + BST_BIAS_M] = spec[SP_BARO + BS_BIAS0_SIGMA_M] * gauss(rng, R_BARO)


@njit(cache=True)
def suite_step(spec: np.ndarray, state: np.ndarray, rng: np.ndarray, out: np.ndarray, rot: np.ndarray,
               x: np.ndarray, dx: np.ndarray, t: float, g: float) -> int:
    """Tick every sensor of a suite at sim time t (s); the bit mask (NEW_*) of those that wrote a reading.

    x, dx: truth state and its derivative (sitl.dynamics X_*); g: gravity, m/s^2; rot: 3x3 scratch. A sensor
    samples when enabled and due (t >= its next due time); GPS and mocap queue the measurement and deliver
    what is due after their latency. One function on purpose: numba's reference-count pruning fails on arrays
    handed to inlined helpers inside conditional blocks (~7 ns of atomics per array per helper per tick), and
    on read-only arrays read inside a conditional block, so the truth is read into locals first.
    """
    px, py, pz = x[X_POS], x[X_POS + 1], x[X_POS + 2]
    vx, vy, vz = x[X_VEL], x[X_VEL + 1], x[X_VEL + 2]
    qw, qx, qy, qz = x[X_QUAT], x[X_QUAT + 1], x[X_QUAT + 2], x[X_QUAT + 3]
    wx, wy, wz = x[X_OMEGA], x[X_OMEGA + 1], x[X_OMEGA + 2]
    fx, fy, fz = dx[X_VEL], dx[X_VEL + 1], dx[X_VEL + 2] + g  # specific force, world frame, m/s^2
    mask = 0
    have_rot = False

    # IMU: gyro = omega + bias + white, accel = R^T f + bias + white; the biases walk after the sample
    if spec[SP_IMU + IS_ENABLED] != 0.0 and _due(state[ST_IMU + IST_NEXT_T], t):
        rate = spec[SP_IMU + IS_RATE_HZ]
        state[ST_IMU + IST_NEXT_T] = _next_due(t, rate)
        root_rate = math.sqrt(rate)
        white_g = spec[SP_IMU + IS_GYRO_DENSITY] * root_rate
        white_a = spec[SP_IMU + IS_ACCEL_DENSITY] * root_rate
        walk_g = spec[SP_IMU + IS_GYRO_WALK] / root_rate
        walk_a = spec[SP_IMU + IS_ACCEL_WALK] / root_rate
        quat_to_rotmat(qw, qx, qy, qz, rot)
        have_rot = True
        for i in range(3):
            w_i = wx if i == 0 else (wy if i == 1 else wz)
            f_b = rot[0, i] * fx + rot[1, i] * fy + rot[2, i] * fz  # (R^T f)_i
            out[OUT_IMU + IO_GYRO + i] = w_i + spec[SP_IMU + IS_GYRO_OFFSET + i] + state[ST_IMU + IST_GYRO_BIAS + i]
            out[OUT_IMU + IO_ACCEL + i] = (f_b + spec[SP_IMU + IS_ACCEL_OFFSET + i]
                                           + state[ST_IMU + IST_ACCEL_BIAS + i])
        for d in range(12):  # white noise on gyro and accel, then the bias walks (one draw site: compile time)
            n = gauss(rng, R_IMU)
            i = d % 3
            if d < 3:
                out[OUT_IMU + IO_GYRO + i] += white_g * n
            elif d < 6:
                out[OUT_IMU + IO_ACCEL + i] += white_a * n
            elif d < 9:
                state[ST_IMU + IST_GYRO_BIAS + i] += walk_g * n
            else:
                state[ST_IMU + IST_ACCEL_BIAS + i] += walk_a * n
        out[OUT_IMU + IO_TIME] = t
        mask |= NEW_IMU

    # magnetometer: R^T field_world + hard iron + white (body FLU, gauss)
    if spec[SP_MAG + MS_ENABLED] != 0.0 and _due(state[ST_MAG + MST_NEXT_T], t):
        state[ST_MAG + MST_NEXT_T] = _next_due(t, spec[SP_MAG + MS_RATE_HZ])
        if not have_rot:
            quat_to_rotmat(qw, qx, qy, qz, rot)
        bx = spec[SP_MAG + MS_FIELD]
        by = spec[SP_MAG + MS_FIELD + 1]
        bz = spec[SP_MAG + MS_FIELD + 2]
        for i in range(3):
            noise = spec[SP_MAG + MS_NOISE + i] * gauss(rng, R_MAG)
            out[OUT_MAG + MO_FIELD + i] = (rot[0, i] * bx + rot[1, i] * by + rot[2, i] * bz
                                           + spec[SP_MAG + MS_OFFSET + i] + noise)
        out[OUT_MAG + MO_TIME] = t
        mask |= NEW_MAG

    # barometer: altitude z + offset + bias + white (m, up); the bias walks after the sample
    if spec[SP_BARO + BS_ENABLED] != 0.0 and _due(state[ST_BARO + BST_NEXT_T], t):
        rate = spec[SP_BARO + BS_RATE_HZ]
        state[ST_BARO + BST_NEXT_T] = _next_due(t, rate)
        out[OUT_BARO + BO_ALT_M] = pz + spec[SP_BARO + BS_OFFSET_M] + state[ST_BARO + BST_BIAS_M]
        out[OUT_BARO + BO_TIME] = t
        for d in range(2):  # white noise, then the bias walk
            n = gauss(rng, R_BARO)
            if d == 0:
                out[OUT_BARO + BO_ALT_M] += spec[SP_BARO + BS_NOISE_M] * n
            else:
                state[ST_BARO + BST_BIAS_M] += spec[SP_BARO + BS_BIAS_WALK] / math.sqrt(rate) * n
        mask |= NEW_BARO

    # GPS: queue truth + white noise when due; deliver what was measured latency_s ago with its fix fields
    if spec[SP_GPS + GS_ENABLED] != 0.0:
        if _due(state[ST_GPS + RST_NEXT_T], t):
            state[ST_GPS + RST_NEXT_T] = _next_due(t, spec[SP_GPS + GS_RATE_HZ])
            head = int(state[ST_GPS + RST_HEAD])
            count = int(state[ST_GPS + RST_COUNT])
            if count == RING_CAPACITY:  # full: drop the oldest
                head = (head + 1) % RING_CAPACITY
                count -= 1
            state[ST_GPS + RST_HEAD] = head
            state[ST_GPS + RST_COUNT] = count + 1
            j = ST_GPS + RST_RING + ((head + count) % RING_CAPACITY) * GPS_SLOT
            state[j] = t
            state[j + 1] = px
            state[j + 2] = py
            state[j + 3] = pz
            state[j + 4] = vx
            state[j + 5] = vy
            state[j + 6] = vz
            for d in range(6):  # position x, y (h), z (v); velocity x, y (h), z (v)
                sigma = spec[SP_GPS + (GS_POS_SIGMA_H, GS_POS_SIGMA_H, GS_POS_SIGMA_V, GS_VEL_SIGMA_H, GS_VEL_SIGMA_H,
                                       GS_VEL_SIGMA_V)[d]]
                state[j + 1 + d] += sigma * gauss(rng, R_GPS)
        delivered = False
        delay = spec[SP_GPS + GS_LATENCY_S]
        while state[ST_GPS + RST_COUNT] > 0.0:
            head = int(state[ST_GPS + RST_HEAD])
            j = ST_GPS + RST_RING + head * GPS_SLOT
            if not _due(state[j] + delay, t):
                break
            for k in range(GPS_SLOT):
                out[OUT_GPS + k] = state[j + k]
            state[ST_GPS + RST_HEAD] = (head + 1) % RING_CAPACITY
            state[ST_GPS + RST_COUNT] -= 1.0
            delivered = True
        if delivered:
            fixed = out[OUT_GPS + GO_TIME] + TIME_EPS_S >= spec[SP_GPS + GS_FIX_AFTER_S]
            for k in range(6):
                out[OUT_GPS + GO_POS + k] = out[OUT_GPS + GO_POS + k] if fixed else np.nan
            out[OUT_GPS + GO_FIX_TYPE] = GPS_FIX_TYPE_3D_FIX if fixed else GPS_FIX_TYPE_NO_FIX
            out[OUT_GPS + GO_SATELLITES] = spec[SP_GPS + GS_SATELLITES] if fixed else 0.0
            out[OUT_GPS + GO_H_ACC_M] = spec[SP_GPS + GS_H_ACC_M] if fixed else GPS_NO_FIX_ACCURACY
            out[OUT_GPS + GO_V_ACC_M] = spec[SP_GPS + GS_V_ACC_M] if fixed else GPS_NO_FIX_ACCURACY
            out[OUT_GPS + GO_S_ACC_M_S] = spec[SP_GPS + GS_S_ACC_M_S] if fixed else GPS_NO_FIX_ACCURACY
            out[OUT_GPS + GO_HDOP] = spec[SP_GPS + GS_HDOP] if fixed else GPS_NO_FIX_ACCURACY
            out[OUT_GPS + GO_VDOP] = spec[SP_GPS + GS_VDOP] if fixed else GPS_NO_FIX_ACCURACY
            mask |= NEW_GPS

    # motion capture: queue position + white and attitude (x) exp(white / 2) when due; deliver after delay_s
    if spec[SP_MOCAP + CS_ENABLED] != 0.0:
        if _due(state[ST_MOCAP + RST_NEXT_T], t):
            state[ST_MOCAP + RST_NEXT_T] = _next_due(t, spec[SP_MOCAP + CS_RATE_HZ])
            head = int(state[ST_MOCAP + RST_HEAD])
            count = int(state[ST_MOCAP + RST_COUNT])
            if count == RING_CAPACITY:  # full: drop the oldest
                head = (head + 1) % RING_CAPACITY
                count -= 1
            state[ST_MOCAP + RST_HEAD] = head
            state[ST_MOCAP + RST_COUNT] = count + 1
            j = ST_MOCAP + RST_RING + ((head + count) % RING_CAPACITY) * MOCAP_SLOT
            state[j] = t
            state[j + 1] = px
            state[j + 2] = py
            state[j + 3] = pz
            for d in range(6):  # position noise in place; the attitude's rotation vector parked in the slot
                sigma = spec[SP_MOCAP + (CS_POS_SIGMA_M if d < 3 else CS_ATT_SIGMA_RAD)]
                n = sigma * gauss(rng, R_MOCAP)
                if d < 3:
                    state[j + 1 + d] += n
                else:
                    state[j + 2 + d] = n
            mw, mx, my, mz = _perturb(qw, qx, qy, qz, state[j + 5], state[j + 6], state[j + 7])
            state[j + 4] = mw
            state[j + 5] = mx
            state[j + 6] = my
            state[j + 7] = mz
        delivered = False
        delay = spec[SP_MOCAP + CS_DELAY_S]
        while state[ST_MOCAP + RST_COUNT] > 0.0:
            head = int(state[ST_MOCAP + RST_HEAD])
            j = ST_MOCAP + RST_RING + head * MOCAP_SLOT
            if not _due(state[j] + delay, t):
                break
            for k in range(MOCAP_SLOT):
                out[OUT_MOCAP + k] = state[j + k]
            state[ST_MOCAP + RST_HEAD] = (head + 1) % RING_CAPACITY
            state[ST_MOCAP + RST_COUNT] -= 1.0
            delivered = True
        if delivered:
            mask |= NEW_MOCAP
    return mask


# ------------------------------------------------------------------------------------------------- suite
class SensorArrays(NamedTuple):
    """The arrays one vehicle's sensor suite carries through the compiled loop (see the module docstring)."""

    spec: np.ndarray
    state: np.ndarray
    rng: np.ndarray
    out: np.ndarray
    rot: np.ndarray


@dataclass(frozen=True)
class SensorSuite:
    """Which sensors a vehicle has (None: absent) and their figures; builds the seeded arrays of a run."""

    imu: ImuSpec | None = ImuSpec()
    mag: MagSpec | None = MagSpec()
    baro: BaroSpec | None = BaroSpec()
    gps: GpsSpec | None = GpsSpec()
    mocap: MocapSpec | None = None

    @classmethod
    def field(cls) -> SensorSuite:
        """Outdoors: IMU, magnetometer, barometer and GPS (the `field` profile's sensors)."""
        return cls()

    @classmethod
    def lab(cls) -> SensorSuite:
        """An indoor motion-capture lab: IMU and motion capture (the `lab` profile's sensors)."""
        return cls(mag=None, baro=None, gps=None, mocap=MocapSpec())

    def packed(self) -> np.ndarray:
        """The suite's spec array (layout SP_*; an absent sensor's block is all zero, i.e. disabled)."""
        p = np.zeros(SPEC_SIZE)
        for offset, size, spec in ((SP_IMU, IS_SIZE, self.imu), (SP_MAG, MS_SIZE, self.mag),
                                   (SP_BARO, BS_SIZE, self.baro), (SP_GPS, GS_SIZE, self.gps),
                                   (SP_MOCAP, CS_SIZE, self.mocap)):
            if spec is not None:
                p[offset:offset + size] = spec.packed()
        return p

    def max_rate_hz(self) -> float:
        """The fastest sensor's rate, Hz (the loop must tick at least this fast)."""
        return max((s.rate_hz for s in (self.imu, self.mag, self.baro, self.gps, self.mocap) if s is not None),
                   default=0.0)

    def arrays(self, seed: int, vehicle: int = 0) -> SensorArrays:
        """Fresh seeded arrays for a run: each sensor's generator is stream vehicle * 64 + STREAM_* of `seed`."""
        from sitl.noise import _check_id

        seed = _check_id(seed, "seed")
        vehicle = _check_id(vehicle, "vehicle")
        spec = self.packed()
        state = np.zeros(STATE_SIZE)
        rng = np.zeros(RNG_SIZE, dtype=np.uint64)
        out = np.full(OUT_SIZE, np.nan)
        base = vehicle * STREAMS_PER_VEHICLE
        for offset, stream in ((R_IMU, STREAM_IMU), (R_MAG, STREAM_MAG), (R_BARO, STREAM_BARO), (R_GPS, STREAM_GPS),
                               (R_MOCAP, STREAM_MOCAP)):
            noise_seed(rng, seed, base + stream, offset)
        suite_init(spec, state, rng, out)
        return SensorArrays(spec=spec, state=state, rng=rng, out=out, rot=np.zeros((3, 3)))
