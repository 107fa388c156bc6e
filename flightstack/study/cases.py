"""The cases of a study: case k drawn from (profile, study seed S, k) alone, and `fly`, which flies one.

Case k uses its own generator, `numpy.random.default_rng([S, k, CASE_STREAM])`, and draws every quantity of the
table below in a fixed order whether it is used or not, so case k is the same whatever the number of cases, the
worker count, the scheduler or the order the cases are flown in. A case is a flat `CaseDescription` (numbers and
strings only: a JSON object, a Parquet row) and `fly` rebuilds the plant, the wind, the turbulence and the helix
from it alone: a pure function of the description, the controller and the gains.

The distribution, one row per drawn quantity (U = uniform):

| quantity | distribution | unit | notes |
|---|---|---|---|
| wind kind | none / step / constant, 1/3 each | - | `sitl.wind.WindField` |
| wind horizontal speed | U(0, 8) | m/s | the seed's step is 7.07 m/s horizontal |
| wind azimuth | U(0, 360) | deg | direction the wind blows towards, counter-clockwise from +x |
| wind vertical | U(-1, 1) | m/s | z up |
| wind step time | U(0.2, 0.7) x flight duration | s | step kind only (constant: from t = 0) |
| turbulence | none / light / moderate, 1/3 each | - | Dryden (`sitl.turbulence`); profiles with turbulence (field) |
| plant mass scale | U(1 - e_m, 1 + e_m) | - | e_m = the profile's mass_error (lab, field 0.2; seed 0) |
| plant inertia scale | U(1 - e_J, 1 + e_J) | - | e_J = the profile's inertia_error (lab, field 0.3; seed 0) |
| sensor seed | U{0 .. 2^62 - 1} | - | sensor noise, turbulence and initial estimate streams |
| trajectory | default (p = 0.25) or varied parameters | - | `flightstack.reference.helix`, `.lemniscate` |
| helix radius | U(1, 3) | m | varied; default 2 (a figure eight's half-width A) |
| helix period | U(15, 30) | s | varied; default 20 (one turn, one figure eight) |
| helix climb | U(0, 0.2) | m/s | varied; default 0.1 |
| rotor lag scale | U(0.7, 1.3) | - | x the profile's rotor time constant (lab 30, field 50 ms); seed: 0 s |
| drag scale | U(0.5, 1.5) | - | x the plant's 0.05 N s/m (the controllers' model keeps it); seed: 1 |
| shape | the study's `--trajectories`, equally likely | - | helix (default), lemniscate (figure eight) |

A run has diverged when the loop stopped it (non-finite, out of its envelope, crashed) or when it meets a row of
DIVERGENCE_CRITERIA (a saturated run can "complete" tens of metres off the reference); `diverged_at_s` is the first
time it did, `divergence` the reason.

| criterion | bound | reason |
|---|---|---|
| position error to the truth, any axis | > 5 m | no goal allows more than 1 m; that far off the run has lost |
|  |  | the reference, and only the loop's 100 m envelope would stop it |

The flight lasts the study's duration (default the helix's 50 s); the speed ramp is the helix's 5 s, or half the
duration for a shorter flight.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np

from flightstack.reference.helix import Helix
from flightstack.reference.lemniscate import Lemniscate
from sitl.wind import WindField

#: Version of the draw and of the row's columns: a study written by another version is another study.
CASE_FORMAT = 2
#: The case generator's third seed word (other streams of the same (S, k) stay free for later draws).
CASE_STREAM = 0x5701
#: Wind kinds, equally likely.
WIND_KINDS = ("none", "step", "constant")
#: Turbulence intensities of a profile with turbulence, equally likely.
TURBULENCE_INTENSITIES = ("none", "light", "moderate")
#: Probability that a case flies the default helix unchanged.
DEFAULT_HELIX_PROBABILITY = 0.25
#: Trajectory shapes a study may fly (`--trajectories`); a row's `trajectory` is the shape, "-varied" when its
#: parameters were drawn.
SHAPES = ("helix", "lemniscate")
DEFAULT_SHAPES = ("helix",)
VARIED_SUFFIX = "-varied"
#: Uniform bounds (low, high) of the drawn quantities, with their unit in the name (see the module's table).
BOUNDS: dict[str, tuple[float, float]] = {
    "wind_speed_m_s": (0.0, 8.0),
    "wind_azimuth_deg": (0.0, 360.0),
    "wind_vertical_m_s": (-1.0, 1.0),
    "wind_step_fraction": (0.2, 0.7),
    "helix_radius_m": (1.0, 3.0),
    "helix_period_s": (15.0, 30.0),
    "helix_climb_m_s": (0.0, 0.2),
    # a motor's thrust time constant varies with its ESC, propeller and battery: +-30 % about the profile's figure
    "rotor_lag_scale": (0.7, 1.3),
    # the drag coefficient is the least known figure of the plant (no thesis value; ours is a chosen 0.05 N s/m)
    "drag_scale": (0.5, 1.5),
}
#: A run that completes this far off the reference (any axis, m) has diverged (see the module's table).
DIVERGED_ERROR_M = 5.0
#: The divergence reasons of a row's `divergence` column ("" when it did not diverge): the loop's, or the error's.
DIVERGED_BY_ERROR = "error"
#: Sensor seeds are drawn in 0 .. SENSOR_SEED_LIMIT - 1 (profiles.draw_case accepts up to 2^63 - 1).
SENSOR_SEED_LIMIT = 2**62
#: A study's flight duration may be as short as this, s (tests), and at most the default helix's.
MIN_DURATION_S = 1.0
MAX_DURATION_S = 600.0


@dataclass(frozen=True)
class CaseDescription:
    """Case `case` of a study: everything a flight depends on besides the controller and its gains (units in the
    names; wind in the z-up world)."""

    case: int
    profile: str
    study_seed: int
    sensor_seed: int
    wind_kind: str
    wind_speed_m_s: float
    wind_azimuth_deg: float
    wind_vertical_m_s: float
    wind_step_s: float
    turbulence: str
    mass_scale: float
    inertia_scale: float
    rotor_lag_s: float
    drag_scale: float
    trajectory: str
    helix_radius_m: float
    helix_period_s: float
    helix_climb_m_s: float
    helix_z0_m: float
    duration_s: float
    ramp_s: float

    def as_dict(self) -> dict:
        """The description as a flat JSON-ready dictionary (one Parquet row's case columns)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: dict) -> CaseDescription:
        """The description of a dictionary as_dict wrote (extra keys, such as a row's results, are ignored)."""
        names = [f.name for f in dataclasses.fields(cls)]
        missing = [n for n in names if n not in values]
        if missing:
            raise ValueError(f"a case description needs {', '.join(missing)}")
        return cls(**{n: values[n] for n in names})

    def wind_velocity_m_s(self) -> tuple[float, float, float]:
        """The wind's velocity once it blows, world z-up, m/s."""
        az = math.radians(self.wind_azimuth_deg)
        return (self.wind_speed_m_s * math.cos(az), self.wind_speed_m_s * math.sin(az), self.wind_vertical_m_s)

    def wind(self) -> WindField:
        """The case's wind field."""
        if self.wind_kind == "none":
            return WindField.none()
        if self.wind_kind == "constant":
            return WindField.constant(self.wind_velocity_m_s())
        if self.wind_kind == "step":
            return WindField.step(self.wind_velocity_m_s(), self.wind_step_s)
        raise ValueError(f"unknown wind kind {self.wind_kind!r} (choose from {', '.join(WIND_KINDS)})")

    def wind_step_time_s(self) -> float | None:
        """When the wind changed (the settling reference of the figures), s; None without a step."""
        return self.wind_step_s if self.wind_kind == "step" else None

    def reference(self) -> Helix | Lemniscate:
        """The case's reference trajectory (a helix, or a figure eight whose half-width is helix_radius_m)."""
        if self.trajectory.removesuffix(VARIED_SUFFIX) == "lemniscate":
            return Lemniscate(half_width_m=self.helix_radius_m, period_s=self.helix_period_s,
                              climb_m_s=self.helix_climb_m_s, z0_m=self.helix_z0_m, duration_s=self.duration_s,
                              ramp_s=self.ramp_s)
        return Helix(radius_m=self.helix_radius_m, period_s=self.helix_period_s, climb_m_s=self.helix_climb_m_s,
                     z0_m=self.helix_z0_m, duration_s=self.duration_s, ramp_s=self.ramp_s)

    def sim_case(self):
        """The flightstack.profiles.Case it flies: the profile (with the case's turbulence), plant and seeds."""
        from flightstack.profiles import Case, profile, scaled_plant
        from sitl.params import QuadrotorParams

        prof = profile(self.profile)
        if self.turbulence != prof.turbulence:
            prof = dataclasses.replace(prof, turbulence=self.turbulence)
        if prof.airframe is not None and self.rotor_lag_s != prof.airframe.time_constant_s:
            prof = dataclasses.replace(prof, airframe=prof.airframe.with_time_constant(self.rotor_lag_s))
        nominal = QuadrotorParams()
        plant = (nominal if self.mass_scale == self.inertia_scale == 1.0
                 else scaled_plant(nominal, self.mass_scale, self.inertia_scale))
        if self.drag_scale != 1.0:
            plant = dataclasses.replace(plant, drag_n_s_per_m=plant.drag_n_s_per_m * self.drag_scale)
        return Case(profile=prof, seed=self.sensor_seed, mass_scale=self.mass_scale,
                    inertia_scale=self.inertia_scale, plant=plant, nominal=nominal)


def check_duration(duration_s: float) -> float:
    """The study's flight duration, s, if it is one (MIN_DURATION_S .. MAX_DURATION_S); ValueError otherwise."""
    if not (isinstance(duration_s, (int, float)) and math.isfinite(duration_s)
            and MIN_DURATION_S <= duration_s <= MAX_DURATION_S):
        raise ValueError(f"the flight duration must be between {MIN_DURATION_S:g} and {MAX_DURATION_S:g} s")
    return float(duration_s)


def _uniform(rng: np.random.Generator, name: str) -> float:
    low, high = BOUNDS[name]
    return float(rng.uniform(low, high))


def check_shapes(shapes: tuple[str, ...]) -> tuple[str, ...]:
    """A study's trajectory shapes if they are known and none repeats; ValueError otherwise."""
    if not shapes or len(set(shapes)) != len(shapes) or any(s not in SHAPES for s in shapes):
        raise ValueError(f"--trajectories takes a comma-separated subset of {','.join(SHAPES)}, each once")
    return tuple(shapes)


def draw_case(profile_name: str, study_seed: int, k: int, duration_s: float | None = None,
              shapes: tuple[str, ...] = DEFAULT_SHAPES) -> CaseDescription:
    """Case k of study seed S on a profile (the module's table), from `default_rng([S, k, CASE_STREAM])` alone;
    duration_s is the flight's length, s (default the helix's), shapes the trajectories it picks among."""
    from flightstack.profiles import profile

    prof = profile(profile_name)
    for name, value in (("study seed", study_seed), ("case index", k)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 <= int(value) < 2**63:
            raise ValueError(f"the {name} must be an integer in 0 .. 2^63 - 1, got {value!r}")
    default = Helix()
    duration = check_duration(default.duration_s if duration_s is None else duration_s)
    rng = np.random.default_rng([int(study_seed), int(k), CASE_STREAM])
    # every draw happens, in this order, whatever is used: the stream never depends on an earlier outcome
    wind_kind = WIND_KINDS[int(rng.integers(len(WIND_KINDS)))]
    speed = _uniform(rng, "wind_speed_m_s")
    azimuth = _uniform(rng, "wind_azimuth_deg")
    vertical = _uniform(rng, "wind_vertical_m_s")
    step_fraction = _uniform(rng, "wind_step_fraction")
    turbulence = TURBULENCE_INTENSITIES[int(rng.integers(len(TURBULENCE_INTENSITIES)))]
    mass_u = float(rng.uniform(-1.0, 1.0))
    inertia_u = float(rng.uniform(-1.0, 1.0))
    sensor_seed = int(rng.integers(SENSOR_SEED_LIMIT))
    varied = bool(rng.uniform() >= DEFAULT_HELIX_PROBABILITY)
    radius = _uniform(rng, "helix_radius_m")
    period = _uniform(rng, "helix_period_s")
    climb = _uniform(rng, "helix_climb_m_s")
    lag_scale = _uniform(rng, "rotor_lag_scale")
    drag_scale = _uniform(rng, "drag_scale")
    shapes = check_shapes(tuple(shapes))
    shape = shapes[min(int(rng.uniform() * len(shapes)), len(shapes) - 1)]
    calm = wind_kind == "none"
    lagged = prof.airframe is not None
    return CaseDescription(
        case=int(k), profile=prof.name, study_seed=int(study_seed), sensor_seed=sensor_seed, wind_kind=wind_kind,
        wind_speed_m_s=0.0 if calm else speed, wind_azimuth_deg=0.0 if calm else azimuth,
        wind_vertical_m_s=0.0 if calm else vertical,
        wind_step_s=step_fraction * duration if wind_kind == "step" else 0.0,
        turbulence=turbulence if prof.turbulence != "none" else "none",
        mass_scale=1.0 + prof.mass_error * mass_u, inertia_scale=1.0 + prof.inertia_error * inertia_u,
        rotor_lag_s=lag_scale * prof.airframe.time_constant_s if lagged else 0.0,
        drag_scale=drag_scale if prof.realistic else 1.0,
        trajectory=shape + VARIED_SUFFIX if varied else shape,
        helix_radius_m=radius if varied else default.radius_m, helix_period_s=period if varied else default.period_s,
        helix_climb_m_s=climb if varied else default.climb_m_s, helix_z0_m=default.z0_m, duration_s=duration,
        ramp_s=min(default.ramp_s, duration / 2.0))


def _finite(value) -> float:
    """A figure as a float, NaN where run_metrics has None (non-finite)."""
    return math.nan if value is None else float(value)


def _max_or_nan(values) -> float:
    finite = [v for v in values if v is not None]
    return max(finite) if len(finite) == len(values) else math.nan


def divergence_of(result, status: str) -> tuple[str, float]:
    """(reason, time s) of a run's divergence: the first time its error to the truth exceeded DIVERGED_ERROR_M on
    any axis ("error"), else the loop's exit status when it stopped the run (its last time); ("", NaN) if neither."""
    err = np.abs(np.asarray(result.reference_m) - np.asarray(result.position_m))
    with np.errstate(invalid="ignore"):
        beyond = ~(err <= DIVERGED_ERROR_M).all(axis=1) if err.size else np.zeros(0, dtype=bool)
    if beyond.any():
        return DIVERGED_BY_ERROR, float(result.time_s[int(np.argmax(beyond))])
    if status != "complete":
        return status, float(result.sim_seconds)
    return "", math.nan


#: Gains as a task carries them: a set name (seed, tuned, robust) or (label, {gain name: value}) from a gains file.
Gains = str | tuple[str, dict[str, float]]


def fly(description: CaseDescription | dict, controller: str, gains: Gains) -> dict:
    """Fly one case with one controller and gain set; its row (the case's columns and the run's figures, errors to
    the truth in m, yaw in rad, control total variation per second, times in s), from the description alone."""
    from flightstack.compare import estimator_errors
    from flightstack.metrics import run_metrics
    from flightstack.simulate import simulate_case

    desc = description if isinstance(description, CaseDescription) else CaseDescription.from_dict(description)
    label, values = (gains, gains) if isinstance(gains, str) else gains
    start, cpu_start = time.perf_counter(), time.thread_time()
    result = simulate_case(controller, values, desc.sim_case(), helix=desc.reference(), wind=desc.wind(),
                           gains_label=label)
    metrics = run_metrics(result, desc.wind_step_time_s())
    if getattr(result, "estimate_m", None) is not None:
        est_rms, est_att = estimator_errors(result)
    else:
        est_rms, est_att = math.nan, math.nan
    wall, cpu = time.perf_counter() - start, time.thread_time() - cpu_start
    divergence, diverged_at = divergence_of(result, metrics.status)
    row = desc.as_dict()
    row.update(
        controller=controller, gains=label, status=metrics.status, diverged=bool(divergence),
        divergence=divergence, diverged_at_s=diverged_at,
        max_error_m=_max_or_nan(metrics.max_abs_error_m),
        max_error_x_m=_finite(metrics.max_abs_error_m[0]), max_error_y_m=_finite(metrics.max_abs_error_m[1]),
        max_error_z_m=_finite(metrics.max_abs_error_m[2]), rms_error_m=float(metrics.rms_error_m),
        max_yaw_error_rad=float(metrics.max_abs_yaw_error_rad), settle_from_s=float(metrics.settle_from_s),
        settled_max_error_m=_max_or_nan(metrics.max_abs_error_after_settle_m),
        thrust_variation_n_per_s=float(metrics.thrust_variation_n_per_s),
        torque_variation_n_m_per_s=float(metrics.torque_variation_n_m_per_s),
        saturation_s=float(metrics.saturation_s), sim_seconds=float(metrics.sim_seconds),
        estimator_rms_error_m=float(est_rms), estimator_max_attitude_error_deg=float(est_att),
        wall_seconds=wall, cpu_seconds=cpu)
    return row


#: The row's columns that depend on where and when it ran, not on the case (left out when comparing runs).
RUN_COLUMNS = ("wall_seconds", "cpu_seconds", "session", "batch", "worker")

__all__ = ["BOUNDS", "CASE_FORMAT", "DIVERGED_ERROR_M", "divergence_of",
           "RUN_COLUMNS", "SHAPES", "CaseDescription", "Gains", "check_duration", "check_shapes", "draw_case", "fly"]
