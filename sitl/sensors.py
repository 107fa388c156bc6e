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

Kernels (numba, allocation-free) sample only on their own ticks: a sensor of rate f takes a sample at the
first call with t >= n / f (n = 0, 1, ...), so at a 1 kHz loop a 120 Hz sensor averages 120 Hz with one tick
of jitter, like an asynchronous real one. Each returns True when it produced (delivered) a new reading, which
it writes into its block of the `out` array; readings persist until the next one. GPS and motion capture
deliver a measurement taken at t at t + latency (a small ring buffer in the state array); their time stamp
(`*_TIME` in `out`) is the measurement time, not the delivery time. A suite is five float64/uint64 arrays:

    spec  (SPEC_SIZE, float64)   SensorSuite.packed(): the blocks ImuSpec / MagSpec / ... .packed() at SP_*
    state (STATE_SIZE, float64)  schedules, biases, ring buffers, at ST_*
    rng   (RNG_SIZE, uint64)     one sitl.noise generator per sensor, at R_* (so one sensor's rate or
                                 presence never shifts another's noise)
    out   (OUT_SIZE, float64)    the latest readings, at OUT_* (times NaN until the first reading)
    rot   (3, 3, float64)        scratch for the attitude matrix

``suite_step(spec, state, rng, out, rot, x, dx, t_s, g_m_s2)`` runs all five and returns a bit mask of the
sensors that produced a reading (NEW_*). ``dx`` is the state derivative (``sitl.dynamics.derivative``) at the
same instant: the accelerometer measures the specific force f_b = R^T (a_world + g e_z), +g on body z at rest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np
from numba import njit

from sitl.dynamics import X_OMEGA, X_POS, X_QUAT, X_VEL
from sitl.noise import NOISE_STATE_SIZE, gauss, gauss_pair, noise_seed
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
GST_NEXT_T = 0
GST_HEAD = 1
GST_COUNT = 2
GST_RING = 3
GST_SIZE = GST_RING + RING_CAPACITY * GPS_SLOT
CST_NEXT_T = 0
CST_HEAD = 1
CST_COUNT = 2
CST_RING = 3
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


@njit(cache=True)
def imu_init(spec: np.ndarray, state: np.ndarray, rng: np.ndarray, out: np.ndarray) -> None:
    """Draw the IMU's turn-on biases (layout IST_*) from its generator, schedule the first sample at t = 0."""
    state[IST_NEXT_T] = 0.0
    for i in range(3):
        a, b = gauss_pair(rng)
        state[IST_GYRO_BIAS + i] = spec[IS_GYRO_BIAS0_SIGMA] * a
        state[IST_ACCEL_BIAS + i] = spec[IS_ACCEL_BIAS0_SIGMA] * b
    for i in range(IO_SIZE):
        out[i] = np.nan


# Each *_step gates on "enabled and due" and hands the work to a branch-free _*_sample: numba's reference-count
# pruning fails on arrays first touched after an early return (~25 ns of atomic increments per array per call).
@njit(cache=True, inline="always")
def _imu_sample(spec: np.ndarray, state: np.ndarray, rng: np.ndarray, out: np.ndarray, rot: np.ndarray,
                x: np.ndarray, dx: np.ndarray, t: float, g: float) -> None:
    """Write the IMU sample at t (s) into out and walk the biases (imu_step's body)."""
    rate = spec[IS_RATE_HZ]
    state[IST_NEXT_T] = _next_due(t, rate)
    root_rate = math.sqrt(rate)
    white_g = spec[IS_GYRO_DENSITY] * root_rate
    white_a = spec[IS_ACCEL_DENSITY] * root_rate
    walk_g = spec[IS_GYRO_WALK] / root_rate
    walk_a = spec[IS_ACCEL_WALK] / root_rate
    quat_to_rotmat(x[X_QUAT], x[X_QUAT + 1], x[X_QUAT + 2], x[X_QUAT + 3], rot)
    ax = dx[X_VEL]
    ay = dx[X_VEL + 1]
    az = dx[X_VEL + 2] + g
    for i in range(3):
        ng, na = gauss_pair(rng)
        f_b = rot[0, i] * ax + rot[1, i] * ay + rot[2, i] * az  # (R^T f_world)_i
        out[IO_GYRO + i] = x[X_OMEGA + i] + spec[IS_GYRO_OFFSET + i] + state[IST_GYRO_BIAS + i] + white_g * ng
        out[IO_ACCEL + i] = f_b + spec[IS_ACCEL_OFFSET + i] + state[IST_ACCEL_BIAS + i] + white_a * na
        wg, wa = gauss_pair(rng)
        state[IST_GYRO_BIAS + i] += walk_g * wg
        state[IST_ACCEL_BIAS + i] += walk_a * wa
    out[IO_TIME] = t


@njit(cache=True, inline="always")
def imu_step(spec: np.ndarray, state: np.ndarray, rng: np.ndarray, out: np.ndarray, rot: np.ndarray,
             x: np.ndarray, dx: np.ndarray, t: float, g: float) -> bool:
    """One IMU tick at sim time t (s): when due, gyro = omega + bias + white, accel = R^T (a + g e_z) + bias + white.

    x, dx: truth state and its derivative (sitl.dynamics X_*); g: gravity, m/s^2; rot: 3x3 scratch. The biases
    walk by sigma_rw sqrt(1 / rate) after each sample. Returns True when a sample was written to out (IO_*).
    """
    if spec[IS_ENABLED] != 0.0 and _due(state[IST_NEXT_T], t):
        _imu_sample(spec, state, rng, out, rot, x, dx, t, g)
        return True
    return False


@njit(cache=True)
def mag_init(spec: np.ndarray, state: np.ndarray, rng: np.ndarray, out: np.ndarray) -> None:
    """Schedule the magnetometer's first sample at t = 0 and clear its output."""
    state[MST_NEXT_T] = 0.0
    for i in range(MO_SIZE):
        out[i] = np.nan


@njit(cache=True, inline="always")
def _mag_sample(spec: np.ndarray, state: np.ndarray, rng: np.ndarray, out: np.ndarray, rot: np.ndarray,
                x: np.ndarray, t: float) -> None:
    """Write the magnetometer sample at t (s) into out (mag_step's body)."""
    state[MST_NEXT_T] = _next_due(t, spec[MS_RATE_HZ])
    quat_to_rotmat(x[X_QUAT], x[X_QUAT + 1], x[X_QUAT + 2], x[X_QUAT + 3], rot)
    n0, n1 = gauss_pair(rng)
    n2 = gauss(rng)
    fx = spec[MS_FIELD]
    fy = spec[MS_FIELD + 1]
    fz = spec[MS_FIELD + 2]
    for i in range(3):  # (R^T field_world)_i
        out[MO_FIELD + i] = rot[0, i] * fx + rot[1, i] * fy + rot[2, i] * fz + spec[MS_OFFSET + i]
    out[MO_FIELD] += spec[MS_NOISE] * n0
    out[MO_FIELD + 1] += spec[MS_NOISE + 1] * n1
    out[MO_FIELD + 2] += spec[MS_NOISE + 2] * n2
    out[MO_TIME] = t


@njit(cache=True, inline="always")
def mag_step(spec: np.ndarray, state: np.ndarray, rng: np.ndarray, out: np.ndarray, rot: np.ndarray,
             x: np.ndarray, t: float) -> bool:
    """One magnetometer tick at sim time t (s): when due, R^T field_world + offset + white (body FLU, gauss)."""
    if spec[MS_ENABLED] != 0.0 and _due(state[MST_NEXT_T], t):
        _mag_sample(spec, state, rng, out, rot, x, t)
        return True
    return False


@njit(cache=True)
def baro_init(spec: np.ndarray, state: np.ndarray, rng: np.ndarray, out: np.ndarray) -> None:
    """Draw the barometer's initial bias, schedule its first sample at t = 0 and clear its output."""
    state[BST_NEXT_T] = 0.0
    state[BST_BIAS_M] = spec[BS_BIAS0_SIGMA_M] * gauss(rng)
    for i in range(BO_SIZE):
        out[i] = np.nan


@njit(cache=True, inline="always")
def _baro_sample(spec: np.ndarray, state: np.ndarray, rng: np.ndarray, out: np.ndarray, x: np.ndarray,
                 t: float) -> None:
    """Write the barometer sample at t (s) into out and walk its bias (baro_step's body)."""
    rate = spec[BS_RATE_HZ]
    state[BST_NEXT_T] = _next_due(t, rate)
    n, w = gauss_pair(rng)
    out[BO_ALT_M] = x[X_POS + 2] + spec[BS_OFFSET_M] + state[BST_BIAS_M] + spec[BS_NOISE_M] * n
    out[BO_TIME] = t
    state[BST_BIAS_M] += spec[BS_BIAS_WALK] / math.sqrt(rate) * w


@njit(cache=True, inline="always")
def baro_step(spec: np.ndarray, state: np.ndarray, rng: np.ndarray, out: np.ndarray, x: np.ndarray,
              t: float) -> bool:
    """One barometer tick at sim time t (s): when due, altitude z + offset + bias + white (m, up)."""
    if spec[BS_ENABLED] != 0.0 and _due(state[BST_NEXT_T], t):
        _baro_sample(spec, state, rng, out, x, t)
        return True
    return False


@njit(cache=True, inline="always")
def _ring_push(state: np.ndarray, head_i: int, count_i: int, ring_i: int, slot: int) -> int:
    """Reserve the next slot of a ring (dropping the oldest when full); returns the slot's index in state."""
    head = int(state[head_i])
    count = int(state[count_i])
    if count == RING_CAPACITY:
        head = (head + 1) % RING_CAPACITY
        count -= 1
    idx = (head + count) % RING_CAPACITY
    state[head_i] = head
    state[count_i] = count + 1
    return ring_i + idx * slot


@njit(cache=True, inline="always")
def _ring_due(state: np.ndarray, head_i: int, count_i: int, ring_i: int, slot: int, delay: float,
              t: float) -> bool:
    """True when a ring's oldest entry, taken at state[slot start], is due for delivery at t (s) after delay."""
    return state[count_i] > 0.0 and _due(state[ring_i + int(state[head_i]) * slot] + delay, t)


@njit(cache=True, inline="always")
def _ring_pop(state: np.ndarray, head_i: int, count_i: int, ring_i: int, slot: int, out: np.ndarray) -> None:
    """Copy a ring's oldest entry into out[0:slot] and drop it."""
    head = int(state[head_i])
    j = ring_i + head * slot
    for k in range(slot):
        out[k] = state[j + k]
    state[head_i] = (head + 1) % RING_CAPACITY
    state[count_i] -= 1.0


@njit(cache=True)
def gps_init(spec: np.ndarray, state: np.ndarray, rng: np.ndarray, out: np.ndarray) -> None:
    """Schedule the GPS's first measurement at t = 0, empty its ring and clear its output."""
    state[GST_NEXT_T] = 0.0
    state[GST_HEAD] = 0.0
    state[GST_COUNT] = 0.0
    for i in range(RING_CAPACITY * GPS_SLOT):
        state[GST_RING + i] = 0.0
    for i in range(GO_SIZE):
        out[i] = np.nan


@njit(cache=True, inline="always")
def _gps_measure(spec: np.ndarray, state: np.ndarray, rng: np.ndarray, x: np.ndarray, t: float) -> None:
    """Queue the GPS measurement of t (s): truth + white noise, into the ring."""
    state[GST_NEXT_T] = _next_due(t, spec[GS_RATE_HZ])
    j = _ring_push(state, GST_HEAD, GST_COUNT, GST_RING, GPS_SLOT)
    sh = spec[GS_POS_SIGMA_H]
    sv = spec[GS_POS_SIGMA_V]
    vh = spec[GS_VEL_SIGMA_H]
    vv = spec[GS_VEL_SIGMA_V]
    n0, n1 = gauss_pair(rng)
    n2, n3 = gauss_pair(rng)
    n4, n5 = gauss_pair(rng)
    state[j] = t
    state[j + 1] = x[X_POS] + sh * n0
    state[j + 2] = x[X_POS + 1] + sh * n1
    state[j + 3] = x[X_POS + 2] + sv * n2
    state[j + 4] = x[X_VEL] + vh * n3
    state[j + 5] = x[X_VEL + 1] + vh * n4
    state[j + 6] = x[X_VEL + 2] + vv * n5


@njit(cache=True, inline="always")
def _gps_quality(spec: np.ndarray, out: np.ndarray) -> None:
    """Fill the delivered reading's fix fields: a 3D fix if it was measured at or after fix_after_s."""
    fixed = out[GO_TIME] + TIME_EPS_S >= spec[GS_FIX_AFTER_S]
    nan = np.nan
    for k in range(6):
        out[GO_POS + k] = out[GO_POS + k] if fixed else nan
    out[GO_FIX_TYPE] = GPS_FIX_TYPE_3D_FIX if fixed else GPS_FIX_TYPE_NO_FIX
    out[GO_SATELLITES] = spec[GS_SATELLITES] if fixed else 0.0
    out[GO_H_ACC_M] = spec[GS_H_ACC_M] if fixed else GPS_NO_FIX_ACCURACY
    out[GO_V_ACC_M] = spec[GS_V_ACC_M] if fixed else GPS_NO_FIX_ACCURACY
    out[GO_S_ACC_M_S] = spec[GS_S_ACC_M_S] if fixed else GPS_NO_FIX_ACCURACY
    out[GO_HDOP] = spec[GS_HDOP] if fixed else GPS_NO_FIX_ACCURACY
    out[GO_VDOP] = spec[GS_VDOP] if fixed else GPS_NO_FIX_ACCURACY


@njit(cache=True, inline="always")
def gps_step(spec: np.ndarray, state: np.ndarray, rng: np.ndarray, out: np.ndarray, x: np.ndarray,
             t: float) -> bool:
    """One GPS tick at sim time t (s): measure when due, deliver what was measured latency_s ago.

    A measurement taken at t_m is delivered at the first tick with t >= t_m + latency; it has a 3D fix when
    t_m >= fix_after_s, otherwise fix type 1 with NaN position and velocity (the noise is drawn either way,
    so the fix time never shifts the sequence). Returns True when a reading was written to out (GO_*).
    """
    if spec[GS_ENABLED] == 0.0:
        return False
    if _due(state[GST_NEXT_T], t):
        _gps_measure(spec, state, rng, x, t)
    delivered = False
    while _ring_due(state, GST_HEAD, GST_COUNT, GST_RING, GPS_SLOT, spec[GS_LATENCY_S], t):
        _ring_pop(state, GST_HEAD, GST_COUNT, GST_RING, GPS_SLOT, out)
        delivered = True
    if delivered:
        _gps_quality(spec, out)
    return delivered


@njit(cache=True)
def mocap_init(spec: np.ndarray, state: np.ndarray, rng: np.ndarray, out: np.ndarray) -> None:
    """Schedule the motion capture's first frame at t = 0, empty its ring and clear its output."""
    state[CST_NEXT_T] = 0.0
    state[CST_HEAD] = 0.0
    state[CST_COUNT] = 0.0
    for i in range(RING_CAPACITY * MOCAP_SLOT):
        state[CST_RING + i] = 0.0
    for i in range(CO_SIZE):
        out[i] = np.nan


@njit(cache=True, inline="always")
def _mocap_measure(spec: np.ndarray, state: np.ndarray, rng: np.ndarray, x: np.ndarray, t: float) -> None:
    """Queue the motion-capture frame of t (s): noisy position and body-frame-perturbed attitude."""
    state[CST_NEXT_T] = _next_due(t, spec[CS_RATE_HZ])
    j = _ring_push(state, CST_HEAD, CST_COUNT, CST_RING, MOCAP_SLOT)
    sp = spec[CS_POS_SIGMA_M]
    sa = spec[CS_ATT_SIGMA_RAD]
    n0, n1 = gauss_pair(rng)
    n2, n3 = gauss_pair(rng)
    n4, n5 = gauss_pair(rng)
    state[j] = t
    state[j + 1] = x[X_POS] + sp * n0
    state[j + 2] = x[X_POS + 1] + sp * n1
    state[j + 3] = x[X_POS + 2] + sp * n2
    ex = sa * n3
    ey = sa * n4
    ez = sa * n5
    angle = math.sqrt(ex * ex + ey * ey + ez * ez)
    pw = math.cos(0.5 * angle)
    s = math.sin(0.5 * angle) / angle if angle > 1e-12 else 0.5
    px = s * ex
    py = s * ey
    pz = s * ez
    qw, qx, qy, qz = x[X_QUAT], x[X_QUAT + 1], x[X_QUAT + 2], x[X_QUAT + 3]
    # Hamilton product q (x) p: the perturbation acts in the body frame
    rw = qw * pw - qx * px - qy * py - qz * pz
    rx = qw * px + qx * pw + qy * pz - qz * py
    ry = qw * py - qx * pz + qy * pw + qz * px
    rz = qw * pz + qx * py - qy * px + qz * pw
    norm = math.copysign(math.sqrt(rw * rw + rx * rx + ry * ry + rz * rz), rw)  # w >= 0
    state[j + 4] = rw / norm
    state[j + 5] = rx / norm
    state[j + 6] = ry / norm
    state[j + 7] = rz / norm


@njit(cache=True, inline="always")
def mocap_step(spec: np.ndarray, state: np.ndarray, rng: np.ndarray, out: np.ndarray, x: np.ndarray,
               t: float) -> bool:
    """One motion-capture tick at sim time t (s): capture when due, deliver the frame taken delay_s ago.

    Position: truth + white noise per world axis. Attitude: q_true (x) exp(d/2) with d a white body-frame
    rotation vector of sigma attitude_sigma_rad per axis, renormalised, w >= 0. Returns True on delivery (CO_*).
    """
    if spec[CS_ENABLED] == 0.0:
        return False
    if _due(state[CST_NEXT_T], t):
        _mocap_measure(spec, state, rng, x, t)
    delivered = False
    while _ring_due(state, CST_HEAD, CST_COUNT, CST_RING, MOCAP_SLOT, spec[CS_DELAY_S], t):
        _ring_pop(state, CST_HEAD, CST_COUNT, CST_RING, MOCAP_SLOT, out)
        delivered = True
    return delivered


@njit(cache=True)
def suite_init(spec: np.ndarray, state: np.ndarray, rng: np.ndarray, out: np.ndarray) -> None:
    """Initialise every sensor's state and output block (biases drawn from the already seeded rng)."""
    imu_init(spec[SP_IMU:SP_IMU + IS_SIZE], state[ST_IMU:ST_IMU + IST_SIZE], rng[R_IMU:R_IMU + NOISE_STATE_SIZE],
             out[OUT_IMU:OUT_IMU + IO_SIZE])
    mag_init(spec[SP_MAG:SP_MAG + MS_SIZE], state[ST_MAG:ST_MAG + MST_SIZE], rng[R_MAG:R_MAG + NOISE_STATE_SIZE],
             out[OUT_MAG:OUT_MAG + MO_SIZE])
    baro_init(spec[SP_BARO:SP_BARO + BS_SIZE], state[ST_BARO:ST_BARO + BST_SIZE],
              rng[R_BARO:R_BARO + NOISE_STATE_SIZE], out[OUT_BARO:OUT_BARO + BO_SIZE])
    gps_init(spec[SP_GPS:SP_GPS + GS_SIZE], state[ST_GPS:ST_GPS + GST_SIZE], rng[R_GPS:R_GPS + NOISE_STATE_SIZE],
             out[OUT_GPS:OUT_GPS + GO_SIZE])
    mocap_init(spec[SP_MOCAP:SP_MOCAP + CS_SIZE], state[ST_MOCAP:ST_MOCAP + CST_SIZE],
               rng[R_MOCAP:R_MOCAP + NOISE_STATE_SIZE], out[OUT_MOCAP:OUT_MOCAP + CO_SIZE])


@njit(cache=True)
def suite_step(spec: np.ndarray, state: np.ndarray, rng: np.ndarray, out: np.ndarray, rot: np.ndarray,
               x: np.ndarray, dx: np.ndarray, t: float, g: float) -> int:
    """Tick every sensor of a suite at sim time t (s); the bit mask (NEW_*) of those that wrote a reading."""
    mask = 0
    if imu_step(spec[SP_IMU:SP_IMU + IS_SIZE], state[ST_IMU:ST_IMU + IST_SIZE],
                rng[R_IMU:R_IMU + NOISE_STATE_SIZE], out[OUT_IMU:OUT_IMU + IO_SIZE], rot, x, dx, t, g):
        mask |= NEW_IMU
    if mag_step(spec[SP_MAG:SP_MAG + MS_SIZE], state[ST_MAG:ST_MAG + MST_SIZE],
                rng[R_MAG:R_MAG + NOISE_STATE_SIZE], out[OUT_MAG:OUT_MAG + MO_SIZE], rot, x, t):
        mask |= NEW_MAG
    if baro_step(spec[SP_BARO:SP_BARO + BS_SIZE], state[ST_BARO:ST_BARO + BST_SIZE],
                 rng[R_BARO:R_BARO + NOISE_STATE_SIZE], out[OUT_BARO:OUT_BARO + BO_SIZE], x, t):
        mask |= NEW_BARO
    if gps_step(spec[SP_GPS:SP_GPS + GS_SIZE], state[ST_GPS:ST_GPS + GST_SIZE],
                rng[R_GPS:R_GPS + NOISE_STATE_SIZE], out[OUT_GPS:OUT_GPS + GO_SIZE], x, t):
        mask |= NEW_GPS
    if mocap_step(spec[SP_MOCAP:SP_MOCAP + CS_SIZE], state[ST_MOCAP:ST_MOCAP + CST_SIZE],
                  rng[R_MOCAP:R_MOCAP + NOISE_STATE_SIZE], out[OUT_MOCAP:OUT_MOCAP + CO_SIZE], x, t):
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
            noise_seed(rng[offset:offset + NOISE_STATE_SIZE], seed, base + stream)
        suite_init(spec, state, rng, out)
        return SensorArrays(spec=spec, state=state, rng=rng, out=out, rot=np.zeros((3, 3)))
