"""The seeded noise source (sitl.noise) and the sensor models (sitl.sensors): statistics, rates, latency, frames.

Every test is written GIVEN / WHEN / THEN. Statistical tolerances are 5 standard errors of the estimate for
the sample size used (a chance failure has probability ~1e-6; with fixed seeds each test is deterministic),
so a wrong sigma, a missing sqrt(dt) or a shifted delay fails them.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit
from scipy import stats
from scipy.spatial.transform import Rotation

from sitl import QuadrotorParams
from sitl.dynamics import X_POS, X_QUAT, X_SIZE, X_VEL, initial_state
from sitl.noise import gauss, gauss_fill, new_noise_state, next_u64, uniform_fill
from sitl.sensors import (
    CO_POS,
    CO_QUAT,
    CO_SIZE,
    CO_TIME,
    GO_FIX_TYPE,
    GO_H_ACC_M,
    GO_POS,
    GO_SATELLITES,
    GO_SIZE,
    GO_TIME,
    GO_VEL,
    GPS_FIX_TYPE_3D_FIX,
    GPS_FIX_TYPE_NO_FIX,
    IO_ACCEL,
    IO_GYRO,
    IO_SIZE,
    IO_TIME,
    IST_ACCEL_BIAS,
    IST_GYRO_BIAS,
    MO_FIELD,
    MO_SIZE,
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
    ST_IMU,
    BaroSpec,
    GpsSpec,
    ImuSpec,
    MagSpec,
    MocapSpec,
    SensorSuite,
    suite_step,
)

G = QuadrotorParams().gravity_m_s2
QUIET_IMU = ImuSpec(gyro_noise_density_rad_s_rthz=0.0, gyro_bias_walk_rad_s2_rthz=0.0,
                    gyro_initial_bias_sigma_rad_s=0.0, accel_noise_density_m_s2_rthz=0.0,
                    accel_bias_walk_m_s3_rthz=0.0, accel_initial_bias_sigma_m_s2=0.0)


def _tol_sigma(n: int) -> float:
    """5 standard errors of a sample standard deviation's ratio to the truth (normal data): 5 / sqrt(2 n)."""
    return 5.0 / math.sqrt(2.0 * n)


@njit
def _drive(spec, state, rng, out, rot, x0, vel, dx, dt, n, bit, off, rec, rec_t):
    """Tick a suite n times at t = k dt along the ramp x0 + vel t; record block out[off:] when `bit` is set."""
    x = x0.copy()
    c = 0
    size = rec.shape[1]
    for k in range(n):
        t = k * dt
        for i in range(3):
            x[X_POS + i] = x0[X_POS + i] + vel[i] * t
            x[X_VEL + i] = vel[i]
        m = suite_step(spec, state, rng, out, rot, x, dx, t, 9.8)
        if (m & bit) != 0 and c < rec.shape[0]:
            for j in range(size):
                rec[c, j] = out[off + j]
            rec_t[c] = t
            c += 1
    return c


def _run(suite: SensorSuite, seed: int, *, bit: int, off: int, size: int, dt: float, n: int,
         x0: np.ndarray | None = None, vel=(0.0, 0.0, 0.0), dx: np.ndarray | None = None, vehicle: int = 0):
    """Readings (rows) and their delivery tick times of one sensor over n ticks of dt s from a fresh suite."""
    a = suite.arrays(seed, vehicle=vehicle)
    x0 = initial_state(position_m=(0.0, 0.0, 1.0)) if x0 is None else x0
    dx = np.zeros(X_SIZE) if dx is None else dx
    rec = np.zeros((n, size))
    rec_t = np.zeros(n)
    c = _drive(a.spec, a.state, a.rng, a.out, a.rot, x0, np.asarray(vel, float), dx, dt, n, bit, off, rec, rec_t)
    return rec[:c], rec_t[:c], a


def _imu_only(imu: ImuSpec) -> SensorSuite:
    return SensorSuite(imu=imu, mag=None, baro=None, gps=None, mocap=None)


# ------------------------------------------------------------------------------------------------ noise
def test_noise_same_seed_identical_other_seed_or_stream_different():
    """GIVEN generators seeded (seed, stream) = (7, 1) twice, (8, 1) and (7, 2)
    WHEN 1000 words are drawn from each
    THEN the two (7, 1) sequences are bit-identical and the others share no word with them."""
    def words(seed, stream):
        s = new_noise_state(seed, stream)
        return np.array([next_u64(s) for _ in range(1000)], dtype=np.uint64)

    a, b = words(7, 1), words(7, 1)
    assert np.array_equal(a, b)
    assert not np.intersect1d(a, words(8, 1)).size
    assert not np.intersect1d(a, words(7, 2)).size


def test_noise_gaussian_moments_and_lag1_autocorrelation():
    """GIVEN 2e6 standard normal deviates of one seeded stream
    WHEN their mean, variance, skewness, excess kurtosis and lag-1 autocorrelation are estimated
    THEN each is within 5 standard errors of a white N(0, 1) sequence's (0, 1, 0, 0, 0), and the KS test
    against the normal law does not reject (p > 1e-4)."""
    n = 2_000_000
    x = np.empty(n)
    gauss_fill(new_noise_state(2024, 3), x)
    assert abs(x.mean()) < 5.0 / math.sqrt(n)
    assert abs(x.var() - 1.0) < 5.0 * math.sqrt(2.0 / n)
    assert abs(stats.skew(x)) < 5.0 * math.sqrt(6.0 / n)
    assert abs(stats.kurtosis(x)) < 5.0 * math.sqrt(24.0 / n)
    lag1 = float(np.dot(x[:-1] - x.mean(), x[1:] - x.mean()) / ((n - 1) * x.var()))
    assert abs(lag1) < 5.0 / math.sqrt(n)
    assert stats.kstest(x[:200_000], "norm").pvalue > 1e-4


def test_noise_uniform_moments_range_and_lag1():
    """GIVEN 1e6 uniform deviates of one stream
    WHEN their range, mean, variance and lag-1 autocorrelation are estimated
    THEN all lie in [0, 1) and the moments are within 5 standard errors of U(0, 1)'s (1/2, 1/12, 0)."""
    n = 1_000_000
    u = np.empty(n)
    uniform_fill(new_noise_state(5, 0), u)
    assert u.min() >= 0.0 and u.max() < 1.0
    assert abs(u.mean() - 0.5) < 5.0 * math.sqrt(1.0 / 12.0 / n)
    assert abs(u.var() - 1.0 / 12.0) < 5.0 * math.sqrt(1.0 / 180.0 / n)  # Var(U^2-ish): (1/80 - 1/144) = 1/180
    c = u - u.mean()
    assert abs(float(np.dot(c[:-1], c[1:]) / np.dot(c, c))) < 5.0 / math.sqrt(n)


def test_noise_streams_of_one_seed_are_uncorrelated():
    """GIVEN streams 1 and 2 of the same seed
    WHEN 1e6 normals are drawn from each
    THEN their correlation is within 5 standard errors (5 / sqrt(n)) of zero."""
    n = 1_000_000
    a, b = np.empty(n), np.empty(n)
    gauss_fill(new_noise_state(11, 1), a)
    gauss_fill(new_noise_state(11, 2), b)
    assert abs(np.corrcoef(a, b)[0, 1]) < 5.0 / math.sqrt(n)


@njit
def _interleaved(state, n):
    """Draw n normals while re-seeding and using numba's global np.random between the draws."""
    out = np.empty(n)
    for i in range(n):
        np.random.seed(i)
        np.random.random()
        out[i] = gauss(state)
    return out


def test_noise_ignores_numbas_global_random_state():
    """GIVEN a seeded stream, and numba's global np.random re-seeded and drawn from between our draws
    WHEN 100 normals are drawn
    THEN they are bit-identical to the same stream's draws without that interference."""
    clean = np.empty(100)
    gauss_fill_state = new_noise_state(3, 9)
    for i in range(100):
        clean[i] = gauss(gauss_fill_state)
    assert np.array_equal(_interleaved(new_noise_state(3, 9), 100), clean)


@pytest.mark.parametrize("bad", [-1, 2**63, 1.5, True])
def test_noise_rejects_bad_seeds(bad):
    """GIVEN a negative, too large, fractional or boolean seed WHEN a generator is made THEN ValueError."""
    with pytest.raises(ValueError):
        new_noise_state(bad, 0)


# -------------------------------------------------------------------------------------------------- IMU
@pytest.mark.parametrize("rate_hz", [1000.0, 250.0])
def test_imu_white_noise_has_the_configured_sigma(rate_hz):
    """GIVEN an IMU with the BMI088 densities and no bias, at rest and level, sampled at rate_hz
    WHEN 20 s of samples are taken
    THEN the gyro and accelerometer scatter around the truth (0 and +g on body z) with sigma =
    density * sqrt(rate) per axis, within 5 standard errors, and the means are the truth."""
    imu = ImuSpec(rate_hz=rate_hz, gyro_bias_walk_rad_s2_rthz=0.0, gyro_initial_bias_sigma_rad_s=0.0,
                  accel_bias_walk_m_s3_rthz=0.0, accel_initial_bias_sigma_m_s2=0.0)
    rec, _, _ = _run(_imu_only(imu), 1, bit=NEW_IMU, off=OUT_IMU, size=IO_SIZE, dt=1e-3, n=20_000)
    n = rec.shape[0]
    assert n == int(20.0 * rate_hz)
    gyro = rec[:, IO_GYRO:IO_GYRO + 3]
    accel = rec[:, IO_ACCEL:IO_ACCEL + 3] - np.array([0.0, 0.0, G])
    for data, sigma in ((gyro, imu.gyro_sigma_rad_s), (accel, imu.accel_sigma_m_s2)):
        assert np.all(np.abs(data.std(axis=0) / sigma - 1.0) < _tol_sigma(n))
        assert np.all(np.abs(data.mean(axis=0)) < 5.0 * sigma / math.sqrt(n))
    assert imu.gyro_sigma_rad_s == pytest.approx(0.014 * math.pi / 180.0 * math.sqrt(rate_hz))


def test_imu_samples_only_on_its_own_ticks():
    """GIVEN a 400 Hz IMU in a 1 kHz loop
    WHEN it runs 1 s
    THEN it delivers 400 samples whose time stamps are the first ticks at or after k / 400 s."""
    rec, rec_t, _ = _run(_imu_only(ImuSpec(rate_hz=400.0)), 1, bit=NEW_IMU, off=OUT_IMU, size=IO_SIZE,
                         dt=1e-3, n=1000)
    assert rec.shape[0] == 400
    expected = np.ceil(np.arange(400) / 400.0 * 1000.0 - 1e-6) / 1000.0
    assert np.allclose(rec_t, expected, atol=1e-12)
    assert np.array_equal(rec[:, IO_TIME], rec_t)


def test_imu_bias_random_walk_grows_as_sigma_rw_sqrt_t():
    """GIVEN 1500 seeded IMUs with only a bias random walk (no white noise, no turn-on bias) at 100 Hz
    WHEN each runs 8 s at rest
    THEN across the runs the gyro and accelerometer errors at t = 0.5, 2 and 8 s have variance sigma_rw^2 t
    per axis (within 5 standard errors of a variance estimated from 3 x 1500 values), so they grow as sqrt(t)."""
    imu = ImuSpec(rate_hz=100.0, gyro_noise_density_rad_s_rthz=0.0, gyro_initial_bias_sigma_rad_s=0.0,
                  accel_noise_density_m_s2_rthz=0.0, accel_initial_bias_sigma_m_s2=0.0)
    suite = _imu_only(imu)
    runs = 1500
    idx = {0.5: 50, 2.0: 200, 8.0: 800}
    err_g = {t: [] for t in idx}
    err_a = {t: [] for t in idx}
    for seed in range(runs):
        rec, rec_t, _ = _run(suite, seed, bit=NEW_IMU, off=OUT_IMU, size=IO_SIZE, dt=0.01, n=801)
        for t, k in idx.items():
            assert rec_t[k] == pytest.approx(t)
            err_g[t].append(rec[k, IO_GYRO:IO_GYRO + 3])
            err_a[t].append(rec[k, IO_ACCEL:IO_ACCEL + 3] - np.array([0.0, 0.0, G]))
    tol = 5.0 * math.sqrt(2.0 / (3 * runs))
    for t in idx:
        var_g = float(np.mean(np.square(err_g[t])))
        var_a = float(np.mean(np.square(err_a[t])))
        assert abs(var_g / (imu.gyro_bias_walk_rad_s2_rthz ** 2 * t) - 1.0) < tol
        assert abs(var_a / (imu.accel_bias_walk_m_s3_rthz ** 2 * t) - 1.0) < tol


def test_imu_turn_on_bias_is_drawn_with_the_configured_sigma():
    """GIVEN 3000 seeds of the default IMU
    WHEN each suite is built
    THEN the drawn turn-on biases scatter with the spec's sigma (gyro 0.5 deg/s, accel 20 mg) per axis."""
    imu = ImuSpec()
    gb, ab = [], []
    for seed in range(3000):
        a = _imu_only(imu).arrays(seed)
        gb.append(a.state[ST_IMU + IST_GYRO_BIAS:ST_IMU + IST_GYRO_BIAS + 3])
        ab.append(a.state[ST_IMU + IST_ACCEL_BIAS:ST_IMU + IST_ACCEL_BIAS + 3])
    n = 3 * 3000
    assert abs(np.std(gb) / imu.gyro_initial_bias_sigma_rad_s - 1.0) < _tol_sigma(n)
    assert abs(np.std(ab) / imu.accel_initial_bias_sigma_m_s2 - 1.0) < _tol_sigma(n)


def test_accelerometer_at_rest_reads_plus_g_on_body_z_and_rotates_with_the_attitude():
    """GIVEN a noise-free IMU and magnetometer, the vehicle at rest (zero acceleration), level and then tilted
    to ZXY angles (0.3, -0.2, 1.0) rad with body rates (0.1, -0.2, 0.3) rad/s
    WHEN one sample is taken
    THEN level: accel = (0, 0, +g); tilted: accel = R^T (0, 0, g) and mag = R^T field (R from scipy's
    quaternion, independently), gyro = the body rates; in free fall (a = -g e_z) the accelerometer reads 0."""
    mag = MagSpec(noise_gauss=(0.0, 0.0, 0.0))
    suite = SensorSuite(imu=QUIET_IMU, mag=mag, baro=None, gps=None)
    for euler, omega in (((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)), ((0.3, -0.2, 1.0), (0.1, -0.2, 0.3))):
        x = initial_state(position_m=(0.0, 0.0, 2.0), euler_zxy_rad=euler, omega_rad_s=omega)
        a = suite.arrays(0)
        mask = suite_step(a.spec, a.state, a.rng, a.out, a.rot, x, np.zeros(X_SIZE), 0.0, G)
        assert mask == NEW_IMU | NEW_MAG
        w, qx, qy, qz = x[X_QUAT:X_QUAT + 4]
        r = Rotation.from_quat([qx, qy, qz, w]).as_matrix()
        assert np.allclose(a.out[OUT_IMU + IO_ACCEL:OUT_IMU + IO_ACCEL + 3], r.T @ [0.0, 0.0, G], atol=1e-12)
        assert np.allclose(a.out[OUT_IMU + IO_GYRO:OUT_IMU + IO_GYRO + 3], omega, atol=1e-15)
        assert np.allclose(a.out[OUT_MAG + MO_FIELD:OUT_MAG + MO_FIELD + 3], r.T @ np.array(mag.field_gauss),
                           atol=1e-12)
        if euler == (0.0, 0.0, 0.0):
            assert np.array_equal(a.out[OUT_IMU + IO_ACCEL:OUT_IMU + IO_ACCEL + 3], [0.0, 0.0, G])
        free_fall = np.zeros(X_SIZE)
        free_fall[X_VEL + 2] = -G
        b = suite.arrays(0)
        suite_step(b.spec, b.state, b.rng, b.out, b.rot, x, free_fall, 0.0, G)
        assert np.allclose(b.out[OUT_IMU + IO_ACCEL:OUT_IMU + IO_ACCEL + 3], 0.0, atol=1e-12)


def test_accelerometer_at_rest_with_default_noise_averages_to_plus_g():
    """GIVEN the default (noisy, biased) IMU at rest and level
    WHEN 10 s of 1 kHz samples are averaged
    THEN the accelerometer's mean minus its drawn turn-on bias is (0, 0, +g) within 5 standard errors
    of the white noise plus the bias walk's spread over 10 s."""
    imu = ImuSpec()
    rec, _, a = _run(_imu_only(imu), 4, bit=NEW_IMU, off=OUT_IMU, size=IO_SIZE, dt=1e-3, n=10_000)
    bias0 = _imu_only(imu).arrays(4).state[ST_IMU + IST_ACCEL_BIAS:ST_IMU + IST_ACCEL_BIAS + 3]
    mean = rec[:, IO_ACCEL:IO_ACCEL + 3].mean(axis=0) - bias0
    spread = imu.accel_sigma_m_s2 / math.sqrt(rec.shape[0]) + imu.accel_bias_walk_m_s3_rthz * math.sqrt(10.0)
    assert np.all(np.abs(mean - [0.0, 0.0, G]) < 5.0 * spread)


# ---------------------------------------------------------------------------------- magnetometer, baro
def test_magnetometer_and_barometer_noise_and_rates():
    """GIVEN the default magnetometer (50 Hz, 2 mG) and a barometer with the SIH sigma 0.14 m and no walk
    (20 Hz), at rest and level at z = 1 m
    WHEN 200 s pass in a 1 kHz loop
    THEN there are 50 / 20 readings per second, the magnetometer scatters around the world field (level:
    body = world axes) with 2 mG per axis, the barometer around 1 m with 0.14 m (5 standard errors)."""
    mag, baro = MagSpec(), BaroSpec(bias_walk_m_rts=0.0)
    suite = SensorSuite(imu=None, mag=mag, baro=baro, gps=None)
    rec_m, _, _ = _run(suite, 2, bit=NEW_MAG, off=OUT_MAG, size=MO_SIZE, dt=1e-3, n=200_000)
    rec_b, _, _ = _run(suite, 2, bit=NEW_BARO, off=OUT_BARO, size=2, dt=1e-3, n=200_000)
    assert rec_m.shape[0] == 50 * 200 and rec_b.shape[0] == 20 * 200
    m_err = rec_m[:, MO_FIELD:MO_FIELD + 3] - np.array(mag.field_gauss)
    assert np.all(np.abs(m_err.std(axis=0) / 0.002 - 1.0) < _tol_sigma(rec_m.shape[0]))
    assert np.all(np.abs(m_err.mean(axis=0)) < 5.0 * 0.002 / math.sqrt(rec_m.shape[0]))
    b_err = rec_b[:, 1] - 1.0
    assert abs(b_err.std() / 0.14 - 1.0) < _tol_sigma(b_err.size)
    assert abs(b_err.mean()) < 5.0 * 0.14 / math.sqrt(b_err.size)


def test_barometer_bias_walk_spreads_as_sigma_rw_sqrt_t():
    """GIVEN 1000 seeded barometers with no white noise and a bias walk of 0.05 m/sqrt(s)
    WHEN each runs 30 s (20 Hz samples)
    THEN the altitude error at 30 s has variance 0.05^2 * 30 m^2 across the runs (5 standard errors)."""
    baro = BaroSpec(noise_m=0.0, bias_walk_m_rts=0.05)
    suite = SensorSuite(imu=None, mag=None, baro=baro, gps=None)
    ends = []
    for seed in range(1000):
        rec, rec_t, _ = _run(suite, seed, bit=NEW_BARO, off=OUT_BARO, size=2, dt=0.05, n=601)
        assert rec_t[-1] == pytest.approx(30.0)
        ends.append(rec[-1, 1] - 1.0)
    var = float(np.mean(np.square(ends)))
    assert abs(var / (0.05**2 * 30.0) - 1.0) < 5.0 * math.sqrt(2.0 / 1000)


# ------------------------------------------------------------------------------------------------- GPS
def test_gps_rate_latency_and_no_fix_before_fix_after_s():
    """GIVEN a noise-free 10 Hz GPS with 110 ms latency and its fix at 3 s, on a truth ramp
    x = (2 t, -t, 1 + 0.5 t) m in a 1 kHz loop
    WHEN 20 s pass
    THEN readings arrive every 0.1 s (10 Hz); each reading's position is the truth at its stamped
    measurement time, and it arrives 110 ms (within one 1 ms tick) after that time; readings measured
    before 3 s carry fix type 1 (no fix), no position, 0 satellites, and none delivered before 3 s has a fix;
    every later one has a 3D fix, 10 satellites and eph 0.9 m."""
    gps = GpsSpec(position_sigma_h_m=0.0, position_sigma_v_m=0.0, velocity_sigma_h_m_s=0.0,
                  velocity_sigma_v_m_s=0.0)
    suite = SensorSuite(imu=None, mag=None, baro=None, gps=gps)
    vel = np.array([2.0, -1.0, 0.5])
    rec, rec_t, _ = _run(suite, 3, bit=NEW_GPS, off=OUT_GPS, size=GO_SIZE, dt=1e-3, n=20_000, vel=vel)
    assert rec.shape[0] == 199  # measurements at 0, 0.1, ..., 19.8 s delivered by 19.999 s; 19.9 s still pending
    assert np.allclose(np.diff(rec_t), 0.1, atol=1.0001e-3)
    assert np.mean(np.diff(rec_t)) == pytest.approx(0.1, abs=1e-5)
    t_meas = rec[:, GO_TIME]
    delay = rec_t - t_meas
    assert np.all(delay >= gps.latency_s - 1e-9) and np.all(delay < gps.latency_s + 1e-3)
    fixed = rec[:, GO_FIX_TYPE] == GPS_FIX_TYPE_3D_FIX
    assert np.array_equal(fixed, t_meas >= gps.fix_after_s - 1e-9)
    assert not np.any(fixed & (rec_t < gps.fix_after_s))
    assert np.all(rec[~fixed, GO_FIX_TYPE] == GPS_FIX_TYPE_NO_FIX)
    assert np.all(np.isnan(rec[~fixed, GO_POS:GO_POS + 6])) and np.all(rec[~fixed, GO_SATELLITES] == 0)
    assert np.all(rec[fixed, GO_SATELLITES] == 10) and np.all(rec[fixed, GO_H_ACC_M] == 0.9)
    truth = np.array([0.0, 0.0, 1.0]) + np.outer(t_meas[fixed], vel)
    assert np.allclose(rec[fixed, GO_POS:GO_POS + 3], truth, atol=1e-9)
    assert np.allclose(rec[fixed, GO_VEL:GO_VEL + 3], vel, atol=1e-12)
    # the truth ramp alone measures the delay: position -> the time it was true -> delivery minus that
    t_from_pos = rec[fixed, GO_POS] / vel[0]
    assert np.allclose(rec_t[fixed] - t_from_pos, gps.latency_s, atol=1e-3 + 1e-9)


def test_gps_latency_follows_the_spec():
    """GIVEN a noise-free 5 Hz GPS with 350 ms latency and its fix at 0 s in a 1 kHz loop on a ramp
    WHEN 10 s pass
    THEN every reading arrives 350 ms (to one tick) after the time its position was true, 5 per second."""
    gps = GpsSpec(rate_hz=5.0, latency_s=0.35, fix_after_s=0.0, position_sigma_h_m=0.0, position_sigma_v_m=0.0,
                  velocity_sigma_h_m_s=0.0, velocity_sigma_v_m_s=0.0)
    vel = np.array([1.0, 0.0, 0.0])
    rec, rec_t, _ = _run(SensorSuite(imu=None, mag=None, baro=None, gps=gps), 3, bit=NEW_GPS, off=OUT_GPS,
                         size=GO_SIZE, dt=1e-3, n=10_000, vel=vel)
    assert rec.shape[0] == 49
    delay = rec_t - rec[:, GO_POS] / vel[0]
    assert np.all(delay > 0.35 - 1e-9) and np.all(delay < 0.351)


def test_gps_noise_has_the_configured_horizontal_and_vertical_sigmas():
    """GIVEN the default GPS (SIH sigmas: position 0.2 m horizontal, 0.5 m vertical; velocity 0.07 / 0.16 m/s)
    at rest, ticked at its own 10 Hz period
    WHEN 20000 fixed readings are collected
    THEN the errors have those sigmas per axis (5 standard errors) and zero mean."""
    gps = GpsSpec()
    rec, _, _ = _run(SensorSuite(imu=None, mag=None, baro=None, gps=gps), 5, bit=NEW_GPS, off=OUT_GPS,
                     size=GO_SIZE, dt=0.01, n=200_500)
    rec = rec[rec[:, GO_FIX_TYPE] == GPS_FIX_TYPE_3D_FIX]
    n = rec.shape[0]
    assert n > 19_900
    pos_err = rec[:, GO_POS:GO_POS + 3] - [0.0, 0.0, 1.0]
    vel_err = rec[:, GO_VEL:GO_VEL + 3]
    for err, sig in ((pos_err, [0.2, 0.2, 0.5]), (vel_err, [0.07, 0.07, 0.16])):
        assert np.all(np.abs(err.std(axis=0) / sig - 1.0) < _tol_sigma(n))
        assert np.all(np.abs(err.mean(axis=0)) < 5.0 * np.array(sig) / math.sqrt(n))


# --------------------------------------------------------------------------------------- motion capture
def test_mocap_rate_delay_and_noise():
    """GIVEN the default motion capture (200 Hz, 7 ms delay, 1 mm, 3 mrad) on a ramp x = (0.5 t, 0, 1) m,
    tilted and yawed, in a 1 kHz loop
    WHEN 60 s pass
    THEN frames arrive at 200 Hz, 7 ms after their measurement time; position errors against the truth at
    that time have 1 mm per axis and the attitude error rotation vector 3 mrad per axis (5 standard errors)."""
    mocap = MocapSpec()
    x0 = initial_state(position_m=(0.0, 0.0, 1.0), euler_zxy_rad=(0.2, -0.1, 2.5))
    vel = np.array([0.5, 0.0, 0.0])
    rec, rec_t, _ = _run(SensorSuite.lab(), 6, bit=NEW_MOCAP, off=OUT_MOCAP, size=CO_SIZE, dt=1e-3, n=60_000,
                         x0=x0, vel=vel)
    n = rec.shape[0]
    assert n == 200 * 60 - 1  # the last frame (59.995 s) is still in flight at 59.999 s
    assert np.allclose(rec_t - rec[:, CO_TIME], mocap.delay_s, atol=1e-9)
    assert np.allclose(np.diff(rec[:, CO_TIME]), 0.005, atol=1e-9)
    pos_err = rec[:, CO_POS:CO_POS + 3] - (x0[X_POS:X_POS + 3] + np.outer(rec[:, CO_TIME], vel))
    assert np.all(np.abs(pos_err.std(axis=0) / mocap.position_sigma_m - 1.0) < _tol_sigma(n))
    q = rec[:, CO_QUAT:CO_QUAT + 4]
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12) and np.all(q[:, 0] >= 0.0)
    w, qx, qy, qz = x0[X_QUAT:X_QUAT + 4]
    truth = Rotation.from_quat([qx, qy, qz, w])
    err = (truth.inv() * Rotation.from_quat(q[:, [1, 2, 3, 0]])).as_rotvec()  # body-frame error
    assert np.all(np.abs(err.std(axis=0) / mocap.attitude_sigma_rad - 1.0) < _tol_sigma(n))
    assert np.all(np.abs(err.mean(axis=0)) < 5.0 * mocap.attitude_sigma_rad / math.sqrt(n))


# -------------------------------------------------------------------------------------------- seeding
def _flight(seed: int, vehicle: int = 0, suite: SensorSuite | None = None) -> np.ndarray:
    """Every output of a field suite (+ mocap) over 5 s of a tilted ramp, one row per tick."""
    suite = suite or SensorSuite(mocap=MocapSpec())
    a = suite.arrays(seed, vehicle=vehicle)
    x = initial_state(position_m=(0.0, 0.0, 1.0), euler_zxy_rad=(0.1, 0.2, 0.3), omega_rad_s=(0.1, 0.0, -0.1))
    dx = np.zeros(X_SIZE)
    dx[X_VEL] = 0.3
    rows = []
    for k in range(5000):
        t = k * 1e-3
        x[X_POS] = 0.2 * t
        suite_step(a.spec, a.state, a.rng, a.out, a.rot, x, dx, t, G)
        rows.append(a.out.copy())
    return np.array(rows)


def test_same_seed_gives_identical_readings_other_seed_or_vehicle_different():
    """GIVEN two suites built with seed 12, one with seed 13 and one as vehicle 1 of seed 12
    WHEN each flies the same 5 s
    THEN the two seed-12 runs give bit-identical readings (NaN where no reading yet) and the others differ
    in every sensor."""
    a, b = _flight(12), _flight(12)
    assert np.array_equal(a, b, equal_nan=True)
    for other in (_flight(13), _flight(12, vehicle=1)):
        assert not np.array_equal(a, other, equal_nan=True)
        for off, size in ((OUT_IMU, IO_SIZE), (OUT_MAG, MO_SIZE), (OUT_BARO, 2), (OUT_GPS, GO_SIZE),
                          (OUT_MOCAP, CO_SIZE)):
            last = np.s_[-1, off + 1:off + size]
            assert not np.array_equal(a[last], other[last], equal_nan=True)


def test_one_sensors_noise_does_not_depend_on_the_others():
    """GIVEN seed 12 with the full suite and with only the IMU
    WHEN both fly the same 5 s
    THEN the IMU readings are bit-identical (each sensor draws from its own stream)."""
    full = _flight(12)
    alone = _flight(12, suite=_imu_only(ImuSpec()))
    assert np.array_equal(full[:, OUT_IMU:OUT_IMU + IO_SIZE], alone[:, OUT_IMU:OUT_IMU + IO_SIZE])


# ------------------------------------------------------------------------------------------ validation
@pytest.mark.parametrize("make", [
    lambda: ImuSpec(rate_hz=0.0),
    lambda: ImuSpec(gyro_noise_density_rad_s_rthz=-1e-4),
    lambda: ImuSpec(accel_offset_m_s2=(0.0, math.nan, 0.0)),
    lambda: MagSpec(noise_gauss=(0.1, 0.1)),
    lambda: BaroSpec(noise_m=math.inf),
    lambda: GpsSpec(latency_s=2.0),
    lambda: MocapSpec(rate_hz=-100.0),
])
def test_specs_reject_invalid_figures(make):
    """GIVEN a zero rate, a negative sigma, a NaN offset, a 2-component vector, an infinite sigma, a latency
    the ring cannot hold, or a negative rate WHEN the spec is made THEN ValueError."""
    with pytest.raises(ValueError):
        make()


def test_specs_accept_signed_offsets_and_the_field_profiles_sensors():
    """GIVEN negative constant offsets and the field / lab suites WHEN built THEN they pack, with the absent
    sensors' blocks all zero (disabled)."""
    ImuSpec(gyro_offset_rad_s=(-0.01, 0.0, 0.02))
    MagSpec(offset_gauss=(-0.05, 0.0, 0.0))
    BaroSpec(offset_m=-3.0)
    lab = SensorSuite.lab().arrays(0)
    x = initial_state(position_m=(0.0, 0.0, 1.0))
    masks = {suite_step(lab.spec, lab.state, lab.rng, lab.out, lab.rot, x, np.zeros(X_SIZE), k * 1e-3, G)
             for k in range(100)}
    assert all(m & (NEW_GPS | NEW_BARO | NEW_MAG) == 0 for m in masks)
    assert any(m & NEW_MOCAP for m in masks)
