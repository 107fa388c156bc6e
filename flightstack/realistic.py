"""The MAVLink vehicle's realistic plant (`flightstack run --profile lab|field`): rotors, sensors, turbulence, EKF.

What one tick does is the batch loop's (flightstack/_profile_loop.py), split at the controller so that the state
lives across the vehicle's chunks: `realistic_tick` takes the command [u1 N, tau N m body FLU] of sim time t,
allocates it to the four rotors (sitl.rotors.allocate; all rotors stopped while the motors are off), lags each
rotor, advances the plant by RK4 under the rotors' wrench and the wind (the vehicle's mean wind plus Dryden
turbulence), and then `realistic_sense` samples the sensors on the new truth at t + dt, predicts and fuses the EKF,
and writes the estimate in the controllers' observation layout (sitl.dynamics O_*). At rest on the ground (disarmed,
or under a thrust that cannot lift the plant) the EKF fuses zero-velocity updates every ZERO_VELOCITY_PERIOD_S: it
aligns there before the take-off (as EKF2 at rest and the batch loop's preflight). Touching the ground, the IMU
measures the step's kinematics (finite differences of velocity and attitude): sitl's ground contact stops and
levels the plant by constraint, which the dynamics' derivative does not show, and an estimator blind to a
touch-down's stop and tilt change would diverge after it. `RealisticPlant` owns every array; the compiled chunk
loops (_realistic_chunk_loop.py, _realistic_attitude_chunk_loop.py) and the per-tick paths of the vehicle share
them. World z-up, body FLU, SI units throughout.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from flightstack.estimation.ekf import (
    D_VEL,
    E_GBIAS,
    E_POS,
    E_QUAT,
    E_VEL,
    K_ATT_GOOD,
    K_EPH_GOOD,
    K_EPV_GOOD,
    K_VEL_GOOD,
    K_ZERO_VEL,
    ST_ATT_GOOD,
    ST_ATT_STD,
    ST_EPH,
    ST_EPV,
    ST_EVH,
    ST_EVV,
    ST_HEALTHY,
    ST_POS_GOOD,
    ST_SIZE,
    ST_VEL_GOOD,
    W_H,
    W_TR,
    W_Y,
    _clear_rows,
    _fuse,
    ekf_arrays,
    ekf_fuse_baro,
    ekf_fuse_gps_pos,
    ekf_fuse_gps_vel,
    ekf_fuse_mag,
    ekf_fuse_mocap,
    ekf_init,
    ekf_observe,
    ekf_predict,
    ekf_status,
)
from sitl.dynamics import GROUND_EPS_M, X_OMEGA, X_POS, X_QUAT, X_SIZE, X_VEL, _resting, derivative, rk4_step
from sitl.rotors import allocate, rotor_lag_step, wrench
from sitl.sensors import (
    BO_ALT_M,
    BO_TIME,
    CO_POS,
    CO_QUAT,
    CO_TIME,
    GO_POS,
    GO_TIME,
    GO_VEL,
    IO_ACCEL,
    IO_GYRO,
    IO_TIME,
    MO_FIELD,
    MS_FIELD,
    NEW_BARO,
    NEW_GPS,
    NEW_IMU,
    NEW_MAG,
    NEW_MOCAP,
    OUT_BARO,
    OUT_GPS,
    OUT_IMU,
    OUT_MAG,
    OUT_MOCAP,
    SP_MAG,
    SensorSuite,
    suite_step,
)
from sitl.turbulence import TT_TIME_S, turbulence_step
from sitl.wind import W_AFTER, W_BEFORE, W_SIZE, W_T_STEP, wind_component

#: Zero-velocity updates while standing disarmed on the ground (s between two; EKF2 fuses one every 200 ms).
ZERO_VELOCITY_PERIOD_S = 0.2
# options (bit flags)
OPT_ESTIMATOR = 1
OPT_TURBULENCE = 2
OPT_MOCAP = 4
OPT_GPS_BLOCKED = 8  # the GPS receiver's data withheld from the EKF and the telemetry (SIM_GPS_BLOCK)
# the aux array: scalars and small vectors carried across ticks
AUX_LAST_IMU_T = 0  # time of the last IMU sample the EKF predicted with, s (-1: none yet)
AUX_NEXT_ZV_T = 1  # when the next zero-velocity update is due, s
AUX_GYRO = 2  # 3: the latest gyro sample, rad/s, body
AUX_GUST = 5  # 3: the turbulence velocity of this tick, m/s, world
AUX_FIELD = 8  # 3: the magnetometer's earth field, gauss, world (the EKF's reference)
AUX_U1 = 11  # the allocated collective thrust of the last tick, N
AUX_NOW_T = 12  # sim time of the latest sensing, s
AUX_LAST_AID_T = 13  # sim time of the last accepted position fusion (GPS or motion capture), s
AUX_VALID = 14  # 1.0: the estimate was valid at the last estimator_status (the hysteresis' state), else 0.0
AUX_SIZE = 15
# the scratch array (rows of length X_SIZE)
S_FCMD = 0  # rotor thrust commands [0:4], N
S_ALLOC = 1  # the allocated wrench [u1, tau] [0:4]
S_APPLIED = 2  # the rotors' wrench [0:4] (what the plant feels)
S_DX = 3  # the truth's derivative (the IMU's specific force)
S_WIND = 4  # the wind of this tick (sitl.wind W_* layout, step folded in) [0:W_SIZE]
S_VEC = 5  # two 3-vectors [0:3], [3:6] and a quaternion [6:10] for the fusions
S_RK = 6  # 5 rows of RK4 work
S_PREV = 11  # the truth before this tick's step (the ground contact's kinematics)
S_XS = 12  # the truth the sensors sample on the ground: body rates replaced by the step's rotation rate
S_ROWS = 13

#: Longest dead-reckoning (s) without an accepted position fusion before the estimate's position and velocity stop
#: being valid: EKF2_NOAID_TOUT's default, 5 s (PX4 then reports no local position, and the failsafe lands).
NO_AIDING_TIMEOUT_S = 5.0
#: While the estimate is valid its flags clear only beyond this multiple of the validation thresholds (PX4's
#: commander widens COM_POS_FS_EPH 2.5 times while the position is valid), so a covariance at a threshold does not
#: flicker the estimate (and the failsafe) on and off.
VALID_HYSTERESIS = 2.5
#: AUX_LAST_AID_T before the first position fusion, s (never aided: not valid).
NEVER_AIDED_S = -1e9

#: Gate (standard deviations) of the vehicle's zero-velocity updates: wide, since the truth is at rest for certain
#: (the ground contact stops and levels the plant in one step, which no IMU sample shows: the touch-down's
#: velocity and tilt errors must be taken out by the first update, not rejected by the GPS velocity gate).
ZERO_VELOCITY_GATE_SD = 1e3

#: Initial estimate errors the EKF starts from (1 sigma, drawn per seed): position m, yaw rad (simulate.py's).
INITIAL_ESTIMATE_SIGMA = {"mocap": (0.01, 0.02), "gps": (1.0, 0.1)}


@njit(cache=True)
def _contact_kinematics(prev, x, dt, xs, dx):
    """What the IMU feels over a step of dt s from prev to x (X_*): xs = x with the body rates of the rotation
    q_prev^-1 q (rad/s, body), dx's velocity part = (v - v_prev) / dt (m/s^2, world)."""
    for i in range(X_SIZE):
        xs[i] = x[i]
        dx[i] = 0.0
    aw, ax, ay, az = prev[X_QUAT], -prev[X_QUAT + 1], -prev[X_QUAT + 2], -prev[X_QUAT + 3]
    bw, bx, by, bz = x[X_QUAT], x[X_QUAT + 1], x[X_QUAT + 2], x[X_QUAT + 3]
    rw = aw * bw - ax * bx - ay * by - az * bz
    rx = aw * bx + ax * bw + ay * bz - az * by
    ry = aw * by - ax * bz + ay * bw + az * bx
    rz = aw * bz + ax * by - ay * bx + az * bw
    if rw < 0.0:
        rw, rx, ry, rz = -rw, -rx, -ry, -rz
    norm = math.sqrt(rx * rx + ry * ry + rz * rz)
    scale = 2.0 * math.atan2(norm, rw) / (norm * dt) if norm > 0.0 else 2.0 / dt
    xs[X_OMEGA] = rx * scale
    xs[X_OMEGA + 1] = ry * scale
    xs[X_OMEGA + 2] = rz * scale
    for i in range(3):
        dx[X_POS + i] = x[X_VEL + i]
        dx[X_VEL + i] = (x[X_VEL + i] - prev[X_VEL + i]) / dt


@njit(cache=True)
def _fuse_at_rest(x, P, spec, work):
    """ekf_fuse_zero_velocity with the gate ZERO_VELOCITY_GATE_SD (velocity 0 m/s, noise spec zero_vel_noise)."""
    _clear_rows(work, 3)
    y = work[W_Y]
    for c in range(3):
        work[W_H + c, D_VEL + c] = 1.0
        y[c] = -x[E_VEL + c]
        y[6 + c] = spec[K_ZERO_VEL] ** 2
        work[W_TR, c] = ZERO_VELOCITY_GATE_SD
    _fuse(x, P, 3, 0.0, spec, work)


@njit(cache=True)
def realistic_sense(x, t, wind, plant, rp, options, at_rest, obs, step_dt):
    """Sensors on truth x at sim time t (s), EKF predict and fusions, and the estimate into obs (O_*).

    wind: the vehicle's packed mean wind (sitl.wind); plant: packed QuadrotorParams of the truth; rp: the
    RealisticPlant's arrays; at_rest: fuse zero-velocity updates (also done whenever the truth rests on the
    ground under a thrust that cannot lift it). step_dt > 0: x is the end of a step of step_dt s from the state
    in scratch row S_PREV; touching the ground, the IMU then measures that step's kinematics (the contact stops
    and levels the plant by constraint, not by a force the dynamics' derivative would show)."""
    af, rotor_f, sens_spec, sens_state, sens_rng, sens_out, sens_rot, turb_spec, turb_state, turb_rng, \
        ekf_x, ekf_p, ekf_spec, ekf_work, aux, s = rp
    wind_now = s[S_WIND]
    applied = s[S_APPLIED]
    dx = s[S_DX]
    vec = s[S_VEC]
    # the wind of this tick: the mean field plus the turbulence
    if (options & OPT_TURBULENCE) != 0:
        last = turb_state[TT_TIME_S]
        dt = t - last if t > last else 0.0
        airspeed = 0.0
        for i in range(3):
            v = x[X_VEL + i] - wind_component(wind, t, i)
            airspeed += v * v
        gust = aux[AUX_GUST:AUX_GUST + 3]
        if dt > 0.0:
            turbulence_step(turb_state, turb_rng, turb_spec, max(x[X_POS + 2], 0.0), math.sqrt(airspeed), dt, gust)
    wind_now[W_T_STEP] = 0.0
    for i in range(3):
        w = wind_component(wind, t, i) + aux[AUX_GUST + i]
        wind_now[W_BEFORE + i] = w
        wind_now[W_AFTER + i] = w
    # the truth's derivative (what the accelerometer feels); standing on the ground nothing accelerates, and the
    # EKF is told so (at rest, armed or not: the ground contact stops and levels the plant in one step, which no
    # IMU sample shows, so without it the touch-down's velocity and tilt errors would gate GPS out for good)
    xs = x
    if x[X_POS + 2] <= GROUND_EPS_M:
        if _resting(x, applied, plant):
            at_rest = True
        if step_dt > 0.0:
            _contact_kinematics(s[S_PREV], x, step_dt, s[S_XS], dx)
            xs = s[S_XS]
        elif at_rest:
            for i in range(X_SIZE):
                dx[i] = 0.0
        else:
            derivative(x, applied, t, wind_now, plant, dx)
    else:
        derivative(x, applied, t, wind_now, plant, dx)
    mask = suite_step(sens_spec, sens_state, sens_rng, sens_out, sens_rot, xs, dx, t, plant[1])
    aux[AUX_NOW_T] = t
    if (options & OPT_ESTIMATOR) == 0:
        return
    if mask & NEW_IMU:
        for i in range(3):
            aux[AUX_GYRO + i] = sens_out[OUT_IMU + IO_GYRO + i]
            vec[3 + i] = sens_out[OUT_IMU + IO_ACCEL + i]
        t_imu = sens_out[OUT_IMU + IO_TIME]
        if aux[AUX_LAST_IMU_T] >= 0.0:
            ekf_predict(ekf_x, ekf_p, aux[AUX_GYRO:AUX_GYRO + 3], vec[3:6], t_imu - aux[AUX_LAST_IMU_T], ekf_spec,
                        ekf_work)
        aux[AUX_LAST_IMU_T] = t_imu
    if at_rest and t >= aux[AUX_NEXT_ZV_T]:
        _fuse_at_rest(ekf_x, ekf_p, ekf_spec, ekf_work)
        aux[AUX_NEXT_ZV_T] = t + ZERO_VELOCITY_PERIOD_S
    if (options & OPT_MOCAP) != 0:
        if mask & NEW_MOCAP:
            for i in range(3):
                vec[i] = sens_out[OUT_MOCAP + CO_POS + i]
            for i in range(4):
                vec[6 + i] = sens_out[OUT_MOCAP + CO_QUAT + i]
            _, fused = ekf_fuse_mocap(ekf_x, ekf_p, vec[0:3], vec[6:10], t - sens_out[OUT_MOCAP + CO_TIME], ekf_spec,
                                      ekf_work)
            if fused:
                aux[AUX_LAST_AID_T] = t
    else:
        if (mask & NEW_GPS) and np.isfinite(sens_out[OUT_GPS + GO_POS]) and (options & OPT_GPS_BLOCKED) == 0:
            delay = t - sens_out[OUT_GPS + GO_TIME]
            for i in range(3):
                vec[i] = sens_out[OUT_GPS + GO_POS + i]
                vec[3 + i] = sens_out[OUT_GPS + GO_VEL + i]
            _, fused = ekf_fuse_gps_pos(ekf_x, ekf_p, vec[0:3], delay, ekf_spec, ekf_work)
            if fused:
                aux[AUX_LAST_AID_T] = t
            ekf_fuse_gps_vel(ekf_x, ekf_p, vec[3:6], delay, ekf_spec, ekf_work)
        if mask & NEW_BARO:
            ekf_fuse_baro(ekf_x, ekf_p, sens_out[OUT_BARO + BO_ALT_M], t - sens_out[OUT_BARO + BO_TIME],
                          ekf_spec, ekf_work)
        if mask & NEW_MAG:
            for i in range(3):
                vec[i] = sens_out[OUT_MAG + MO_FIELD + i]
            ekf_fuse_mag(ekf_x, ekf_p, vec[0:3], aux[AUX_FIELD:AUX_FIELD + 3], ekf_spec, ekf_work)
    ekf_observe(ekf_x, aux[AUX_GYRO:AUX_GYRO + 3], obs)


@njit(cache=True)
def realistic_tick(x, cmd, t, dt, wind, plant, rp, options, motors_on, at_rest, obs):
    """One tick of command cmd [u1 N, tau N m] from sim time t (s) to t + dt; the estimate at t + dt into obs.

    The mixer allocates cmd to the rotors (all stopped when not motors_on), each rotor lags its command, RK4
    advances the truth x under the rotors' wrench, the sensors and the EKF run at t + dt. Returns the allocated
    collective thrust (N: what the disturbance observers are told, as in the batch loop)."""
    af = rp[0]
    rotor_f = rp[1]
    aux = rp[14]
    s = rp[15]
    f_cmd = s[S_FCMD]
    alloc = s[S_ALLOC]
    applied = s[S_APPLIED]
    if motors_on:
        allocate(cmd[0], cmd[1:4], af, f_cmd)
        wrench(f_cmd, af, alloc)
        rotor_lag_step(rotor_f, f_cmd, af, dt)
    else:
        for i in range(4):
            f_cmd[i] = 0.0
            rotor_f[i] = 0.0
            alloc[i] = 0.0
    aux[AUX_U1] = alloc[0]
    wrench(rotor_f, af, applied)
    prev = s[S_PREV]
    for i in range(X_SIZE):
        prev[i] = x[i]
    rk4_step(x, applied, t, dt, s[S_WIND], plant, s[S_RK:S_RK + 5])
    realistic_sense(x, t + dt, wind, plant, rp, options, at_rest, obs, dt)
    return alloc[0]


@njit(cache=True)
def realistic_idle(x, n, t0, dt, wind, plant, rp, options, at_rest, obs, cmd):
    """n ticks with the motors off from sim time t0 (s) (disarmed, or armed and waiting on the ground)."""
    for k in range(n):
        realistic_tick(x, cmd, t0 + k * dt, dt, wind, plant, rp, options, False, at_rest, obs)


@njit(cache=True)
def _max_first(a, b, c):
    """Python's max(a, b, c) (a NaN kept only in first place, as the builtin compares later items against it)."""
    m = a
    if b > m:
        m = b
    if c > m:
        m = c
    return m


@njit(cache=True)
def estimator_status(ekf_x, ekf_p, spec, aux, out):
    """The EKF's status (flightstack.estimation ST_* layout) into out: the filter's own flags, widened by
    VALID_HYSTERESIS while the estimate was valid at the last call (the hysteresis' state in aux AUX_VALID), and
    position, velocity and health cleared after NO_AIDING_TIMEOUT_S of dead reckoning. The RealisticPlant's
    EKF state, covariance and spec and its aux array (not the arrays tuple: its dispatch costs ~1 us more)."""
    ekf_status(ekf_x, ekf_p, spec, out)
    if aux[AUX_VALID] > 0.5:
        att = _max_first(out[ST_ATT_STD], out[ST_ATT_STD + 1], out[ST_ATT_STD + 2])
        finite = math.isfinite(att + out[ST_EVH] + out[ST_EVV] + out[ST_EPH] + out[ST_EPV])
        vel = out[ST_EVH] if not out[ST_EVV] > out[ST_EVH] else out[ST_EVV]  # Python's max(evh, evv)
        att_good = finite and att < VALID_HYSTERESIS * spec[K_ATT_GOOD]
        vel_good = finite and vel < VALID_HYSTERESIS * spec[K_VEL_GOOD]
        pos_good = (finite and out[ST_EPH] < VALID_HYSTERESIS * spec[K_EPH_GOOD]
                    and out[ST_EPV] < VALID_HYSTERESIS * spec[K_EPV_GOOD])
        out[ST_ATT_GOOD] = 1.0 if att_good else 0.0
        out[ST_VEL_GOOD] = 1.0 if vel_good else 0.0
        out[ST_POS_GOOD] = 1.0 if pos_good else 0.0
        out[ST_HEALTHY] = 1.0 if (att_good and vel_good and pos_good) else 0.0
    if aux[AUX_NOW_T] - aux[AUX_LAST_AID_T] > NO_AIDING_TIMEOUT_S:
        out[ST_POS_GOOD] = 0.0
        out[ST_VEL_GOOD] = 0.0
        out[ST_HEALTHY] = 0.0
    aux[AUX_VALID] = 1.0 if out[ST_HEALTHY] > 0.5 else 0.0


@njit(cache=True)
def estimated_x(ekf_x, aux, out):
    """The estimate in the X_* layout into out: position m, velocity m/s (world z-up), quaternion (w, x, y, z) body
    to world, body rates rad/s FLU (the latest gyro sample - the bias)."""
    for i in range(3):
        out[X_POS + i] = ekf_x[E_POS + i]
        out[X_VEL + i] = ekf_x[E_VEL + i]
        out[X_OMEGA + i] = aux[AUX_GYRO + i] - ekf_x[E_GBIAS + i]
    for i in range(4):
        out[X_QUAT + i] = ekf_x[E_QUAT + i]


@njit(cache=True)
def finite_and_estimate(x, ekf_x, ekf_p, spec, aux, obs, est_out, status_out):
    """What every vehicle tick asks after the physics, in one call (three cost ~1.5 us more): whether the truth x
    (X_*) is finite (each value), estimated_x into est_out, and, when the estimate and obs are finite, estimator_status
    into status_out. The estimate is finite as Vehicle.step tests it: the sum of est_out's values plus the sum of obs's
    (each summed in order, as Python's sum) finite; else status_out is left as it was (the vehicle restarts the EKF
    first). Returns (truth finite, estimate finite)."""
    truth_finite = True
    for i in range(x.shape[0]):
        if not math.isfinite(x[i]):
            truth_finite = False
    estimated_x(ekf_x, aux, est_out)
    total_x = 0.0
    for i in range(est_out.shape[0]):
        total_x += est_out[i]
    total_obs = 0.0
    for i in range(obs.shape[0]):
        total_obs += obs[i]
    if not math.isfinite(total_x + total_obs):
        return truth_finite, False
    estimator_status(ekf_x, ekf_p, spec, aux, status_out)
    return truth_finite, True


class RealisticPlant:
    """Every array a realistic vehicle carries across ticks: rotors, sensors, turbulence, EKF (one case).

    Built from a case (flightstack.profiles.draw_case) standing at position_m (world z-up, m) with the vehicle's
    truth state x; `arrays` is the tuple the compiled kernels take."""

    def __init__(self, case, x: np.ndarray) -> None:
        prof = case.profile
        self.case = case
        self.profile = prof
        self.af = prof.airframe.packed()
        self.rotor_f = np.zeros(4)
        sensors = prof.sensors or SensorSuite(imu=None, mag=None, baro=None, gps=None, mocap=None)
        sens = sensors.arrays(case.sensor_seed)
        turb_spec, turb_state, turb_rng = case.turbulence.arrays()
        self.ekf_x, self.ekf_p, ekf_work = ekf_arrays()
        self.ekf_spec = ekf_spec = prof.ekf.packed() if prof.ekf is not None else np.zeros(64)
        self.aux = np.zeros(AUX_SIZE)
        self.aux[AUX_LAST_IMU_T] = -1.0
        self.aux[AUX_LAST_AID_T] = NEVER_AIDED_S
        self.aux[AUX_FIELD:AUX_FIELD + 3] = sens.spec[SP_MAG + MS_FIELD:SP_MAG + MS_FIELD + 3]
        self.scratch = np.zeros((S_ROWS, X_SIZE))
        assert W_SIZE <= X_SIZE
        self.options = 0
        if prof.sensing != "truth":
            from sitl.rotation import euler_zxy_to_quat, quat_to_euler_zxy

            self.options |= OPT_ESTIMATOR
            pos_sigma, yaw_sigma = INITIAL_ESTIMATE_SIGMA[prof.sensing]
            rng = np.random.default_rng([case.seed, 0x12])  # stream 0x12: the estimate's initial error
            start = np.asarray(x[X_POS:X_POS + 3], dtype=float) + rng.normal(0.0, pos_sigma, 3)
            phi, theta, psi = quat_to_euler_zxy(*x[6:10])
            quat = np.array(euler_zxy_to_quat(phi, theta, psi + float(rng.normal(0.0, yaw_sigma))))
            ekf_init(self.ekf_x, self.ekf_p, ekf_spec, start, np.zeros(3), quat)
        if prof.sensing == "mocap":
            self.options |= OPT_MOCAP
        if prof.turbulence != "none":
            self.options |= OPT_TURBULENCE
        self.arrays = (self.af, self.rotor_f, sens.spec, sens.state, sens.rng, sens.out, sens.rot, turb_spec,
                       turb_state, turb_rng, self.ekf_x, self.ekf_p, ekf_spec, ekf_work, self.aux, self.scratch)
        #: what the sensor suite measures and what it last read (sitl.sensors OUT_* layout: body FLU, world z-up)
        self.sensors = sensors
        self.sensor_out = sens.out
        self.status = np.zeros(ST_SIZE)
        self._est_x = np.zeros(X_SIZE)
        self._zero4 = np.zeros(4)

    def reset(self, x: np.ndarray, obs: np.ndarray) -> None:
        """Restart the EKF at the truth x (X_*) and write its estimate into obs (the numerical guard's recovery)."""
        ekf_init(self.ekf_x, self.ekf_p, self.arrays[12], x[X_POS:X_POS + 3].copy(), x[X_VEL:X_VEL + 3].copy(),
                 x[X_QUAT:X_QUAT + 4].copy())
        self.aux[AUX_GYRO:AUX_GYRO + 3] = 0.0
        ekf_observe(self.ekf_x, self.aux[AUX_GYRO:AUX_GYRO + 3], obs)

    def sense(self, x: np.ndarray, t_s: float, wind: np.ndarray, plant: np.ndarray, at_rest: bool,
              obs: np.ndarray) -> None:
        """Sensors and EKF at sim time t_s (s) on truth x; the estimate into obs (the first tick, at boot)."""
        realistic_sense(x, t_s, wind, plant, self.arrays, self.options, at_rest, obs, 0.0)

    def tick(self, x, cmd, t_s, dt_s, wind, plant, motors_on: bool, at_rest: bool, obs) -> float:
        """realistic_tick on these arrays; the allocated collective thrust, N."""
        return realistic_tick(x, cmd, t_s, dt_s, wind, plant, self.arrays, self.options, motors_on, at_rest, obs)

    def idle(self, x, n: int, t0_s: float, dt_s: float, wind, plant, at_rest: bool, obs) -> None:
        """n ticks with the motors off from sim time t0_s (s)."""
        realistic_idle(x, n, t0_s, dt_s, wind, plant, self.arrays, self.options, at_rest, obs, self._zero4)

    @property
    def allocated(self) -> np.ndarray:
        """The last tick's allocated wrench [u1 N, tau N m body FLU] (a view)."""
        return self.scratch[S_ALLOC, :4]

    @property
    def healthy(self) -> bool:
        """The EKF's ST_HEALTHY flag now."""
        return self.estimator_status()[ST_HEALTHY] > 0.5

    def estimator_status(self) -> np.ndarray:
        """The EKF's status now (flightstack.estimation ST_* layout; one array refilled on each call): the filter's
        own flags with the validity hysteresis, position, velocity and health cleared after NO_AIDING_TIMEOUT_S of
        dead reckoning (the compiled estimator_status)."""
        estimator_status(self.ekf_x, self.ekf_p, self.ekf_spec, self.aux, self.status)
        return self.status

    def block_gps(self, blocked: bool) -> None:
        """Withhold the GPS receiver's data from the EKF (and the telemetry) or release it (SIM_GPS_BLOCK)."""
        self.options = (self.options | OPT_GPS_BLOCKED) if blocked else (self.options & ~OPT_GPS_BLOCKED)

    def finite_and_estimate(self, x: np.ndarray, obs: np.ndarray) -> tuple[bool, np.ndarray, bool]:
        """The truth x's finiteness, estimated_x and, when the estimate and obs (O_*) are finite, estimator_status
        (`status` refilled), in one compiled call: (every value of x finite, estimated_x's array, the estimate finite:
        the sum of its values plus the sum of obs's)."""
        truth_finite, finite = finite_and_estimate(x, self.ekf_x, self.ekf_p, self.ekf_spec, self.aux, obs,
                                                   self._est_x, self.status)
        return truth_finite, self._est_x, finite

    def estimated_x(self, obs: np.ndarray) -> np.ndarray:
        """The estimate in the X_* layout: position m, velocity m/s (world z-up), quaternion (w, x, y, z) body to
        world, body rates rad/s FLU (gyro - bias); one array refilled on each call."""
        estimated_x(self.ekf_x, self.aux, self._est_x)
        return self._est_x


__all__ = ["RealisticPlant", "estimated_x", "estimator_status", "finite_and_estimate", "realistic_idle",
           "realistic_sense", "realistic_tick"]
