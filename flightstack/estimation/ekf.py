"""Error-state extended Kalman filter: IMU propagation, GPS / barometer / magnetometer / motion-capture fusion.

Frames and conventions are the seed's (sitl.dynamics): world z-up, body x forward, y left, z up, quaternions
(w, x, y, z) rotating body vectors into the world. The gyroscope measures the body rates plus a bias, the
accelerometer the specific force in the body frame plus a bias, f_b = R^T (a_world + g e_z): at rest it reads
+g along body z.

Nominal state (in the filter array `x`, layout E_*): position m, velocity m/s (world), attitude quaternion,
accelerometer bias m/s^2 and gyro bias rad/s (body). Error state (15, layout D_*, covariance `P`):

    dp, dv (world), dtheta (world-frame attitude error: q_true = Exp(dtheta) (x) q), dba, dbg (body)

    dp'     = dv
    dv'     = -[R f]x dtheta - R dba - R n_a          f = f_meas - ba
    dtheta' = -R dbg - R n_g
    dba'    = n_ba,    dbg' = n_bg

discretised to first order at each IMU sample (Phi = I + F dt, applied to P in place without forming Phi).
The noises are isotropic, so R Q R^T = Q and the discrete process noise is diagonal. Measurements are fused
one scalar at a time (their noise is diagonal), after a per-axis chi-square gate on the whole measurement
(EKF2's test ratio innov^2 / (gate^2 S); the measurement is rejected when any axis exceeds 1).

Delayed measurements (GPS arrives 100-200 ms late, EKF2_GPS_DELAY = 110 ms): every prediction stores the
nominal position, velocity and attitude in a ring of HIST_LEN samples (HIST_LEN IMU periods: 0.512 s at 1 kHz).
A measurement of age d = delay_s is compared with the state of that time, rebuilt from the ring with every
correction made since (kept as running sums, so a correction never rewrites the ring), and the correction is
applied to the current state: the Jacobian maps the current error back over d (dv(t-d) = dv + d([R f]x dtheta
+ R dba), dp(t-d) = dp - d dv + d^2/2 (...), R f averaged over the lag), and the process noise of the last d
seconds, which the current error holds and the old measurement cannot see, is taken out of the gain (Larsen et
al. 1998, "Incorporation of time delayed measurements in a discrete-time Kalman filter"). This is EKF2's
delayed-horizon idea without running the filter behind; over 40 test flights the NEES with a 150 ms GPS delay
equals the one without delay.
A measurement older than the ring (or than ekf_init) is refused.

Magnetometer: heading fusion. The body-frame field is rotated into the world with the estimated attitude and
its horizontal direction compared with the known world field's; the Jacobian includes the tilt terms (the
inclination couples a tilt error into the levelled heading). A 15-state filter has no earth/body field states,
so fusing the 3 axes would let a hard-iron offset or a local field disturbance pull roll and pitch as well;
one heading component keeps magnetic errors in yaw (EKF2_MAG_TYPE = 1, "magnetic heading"), and its scalar gate
is EKF2_HDG_GATE.

At rest on the ground (no GPS yet) ekf_fuse_zero_velocity levels the attitude and learns the biases, as EKF2's
zero-velocity update does. All kernels are numba-compiled on float64 arrays, allocate nothing, and read the
tuning from EkfSpec.packed(). No I/O, no clock: dt and measurement ages are arguments.

Typical use at the IMU rate: x, P, work = ekf_arrays(); ekf_init(...); then each IMU sample ekf_predict(...),
each aiding sample its ekf_fuse_*(...) with its age, ekf_observe(...) for the controllers, ekf_status(...) for
ESTIMATOR_STATUS and the health checks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np
from numba import njit

from sitl.dynamics import O_EULER, O_EULER_RATE, O_OMEGA, O_POS, O_VEL
from sitl.params import GRAVITY_M_S2
from sitl.rotation import euler_rates_from_body, quat_to_euler_zxy, quat_to_rotmat

# ----------------------------------------------------------------------------------------------------------
# Layouts
# ----------------------------------------------------------------------------------------------------------

# Error state (rows/columns of P).
D_POS = 0  # 3: position error, m, world
D_VEL = 3  # 3: velocity error, m/s, world
D_ATT = 6  # 3: attitude error, rad, world frame (q_true = Exp(dtheta) (x) q)
D_ABIAS = 9  # 3: accelerometer bias error, m/s^2, body
D_GBIAS = 12  # 3: gyro bias error, rad/s, body
D_SIZE = 15

#: Samples of the delayed-measurement history (one per prediction).
HIST_LEN = 512
HIST_STRIDE = 11  # time s, position (3), velocity (3), quaternion (4); stored without later corrections

# The filter array x.
E_POS = 0  # 3: position, m, world z-up
E_VEL = 3  # 3: velocity, m/s, world
E_QUAT = 6  # 4: attitude (w, x, y, z), body to world
E_ABIAS = 10  # 3: accelerometer bias, m/s^2, body
E_GBIAS = 13  # 3: gyro bias, rad/s, body
E_TIME = 16  # filter time, s (sum of the prediction steps since ekf_init)
E_TR_GPS_POS = 17  # last test ratios (innov^2 / (gate^2 S), max over the axes; > 1 means rejected)
E_TR_GPS_VEL = 18
E_TR_BARO = 19
E_TR_MAG = 20
E_TR_MOCAP_POS = 21
E_TR_MOCAP_ATT = 22  # (the zero-velocity update shares E_TR_GPS_VEL)
E_CORR_A = 23  # 3: running sum of dp - t dv over the corrections (history rebuild), m
E_CORR_B = 26  # 3: running sum of dv over the corrections, m/s
E_CORR_Q = 29  # 4: running product of the attitude corrections Exp(dtheta) (w, x, y, z)
E_HIST_HEAD = 33  # index of the newest history sample
E_HIST_COUNT = 34  # number of valid history samples
E_SF_WORLD = 35  # 3: last specific force in the world frame R (f - ba), m/s^2 (delayed-measurement Jacobians)
E_HIST = 38  # HIST_LEN x HIST_STRIDE history ring
E_SIZE = E_HIST + HIST_LEN * HIST_STRIDE

# Scratch rows of the work array (shape WORK_SHAPE).
W_H = 0  # 6 rows: measurement Jacobian rows
W_PHT = 6  # P h
W_DX = 7  # accumulated error-state correction
W_Y = 8  # innovations [0:6], measurement variances [6:12]
W_TR = 9  # per-axis test ratios [0:6]
W_ROT = 10  # 3 rows, columns 0..2: rotation matrix
W_M1 = 13  # -dt [R f]x, row-major [0:9]
W_PAST = 14  # delayed state: position [0:3], velocity [3:6], quaternion [6:10], delay used [10]
WORK_SHAPE = (15, D_SIZE)

# Status (ekf_status), for MAVLink's ESTIMATOR_STATUS and the health checks.
ST_POS_STD = 0  # 3: position standard deviation, m, world
ST_VEL_STD = 3  # 3: velocity standard deviation, m/s
ST_ATT_STD = 6  # 3: attitude-error standard deviation about world x, y, z, rad
ST_EPH = 9  # horizontal position std sqrt(Pxx + Pyy), m (ESTIMATOR_STATUS pos_horiz_accuracy)
ST_EPV = 10  # vertical position std, m (pos_vert_accuracy)
ST_EVH = 11  # horizontal velocity std, m/s
ST_EVV = 12  # vertical velocity std, m/s
ST_TR_GPS_POS = 13  # last test ratios, copied from x (E_TR_*)
ST_TR_GPS_VEL = 14
ST_TR_BARO = 15
ST_TR_MAG = 16
ST_TR_MOCAP_POS = 17
ST_TR_MOCAP_ATT = 18
ST_ATT_GOOD = 19  # 1.0 / 0.0 flags from the covariance
ST_VEL_GOOD = 20
ST_POS_GOOD = 21
ST_HEALTHY = 22  # all three good and every state and variance finite
ST_SIZE = 23

# Packed spec (EkfSpec.packed()).
K_GYR_NOISE = 0
K_ACC_NOISE = 1
K_GYR_B_NOISE = 2
K_ACC_B_NOISE = 3
K_GRAVITY = 4
K_INIT_POS = 5
K_INIT_VEL = 6
K_INIT_TILT = 7
K_INIT_YAW = 8
K_INIT_GYR_B = 9
K_INIT_ACC_B = 10
K_GPS_POS_H = 11
K_GPS_POS_V = 12
K_GPS_VEL_H = 13
K_GPS_VEL_V = 14
K_BARO = 15
K_MAG = 16
K_MOCAP_POS = 17
K_MOCAP_ATT = 18
K_GPS_POS_GATE = 19
K_GPS_VEL_GATE = 20
K_BARO_GATE = 21
K_MAG_GATE = 22
K_MOCAP_POS_GATE = 23
K_MOCAP_ATT_GATE = 24
K_GYR_B_LIM = 25
K_ACC_B_LIM = 26
K_ATT_GOOD = 27
K_VEL_GOOD = 28
K_EPH_GOOD = 29
K_EPV_GOOD = 30
K_ZERO_VEL = 31
K_SIZE = 32

#: EKF2 predicts at EKF2_PREDICT_US = 10000 us; its IMU "noise" figures are per-prediction standard deviations,
#: so a density is figure * sqrt(0.01 s) (the process variance EKF2 adds per step is (figure * dt)^2).
_EKF2_DT_S = 0.01
_EKF2_RT_DT = math.sqrt(_EKF2_DT_S)


@dataclass(frozen=True)
class EkfSpec:
    """Tuning of the error-state EKF (SI units; noises are 1-sigma; densities per sqrt(Hz)); defaults: PX4 EKF2."""

    # Process noise (continuous densities). EKF2 figure x sqrt(EKF2_PREDICT_US = 10 ms), see _EKF2_DT_S.
    gyro_noise_density_rad_s_rt_hz: float = 0.015 * _EKF2_RT_DT  # EKF2_GYR_NOISE 0.015 rad/s
    accel_noise_density_m_s2_rt_hz: float = 0.35 * _EKF2_RT_DT  # EKF2_ACC_NOISE 0.35 m/s^2
    gyro_bias_walk_rad_s2_rt_hz: float = 1.0e-3 * _EKF2_RT_DT  # EKF2_GYR_B_NOISE 1e-3 rad/s^2
    accel_bias_walk_m_s3_rt_hz: float = 3.0e-3 * _EKF2_RT_DT  # EKF2_ACC_B_NOISE 3e-3 m/s^3
    gravity_m_s2: float = GRAVITY_M_S2  # sitl.params.GRAVITY_M_S2 (the seed's 9.8)
    # Initial standard deviations. Chosen so that no "good" flag holds before an aiding source is fused.
    init_pos_std_m: float = 10.0  # EKF2_NOAID_NOISE 10 m (position uncertainty without aiding) > COM_POS_FS_EPH
    init_vel_std_m_s: float = 1.0  # = COM_VEL_FS_EVH 1 m/s (the velocity-good threshold)
    init_tilt_std_rad: float = 0.1  # EKF2_ANGERR_INIT 0.1 rad (tilt after gravity alignment)
    init_yaw_std_rad: float = 0.5  # ~30 deg: a heading not yet aligned by the magnetometer (EKF2 has no parameter)
    init_gyro_bias_std_rad_s: float = 0.1  # EKF2_GBIAS_INIT 0.1 rad/s
    init_accel_bias_std_m_s2: float = 0.2  # EKF2_ABIAS_INIT 0.2 m/s^2
    # Measurement noise.
    gps_pos_h_noise_m: float = 0.5  # EKF2_GPS_P_NOISE 0.5 m
    gps_pos_v_noise_m: float = 0.5  # EKF2_GPS_P_NOISE 0.5 m (no receiver-reported epv to scale here)
    gps_vel_h_noise_m_s: float = 0.3  # EKF2_GPS_V_NOISE 0.3 m/s
    gps_vel_v_noise_m_s: float = 0.3  # EKF2_GPS_V_NOISE 0.3 m/s
    baro_noise_m: float = 3.5  # EKF2_BARO_NOISE 3.5 m
    mag_noise_gauss: float = 0.05  # EKF2_MAG_NOISE 0.05 gauss per axis (heading noise = this / horizontal field)
    mocap_pos_noise_m: float = 0.1  # EKF2_EVP_NOISE 0.1 m
    mocap_att_noise_rad: float = 0.1  # EKF2_EVA_NOISE 0.1 rad
    zero_vel_noise_m_s: float = 0.2  # EKF2's zero-velocity update at rest, sq(0.2) m^2/s^2 (zero_velocity_update.cpp)
    # Innovation gates, standard deviations.
    gps_pos_gate_sd: float = 5.0  # EKF2_GPS_P_GATE 5
    gps_vel_gate_sd: float = 5.0  # EKF2_GPS_V_GATE 5
    baro_gate_sd: float = 5.0  # EKF2_BARO_GATE 5
    mag_gate_sd: float = 2.6  # EKF2_HDG_GATE 2.6 (heading fusion)
    mocap_pos_gate_sd: float = 5.0  # EKF2_EVP_GATE 5
    mocap_att_gate_sd: float = 5.0  # EKF2_EVP_GATE 5 (EKF2 has no vision-attitude gate; the position one)
    # Bias learning limits.
    gyro_bias_limit_rad_s: float = 0.15  # EKF2_GYR_B_LIM 0.15 rad/s
    accel_bias_limit_m_s2: float = 0.4  # EKF2_ABL_LIM 0.4 m/s^2
    # "Good" flags from the covariance (PX4 commander's validity thresholds).
    att_good_std_rad: float = 0.05  # our choice, half EKF2_ANGERR_INIT (EKF2 flags alignment, not a covariance)
    vel_good_std_m_s: float = 1.0  # COM_VEL_FS_EVH 1 m/s (horizontal and vertical velocity std)
    pos_good_eph_m: float = 5.0  # COM_POS_FS_EPH 5 m
    pos_good_epv_m: float = 10.0  # COM_POS_FS_EPV 10 m

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"EKF parameter {f.name} must be a finite number")
            if f.name.endswith("_gate_sd"):
                if value < 1.0:
                    raise ValueError(f"EKF gate {f.name} must be at least 1 standard deviation")
            elif f.name.startswith(("gyro_noise", "accel_noise", "gyro_bias_walk", "accel_bias_walk")):
                if value < 0.0:
                    raise ValueError(f"EKF process noise {f.name} must not be negative")
            elif value <= 0.0:
                raise ValueError(f"EKF parameter {f.name} must be positive")

    @classmethod
    def field(cls, **overrides: float) -> EkfSpec:
        """Outdoor tuning: the measurement noises of PX4 SIH's GPS, barometer and magnetometer; EKF2 otherwise."""
        base = {
            "gps_pos_h_noise_m": 0.2,  # PX4 SIH GPS horizontal position sigma 0.2 m (DESIGN.md, issue 11)
            "gps_pos_v_noise_m": 0.5,  # PX4 SIH GPS vertical position sigma 0.5 m
            "gps_vel_h_noise_m_s": 0.1,  # PX4 SIH GPS velocity sigma ~0.1 m/s
            "gps_vel_v_noise_m_s": 0.1,
            "baro_noise_m": 0.14,  # PX4 SIH barometer altitude sigma 0.14 m
            "mag_noise_gauss": 0.03,  # PX4 SIH magnetometer noise (0.02, 0.02, 0.03) gauss: the largest axis
        }
        base.update(overrides)
        return cls(**base)

    @classmethod
    def lab(cls, **overrides: float) -> EkfSpec:
        """Indoor motion-capture tuning: millimetre pose noise, EKF2 defaults otherwise."""
        base = {
            # Vicon-class systems: errors below 2 mm (Merriaux et al. 2017, "A study of Vicon system positioning
            # performance", Sensors 17(7), 1591); 1 mm 1-sigma.
            "mocap_pos_noise_m": 1.0e-3,
            # 1 mm marker noise over a ~0.1 m marker baseline: ~0.01 rad; 0.5 deg 1-sigma.
            "mocap_att_noise_rad": math.radians(0.5),
        }
        base.update(overrides)
        return cls(**base)

    def replace(self, **changes: float) -> EkfSpec:
        """A copy with some fields changed (validated)."""
        return replace(self, **changes)

    def packed(self) -> np.ndarray:
        """The parameter array the compiled kernels read (layout K_*)."""
        k = np.zeros(K_SIZE)
        k[K_GYR_NOISE] = self.gyro_noise_density_rad_s_rt_hz
        k[K_ACC_NOISE] = self.accel_noise_density_m_s2_rt_hz
        k[K_GYR_B_NOISE] = self.gyro_bias_walk_rad_s2_rt_hz
        k[K_ACC_B_NOISE] = self.accel_bias_walk_m_s3_rt_hz
        k[K_GRAVITY] = self.gravity_m_s2
        k[K_INIT_POS] = self.init_pos_std_m
        k[K_INIT_VEL] = self.init_vel_std_m_s
        k[K_INIT_TILT] = self.init_tilt_std_rad
        k[K_INIT_YAW] = self.init_yaw_std_rad
        k[K_INIT_GYR_B] = self.init_gyro_bias_std_rad_s
        k[K_INIT_ACC_B] = self.init_accel_bias_std_m_s2
        k[K_GPS_POS_H] = self.gps_pos_h_noise_m
        k[K_GPS_POS_V] = self.gps_pos_v_noise_m
        k[K_GPS_VEL_H] = self.gps_vel_h_noise_m_s
        k[K_GPS_VEL_V] = self.gps_vel_v_noise_m_s
        k[K_BARO] = self.baro_noise_m
        k[K_MAG] = self.mag_noise_gauss
        k[K_MOCAP_POS] = self.mocap_pos_noise_m
        k[K_MOCAP_ATT] = self.mocap_att_noise_rad
        k[K_GPS_POS_GATE] = self.gps_pos_gate_sd
        k[K_GPS_VEL_GATE] = self.gps_vel_gate_sd
        k[K_BARO_GATE] = self.baro_gate_sd
        k[K_MAG_GATE] = self.mag_gate_sd
        k[K_MOCAP_POS_GATE] = self.mocap_pos_gate_sd
        k[K_MOCAP_ATT_GATE] = self.mocap_att_gate_sd
        k[K_GYR_B_LIM] = self.gyro_bias_limit_rad_s
        k[K_ACC_B_LIM] = self.accel_bias_limit_m_s2
        k[K_ATT_GOOD] = self.att_good_std_rad
        k[K_VEL_GOOD] = self.vel_good_std_m_s
        k[K_EPH_GOOD] = self.pos_good_eph_m
        k[K_EPV_GOOD] = self.pos_good_epv_m
        k[K_ZERO_VEL] = self.zero_vel_noise_m_s
        return k


def ekf_arrays() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fresh (x, P, work) arrays of the filter: x (E_SIZE), P (15 x 15), work (WORK_SHAPE); all float64 zeros."""
    return np.zeros(E_SIZE), np.zeros((D_SIZE, D_SIZE)), np.zeros(WORK_SHAPE)


# ----------------------------------------------------------------------------------------------------------
# Quaternion helpers (products, exponential and logarithm; sitl.rotation has the rotation-matrix and Euler ones)
# ----------------------------------------------------------------------------------------------------------


@njit(cache=True)
def _quat_mul(aw: float, ax: float, ay: float, az: float,
              bw: float, bx: float, by: float, bz: float) -> tuple[float, float, float, float]:
    """Hamilton product a (x) b of two quaternions (w, x, y, z)."""
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


@njit(cache=True)
def _quat_exp(vx: float, vy: float, vz: float) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z) of the rotation vector v (rad)."""
    a2 = vx * vx + vy * vy + vz * vz
    if a2 < 1.0e-12:
        s = 0.5 - a2 / 48.0
        return 1.0 - a2 / 8.0, s * vx, s * vy, s * vz
    a = math.sqrt(a2)
    s = math.sin(0.5 * a) / a
    return math.cos(0.5 * a), s * vx, s * vy, s * vz


@njit(cache=True)
def _quat_log(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """Rotation vector (rad) of a unit quaternion (w, x, y, z), the shorter way round (angle <= pi)."""
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    n = math.sqrt(x * x + y * y + z * z)
    if n < 1.0e-9:
        return 2.0 * x, 2.0 * y, 2.0 * z
    a = 2.0 * math.atan2(n, w) / n
    return a * x, a * y, a * z


@njit(cache=True)
def _normalise_quat(v: np.ndarray, i: int) -> None:
    """Normalise the quaternion stored in v[i:i+4] in place."""
    n = math.sqrt(v[i] ** 2 + v[i + 1] ** 2 + v[i + 2] ** 2 + v[i + 3] ** 2)
    for k in range(4):
        v[i + k] /= n


# ----------------------------------------------------------------------------------------------------------
# Initialisation, history, prediction
# ----------------------------------------------------------------------------------------------------------


@njit(cache=True)
def _history_store(x: np.ndarray) -> None:
    """Append the current nominal state to the ring, with the corrections made so far taken out."""
    head = (int(x[E_HIST_HEAD]) + 1) % HIST_LEN
    base = E_HIST + head * HIST_STRIDE
    t = x[E_TIME]
    x[base] = t
    for i in range(3):
        x[base + 1 + i] = x[E_POS + i] - x[E_CORR_A + i] - x[E_CORR_B + i] * t
        x[base + 4 + i] = x[E_VEL + i] - x[E_CORR_B + i]
    qw, qx, qy, qz = _quat_mul(x[E_CORR_Q], -x[E_CORR_Q + 1], -x[E_CORR_Q + 2], -x[E_CORR_Q + 3],
                               x[E_QUAT], x[E_QUAT + 1], x[E_QUAT + 2], x[E_QUAT + 3])
    x[base + 7] = qw
    x[base + 8] = qx
    x[base + 9] = qy
    x[base + 10] = qz
    x[E_HIST_HEAD] = head
    if x[E_HIST_COUNT] < HIST_LEN:
        x[E_HIST_COUNT] += 1.0


@njit(cache=True)
def _history_entry(x: np.ndarray, idx: int, out: np.ndarray) -> None:
    """Rebuild history sample idx into out[0:10] (position, velocity, quaternion) with every correction since."""
    base = E_HIST + idx * HIST_STRIDE
    t = x[base]
    for i in range(3):
        out[i] = x[base + 1 + i] + x[E_CORR_A + i] + x[E_CORR_B + i] * t
        out[3 + i] = x[base + 4 + i] + x[E_CORR_B + i]
    qw, qx, qy, qz = _quat_mul(x[E_CORR_Q], x[E_CORR_Q + 1], x[E_CORR_Q + 2], x[E_CORR_Q + 3],
                               x[base + 7], x[base + 8], x[base + 9], x[base + 10])
    out[6] = qw
    out[7] = qx
    out[8] = qy
    out[9] = qz


@njit(cache=True)
def _state_at(x: np.ndarray, delay_s: float, out: np.ndarray) -> None:
    """Position, velocity, quaternion delay_s seconds ago into out[0:10], the delay actually used into out[10].

    Linear interpolation of position and velocity between the two history samples around that time, the
    nearer sample's attitude; the current state for a delay <= 0; out[10] = -1 when that time is older than
    the history (HIST_LEN predictions) or than ekf_init: such a measurement is not fused.
    """
    t_now = x[E_TIME]
    count = int(x[E_HIST_COUNT])
    if not delay_s > 0.0 or count == 0:
        for i in range(10):
            out[i] = x[E_POS + i]
        out[10] = 0.0
        return
    t_meas = t_now - delay_s
    head = int(x[E_HIST_HEAD])
    newer = -1
    for k in range(count):
        idx = (head - k) % HIST_LEN
        t_k = x[E_HIST + idx * HIST_STRIDE]
        if t_k <= t_meas:
            if newer < 0:  # later than the newest sample: the current state
                for i in range(10):
                    out[i] = x[E_POS + i]
                out[10] = 0.0
                return
            t_n = x[E_HIST + newer * HIST_STRIDE]
            frac = (t_meas - t_k) / (t_n - t_k) if t_n > t_k else 0.0
            # older sample into out[0:10], then blend position and velocity towards the newer one
            _history_entry(x, idx, out)
            p0, p1, p2, v0, v1, v2 = out[0], out[1], out[2], out[3], out[4], out[5]
            q0, q1, q2, q3 = out[6], out[7], out[8], out[9]
            _history_entry(x, newer, out)
            out[0] = p0 + frac * (out[0] - p0)
            out[1] = p1 + frac * (out[1] - p1)
            out[2] = p2 + frac * (out[2] - p2)
            out[3] = v0 + frac * (out[3] - v0)
            out[4] = v1 + frac * (out[4] - v1)
            out[5] = v2 + frac * (out[5] - v2)
            if frac < 0.5:
                out[6], out[7], out[8], out[9] = q0, q1, q2, q3
            out[10] = delay_s
            return
        newer = idx
    # older than the whole history (or than ekf_init): not available
    if t_meas >= x[E_HIST + newer * HIST_STRIDE] - 1.0e-9:
        _history_entry(x, newer, out)
        out[10] = t_now - x[E_HIST + newer * HIST_STRIDE]
    else:
        out[10] = -1.0


@njit(cache=True)
def ekf_init(x: np.ndarray, P: np.ndarray, spec: np.ndarray, position: np.ndarray, velocity: np.ndarray,
             quat: np.ndarray) -> None:
    """Reset the filter: nominal position m, velocity m/s (world z-up), quaternion (w,x,y,z), zero biases; P0."""
    for i in range(x.shape[0]):
        x[i] = 0.0
    for i in range(3):
        x[E_POS + i] = position[i]
        x[E_VEL + i] = velocity[i]
    for i in range(4):
        x[E_QUAT + i] = quat[i]
    _normalise_quat(x, E_QUAT)
    x[E_CORR_Q] = 1.0
    x[E_HIST_HEAD] = HIST_LEN - 1
    for i in range(D_SIZE):
        for j in range(D_SIZE):
            P[i, j] = 0.0
    for i in range(3):
        P[D_POS + i, D_POS + i] = spec[K_INIT_POS] ** 2
        P[D_VEL + i, D_VEL + i] = spec[K_INIT_VEL] ** 2
        P[D_ABIAS + i, D_ABIAS + i] = spec[K_INIT_ACC_B] ** 2
        P[D_GBIAS + i, D_GBIAS + i] = spec[K_INIT_GYR_B] ** 2
    P[D_ATT, D_ATT] = spec[K_INIT_TILT] ** 2
    P[D_ATT + 1, D_ATT + 1] = spec[K_INIT_TILT] ** 2
    P[D_ATT + 2, D_ATT + 2] = spec[K_INIT_YAW] ** 2
    _history_store(x)


@njit(cache=True)
def ekf_predict(x: np.ndarray, P: np.ndarray, gyro_rad_s: np.ndarray, accel_m_s2: np.ndarray, dt: float,
                spec: np.ndarray, work: np.ndarray) -> None:
    """Propagate state and covariance over dt s with one IMU sample: body rates rad/s, specific force m/s^2 (body).

    The sample is taken as the mean over the interval (delta-angle / delta-velocity IMU): the attitude turns
    by (gyro - bias) dt, and the specific force is rotated to the middle of the interval before it is taken
    into the world. A dt that is not positive is ignored.
    """
    if not dt > 0.0:
        return
    g = spec[K_GRAVITY]
    wx = gyro_rad_s[0] - x[E_GBIAS]
    wy = gyro_rad_s[1] - x[E_GBIAS + 1]
    wz = gyro_rad_s[2] - x[E_GBIAS + 2]
    fx = accel_m_s2[0] - x[E_ABIAS]
    fy = accel_m_s2[1] - x[E_ABIAS + 1]
    fz = accel_m_s2[2] - x[E_ABIAS + 2]
    rot = work[W_ROT:W_ROT + 3, 0:3]
    quat_to_rotmat(x[E_QUAT], x[E_QUAT + 1], x[E_QUAT + 2], x[E_QUAT + 3], rot)
    # specific force at mid-interval attitude (first order in w dt)
    hdt = 0.5 * dt
    mx = fx + hdt * (wy * fz - wz * fy)
    my = fy + hdt * (wz * fx - wx * fz)
    mz = fz + hdt * (wx * fy - wy * fx)
    rfx = rot[0, 0] * mx + rot[0, 1] * my + rot[0, 2] * mz
    rfy = rot[1, 0] * mx + rot[1, 1] * my + rot[1, 2] * mz
    rfz = rot[2, 0] * mx + rot[2, 1] * my + rot[2, 2] * mz
    ax, ay, az = rfx, rfy, rfz - g
    x[E_POS] += x[E_VEL] * dt + 0.5 * ax * dt * dt
    x[E_POS + 1] += x[E_VEL + 1] * dt + 0.5 * ay * dt * dt
    x[E_POS + 2] += x[E_VEL + 2] * dt + 0.5 * az * dt * dt
    x[E_VEL] += ax * dt
    x[E_VEL + 1] += ay * dt
    x[E_VEL + 2] += az * dt
    dw, dx_, dy, dz = _quat_exp(wx * dt, wy * dt, wz * dt)
    qw, qx, qy, qz = _quat_mul(x[E_QUAT], x[E_QUAT + 1], x[E_QUAT + 2], x[E_QUAT + 3], dw, dx_, dy, dz)
    x[E_QUAT] = qw
    x[E_QUAT + 1] = qx
    x[E_QUAT + 2] = qy
    x[E_QUAT + 3] = qz
    _normalise_quat(x, E_QUAT)

    # Covariance: P <- Phi P Phi^T + Q, Phi = I + F dt, applied as row operations then column operations.
    # M1 = -dt [R f]x (dv from dtheta); M2 = -dt R (dv from dba and dtheta from dbg).
    m1 = work[W_M1]
    m1[0] = 0.0
    m1[1] = dt * rfz
    m1[2] = -dt * rfy
    m1[3] = -dt * rfz
    m1[4] = 0.0
    m1[5] = dt * rfx
    m1[6] = dt * rfy
    m1[7] = -dt * rfx
    m1[8] = 0.0
    for j in range(D_SIZE):  # rows: Phi P (order p, v, theta reads rows not yet updated)
        for i in range(3):
            P[D_POS + i, j] += dt * P[D_VEL + i, j]
        t0, t1, t2 = P[D_ATT, j], P[D_ATT + 1, j], P[D_ATT + 2, j]
        a0, a1, a2 = P[D_ABIAS, j], P[D_ABIAS + 1, j], P[D_ABIAS + 2, j]
        g0, g1, g2 = P[D_GBIAS, j], P[D_GBIAS + 1, j], P[D_GBIAS + 2, j]
        for i in range(3):
            P[D_VEL + i, j] += (m1[3 * i] * t0 + m1[3 * i + 1] * t1 + m1[3 * i + 2] * t2
                                - dt * (rot[i, 0] * a0 + rot[i, 1] * a1 + rot[i, 2] * a2))
            P[D_ATT + i, j] -= dt * (rot[i, 0] * g0 + rot[i, 1] * g1 + rot[i, 2] * g2)
    for j in range(D_SIZE):  # columns: (Phi P) Phi^T
        for i in range(3):
            P[j, D_POS + i] += dt * P[j, D_VEL + i]
        t0, t1, t2 = P[j, D_ATT], P[j, D_ATT + 1], P[j, D_ATT + 2]
        a0, a1, a2 = P[j, D_ABIAS], P[j, D_ABIAS + 1], P[j, D_ABIAS + 2]
        g0, g1, g2 = P[j, D_GBIAS], P[j, D_GBIAS + 1], P[j, D_GBIAS + 2]
        for i in range(3):
            P[j, D_VEL + i] += (m1[3 * i] * t0 + m1[3 * i + 1] * t1 + m1[3 * i + 2] * t2
                                - dt * (rot[i, 0] * a0 + rot[i, 1] * a1 + rot[i, 2] * a2))
            P[j, D_ATT + i] -= dt * (rot[i, 0] * g0 + rot[i, 1] * g1 + rot[i, 2] * g2)
    # process noise (isotropic, so diagonal in the world frame too); velocity noise also feeds position
    qa = spec[K_ACC_NOISE] ** 2
    qg = spec[K_GYR_NOISE] ** 2 * dt
    qba = spec[K_ACC_B_NOISE] ** 2 * dt
    qbg = spec[K_GYR_B_NOISE] ** 2 * dt
    for i in range(3):
        P[D_POS + i, D_POS + i] += qa * dt * dt * dt / 3.0
        P[D_POS + i, D_VEL + i] += qa * dt * dt * 0.5
        P[D_VEL + i, D_POS + i] += qa * dt * dt * 0.5
        P[D_VEL + i, D_VEL + i] += qa * dt
        P[D_ATT + i, D_ATT + i] += qg
        P[D_ABIAS + i, D_ABIAS + i] += qba
        P[D_GBIAS + i, D_GBIAS + i] += qbg
    for i in range(D_SIZE):
        for j in range(i):
            s = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = s
            P[j, i] = s
    x[E_SF_WORLD] = rfx
    x[E_SF_WORLD + 1] = rfy
    x[E_SF_WORLD + 2] = rfz
    x[E_TIME] += dt
    _history_store(x)


# ----------------------------------------------------------------------------------------------------------
# Measurement update
# ----------------------------------------------------------------------------------------------------------


@njit(cache=True)
def _inject(x: np.ndarray, dx: np.ndarray, spec: np.ndarray) -> None:
    """Add the error-state correction dx to the nominal state (and to the history's running corrections)."""
    t = x[E_TIME]
    for i in range(3):
        x[E_POS + i] += dx[D_POS + i]
        x[E_VEL + i] += dx[D_VEL + i]
        x[E_CORR_A + i] += dx[D_POS + i] - t * dx[D_VEL + i]
        x[E_CORR_B + i] += dx[D_VEL + i]
    ew, ex, ey, ez = _quat_exp(dx[D_ATT], dx[D_ATT + 1], dx[D_ATT + 2])
    qw, qx, qy, qz = _quat_mul(ew, ex, ey, ez, x[E_QUAT], x[E_QUAT + 1], x[E_QUAT + 2], x[E_QUAT + 3])
    x[E_QUAT] = qw
    x[E_QUAT + 1] = qx
    x[E_QUAT + 2] = qy
    x[E_QUAT + 3] = qz
    _normalise_quat(x, E_QUAT)
    qw, qx, qy, qz = _quat_mul(ew, ex, ey, ez, x[E_CORR_Q], x[E_CORR_Q + 1], x[E_CORR_Q + 2], x[E_CORR_Q + 3])
    x[E_CORR_Q] = qw
    x[E_CORR_Q + 1] = qx
    x[E_CORR_Q + 2] = qy
    x[E_CORR_Q + 3] = qz
    _normalise_quat(x, E_CORR_Q)
    alim = spec[K_ACC_B_LIM]
    glim = spec[K_GYR_B_LIM]
    for i in range(3):
        x[E_ABIAS + i] = min(max(x[E_ABIAS + i] + dx[D_ABIAS + i], -alim), alim)
        x[E_GBIAS + i] = min(max(x[E_GBIAS + i] + dx[D_GBIAS + i], -glim), glim)


@njit(cache=True)
def _ph(P: np.ndarray, h: np.ndarray, lag_s: float, spec: np.ndarray, out: np.ndarray) -> None:
    """out = (P - Q_lag) h: the covariance of the current error with a measurement of the state lag_s ago.

    Q_lag is the process noise accumulated over the lag (white acceleration into velocity and position,
    gyro noise into attitude, the bias walks): the current error holds it, the delayed measurement cannot
    see it (Larsen et al. 1998's delayed-measurement argument with the noise of the lag taken out).
    """
    for i in range(D_SIZE):
        acc = 0.0
        for j in range(D_SIZE):
            if h[j] != 0.0:
                acc += P[i, j] * h[j]
        out[i] = acc
    if lag_s > 0.0:
        qa = spec[K_ACC_NOISE] ** 2
        qpp = qa * lag_s ** 3 / 3.0
        qpv = qa * lag_s ** 2 * 0.5
        qvv = qa * lag_s
        qtt = spec[K_GYR_NOISE] ** 2 * lag_s
        qba = spec[K_ACC_B_NOISE] ** 2 * lag_s
        qbg = spec[K_GYR_B_NOISE] ** 2 * lag_s
        for i in range(3):
            out[D_POS + i] -= qpp * h[D_POS + i] + qpv * h[D_VEL + i]
            out[D_VEL + i] -= qpv * h[D_POS + i] + qvv * h[D_VEL + i]
            out[D_ATT + i] -= qtt * h[D_ATT + i]
            out[D_ABIAS + i] -= qba * h[D_ABIAS + i]
            out[D_GBIAS + i] -= qbg * h[D_GBIAS + i]


@njit(cache=True)
def _fuse(x: np.ndarray, P: np.ndarray, m: int, lag_s: float, spec: np.ndarray, work: np.ndarray) -> tuple[
        float, bool]:
    """Gate and fuse m scalar measurements of the state lag_s s ago: Jacobian rows work[W_H + c], innovation
    work[W_Y, c], variance work[W_Y, 6 + c], gate (SD) work[W_TR, c], replaced by the axis's test ratio.

    Returns (max test ratio, accepted); nothing changes when rejected."""
    y = work[W_Y]
    tr = work[W_TR]
    pht = work[W_PHT]
    dx = work[W_DX]
    ratio = 0.0
    for c in range(m):
        h = work[W_H + c]
        _ph(P, h, lag_s, spec, pht)
        s = y[6 + c]
        for i in range(D_SIZE):
            s += h[i] * pht[i]
        gate = tr[c]
        tr[c] = y[c] * y[c] / (gate * gate * s) if s > 0.0 else math.inf
        if not tr[c] <= ratio:  # also propagates NaN
            ratio = tr[c]
    if not ratio <= 1.0:
        return ratio, False
    for i in range(D_SIZE):
        dx[i] = 0.0
    for c in range(m):
        h = work[W_H + c]
        _ph(P, h, lag_s, spec, pht)
        s = y[6 + c]
        res = y[c]
        for i in range(D_SIZE):
            s += h[i] * pht[i]
            res -= h[i] * dx[i]
        if not s > 0.0:
            continue
        inv = 1.0 / s
        for i in range(D_SIZE):
            dx[i] += pht[i] * res * inv
        for i in range(D_SIZE):
            ki = pht[i] * inv
            for j in range(i + 1):
                v = P[i, j] - ki * pht[j]
                P[i, j] = v
                P[j, i] = v
    _inject(x, dx, spec)
    return ratio, True


@njit(cache=True)
def _clear_rows(work: np.ndarray, m: int) -> None:
    """Zero the first m Jacobian rows."""
    for c in range(m):
        for i in range(D_SIZE):
            work[W_H + c, i] = 0.0


@njit(cache=True)
def _delayed_rows(x: np.ndarray, work: np.ndarray, first: int, axis0: int, n: int, lag_s: float,
                  velocity: bool, gravity: float) -> None:
    """Jacobian rows first..first+n-1 for position (or velocity) axes axis0.. measured lag_s s ago.

    Back from now over the lag: dv(t - d) = dv + d ([R f]x dtheta + R dba), dp(t - d) = dp - d dv
    + d^2 / 2 ([R f]x dtheta + R dba), with R f the world specific force averaged over the lag: (v(t) - v(t - d))
    / d + g e_z from the nominal velocity now and in the history (work[W_PAST], _state_at; the corrections made
    since are in both). The last sample instead would be a random phase of the vibration when the attitude loop
    shakes (tilt oscillating by ~10 deg at ~10 Hz: +-1.7 m/s^2 of horizontal specific force against a mean of
    ~0.2), coupling the GPS innovations into yaw, tilt and accelerometer bias with the wrong weights.
    """
    rot = work[W_ROT:W_ROT + 3, 0:3]
    quat_to_rotmat(x[E_QUAT], x[E_QUAT + 1], x[E_QUAT + 2], x[E_QUAT + 3], rot)
    past = work[W_PAST]
    if lag_s > 0.0:
        fx = (x[E_VEL] - past[3]) / lag_s
        fy = (x[E_VEL + 1] - past[4]) / lag_s
        fz = (x[E_VEL + 2] - past[5]) / lag_s + gravity
    else:
        fx, fy, fz = x[E_SF_WORLD], x[E_SF_WORLD + 1], x[E_SF_WORLD + 2]
    for c in range(n):
        a = axis0 + c
        h = work[W_H + first + c]
        if velocity:
            h[D_VEL + a] = 1.0
            k = lag_s
        else:
            h[D_POS + a] = 1.0
            h[D_VEL + a] = -lag_s
            k = 0.5 * lag_s * lag_s
        # row a of [R f]x
        if a == 0:
            s0, s1, s2 = 0.0, -fz, fy
        elif a == 1:
            s0, s1, s2 = fz, 0.0, -fx
        else:
            s0, s1, s2 = -fy, fx, 0.0
        h[D_ATT] = k * s0
        h[D_ATT + 1] = k * s1
        h[D_ATT + 2] = k * s2
        for j in range(3):
            h[D_ABIAS + j] = k * rot[a, j]


@njit(cache=True)
def ekf_fuse_gps_pos(x: np.ndarray, P: np.ndarray, pos_m: np.ndarray, delay_s: float, spec: np.ndarray,
                     work: np.ndarray) -> tuple[float, bool]:
    """Fuse a GPS position (local world z-up, m) measured delay_s s ago; returns (test ratio, accepted).

    Horizontal and vertical noise from the spec; one gate for the three axes (a failing axis rejects the fix).
    A measurement older than the history is not fused: (inf, False). Likewise for every delayed fusion below.
    """
    past = work[W_PAST]
    _state_at(x, delay_s, past)
    if past[10] < 0.0:
        return math.inf, False
    _clear_rows(work, 3)
    _delayed_rows(x, work, 0, 0, 3, past[10], False, spec[K_GRAVITY])
    y = work[W_Y]
    for i in range(3):
        y[i] = pos_m[i] - past[i]
    y[6] = spec[K_GPS_POS_H] ** 2
    y[7] = spec[K_GPS_POS_H] ** 2
    y[8] = spec[K_GPS_POS_V] ** 2
    for c in range(3):
        work[W_TR, c] = spec[K_GPS_POS_GATE]
    ratio, ok = _fuse(x, P, 3, past[10], spec, work)
    x[E_TR_GPS_POS] = ratio
    return ratio, ok


@njit(cache=True)
def ekf_fuse_gps_vel(x: np.ndarray, P: np.ndarray, vel_m_s: np.ndarray, delay_s: float, spec: np.ndarray,
                     work: np.ndarray) -> tuple[float, bool]:
    """Fuse a GPS velocity (world z-up, m/s) measured delay_s s ago; returns (test ratio, accepted)."""
    past = work[W_PAST]
    _state_at(x, delay_s, past)
    if past[10] < 0.0:
        return math.inf, False
    _clear_rows(work, 3)
    _delayed_rows(x, work, 0, 0, 3, past[10], True, spec[K_GRAVITY])
    y = work[W_Y]
    for i in range(3):
        y[i] = vel_m_s[i] - past[3 + i]
    y[6] = spec[K_GPS_VEL_H] ** 2
    y[7] = spec[K_GPS_VEL_H] ** 2
    y[8] = spec[K_GPS_VEL_V] ** 2
    for c in range(3):
        work[W_TR, c] = spec[K_GPS_VEL_GATE]
    ratio, ok = _fuse(x, P, 3, past[10], spec, work)
    x[E_TR_GPS_VEL] = ratio
    return ratio, ok


@njit(cache=True)
def ekf_fuse_zero_velocity(x: np.ndarray, P: np.ndarray, spec: np.ndarray, work: np.ndarray) -> tuple[float, bool]:
    """Fuse "the vehicle is at rest" (velocity 0 m/s, spec zero_vel_noise_m_s) while landed: levels the attitude
    and learns the biases before any GPS fix (EKF2 does it every 200 ms at rest); returns (test ratio, accepted)."""
    _clear_rows(work, 3)
    y = work[W_Y]
    for c in range(3):
        work[W_H + c, D_VEL + c] = 1.0
        y[c] = -x[E_VEL + c]
        y[6 + c] = spec[K_ZERO_VEL] ** 2
        work[W_TR, c] = spec[K_GPS_VEL_GATE]
    ratio, ok = _fuse(x, P, 3, 0.0, spec, work)
    x[E_TR_GPS_VEL] = ratio
    return ratio, ok


@njit(cache=True)
def ekf_fuse_baro(x: np.ndarray, P: np.ndarray, alt_m: float, delay_s: float, spec: np.ndarray,
                  work: np.ndarray) -> tuple[float, bool]:
    """Fuse a barometric altitude (world z, m, same datum as the position) measured delay_s s ago."""
    past = work[W_PAST]
    _state_at(x, delay_s, past)
    if past[10] < 0.0:
        return math.inf, False
    _clear_rows(work, 1)
    _delayed_rows(x, work, 0, 2, 1, past[10], False, spec[K_GRAVITY])
    y = work[W_Y]
    y[0] = alt_m - past[2]
    y[6] = spec[K_BARO] ** 2
    work[W_TR, 0] = spec[K_BARO_GATE]
    ratio, ok = _fuse(x, P, 1, past[10], spec, work)
    x[E_TR_BARO] = ratio
    return ratio, ok


@njit(cache=True)
def ekf_fuse_mag(x: np.ndarray, P: np.ndarray, mag_body: np.ndarray, field_world: np.ndarray, spec: np.ndarray,
                 work: np.ndarray) -> tuple[float, bool]:
    """Fuse the heading of a magnetometer reading (body frame) against the known world field (z-up, same unit,
    gauss for spec's noise); returns (test ratio, accepted). A field without horizontal part is not fused."""
    rot = work[W_ROT:W_ROT + 3, 0:3]
    quat_to_rotmat(x[E_QUAT], x[E_QUAT + 1], x[E_QUAT + 2], x[E_QUAT + 3], rot)
    ex = rot[0, 0] * mag_body[0] + rot[0, 1] * mag_body[1] + rot[0, 2] * mag_body[2]
    ey = rot[1, 0] * mag_body[0] + rot[1, 1] * mag_body[1] + rot[1, 2] * mag_body[2]
    mx, my, mz = field_world[0], field_world[1], field_world[2]
    mh2 = mx * mx + my * my
    if not (mh2 > 1.0e-12 and ex * ex + ey * ey > 1.0e-12):
        return math.inf, False
    # innovation: heading of the levelled reading minus the field's heading; d(heading) / d(dtheta) below
    innov = math.atan2(ey, ex) - math.atan2(my, mx)
    innov = math.atan2(math.sin(innov), math.cos(innov))
    _clear_rows(work, 1)
    work[W_H, D_ATT] = mx * mz / mh2
    work[W_H, D_ATT + 1] = my * mz / mh2
    work[W_H, D_ATT + 2] = -1.0
    y = work[W_Y]
    y[0] = innov
    y[6] = spec[K_MAG] ** 2 / mh2
    work[W_TR, 0] = spec[K_MAG_GATE]
    ratio, ok = _fuse(x, P, 1, 0.0, spec, work)
    x[E_TR_MAG] = ratio
    return ratio, ok


@njit(cache=True)
def ekf_fuse_mocap(x: np.ndarray, P: np.ndarray, pos_m: np.ndarray, quat: np.ndarray, delay_s: float,
                   spec: np.ndarray, work: np.ndarray) -> tuple[float, bool]:
    """Fuse a motion-capture pose (position m world z-up, attitude quaternion (w,x,y,z) body to world) measured
    delay_s s ago, gated as one measurement; returns (max test ratio, accepted)."""
    past = work[W_PAST]
    _state_at(x, delay_s, past)
    if past[10] < 0.0:
        return math.inf, False
    _clear_rows(work, 6)
    _delayed_rows(x, work, 0, 0, 3, past[10], False, spec[K_GRAVITY])
    for c in range(3):
        work[W_H + 3 + c, D_ATT + c] = 1.0
    y = work[W_Y]
    for i in range(3):
        y[i] = pos_m[i] - past[i]
    # attitude innovation Log(q_meas (x) q_est^*), a world-frame rotation vector like dtheta
    ew, ex, ey, ez = _quat_mul(quat[0], quat[1], quat[2], quat[3], past[6], -past[7], -past[8], -past[9])
    n = math.sqrt(ew * ew + ex * ex + ey * ey + ez * ez)
    rx, ry, rz = _quat_log(ew / n, ex / n, ey / n, ez / n)
    y[3] = rx
    y[4] = ry
    y[5] = rz
    for i in range(3):
        y[6 + i] = spec[K_MOCAP_POS] ** 2
        y[9 + i] = spec[K_MOCAP_ATT] ** 2
        work[W_TR, i] = spec[K_MOCAP_POS_GATE]
        work[W_TR, 3 + i] = spec[K_MOCAP_ATT_GATE]
    ratio, ok = _fuse(x, P, 6, past[10], spec, work)
    tr = work[W_TR]
    x[E_TR_MOCAP_POS] = max(tr[0], tr[1], tr[2])
    x[E_TR_MOCAP_ATT] = max(tr[3], tr[4], tr[5])
    return ratio, ok


# ----------------------------------------------------------------------------------------------------------
# Outputs
# ----------------------------------------------------------------------------------------------------------


@njit(cache=True)
def ekf_observe(x: np.ndarray, gyro_latest_rad_s: np.ndarray, out_obs: np.ndarray) -> None:
    """The estimate in sitl.dynamics' observation layout (O_*): position, velocity, ZXY Euler angles and rates,
    body rates = latest gyro sample minus the estimated gyro bias (rad/s)."""
    for i in range(3):
        out_obs[O_POS + i] = x[E_POS + i]
        out_obs[O_VEL + i] = x[E_VEL + i]
        out_obs[O_OMEGA + i] = gyro_latest_rad_s[i] - x[E_GBIAS + i]
    phi, theta, psi = quat_to_euler_zxy(x[E_QUAT], x[E_QUAT + 1], x[E_QUAT + 2], x[E_QUAT + 3])
    out_obs[O_EULER] = phi
    out_obs[O_EULER + 1] = theta
    out_obs[O_EULER + 2] = psi
    phid, thetad, psid = euler_rates_from_body(phi, theta, out_obs[O_OMEGA], out_obs[O_OMEGA + 1],
                                               out_obs[O_OMEGA + 2])
    out_obs[O_EULER_RATE] = phid
    out_obs[O_EULER_RATE + 1] = thetad
    out_obs[O_EULER_RATE + 2] = psid


@njit(cache=True)
def ekf_status(x: np.ndarray, P: np.ndarray, spec: np.ndarray, out: np.ndarray) -> None:
    """Standard deviations from P, the last test ratios and the good/healthy flags into out (layout ST_*)."""
    finite = True
    for i in range(E_GBIAS + 3):
        if not math.isfinite(x[i]):
            finite = False
    for i in range(D_SIZE):
        if not (P[i, i] >= 0.0 and math.isfinite(P[i, i])):
            finite = False
    for i in range(3):
        out[ST_POS_STD + i] = math.sqrt(max(P[D_POS + i, D_POS + i], 0.0))
        out[ST_VEL_STD + i] = math.sqrt(max(P[D_VEL + i, D_VEL + i], 0.0))
        out[ST_ATT_STD + i] = math.sqrt(max(P[D_ATT + i, D_ATT + i], 0.0))
    out[ST_EPH] = math.sqrt(max(P[D_POS, D_POS] + P[D_POS + 1, D_POS + 1], 0.0))
    out[ST_EPV] = out[ST_POS_STD + 2]
    out[ST_EVH] = math.sqrt(max(P[D_VEL, D_VEL] + P[D_VEL + 1, D_VEL + 1], 0.0))
    out[ST_EVV] = out[ST_VEL_STD + 2]
    out[ST_TR_GPS_POS] = x[E_TR_GPS_POS]
    out[ST_TR_GPS_VEL] = x[E_TR_GPS_VEL]
    out[ST_TR_BARO] = x[E_TR_BARO]
    out[ST_TR_MAG] = x[E_TR_MAG]
    out[ST_TR_MOCAP_POS] = x[E_TR_MOCAP_POS]
    out[ST_TR_MOCAP_ATT] = x[E_TR_MOCAP_ATT]
    att = max(out[ST_ATT_STD], out[ST_ATT_STD + 1], out[ST_ATT_STD + 2])
    att_good = finite and att < spec[K_ATT_GOOD]
    vel_good = finite and out[ST_EVH] < spec[K_VEL_GOOD] and out[ST_EVV] < spec[K_VEL_GOOD]
    pos_good = finite and out[ST_EPH] < spec[K_EPH_GOOD] and out[ST_EPV] < spec[K_EPV_GOOD]
    out[ST_ATT_GOOD] = 1.0 if att_good else 0.0
    out[ST_VEL_GOOD] = 1.0 if vel_good else 0.0
    out[ST_POS_GOOD] = 1.0 if pos_good else 0.0
    out[ST_HEALTHY] = 1.0 if (att_good and vel_good and pos_good) else 0.0
