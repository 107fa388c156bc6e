"""Vehicle profiles (`--profile seed|lab|field`): how much of the realistic vehicle is on, in one table.

- `seed`: the thesis's model exactly: instant actuators with the seed's box limits, the exact state fed to the
  controller, the plant equal to the controller's nominal model. `flightstack compare` prints Table 4.3 unchanged.
- `lab`: an indoor motion-capture lab: four rotors with a 30 ms thrust lag (sitl.airframe, sitl.rotors), an IMU
  and a motion-capture pose (sitl.sensors) fused by the EKF (flightstack.estimation), the plant's mass and
  inertia off the nominal model by up to 20 % / 30 % (drawn per seed), no turbulence.
- `field`: outdoors: rotors with PX4 SIH's 50 ms lag, IMU + magnetometer + barometer + GPS fused by the EKF,
  light Dryden turbulence (sitl.turbulence), the same model error as `lab`.

Every figure of a profile lives here or in the spec it names (each spec's defaults carry their sources). A case
is a profile and a seed: `draw_case(profile, seed)` gives the plant and every noise seed, the same whatever else
runs; the same seed gives the same flight bit for bit.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from flightstack.estimation import EkfSpec
from sitl.airframe import Airframe
from sitl.params import QuadrotorParams
from sitl.sensors import ImuSpec, SensorSuite
from sitl.turbulence import TurbulenceSpec

#: What the controllers read (Profile.sensing): the exact state, or the EKF's estimate from these sensors.
SENSING_TRUTH = "truth"
SENSING_MOCAP = "mocap"
SENSING_GPS = "gps"
#: The accelerometer's turn-on bias after PX4's accelerometer calibration, 1 sigma, m/s^2: 5 mg, the BMI088's
#: zero-g offset temperature drift (0.2 mg/K, data sheet BST-BMI088-DS001) over +-25 K from the calibration. The
#: sensor model's default (20 mg) is the uncalibrated part's offset; at rest a bias is a tilt no filter can see.
CALIBRATED_ACCEL_BIAS_SIGMA_M_S2 = 5e-3 * 9.80665


def _calibrated(sensors: SensorSuite) -> SensorSuite:
    """The suite with its accelerometer calibrated (CALIBRATED_ACCEL_BIAS_SIGMA_M_S2)."""
    imu = dataclasses.replace(sensors.imu or ImuSpec(), accel_initial_bias_sigma_m_s2=CALIBRATED_ACCEL_BIAS_SIGMA_M_S2)
    return dataclasses.replace(sensors, imu=imu)


#: The EKF's magnetometer noise is at least this, gauss (the sensor's 2 mG floor leaves out motor interference).
MAG_NOISE_FLOOR_GAUSS = 0.005


@dataclass(frozen=True)
class Profile:
    """One vehicle profile: actuators, sensors and estimator, disturbances, model error (see the module doc)."""

    name: str
    title: str
    #: Rotors behind the mixer; None: the seed's instant actuators with independent box limits.
    airframe: Airframe | None
    #: SENSING_TRUTH (perfect state, no estimator), SENSING_MOCAP or SENSING_GPS.
    sensing: str
    sensors: SensorSuite | None
    ekf: EkfSpec | None
    #: Dryden intensity: none, light, moderate, severe.
    turbulence: str
    #: The plant's mass / inertia is the nominal times a scale drawn uniformly in [1 - x, 1 + x] per seed.
    mass_error: float
    inertia_error: float
    #: Sim seconds the vehicle stands still at the start point before the flight (the estimator aligns, the GPS
    #: gets its fix, as on the ground before a take-off); 0 without an estimator.
    preflight_s: float

    @property
    def realistic(self) -> bool:
        """False for the seed's ideal model (flown by the seed's loop, bit for bit)."""
        return self.airframe is not None or self.sensing != SENSING_TRUTH

    def with_gps_fix_after(self, seconds: float) -> Profile:
        """This profile with its GPS receiver's first fix at `seconds` of sim time (the vehicle's SIM_GPS_FIX_T)."""
        if self.sensors is None or self.sensors.gps is None:
            return self
        gps = dataclasses.replace(self.sensors.gps, fix_after_s=float(seconds))
        return dataclasses.replace(self, sensors=dataclasses.replace(self.sensors, gps=gps))


def _ekf_for(sensors: SensorSuite, base: EkfSpec) -> EkfSpec:
    """The EKF tuned to the sensors it reads, as one tunes EKF2 to a vehicle's sensors: its process noise from the
    IMU's densities, its initial accelerometer-bias uncertainty from the IMU's turn-on bias (calibrated), and its
    measurement noises from each sensor's figures (the rest from base). The magnetometer's is floored at
    MAG_NOISE_FLOOR_GAUSS for what a real compass adds (motor currents, soft iron).

    The accelerometer bias matters for the attitude: at rest, and in flight while the yaw does not turn, a
    horizontal bias b is indistinguishable from a tilt b / g, and with the heading fusion's tilt coupling (the
    field's 63.5 deg inclination) that error mode is a rotation about the field vector, which no magnetometer
    sees. EKF2's EKF2_ABIAS_INIT (0.2 m/s^2, an uncalibrated part) leaves it ~2.6 deg wide (0.2 / (g sin 26.5 deg));
    the calibrated part's 5 mg leaves ~0.6 deg (see the README's profile table)."""
    imu = sensors.imu or ImuSpec()
    values = dict(gyro_noise_density_rad_s_rt_hz=imu.gyro_noise_density_rad_s_rthz,
                  accel_noise_density_m_s2_rt_hz=imu.accel_noise_density_m_s2_rthz,
                  gyro_bias_walk_rad_s2_rt_hz=imu.gyro_bias_walk_rad_s2_rthz,
                  accel_bias_walk_m_s3_rt_hz=imu.accel_bias_walk_m_s3_rthz,
                  init_accel_bias_std_m_s2=imu.accel_initial_bias_sigma_m_s2)
    if sensors.gps is not None:
        values.update(gps_pos_h_noise_m=sensors.gps.position_sigma_h_m,
                      gps_pos_v_noise_m=sensors.gps.position_sigma_v_m,
                      gps_vel_h_noise_m_s=sensors.gps.velocity_sigma_h_m_s,
                      gps_vel_v_noise_m_s=sensors.gps.velocity_sigma_v_m_s)
    if sensors.baro is not None:
        values.update(baro_noise_m=sensors.baro.noise_m)
    if sensors.mag is not None:
        values.update(mag_noise_gauss=max(MAG_NOISE_FLOOR_GAUSS, *sensors.mag.noise_gauss))
    if sensors.mocap is not None:
        values.update(mocap_pos_noise_m=sensors.mocap.position_sigma_m,
                      mocap_att_noise_rad=sensors.mocap.attitude_sigma_rad)
    return dataclasses.replace(base, **values)


def _lab() -> Profile:
    sensors = _calibrated(SensorSuite.lab())
    return Profile(
        name="lab", title="indoor motion-capture lab", airframe=Airframe(time_constant_s=0.03),
        sensing=SENSING_MOCAP, sensors=sensors, ekf=_ekf_for(sensors, EkfSpec.lab()), turbulence="none",
        mass_error=0.2, inertia_error=0.3, preflight_s=2.0)


def _field() -> Profile:
    sensors = _calibrated(SensorSuite.field())
    ekf = _ekf_for(sensors, EkfSpec.field())
    gps = sensors.gps
    return Profile(
        name="field", title="outdoors (GPS, barometer, magnetometer)", airframe=Airframe(),  # SIH_T_TAU 50 ms
        sensing=SENSING_GPS, sensors=sensors, ekf=ekf, turbulence="light", mass_error=0.2, inertia_error=0.3,
        preflight_s=max(10.0, (gps.fix_after_s if gps is not None else 0.0) + 5.0))


SEED = Profile(name="seed", title="the seed thesis's ideal model", airframe=None, sensing=SENSING_TRUTH,
               sensors=None, ekf=None, turbulence="none", mass_error=0.0, inertia_error=0.0, preflight_s=0.0)

#: Every profile by name; `seed` is the default everywhere.
PROFILES: dict[str, Profile] = {p.name: p for p in (SEED, _lab(), _field())}


def profile(name: str) -> Profile:
    """The profile called name; ValueError naming the choices otherwise."""
    if name not in PROFILES:
        raise ValueError(f"unknown profile {name!r} (choose from {', '.join(PROFILES)})")
    return PROFILES[name]


@dataclass(frozen=True)
class Case:
    """One seeded case of a profile: the plant the rotors push and the seed of every noise source."""

    profile: Profile
    seed: int
    mass_scale: float
    inertia_scale: float
    plant: QuadrotorParams  # what the rotors push
    nominal: QuadrotorParams  # the controllers' model of it

    @property
    def sensor_seed(self) -> int:
        """Seed of the sensor noise streams (sitl.sensors.SensorSuite.arrays)."""
        return self.seed

    @property
    def turbulence(self) -> TurbulenceSpec:
        """The case's turbulence, seeded by the case."""
        return TurbulenceSpec(intensity=self.profile.turbulence, seed=self.seed)


def draw_case(prof: Profile, seed: int, nominal: QuadrotorParams | None = None, mass_scale: float = 1.0,
              inertia_scale: float = 1.0) -> Case:
    """Case `seed` of a profile: the plant's mass and inertia scales drawn from the profile's model error with a
    generator of this seed alone (case k is the same whatever else is flown), times the given scales
    (`--plant-mass-scale`, `--plant-inertia-scale`)."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= int(seed) < 2**63:
        raise ValueError(f"a case seed must be an integer in 0 .. 2^63 - 1, got {seed!r}")
    nominal = nominal or QuadrotorParams()
    rng = np.random.default_rng([int(seed), 0x11])  # stream 0x11: the plant draw (sensors use sitl.noise)
    mass_scale *= 1.0 + prof.mass_error * float(rng.uniform(-1.0, 1.0))
    inertia_scale *= 1.0 + prof.inertia_error * float(rng.uniform(-1.0, 1.0))
    plant = nominal if mass_scale == inertia_scale == 1.0 else scaled_plant(nominal, mass_scale, inertia_scale)
    return Case(profile=prof, seed=int(seed), mass_scale=mass_scale, inertia_scale=inertia_scale, plant=plant,
                nominal=nominal)


def scaled_plant(nominal: QuadrotorParams, mass_scale: float = 1.0, inertia_scale: float = 1.0) -> QuadrotorParams:
    """The nominal plant with its mass and inertia scaled (`--plant-mass-scale`, `--plant-inertia-scale`)."""
    if not (0.1 <= mass_scale <= 10.0 and 0.1 <= inertia_scale <= 10.0):
        raise ValueError("plant scales must be between 0.1 and 10")
    inertia = tuple(tuple(v * inertia_scale for v in row) for row in nominal.inertia_kg_m2)
    return dataclasses.replace(nominal, mass_kg=nominal.mass_kg * mass_scale, inertia_kg_m2=inertia)


__all__ = ["PROFILES", "SEED", "SENSING_GPS", "SENSING_MOCAP", "SENSING_TRUTH", "Case", "Profile", "draw_case",
           "profile", "scaled_plant"]
