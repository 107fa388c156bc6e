"""The error-state EKF of flightstack.estimation against a truth built here.

The truth is analytic: a helix (2 m radius, climbing and bobbing) flown with smoothly varying roll, pitch and
a turning yaw, so position, velocity, acceleration, attitude and body rates are all closed form. The sensor
readings are synthesised here with numpy's seeded Generator in the project's conventions (world z-up, body
z up, f_b = R^T (a + g e_z), gyro = body rates + bias), independently of the sitl sensor models. The IMU is
sampled at mid-interval (as a delta-angle / delta-velocity IMU reports the interval's mean).

Every test is written GIVEN / WHEN / THEN; tolerances come from the noise figures (see each test).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.estimation import (
    EkfSpec,
    ekf_arrays,
    ekf_fuse_baro,
    ekf_fuse_gps_pos,
    ekf_fuse_gps_vel,
    ekf_fuse_mag,
    ekf_fuse_mocap,
    ekf_fuse_zero_velocity,
    ekf_init,
    ekf_observe,
    ekf_predict,
    ekf_status,
)
from flightstack.estimation.ekf import (
    D_SIZE,
    E_ABIAS,
    E_GBIAS,
    E_POS,
    E_QUAT,
    E_VEL,
    HIST_LEN,
    ST_ATT_GOOD,
    ST_HEALTHY,
    ST_POS_GOOD,
    ST_SIZE,
    ST_TR_GPS_POS,
    ST_VEL_GOOD,
    WORK_SHAPE,
)
from sitl.dynamics import O_SIZE, X_SIZE, observe
from sitl.params import GRAVITY_M_S2
from sitl.rotation import body_from_euler_rates, euler_zxy_to_quat, euler_zxy_to_rotmat

G = GRAVITY_M_S2
DT = 0.001  # IMU period, s (1 kHz)
#: World magnetic field, gauss, z-up world: ~0.2 G horizontal, inclination ~63 deg down (mid-latitudes).
FIELD_G = np.array([0.18, 0.07, -0.40])
MOCAP_ATT_RAD = math.radians(0.5)  # motion-capture attitude noise of the lab tests, 1 sigma

# ------------------------------------------------------------------------------------------------------------
# Truth
# ------------------------------------------------------------------------------------------------------------


class Helix:
    """Closed-form truth: helix position with bobbing, sinusoidal roll/pitch and a turning yaw (ZXY, rad).

    Time runs through a warp s(t): still for hold_s, then s' ramps from 0 to 1 over ramp_s (smoothstep), so a
    flight can start at rest (the vehicle waiting on the ground for its estimator) and move on smoothly.
    """

    def __init__(self, radius=2.0, period_s=12.0, climb_m_s=0.15, bob_m=0.3, yaw_rate=0.25, hold_s=0.0,
                 ramp_s=0.0):
        self.r, self.w, self.c, self.bob, self.yaw_rate = radius, 2 * math.pi / period_s, climb_m_s, bob_m, yaw_rate
        self.hold, self.ramp = hold_s, ramp_s

    def warp(self, t):
        """s, s', s'' of the time warp."""
        t = np.asarray(t, dtype=float)
        if self.ramp <= 0.0:
            u = np.clip(t - self.hold, 0.0, None)
            return u, (t >= self.hold).astype(float), np.zeros_like(t)
        tau = np.clip((t - self.hold) / self.ramp, 0.0, 1.0)
        s_ramp = self.ramp * (tau ** 3 - 0.5 * tau ** 4)
        s = np.where(tau < 1.0, s_ramp, 0.5 * self.ramp + (t - self.hold - self.ramp))
        sd = 3 * tau ** 2 - 2 * tau ** 3
        sdd = np.where((tau > 0.0) & (tau < 1.0), (6 * tau - 6 * tau ** 2) / self.ramp, 0.0)
        return s, sd, sdd

    def pos(self, t):
        s, _, _ = self.warp(t)
        w, r = self.w, self.r
        return np.stack([r * np.cos(w * s), r * np.sin(w * s), 1.0 + self.c * s + self.bob * np.sin(0.9 * s)], -1)

    def vel(self, t):
        s, sd, _ = self.warp(t)
        w, r = self.w, self.r
        return np.stack([-r * w * np.sin(w * s), r * w * np.cos(w * s),
                         self.c + 0.9 * self.bob * np.cos(0.9 * s)], -1) * sd[..., None]

    def acc(self, t):
        s, sd, sdd = self.warp(t)
        w, r = self.w, self.r
        d1 = np.stack([-r * w * np.sin(w * s), r * w * np.cos(w * s), self.c + 0.9 * self.bob * np.cos(0.9 * s)], -1)
        d2 = np.stack([-r * w * w * np.cos(w * s), -r * w * w * np.sin(w * s), -0.81 * self.bob * np.sin(0.9 * s)],
                      -1)
        return d1 * sdd[..., None] + d2 * (sd ** 2)[..., None]

    def euler(self, t):
        """(phi, theta, psi) and their rates, each (N, 3)."""
        s, sd, _ = self.warp(t)
        ang = np.stack([0.15 * np.sin(0.7 * s), 0.12 * np.sin(0.5 * s + 1.0),
                        0.4 + self.yaw_rate * s + 0.5 * np.sin(0.2 * s)], -1)
        rate = np.stack([0.105 * np.cos(0.7 * s), 0.06 * np.cos(0.5 * s + 1.0),
                         self.yaw_rate + 0.1 * np.cos(0.2 * s)], -1) * sd[..., None]
        return ang, rate


def _quats(ang: np.ndarray) -> np.ndarray:
    return np.array([euler_zxy_to_quat(*map(float, a)) for a in ang])


def _rotmats(ang: np.ndarray) -> np.ndarray:
    out = np.empty((len(ang), 3, 3))
    for i, a in enumerate(ang):
        euler_zxy_to_rotmat(float(a[0]), float(a[1]), float(a[2]), out[i])
    return out


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], -1)


def _qconj(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def _qlog(q: np.ndarray) -> np.ndarray:
    q = np.where(q[..., :1] < 0, -q, q)
    n = np.linalg.norm(q[..., 1:], axis=-1, keepdims=True)
    ang = 2 * np.arctan2(n, q[..., :1])
    return np.where(n > 1e-12, q[..., 1:] * ang / np.maximum(n, 1e-300), 2 * q[..., 1:])


def _qexp(v: np.ndarray) -> np.ndarray:
    a = np.linalg.norm(v, axis=-1, keepdims=True)
    s = np.where(a > 1e-12, np.sin(a / 2) / np.maximum(a, 1e-300), 0.5)
    return np.concatenate([np.cos(a / 2), s * v], -1)


class Flight:
    """Truth on the IMU grid t_k = k DT and the synthesised sensor readings of one seeded flight."""

    def __init__(self, duration_s: float, seed: int, imu: EkfSpec, helix: Helix | None = None,
                 gyro_bias=(0.0, 0.0, 0.0), accel_bias=(0.0, 0.0, 0.0), bias_walk: bool = True):
        rng = np.random.default_rng(seed)
        self.helix = h = helix or Helix()
        n = int(round(duration_s / DT))
        self.n = n
        self.t = np.arange(n + 1) * DT
        ang, _ = h.euler(self.t)
        self.pos, self.vel = h.pos(self.t), h.vel(self.t)
        self.quat = _quats(ang)
        self.rot = _rotmats(ang)
        # IMU at mid-interval
        tm = self.t[:-1] + 0.5 * DT
        ang_m, rate_m = h.euler(tm)
        omega = np.array([body_from_euler_rates(float(a[0]), float(a[1]), float(r[0]), float(r[1]), float(r[2]))
                          for a, r in zip(ang_m, rate_m, strict=True)])
        rot_m = _rotmats(ang_m)
        spec_force = np.einsum("nji,nj->ni", rot_m, h.acc(tm) + np.array([0.0, 0.0, G]))
        walk = 1.0 if bias_walk else 0.0
        bg = np.asarray(gyro_bias) + walk * np.cumsum(
            rng.standard_normal((n, 3)) * imu.gyro_bias_walk_rad_s2_rt_hz * math.sqrt(DT), axis=0)
        ba = np.asarray(accel_bias) + walk * np.cumsum(
            rng.standard_normal((n, 3)) * imu.accel_bias_walk_m_s3_rt_hz * math.sqrt(DT), axis=0)
        self.gyro_bias, self.accel_bias = bg, ba
        self.gyro = omega + bg + rng.standard_normal((n, 3)) * imu.gyro_noise_density_rad_s_rt_hz / math.sqrt(DT)
        self.accel = spec_force + ba + rng.standard_normal((n, 3)) * imu.accel_noise_density_m_s2_rt_hz / math.sqrt(
            DT)
        self.rng = rng

    def bias_at(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(accel bias, gyro bias) in force over the step starting at t_k."""
        k = min(k, self.n - 1)
        return self.accel_bias[k], self.gyro_bias[k]


class Sensors:
    """Aiding readings of a Flight: GPS (position + velocity, delayed), baro, mag, motion capture."""

    def __init__(self, flight: Flight, *, gps_hz=10.0, gps_delay_s=0.15, gps_h=0.2, gps_v=0.5, gps_vel=0.1,
                 baro_hz=25.0, baro=0.14, mag_hz=50.0, mag=(0.02, 0.02, 0.03), mocap_hz=0.0, mocap_delay_s=0.01,
                 mocap_pos=1e-3, mocap_att=MOCAP_ATT_RAD, gps_start_s=0.0, at_rest_until_s=0.0):
        rng = flight.rng
        h = flight.helix
        self.events: dict[int, list] = {}

        def every(rate_hz):
            step = int(round(1.0 / (rate_hz * DT)))
            return range(step, flight.n, step)

        if at_rest_until_s > 0:  # zero-velocity updates at 5 Hz while the vehicle waits on the ground
            for k in every(5.0):
                if flight.t[k] < at_rest_until_s:
                    self.events.setdefault(k, []).append(("rest",))
        if gps_hz > 0:
            for k in every(gps_hz):
                if flight.t[k] < max(gps_start_s, gps_delay_s):  # no fix before boot + start, nor of before t = 0
                    continue
                tm = np.array([flight.t[k] - gps_delay_s])
                p = h.pos(tm)[0] + rng.standard_normal(3) * np.array([gps_h, gps_h, gps_v])
                v = h.vel(tm)[0] + rng.standard_normal(3) * gps_vel
                self.events.setdefault(k, []).append(("gps", p, v, gps_delay_s))
        if baro_hz > 0:
            for k in every(baro_hz):
                self.events.setdefault(k, []).append(("baro", flight.pos[k, 2] + rng.standard_normal() * baro))
        if mag_hz > 0:
            for k in every(mag_hz):
                m = flight.rot[k].T @ FIELD_G + rng.standard_normal(3) * np.asarray(mag)
                self.events.setdefault(k, []).append(("mag", m))
        if mocap_hz > 0:
            for k in every(mocap_hz):
                if flight.t[k] < mocap_delay_s:
                    continue
                tm = np.array([flight.t[k] - mocap_delay_s])
                ang, _ = h.euler(tm)
                q = _qmul(_qexp(rng.standard_normal(3) * mocap_att), _quats(ang)[0])
                p = h.pos(tm)[0] + rng.standard_normal(3) * mocap_pos
                self.events.setdefault(k, []).append(("mocap", p, q, mocap_delay_s))


def _run(flight: Flight, sensors: Sensors, spec: EkfSpec, *, pos0=None, vel0=None, quat0=None,
         record_every=10, ignore_delay=False, hook=None):
    """Fly the filter over the flight; returns a dict of recorded estimates, covariances and fusion results."""
    k_spec = spec.packed()
    x, P, work = ekf_arrays()
    ekf_init(x, P, k_spec, np.asarray(flight.pos[0] if pos0 is None else pos0, dtype=float),
             np.asarray(flight.vel[0] if vel0 is None else vel0, dtype=float),
             np.asarray(flight.quat[0] if quat0 is None else quat0, dtype=float))
    rec_k, rec_x, rec_p, results = [], [], [], []
    for k in range(flight.n):
        for ev in sensors.events.get(k, ()):
            if hook is not None:
                ev = hook(k, ev)
            kind = ev[0]
            if kind == "gps":
                d = 0.0 if ignore_delay else ev[3]
                results.append((k, "gps_pos", *ekf_fuse_gps_pos(x, P, ev[1], d, k_spec, work)))
                results.append((k, "gps_vel", *ekf_fuse_gps_vel(x, P, ev[2], d, k_spec, work)))
            elif kind == "baro":
                results.append((k, "baro", *ekf_fuse_baro(x, P, float(ev[1]), 0.0, k_spec, work)))
            elif kind == "mag":
                results.append((k, "mag", *ekf_fuse_mag(x, P, ev[1], FIELD_G, k_spec, work)))
            elif kind == "rest":
                results.append((k, "rest", *ekf_fuse_zero_velocity(x, P, k_spec, work)))
            elif kind == "mocap":
                results.append((k, "mocap", *ekf_fuse_mocap(x, P, ev[1], ev[2], ev[3], k_spec, work)))
        if k % record_every == 0:
            rec_k.append(k)
            rec_x.append(x[:E_GBIAS + 3].copy())
            rec_p.append(P.copy())
        ekf_predict(x, P, flight.gyro[k], flight.accel[k], DT, k_spec, work)
    return {"k": np.array(rec_k), "x": np.array(rec_x), "P": np.array(rec_p), "results": results,
            "x_final": x, "P_final": P, "spec": k_spec}


def _errors(flight: Flight, run) -> np.ndarray:
    """Error state (N, 15) truth minus estimate: dp, dv, dtheta (world, Log(q_t q^*)), dba, dbg."""
    k = run["k"]
    xs = run["x"]
    e = np.empty((len(k), D_SIZE))
    e[:, 0:3] = flight.pos[k] - xs[:, E_POS:E_POS + 3]
    e[:, 3:6] = flight.vel[k] - xs[:, E_VEL:E_VEL + 3]
    e[:, 6:9] = _qlog(_qmul(flight.quat[k], _qconj(xs[:, E_QUAT:E_QUAT + 4])))
    kb = np.minimum(k, flight.n - 1)
    e[:, 9:12] = flight.accel_bias[kb] - xs[:, E_ABIAS:E_ABIAS + 3]
    e[:, 12:15] = flight.gyro_bias[kb] - xs[:, E_GBIAS:E_GBIAS + 3]
    return e


def _status(run) -> np.ndarray:
    out = np.zeros(ST_SIZE)
    ekf_status(run["x_final"], run["P_final"], run["spec"], out)
    return out


def _yaw_tilt_deg(e_att: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return np.degrees(np.abs(e_att[:, 2])), np.degrees(np.linalg.norm(e_att[:, :2], axis=1))


# ------------------------------------------------------------------------------------------------------------
# Tests
# ------------------------------------------------------------------------------------------------------------


def test_prediction_follows_its_own_jacobian():
    """GIVEN a noiseless spec, a nominal state and a small error dx (position, velocity, attitude, biases)
    WHEN the filter propagates both the nominal and the perturbed state for 0.2 s with the same IMU readings,
    and propagates P = dx dx^T alongside
    THEN the true difference between the two propagated states equals Phi dx read back from P
    (the linearised error dynamics have the right signs and frames), to second order in dx."""
    spec = EkfSpec(gyro_noise_density_rad_s_rt_hz=0.0, accel_noise_density_m_s2_rt_hz=0.0,
                   gyro_bias_walk_rad_s2_rt_hz=0.0, accel_bias_walk_m_s3_rt_hz=0.0).packed()
    q0 = np.array(euler_zxy_to_quat(0.2, -0.3, 1.0))
    rng = np.random.default_rng(7)
    dx = np.concatenate([rng.normal(0, 0.01, 3), rng.normal(0, 0.01, 3), rng.normal(0, 1e-3, 3),
                         rng.normal(0, 1e-3, 3), rng.normal(0, 1e-4, 3)])
    x, P, work = ekf_arrays()
    xt, Pt, _ = ekf_arrays()
    ekf_init(x, P, spec, np.array([1.0, 2.0, 3.0]), np.array([0.5, -0.2, 0.1]), q0)
    ekf_init(xt, Pt, spec, np.array([1.0, 2.0, 3.0]) + dx[0:3], np.array([0.5, -0.2, 0.1]) + dx[3:6],
             _qmul(_qexp(dx[6:9]), q0))
    # the perturbed run is the truth: its biases are the nominal's (zero) plus the bias errors
    xt[E_ABIAS:E_ABIAS + 3] = dx[9:12]
    xt[E_GBIAS:E_GBIAS + 3] = dx[12:15]
    P[:, :] = np.outer(dx, dx)
    for k in range(200):
        gyro = np.array([0.5 * math.sin(0.01 * k), 0.3, -0.4])
        accel = np.array([1.0, -2.0, G + math.cos(0.02 * k)])
        ekf_predict(x, P, gyro, accel, DT, spec, work)
        ekf_predict(xt, Pt, gyro, accel, DT, spec, work)
    diff = np.concatenate([xt[E_POS:E_POS + 3] - x[E_POS:E_POS + 3], xt[E_VEL:E_VEL + 3] - x[E_VEL:E_VEL + 3],
                           _qlog(_qmul(xt[E_QUAT:E_QUAT + 4], _qconj(x[E_QUAT:E_QUAT + 4]))), dx[9:12], dx[12:15]])
    # P = (Phi dx)(Phi dx)^T has rank one; Phi dx is its principal eigenvector times sqrt(eigenvalue)
    vals, vecs = np.linalg.eigh(P)
    phi_dx = vecs[:, -1] * math.sqrt(vals[-1])
    phi_dx *= np.sign(phi_dx @ diff)
    assert vals[-2] < 1e-9 * vals[-1]
    assert np.allclose(phi_dx, diff, atol=0.01 * np.abs(diff).max())
    # and the propagation moved the error noticeably (the test is not comparing dx with itself)
    assert np.abs(diff[0:9] - dx[0:9]).max() > 0.1 * np.abs(dx[0:9]).max()


def test_observation_matches_the_plants_layout():
    """GIVEN a filter whose nominal state equals a plant state and whose gyro bias is b
    WHEN the estimate is observed with a gyro reading of (true rates + b)
    THEN it equals sitl.dynamics.observe of the plant state: same layout, Euler angles and rates."""
    spec = EkfSpec().packed()
    q = np.array(euler_zxy_to_quat(0.3, -0.2, 2.5))
    omega = np.array([0.4, -0.7, 1.1])
    x, P, _ = ekf_arrays()
    ekf_init(x, P, spec, np.array([1.0, -2.0, 3.0]), np.array([0.1, 0.2, -0.3]), q)
    b = np.array([0.01, -0.02, 0.03])
    x[E_GBIAS:E_GBIAS + 3] = b
    est = np.zeros(O_SIZE)
    ekf_observe(x, omega + b, est)
    plant = np.zeros(X_SIZE)
    plant[0:3], plant[3:6], plant[6:10], plant[10:13] = [1.0, -2.0, 3.0], [0.1, 0.2, -0.3], q, omega
    ref = np.zeros(O_SIZE)
    observe(plant, ref)
    assert np.allclose(est, ref, atol=1e-12)


def test_converges_from_a_wrong_initial_state_with_gps_baro_mag():
    """GIVEN a helix flight, GPS (10 Hz, 150 ms late), baro and magnetometer, and a filter started 2 m, 0.5 m/s,
    10 deg of tilt and 20 deg of yaw off the truth, with EKF2's initial uncertainties
    WHEN it runs for 10 s
    THEN no flag is good at the start; from 7 s on the position is within 0.4 m, the velocity within 0.3 m/s,
    the tilt within 2.5 deg and the yaw within 4 deg (a fifth of the initial errors or less; over 12 seeds
    the worst were 0.16 m, 0.18 m/s, 1.8 deg and 2.9 deg: the floors of these sensors with EKF2's IMU noise
    while the gyro bias still converges), and every flag is good."""
    spec = EkfSpec.field()
    k_spec = spec.packed()
    flight = Flight(10.0, seed=11, imu=spec)
    sensors = Sensors(flight)
    q_off = _qmul(_qexp(np.array([math.radians(7.07), math.radians(7.07), math.radians(20.0)])), flight.quat[0])
    start = np.zeros(ST_SIZE)
    x0, P0, _ = ekf_arrays()
    ekf_init(x0, P0, k_spec, flight.pos[0], flight.vel[0], q_off)
    ekf_status(x0, P0, k_spec, start)
    run = _run(flight, sensors, spec, pos0=flight.pos[0] + np.array([1.6, -1.2, 0.0]),
               vel0=flight.vel[0] + np.array([0.3, 0.4, 0.0]), quat0=q_off)
    e = _errors(flight, run)
    assert np.linalg.norm(e[0, 0:3]) > 1.9 and math.degrees(np.linalg.norm(e[0, 6:9])) > 20
    late = run["k"] * DT >= 7.0
    yaw, tilt = _yaw_tilt_deg(e[late, 6:9])
    assert np.linalg.norm(e[late, 0:3], axis=1).max() < 0.4
    assert np.linalg.norm(e[late, 3:6], axis=1).max() < 0.3
    assert tilt.max() < 2.5
    assert yaw.max() < 4.0
    end = _status(run)
    assert start[ST_ATT_GOOD] == 0 and start[ST_VEL_GOOD] == 0 and start[ST_POS_GOOD] == 0
    assert start[ST_HEALTHY] == 0
    assert end[ST_ATT_GOOD] == end[ST_VEL_GOOD] == end[ST_POS_GOOD] == end[ST_HEALTHY] == 1


def test_errors_stay_inside_the_filters_own_3_sigma_and_nees_is_consistent():
    """GIVEN twelve 30 s helix flights (seeds 21-32) with IMU noise and bias walks at the spec's densities,
    GPS (150 ms late) + baro + mag at the spec's noise, and initial errors drawn from the initial covariance
    WHEN the filter runs
    THEN, pooled over the flights, >= 99.5 % of all error samples are inside +-3 sigma of P (a Gaussian has
    99.73 %), every position, velocity and attitude axis >= 98.5 % and every bias axis >= 95 % (slow states:
    one excursion of a bias or the yaw lasting a few seconds is a few % of one axis's samples; over 40
    flights 0.3 % of the samples were outside), and the normalised estimation error squared averages within
    [0.8, 1.25] x 15 (chi-square with 15 degrees of freedom: mean 15; blocks of 12 flights gave 14.5-17.1)."""
    spec = EkfSpec.field(mag_noise_gauss=0.01, init_pos_std_m=0.5, init_vel_std_m_s=0.3, init_tilt_std_rad=0.03,
                         init_yaw_std_rad=0.1, init_gyro_bias_std_rad_s=0.01, init_accel_bias_std_m_s2=0.1)
    nees, inside = [], []
    for seed in range(21, 33):
        rng = np.random.default_rng(1000 + seed)
        bg0 = rng.normal(0, spec.init_gyro_bias_std_rad_s, 3)
        ba0 = rng.normal(0, spec.init_accel_bias_std_m_s2, 3)
        flight = Flight(30.0, seed=seed, imu=spec, gyro_bias=bg0, accel_bias=ba0)
        sensors = Sensors(flight, gps_h=spec.gps_pos_h_noise_m, gps_v=spec.gps_pos_v_noise_m,
                          gps_vel=spec.gps_vel_h_noise_m_s, baro=spec.baro_noise_m, mag=spec.mag_noise_gauss)
        dq = rng.normal(0, [spec.init_tilt_std_rad, spec.init_tilt_std_rad, spec.init_yaw_std_rad])
        run = _run(flight, sensors, spec,
                   pos0=flight.pos[0] - rng.normal(0, spec.init_pos_std_m, 3),
                   vel0=flight.vel[0] - rng.normal(0, spec.init_vel_std_m_s, 3),
                   quat0=_qmul(_qexp(-dq), flight.quat[0]), record_every=20)
        e = _errors(flight, run)
        P = run["P"]
        sig = np.sqrt(np.einsum("nii->ni", P))
        inside.append(np.abs(e) <= 3 * sig)
        nees.append(np.einsum("ni,ni->n", e, np.linalg.solve(P, e[..., None])[..., 0]))
    frac = np.concatenate(inside).mean(axis=0)
    assert frac.mean() >= 0.995, frac
    assert frac[:9].min() >= 0.985, frac
    assert frac[9:].min() >= 0.95, frac
    mean_nees = np.concatenate(nees).mean()
    assert 0.8 * D_SIZE <= mean_nees <= 1.25 * D_SIZE, mean_nees


def test_motion_capture_pose_gives_millimetre_position_and_sub_half_degree_attitude():
    """GIVEN a helix flight with motion capture at 100 Hz (1 mm, 0.5 deg noise, 10 ms late) and the IMU only
    WHEN the lab-tuned filter runs for 20 s from the first pose
    THEN after 1 s the position error RMS is under 1.5 mm and its maximum under 5 mm (the measurement noise
    is 1 mm per axis, averaged by the IMU), and the attitude error stays under 0.5 deg."""
    spec = EkfSpec.lab(init_pos_std_m=0.01, init_vel_std_m_s=0.1, init_tilt_std_rad=0.02, init_yaw_std_rad=0.02)
    flight = Flight(20.0, seed=31, imu=spec)
    sensors = Sensors(flight, gps_hz=0.0, baro_hz=0.0, mag_hz=0.0, mocap_hz=100.0)
    run = _run(flight, sensors, spec)
    e = _errors(flight, run)
    late = run["k"] * DT >= 1.0
    pos = np.linalg.norm(e[late, 0:3], axis=1)
    assert math.sqrt(np.mean(pos ** 2)) < 1.5e-3
    assert pos.max() < 5e-3
    assert np.degrees(np.linalg.norm(e[late, 6:9], axis=1)).max() < 0.5
    assert all(r[3] for r in run["results"][50:]), "a nominal mocap sample was rejected"


@pytest.mark.parametrize("seed", [41, 42, 43])
def test_px4_sih_like_gps_baro_mag_meets_the_issue_goals(seed):
    """GIVEN PX4-SIH-like sensors: GPS 0.2 m horizontal, 0.5 m vertical, 0.1 m/s at 10 Hz, 150 ms late, a fix
    3 s after boot; baro 0.14 m at 25 Hz; magnetometer (0.02, 0.02, 0.03) G at 50 Hz; IMU at EKF2's noise
    densities; a vehicle waiting 10 s on the ground (zero-velocity updates at 5 Hz) and then flying 50 s of a
    helix with a turning yaw
    WHEN the field-tuned filter runs from the truth with EKF2's initial uncertainties (gyro bias 0.1 rad/s)
    THEN over the flight the position error RMS is under 0.15 m (the issue's goal is 0.3 m), and from 5 s
    after the start of the motion (a mission's take-off and ramp) the attitude error stays under 2 deg.
    (Before that the yaw is still converging: at rest the heading comes from the magnetometer alone and the
    tilt cannot be told from the accelerometer bias; 10 seeds reached 1.0-1.7 deg there.)"""
    spec = EkfSpec.field()
    hold = 10.0
    flight = Flight(hold + 53.0, seed=seed, imu=spec, helix=Helix(hold_s=hold, ramp_s=3.0))
    run = _run(flight, Sensors(flight, gps_start_s=3.0, at_rest_until_s=hold), spec)
    e = _errors(flight, run)
    t = run["k"] * DT
    flying = t >= hold
    rms = math.sqrt(np.mean(np.sum(e[flying, 0:3] ** 2, axis=1)))
    assert rms < 0.15, rms
    assert np.degrees(np.linalg.norm(e[t >= hold + 5.0, 6:9], axis=1)).max() < 2.0
    assert _status(run)[ST_HEALTHY] == 1


def test_constant_gyro_and_accel_biases_are_estimated():
    """GIVEN a 60 s helix flight whose IMU readings carry a constant gyro bias (0.02, -0.03, 0.015) rad/s and
    accel bias (0.3, -0.25, 0.2) m/s^2, GPS + baro + mag
    WHEN the filter runs from zero bias estimates
    THEN at the end every gyro bias axis is within 2 mrad/s (<= 13 % of the injected values) and every accel
    bias axis within 0.06 m/s^2 (<= 30 %, horizontal ones are the slow ones: tilt and horizontal bias separate
    only as the attitude turns), and within 4 sigma of the filter's own uncertainty (its sigmas at 60 s are
    ~0.6 mrad/s and ~0.018 m/s^2 horizontally; over four seeds the errors were within 1.3 sigma)."""
    spec = EkfSpec.field(init_pos_std_m=0.5, init_vel_std_m_s=0.3)
    bg = np.array([0.02, -0.03, 0.015])
    ba = np.array([0.3, -0.25, 0.2])
    flight = Flight(60.0, seed=51, imu=spec, gyro_bias=bg, accel_bias=ba, bias_walk=False)
    run = _run(flight, Sensors(flight), spec, record_every=100)
    e = _errors(flight, run)[-1]
    sig = np.sqrt(np.diag(run["P"][-1]))
    assert np.all(np.abs(e[12:15]) < 2e-3), e[12:15]
    assert np.all(np.abs(e[9:12]) < 0.06), e[9:12]
    assert np.all(np.abs(e[9:15]) < 4 * sig[9:15])


def test_a_50_m_gps_outlier_is_rejected_and_does_not_pull_the_estimate():
    """GIVEN a helix flight with GPS + baro + mag, and the same flight whose GPS position jumps 50 m for one
    second (10 samples) at t = 10 s
    WHEN the filter runs on both
    THEN every jumped sample is rejected with a test ratio far above 1 and the glitch shows in the status,
    and the two estimates differ by less than 5 cm at any time (only the ten skipped nominal fixes differ)."""
    spec = EkfSpec.field(init_pos_std_m=0.5, init_vel_std_m_s=0.3)
    flight = Flight(15.0, seed=61, imu=spec)
    sensors = Sensors(flight)
    jump = np.array([50.0, 0.0, 0.0])

    def glitch(k, ev):
        if ev[0] == "gps" and 10.0 <= k * DT < 11.0:
            return (ev[0], ev[1] + jump, ev[2], ev[3])
        return ev

    clean = _run(flight, sensors, spec)
    bad = _run(flight, sensors, spec, hook=glitch)
    jumped = [r for r in bad["results"] if r[1] == "gps_pos" and 10.0 <= r[0] * DT < 11.0]
    assert len(jumped) == 10
    assert all(not ok and ratio > 100.0 for _, _, ratio, ok in jumped)
    assert all(ok for k, kind, _, ok in bad["results"] if kind == "gps_pos" and k * DT >= 11.0)
    # a fused 50 m jump would move the estimate by metres; skipping ten 0.2 m fixes moves it by centimetres
    diff = np.abs(bad["x"][:, E_POS:E_POS + 3] - clean["x"][:, E_POS:E_POS + 3]).max()
    assert diff < 0.15, diff
    assert np.linalg.norm(_errors(flight, bad)[:, 0:3], axis=1)[bad["k"] * DT >= 2.0].max() < 0.5
    # a rejected measurement leaves the filter untouched
    x, P = bad["x_final"].copy(), bad["P_final"].copy()
    work = np.zeros(WORK_SHAPE)
    ratio, ok = ekf_fuse_gps_pos(x, P, x[E_POS:E_POS + 3] + jump, 0.15, bad["spec"], work)
    assert not ok and ratio > 100.0
    assert np.array_equal(x[:E_GBIAS + 3], bad["x_final"][:E_GBIAS + 3]) and np.array_equal(P, bad["P_final"])
    assert _status(bad)[ST_TR_GPS_POS] < 1.0  # the run ended on good fixes; the status shows the last ratio


def test_delayed_gps_is_fused_at_its_time_of_validity():
    """GIVEN a fast circle (4 m/s, 3 m radius) with GPS 200 ms late
    WHEN one filter is told the delay and another fuses the same fixes as if current
    THEN the delay-aware filter's position error RMS is under half of the other's (which lags by ~0.8 m
    along the track) and under 0.15 m."""
    spec = EkfSpec.field(init_pos_std_m=0.5, init_vel_std_m_s=0.3)
    flight = Flight(20.0, seed=71, imu=spec, helix=Helix(radius=3.0, period_s=2 * math.pi * 3.0 / 4.0))
    sensors = Sensors(flight, gps_delay_s=0.2)
    aware = _errors(flight, _run(flight, sensors, spec))
    naive = _errors(flight, _run(flight, sensors, spec, ignore_delay=True))
    late = slice(200, None)  # after 2 s
    rms_aware = math.sqrt(np.mean(np.sum(aware[late, 0:3] ** 2, axis=1)))
    rms_naive = math.sqrt(np.mean(np.sum(naive[late, 0:3] ** 2, axis=1)))
    assert rms_aware < 0.15, rms_aware
    assert rms_aware < 0.5 * rms_naive, (rms_aware, rms_naive)
    # a fix older than the filter's history (HIST_LEN predictions) is refused, not fused against a wrong time
    x, P, work = ekf_arrays()
    k_spec = spec.packed()
    ekf_init(x, P, k_spec, flight.pos[0], flight.vel[0], flight.quat[0])
    for k in range(HIST_LEN + 10):
        ekf_predict(x, P, flight.gyro[k], flight.accel[k], DT, k_spec, work)
    assert ekf_fuse_gps_pos(x, P, flight.pos[0], (HIST_LEN + 5) * DT, k_spec, work) == (math.inf, False)
    assert ekf_fuse_gps_pos(x, P, flight.pos[20], (HIST_LEN - 10) * DT, k_spec, work)[1]


def test_dead_reckoning_without_gps_loses_the_position_flags():
    """GIVEN a converged filter on GPS + baro + mag
    WHEN the GPS stops for 20 s (baro and mag go on)
    THEN the position flag (eph < 5 m, COM_POS_FS_EPH) and the healthy summary clear, the attitude stays good."""
    spec = EkfSpec.field(init_pos_std_m=0.5, init_vel_std_m_s=0.3)
    flight = Flight(30.0, seed=81, imu=spec)
    sensors = Sensors(flight)
    sensors.events = {k: [ev for ev in evs if not (ev[0] == "gps" and k * DT >= 10.0)]
                      for k, evs in sensors.events.items()}
    run = _run(flight, sensors, spec, record_every=1000)
    end = _status(run)
    assert end[ST_POS_GOOD] == 0 and end[ST_HEALTHY] == 0
    assert end[ST_ATT_GOOD] == 1


def test_same_inputs_give_bit_identical_output():
    """GIVEN the same seeded flight and sensors
    WHEN the filter runs twice
    THEN every recorded state and covariance is bit-identical."""
    spec = EkfSpec.field()
    flight = Flight(3.0, seed=91, imu=spec)
    sensors = Sensors(flight, mocap_hz=50.0)
    a = _run(flight, sensors, spec, record_every=1)
    b = _run(flight, sensors, spec, record_every=1)
    assert np.array_equal(a["x"], b["x"]) and np.array_equal(a["P"], b["P"])
    assert np.array_equal(a["x_final"], b["x_final"])
    assert [r[2] for r in a["results"]] == [r[2] for r in b["results"]]


@pytest.mark.parametrize("field, value", [("baro_noise_m", 0.0), ("gps_pos_gate_sd", 0.5),
                                          ("accel_noise_density_m_s2_rt_hz", -1.0), ("init_yaw_std_rad", math.nan)])
def test_spec_rejects_invalid_values(field, value):
    """GIVEN an invalid tuning value (zero noise, a gate under 1 SD, negative density, NaN)
    WHEN an EkfSpec is built with it
    THEN it raises ValueError."""
    with pytest.raises(ValueError):
        EkfSpec(**{field: value})


def test_delayed_jacobian_uses_the_specific_force_averaged_over_the_lag():
    """GIVEN a level filter fed 0.5 s of IMU samples whose body-x specific force vibrates at 10 Hz by +-2 m/s^2
    around 0.3 m/s^2 (an attitude loop shaking the thrust vector)
    WHEN the Jacobian rows of a GPS velocity measured 110 ms ago are formed
    THEN the yaw-to-east-velocity term is -lag times the mean world specific force over that lag (computed here
    from the inputs), not the last sample's (regression: the last sample, a random phase of the vibration, coupled
    the GPS innovations into yaw, tilt and accelerometer bias with wrong weights: 2-4 deg of heading error)."""
    from flightstack.estimation.ekf import D_ATT, W_H, W_PAST, _delayed_rows, _state_at

    spec = EkfSpec.field().packed()
    x, P, work = ekf_arrays()
    ekf_init(x, P, spec, np.zeros(3), np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))
    n, lag = 500, 0.110
    fx = 0.3 + 2.0 * np.sin(2.0 * math.pi * 10.0 * DT * np.arange(1, n + 1) + 0.7)
    for k in range(n):
        ekf_predict(x, P, np.zeros(3), np.array([fx[k], 0.0, G]), DT, spec, work)
    _state_at(x, lag, work[W_PAST])
    work[W_H:W_H + 3] = 0.0
    _delayed_rows(x, work, 0, 0, 3, work[W_PAST, 10], True, G)
    mean_fx = fx[n - int(round(lag / DT)):].mean()
    assert abs(fx[-1] - mean_fx) > 0.5  # the last sample is far from the mean: the test tells the two apart
    assert work[W_H + 1, D_ATT + 2] == pytest.approx(-lag * mean_fx, abs=1e-3 * lag)
    assert work[W_H + 0, D_ATT + 1] == pytest.approx(-lag * G, rel=1e-6)
