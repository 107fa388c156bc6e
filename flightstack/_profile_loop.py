"""Template (see flightstack/control/specialize.py): a batch helix flight of one controller on a realistic vehicle.

Each tick (sim time t from boot; the flight's time t - preflight):
1. the wind: the mean field (the seed's step) plus Dryden turbulence and gusts (sitl.turbulence);
2. the sensors sample the truth (sitl.sensors); the EKF predicts with each IMU sample and fuses what arrived
   (GPS position and velocity, barometer, magnetometer heading, or the motion-capture pose); the controller reads
   its estimate (flightstack.estimation.ekf_observe), or the truth when the profile has no estimator;
3. the law's [u1, tau] goes through the mixer's allocation to four rotor thrusts (sitl.rotors), the disturbance
   observer is told the allocated thrust, each rotor lags its command, and RK4 advances the plant (whose mass and
   inertia may differ from the controller's model) under the rotors' wrench.
During the preflight the vehicle stands still at the start point (the truth does not move; the EKF aligns with
zero-velocity updates at 5 Hz, as EKF2 does at rest) and nothing is logged.
"""

import math

import numpy as np
from numba import njit

from flightstack._batch_loop import ENVELOPE_POSITION_M, ENVELOPE_RATE_RAD_S
from flightstack.control.common import record_applied_thrust
from flightstack.control.pd import law  # LAW-IMPORT
from flightstack.estimation.ekf import (
    ST_EPH,
    ekf_fuse_baro,
    ekf_fuse_gps_pos,
    ekf_fuse_gps_vel,
    ekf_fuse_mag,
    ekf_fuse_mocap,
    ekf_fuse_zero_velocity,
    ekf_observe,
    ekf_predict,
    ekf_status,
)
from flightstack.reference.helix import helix_eval
from flightstack.reference.layout import R_POS, R_SIZE, R_YAW
from sitl.dynamics import O_EULER, O_POS, O_SIZE, X_OMEGA, X_POS, X_SIZE, X_VEL, derivative, observe, rk4_step
from sitl.params import P_GRAVITY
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
    suite_step,
)
from sitl.turbulence import turbulence_step
from sitl.wind import W_AFTER, W_BEFORE, W_SIZE, W_T_STEP, wind_component

#: The helix flies at 1 m and above: touching the ground during the flight is a crash (exit status 3).
CRASH_HEIGHT_M = 0.0
#: Zero-velocity updates while standing (s between two; EKF2 fuses one every 200 ms at rest).
ZERO_VELOCITY_PERIOD_S = 0.2
# flags (the `options` argument)
OPT_ESTIMATOR = 1  # the controller reads the EKF's estimate (else the truth)
OPT_TURBULENCE = 2
OPT_MOCAP = 4  # fuse the motion-capture pose (else GPS, barometer and magnetometer)


@njit(cache=True)
def run(x, gains, model, plant, mem, wind, hp, dt, n_pre, n_steps, af, rotor_f, options, sens_spec, sens_state,
        sens_rng, sens_out, sens_rot, turb_spec, turb_state, turb_rng, ekf_x, ekf_p, ekf_spec, ekf_work, ekf_st,
        t_log, pos_log, est_log, ref_log, eul_log, est_eul_log, yref_log, cmd_log, sat_log, est_std_log):
    """Stand n_pre ticks, then fly n_steps ticks logging every one; (flight steps done, exit status 0 complete /
    1 non-finite / 2 diverged / 3 crashed)."""
    obs = np.zeros(O_SIZE)
    truth = np.zeros(O_SIZE)
    ref = np.zeros(R_SIZE)
    out = np.zeros(4)
    f_cmd = np.zeros(4)
    allocated = np.zeros(4)
    applied = np.zeros(4)
    work = np.zeros((5, X_SIZE))
    dx = np.zeros(X_SIZE)
    wind_now = np.zeros(W_SIZE)
    gust = np.zeros(3)
    gyro = np.zeros(3)
    accel = np.zeros(3)
    vec3 = np.zeros(3)
    vec3b = np.zeros(3)
    quat = np.zeros(4)
    field = np.zeros(3)
    use_ekf = (options & OPT_ESTIMATOR) != 0
    use_turb = (options & OPT_TURBULENCE) != 0
    use_mocap = (options & OPT_MOCAP) != 0
    for i in range(3):
        field[i] = sens_spec[SP_MAG + MS_FIELD + i]
    g = plant[P_GRAVITY]
    wrench(rotor_f, af, applied)
    last_imu_t = -1.0
    next_zero_vel_t = 0.0
    for k in range(n_pre + n_steps):
        t = k * dt
        flying = k >= n_pre
        tf = (k - n_pre) * dt  # the flight's time (helix, wind step)
        # 1. the wind at this tick
        if use_turb:
            airspeed = 0.0
            for i in range(3):
                v = x[X_VEL + i] - wind_component(wind, tf, i)
                airspeed += v * v
            turbulence_step(turb_state, turb_rng, turb_spec, x[X_POS + 2], math.sqrt(airspeed), dt, gust)
        wind_now[W_T_STEP] = 0.0
        for i in range(3):
            w = wind_component(wind, tf, i) + gust[i] if flying else 0.0
            wind_now[W_BEFORE + i] = w
            wind_now[W_AFTER + i] = w
        # 2. sensors and the estimate
        if flying:
            derivative(x, applied, t, wind_now, plant, dx)
        else:
            for i in range(X_SIZE):
                dx[i] = 0.0
        mask = suite_step(sens_spec, sens_state, sens_rng, sens_out, sens_rot, x, dx, t, g)
        if use_ekf:
            if mask & NEW_IMU:
                for i in range(3):
                    gyro[i] = sens_out[OUT_IMU + IO_GYRO + i]
                    accel[i] = sens_out[OUT_IMU + IO_ACCEL + i]
                t_imu = sens_out[OUT_IMU + IO_TIME]
                if last_imu_t >= 0.0:
                    ekf_predict(ekf_x, ekf_p, gyro, accel, t_imu - last_imu_t, ekf_spec, ekf_work)
                last_imu_t = t_imu
            if not flying and t >= next_zero_vel_t:
                ekf_fuse_zero_velocity(ekf_x, ekf_p, ekf_spec, ekf_work)
                next_zero_vel_t = t + ZERO_VELOCITY_PERIOD_S
            if use_mocap:
                if mask & NEW_MOCAP:
                    for i in range(3):
                        vec3[i] = sens_out[OUT_MOCAP + CO_POS + i]
                    for i in range(4):
                        quat[i] = sens_out[OUT_MOCAP + CO_QUAT + i]
                    ekf_fuse_mocap(ekf_x, ekf_p, vec3, quat, t - sens_out[OUT_MOCAP + CO_TIME], ekf_spec, ekf_work)
            else:
                if (mask & NEW_GPS) and np.isfinite(sens_out[OUT_GPS + GO_POS]):
                    delay = t - sens_out[OUT_GPS + GO_TIME]
                    for i in range(3):
                        vec3[i] = sens_out[OUT_GPS + GO_POS + i]
                        vec3b[i] = sens_out[OUT_GPS + GO_VEL + i]
                    ekf_fuse_gps_pos(ekf_x, ekf_p, vec3, delay, ekf_spec, ekf_work)
                    ekf_fuse_gps_vel(ekf_x, ekf_p, vec3b, delay, ekf_spec, ekf_work)
                if mask & NEW_BARO:
                    ekf_fuse_baro(ekf_x, ekf_p, sens_out[OUT_BARO + BO_ALT_M], t - sens_out[OUT_BARO + BO_TIME],
                                  ekf_spec, ekf_work)
                if mask & NEW_MAG:
                    for i in range(3):
                        vec3[i] = sens_out[OUT_MAG + MO_FIELD + i]
                    ekf_fuse_mag(ekf_x, ekf_p, vec3, field, ekf_spec, ekf_work)
        if not flying:
            continue
        observe(x, truth)
        if use_ekf:
            ekf_observe(ekf_x, gyro, obs)
        else:
            for i in range(O_SIZE):
                obs[i] = truth[i]
        # 3. control, allocation, rotors, plant
        helix_eval(hp, tf, ref)
        law(obs, ref, gains, model, mem, dt, out)
        j = k - n_pre
        saturated = allocate(out[0], out[1:4], af, f_cmd)
        wrench(f_cmd, af, allocated)
        record_applied_thrust(mem, allocated[0])
        rotor_lag_step(rotor_f, f_cmd, af, dt)
        wrench(rotor_f, af, applied)
        t_log[j] = tf
        for i in range(3):
            pos_log[j, i] = truth[O_POS + i]
            est_log[j, i] = obs[O_POS + i]
            ref_log[j, i] = ref[R_POS + i]
            eul_log[j, i] = truth[O_EULER + i]
            est_eul_log[j, i] = obs[O_EULER + i]
        yref_log[j] = ref[R_YAW]
        for i in range(4):
            cmd_log[j, i] = applied[i]
        sat_log[j] = saturated
        if use_ekf:
            ekf_status(ekf_x, ekf_p, ekf_spec, ekf_st)
            est_std_log[j] = ekf_st[ST_EPH]
        for i in range(4):
            if not np.isfinite(out[i]):
                return j + 1, 1
        rk4_step(x, applied, t, dt, wind_now, plant, work)
        for i in range(X_SIZE):
            if not np.isfinite(x[i]):
                return j + 1, 1
        for i in range(3):
            if abs(x[X_POS + i] - ref[R_POS + i]) > ENVELOPE_POSITION_M or abs(x[X_OMEGA + i]) > ENVELOPE_RATE_RAD_S:
                return j + 1, 2
        if x[X_POS + 2] <= CRASH_HEIGHT_M:
            return j + 1, 3
    return n_steps, 0
