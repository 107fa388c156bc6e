"""`flightstack tune`: robust gains for one controller, searched over training cases of a study's distribution.

The training cases are study cases (flightstack.study.cases.draw_case) of a training seed that is not the study's
default seed, every second one (k odd) with its wind replaced by the seed's step (5, 5, 5) m/s at half the flight
(the wind `flightstack compare` judges with, which has more vertical wind than the study's distribution), so a
study flown with its defaults and `flightstack compare` (profile seeds 1..N, another generator) judge the result
on cases the search never saw. Every member of a generation is one Dask task that flies every training case (the
same cluster as the study: `local` or an address); differential evolution (scipy, fixed seed, `updating=
"deferred"` so a generation is one parallel map) or CMA-ES (the `cma` package's ask/tell, if installed).

A member's cost is the worst of its runs' costs (robust: every case must be good), a run's cost

    worst goal ratio + W_YAW * |yaw error| max / YAW_REF_RAD + W_EFFORT * torque TV / TV_REF_N_M_PER_S
                     + W_SATURATION * (time in saturation / flight time)

and a diverged run (the study's criterion: the loop stopped it, or it went DIVERGED_ERROR_M off) costs
FAIL_COST * (2 - time of divergence / flight time): failure dominates any figure, an earlier one more.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flightstack.study.cases import draw_case, fly

#: The study's default seed (`flightstack study --seed`): the training seed must differ from it.
STUDY_DEFAULT_SEED = 1
#: Default training seed (study cases 0 .. N-1 of this seed).
DEFAULT_TRAIN_SEED = 1001
#: The goals per profile and wind (a run's figure over its bound; the worst ratio is the run's goal ratio), with
#: their source: issue 11's realistic-vehicle goals (lab: max 0.03 m calm, 0.10 m in wind; field: RMS 0.3 m,
#: max 1.0 m); the seed profile takes Table 4.3's best published max error (SMC, 0.01 m calm, 0.08 m in wind).
GOALS: dict[str, dict[bool, tuple[tuple[str, float], ...]]] = {
    "seed": {False: (("max_error_m", 0.01),), True: (("max_error_m", 0.08),)},
    "lab": {False: (("max_error_m", 0.03),), True: (("max_error_m", 0.10),)},
    "field": {False: (("rms_error_m", 0.3), ("max_error_m", 1.0)), True: (("rms_error_m", 0.3), ("max_error_m", 1.0))},
}
#: Cost weights and references (reasons): a yaw error of YAW_REF_RAD (PD robust's on field) costs W_YAW; a torque
#: total variation of TV_REF_N_M_PER_S (SMC robust chatters at ~2 N m/s on field, PD at 0.2) costs W_EFFORT; a
#: run saturated for 1 % of its flight costs W_SATURATION / 100 = 0.5, half a goal: saturation is where held-out
#: failures start (a light vehicle in the seed's updraft drives a rotor to zero thrust and loses yaw; a PD search
#: with weight 1 kept 0.3 s of saturation on its training cases and missed the wind goal on 2 of 20 held-out seeds).
YAW_REF_RAD = 0.2
W_YAW = 0.1
TV_REF_N_M_PER_S = 1.0
W_EFFORT = 0.1
W_SATURATION = 50.0
#: A diverged run costs FAIL_COST * (2 - t_div / T): more than any run that flies (unless absurdly off).
FAIL_COST = 100.0
#: The seed's wind (z-up world, m/s) and its step time as a share of the flight (25 s of the helix's 50 s).
SEED_WIND_M_S = (5.0, 5.0, 5.0)
SEED_WIND_STEP_FRACTION = 0.5
#: Methods: differential evolution (scipy) and CMA-ES (the cma package, optional).
METHODS = ("de", "cmaes")
#: CMA-ES's initial step, as a share of each dimension's (log) range.
CMAES_SIGMA0 = 0.25
#: Smallest population: scipy's differential evolution needs at least 5 members.
MIN_POPULATION = 5


# ---------------------------------------------------------------- the search space

def _pair(kp_names: tuple[str, ...], kd_names: tuple[str, ...]) -> Callable[[dict, float], None]:
    """A critically damped PD pair from a bandwidth w, rad/s: kp = w^2, kd = 2 w."""
    def put(values: dict, w: float) -> None:
        for name in kp_names:
            values[name] = w * w
        for name in kd_names:
            values[name] = 2.0 * w
    put.read = lambda values: math.sqrt(values[kp_names[0]])  # type: ignore[attr-defined]
    return put


def _same(*names: str) -> Callable[[dict, float], None]:
    """One value for several gains."""
    def put(values: dict, v: float) -> None:
        for name in names:
            values[name] = v
    put.read = lambda values: values[names[0]]  # type: ignore[attr-defined]
    return put


@dataclass(frozen=True)
class Dimension:
    """One searched figure: its name, bounds, whether it is searched on a log scale, and how it sets the gains."""

    name: str
    low: float
    high: float
    log: bool
    put: Callable[[dict, float], None] = field(compare=False, repr=False)

    def to_unit(self, value: float) -> float:
        """The figure as the search's coordinate (its log for a log dimension), clipped into the bounds."""
        v = min(max(value, self.low), self.high)
        return math.log(v) if self.log else v

    def bounds(self) -> tuple[float, float]:
        """The search coordinate's bounds."""
        return (math.log(self.low), math.log(self.high)) if self.log else (self.low, self.high)

    def from_unit(self, x: float) -> float:
        """The figure of a search coordinate."""
        return math.exp(x) if self.log else float(x)


_POS_XYZ = _pair(("kp_x", "kp_y", "kp_z"), ("kd_x", "kd_y", "kd_z"))
_POS_XY = _pair(("kp_x", "kp_y"), ("kd_x", "kd_y"))
_DOB = _same("dob_bw")
#: Searched dimensions per controller. The bounds hold the ideal model's `tuned` set (the start) and the slow
#: inner loops a 30-50 ms rotor lag and a noisy estimate allow (tools/tune.py's two spaces, joined); bandwidths and
#: switching gains on a log scale (the slow region is small on a linear one), the observer's bandwidth linear
#: (0 = off).
SPACE: dict[str, tuple[Dimension, ...]] = {
    "pd": (Dimension("position_bw_rad_s", 1.5, 15.0, True, _POS_XYZ), Dimension("dob_bw_rad_s", 0.0, 60.0, False, _DOB),
           Dimension("attitude_bw_rad_s", 6.0, 100.0, True,
                     _pair(("kp_phi", "kp_theta", "kp_psi"), ("kd_phi", "kd_theta", "kd_psi")))),
    "smc": (Dimension("position_bw_rad_s", 1.5, 15.0, True, _POS_XYZ),
            Dimension("dob_bw_rad_s", 0.0, 60.0, False, _DOB),
            Dimension("lambda_1_s", 3.0, 100.0, True, _same("lambda_phi", "lambda_theta", "lambda_psi")),
            Dimension("k_rad_s2", 5.0, 600.0, True, _same("k_phi", "k_theta", "k_psi")),
            Dimension("boundary_rad_s", 0.2, 10.0, True, _same("boundary"))),
    "bsc": (Dimension("position_bw_rad_s", 1.5, 15.0, True, _POS_XY), Dimension("dob_bw_rad_s", 0.0, 60.0, False, _DOB),
            Dimension("c_att_1_s", 2.0, 100.0, True, _same("c1", "c2", "c3", "c4", "c5", "c6")),
            Dimension("c_alt_1_s", 0.5, 20.0, True, _same("c7", "c8"))),
}


def start_vector(controller: str, start: dict[str, float]) -> np.ndarray:
    """The search coordinates of a gain set (each dimension read from its first gain, clipped into the bounds)."""
    return np.array([d.to_unit(d.put.read(start)) for d in SPACE[controller]])  # type: ignore[attr-defined]


def gains_of(controller: str, start: dict[str, float], x) -> dict[str, float]:
    """Every gain: the start set with the searched dimensions set from the coordinates x."""
    values = dict(start)
    for dim, v in zip(SPACE[controller], x, strict=True):
        dim.put(values, dim.from_unit(float(v)))
    return values


def searched_figures(controller: str, x) -> dict[str, float]:
    """The searched figures of coordinates x, by dimension name."""
    return {d.name: d.from_unit(float(v)) for d, v in zip(SPACE[controller], x, strict=True)}


# ---------------------------------------------------------------- the cost (runs on a worker)

def run_cost(row: dict) -> float:
    """A run's cost from its study row (the module's formula)."""
    duration = max(float(row["duration_s"]), 1e-9)
    if row["diverged"]:
        at = row["diverged_at_s"]
        share = min(max(float(at) / duration, 0.0), 1.0) if math.isfinite(at) else 0.0
        return FAIL_COST * (2.0 - share)
    windy = row["wind_kind"] != "none"
    ratio = max(float(row[name]) / bound for name, bound in GOALS[row["profile"]][windy])
    if not math.isfinite(ratio):
        return 2.0 * FAIL_COST
    return (ratio + W_YAW * float(row["max_yaw_error_rad"]) / YAW_REF_RAD
            + W_EFFORT * float(row["torque_variation_n_m_per_s"]) / TV_REF_N_M_PER_S
            + W_SATURATION * float(row["saturation_s"]) / duration)


@dataclass(frozen=True)
class TrainingCost:
    """The objective: a member's cost over the training cases (a picklable callable, flown where it is called)."""

    controller: str
    start: dict[str, float]
    cases: tuple[dict, ...]
    sources: str | None = None

    def rows(self, x) -> list[dict]:
        """The study rows of every training case flown with the gains of coordinates x."""
        from flightstack.study.runner import SourceMismatch, _load_kernels, source_hash

        if self.sources is not None and self.sources != source_hash():
            raise SourceMismatch(f"a worker runs flightstack sources {source_hash()}, the tune {self.sources}")
        _load_kernels((self.controller,), self.cases[0]["profile"])
        gains = ("tune", gains_of(self.controller, self.start, x))
        return [fly(case, self.controller, gains) for case in self.cases]

    def __call__(self, x) -> float:
        """The worst run cost over the training cases."""
        return max(run_cost(row) for row in self.rows(x))


def _member_rows(objective: TrainingCost, x) -> list[dict]:
    return objective.rows(x)


class DaskMap:
    """A map-like for scipy (`workers=`): every member of a generation one Dask task; records each generation."""

    def __init__(self, client, on_generation: Callable[[int, list[float]], None] | None = None) -> None:
        self.client = client
        self.generations = 0
        self.evaluations = 0
        self.on_generation = on_generation

    def __call__(self, func, iterable) -> list[float]:
        """func over the members, in parallel on the cluster, in order."""
        members = [np.asarray(x, dtype=float) for x in iterable]
        futures = self.client.map(func, members, pure=False)
        costs = [float(c) for c in self.client.gather(futures)]
        self.evaluations += len(members)
        if self.on_generation is not None:
            self.on_generation(self.generations, costs)
        self.generations += 1
        return costs


# ---------------------------------------------------------------- the search

class TuneError(ValueError):
    """A tune that cannot run as asked: one line for the user."""


@dataclass(frozen=True)
class TuneSpec:
    """What a tune searches: controller, profile, training cases (seed, count, flight s), method, generations,
    population, the search's own seed, and the start set's name."""

    controller: str
    profile: str
    train_cases: int
    train_seed: int
    method: str
    generations: int
    population: int
    seed: int
    duration_s: float
    start: str = "tuned"


def check_spec(spec: TuneSpec) -> TuneSpec:
    """The spec if it can run; TuneError with one line otherwise."""
    from flightstack.control import controller_modules
    from flightstack.profiles import PROFILES
    from flightstack.study.cases import check_duration

    if spec.controller not in SPACE or spec.controller not in controller_modules():
        raise TuneError(f"unknown controller {spec.controller!r} (choose from {', '.join(SPACE)})")
    if spec.profile not in PROFILES:
        raise TuneError(f"unknown profile {spec.profile!r} (choose from {', '.join(PROFILES)})")
    if spec.method not in METHODS:
        raise TuneError(f"unknown --method {spec.method!r} (choose from {', '.join(METHODS)})")
    if spec.method == "cmaes":
        try:
            import cma  # noqa: F401
        except ImportError:
            raise TuneError("--method cmaes needs the cma package (pip install cma), which is not installed; "
                            "use --method de") from None
    if not 1 <= spec.train_cases <= 1000:
        raise TuneError("--train-cases must be between 1 and 1000")
    if not 0 <= spec.train_seed < 2**63:
        raise TuneError("--train-seed must be an integer in 0 .. 2^63 - 1")
    if spec.train_seed == STUDY_DEFAULT_SEED:
        raise TuneError(f"--train-seed must not be the study's default seed {STUDY_DEFAULT_SEED} (the cases a "
                        "study judges on)")
    if not 1 <= spec.generations <= 10000:
        raise TuneError("--generations must be between 1 and 10000")
    if not MIN_POPULATION <= spec.population <= 10000:
        raise TuneError(f"--population must be between {MIN_POPULATION} and 10000 (differential evolution needs "
                        f"{MIN_POPULATION})")
    if not 0 <= spec.seed < 2**32:
        raise TuneError("--seed must be an integer in 0 .. 2^32 - 1")
    try:
        check_duration(spec.duration_s)
    except ValueError as exc:
        raise TuneError(f"--duration: {exc}") from None
    return spec


@dataclass
class TuneOutcome:
    """The result: the best gains, the searched figures, start and best costs, evaluations, generations, wall s."""

    gains: dict[str, float]
    searched: dict[str, float]
    start_cost: float
    cost: float
    start_rows: list[dict]
    rows: list[dict]
    evaluations: int
    generations: int
    wall_s: float
    workers: int


def training_cases(spec: TuneSpec) -> list[dict]:
    """The training cases: study cases 0 .. N-1 of the training seed, the odd ones in the seed's wind step, as
    descriptions."""
    cases = []
    for k in range(spec.train_cases):
        desc = draw_case(spec.profile, spec.train_seed, k, spec.duration_s)
        if k % 2 == 1:
            vx, vy, vz = SEED_WIND_M_S
            desc = dataclasses.replace(desc, wind_kind="step", wind_speed_m_s=math.hypot(vx, vy),
                                       wind_azimuth_deg=math.degrees(math.atan2(vy, vx)), wind_vertical_m_s=vz,
                                       wind_step_s=SEED_WIND_STEP_FRACTION * desc.duration_s)
        cases.append(desc.as_dict())
    return cases


def _initial_population(spec: TuneSpec, x0: np.ndarray) -> np.ndarray:
    """The start set's coordinates and population - 1 Latin-hypercube points of the bounds (seeded)."""
    from scipy.stats import qmc

    bounds = np.array([d.bounds() for d in SPACE[spec.controller]])
    sampler = qmc.LatinHypercube(d=len(bounds), seed=np.random.default_rng([spec.seed, 0x70E]))
    points = qmc.scale(sampler.random(spec.population - 1), bounds[:, 0], bounds[:, 1])
    return np.vstack([x0, points])


def run_tune(spec: TuneSpec, scheduler: str = "local", workers: int = 1, say: Callable[[str], None] = print,
             warn: Callable[[str], None] = print, tls=None) -> TuneOutcome:
    """Search the gains (spec) on a Dask cluster (a tls:// scheduler with `tls`, flightstack.study.runner.TlsFiles);
    the outcome (for de the best member never costs more than the start)."""
    from distributed import KilledWorker

    from flightstack.control import controller_module
    from flightstack.study.runner import SourceMismatch, check_scheduler, open_client, source_hash

    start_time = time.perf_counter()
    spec = check_spec(spec)
    scheduler = check_scheduler(scheduler, tls)
    if workers < 1:
        raise TuneError("--workers must be at least 1")
    start = controller_module(spec.controller).GAINS.values(spec.start)
    cases = training_cases(spec)
    objective = TrainingCost(spec.controller, start, tuple(cases), source_hash())
    x0 = start_vector(spec.controller, start)
    client, cluster = open_client(scheduler, workers, say, warn, tls)
    try:
        return _search(spec, client, objective, x0, start, start_time, say)
    except SourceMismatch as exc:
        raise TuneError(f"{exc}: install the same version on every worker") from None
    except KilledWorker as exc:
        raise TuneError(f"a task kept killing its workers ({exc})") from None
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _search(spec: TuneSpec, client, objective: TrainingCost, x0: np.ndarray, start: dict[str, float],
            start_time: float, say: Callable[[str], None]) -> TuneOutcome:
    """The search on a connected client."""
    from scipy.optimize import differential_evolution

    from flightstack.study.runner import _load_kernels

    addresses = list(client.scheduler_info()["workers"])
    client.gather([client.submit(_load_kernels, (spec.controller,), spec.profile, workers=[a],
                                 allow_other_workers=True, pure=False) for a in addresses])
    start_rows = client.submit(_member_rows, objective, x0, pure=False).result()
    start_cost = max(run_cost(r) for r in start_rows)
    say(f"start ({spec.start}): training cost {start_cost:.4g}")

    def on_generation(g: int, costs: list[float]) -> None:
        what = "initial population" if g == 0 else f"generation {g} trials"
        say(f"{what}: {len(costs)} members, best {min(costs):.4g}, median {float(np.median(costs)):.4g}")

    mapper = DaskMap(client, on_generation)
    if spec.method == "de":
        bounds = [d.bounds() for d in SPACE[spec.controller]]
        result = differential_evolution(objective, bounds, init=_initial_population(spec, x0),
                                        maxiter=spec.generations, seed=spec.seed, polish=False, tol=0.0,
                                        updating="deferred", workers=mapper)
        best_x, generations = np.asarray(result.x), int(result.nit)
    else:
        best_x, generations = _cmaes(spec, objective, x0, mapper), mapper.generations
    rows = client.submit(_member_rows, objective, best_x, pure=False).result()
    cost = max(run_cost(r) for r in rows)
    if cost > start_cost:  # cannot happen for de (the start is a member); for cmaes keep the start
        best_x, rows, cost = x0, start_rows, start_cost
    return TuneOutcome(gains=gains_of(spec.controller, start, best_x),
                       searched=searched_figures(spec.controller, best_x), start_cost=start_cost, cost=cost,
                       start_rows=start_rows, rows=rows, evaluations=mapper.evaluations + 2, generations=generations,
                       wall_s=time.perf_counter() - start_time, workers=len(addresses))


def _cmaes(spec: TuneSpec, objective: TrainingCost, x0: np.ndarray, mapper: DaskMap) -> np.ndarray:
    """CMA-ES by the cma package's ask/tell, each generation one parallel map; the best coordinates seen (the
    search runs in the unit box of the bounds)."""
    import cma

    bounds = np.array([d.bounds() for d in SPACE[spec.controller]])
    span = bounds[:, 1] - bounds[:, 0]
    es = cma.CMAEvolutionStrategy(list((x0 - bounds[:, 0]) / span), CMAES_SIGMA0,
                                  {"popsize": spec.population, "seed": spec.seed + 1, "bounds": [0.0, 1.0],
                                   "maxiter": spec.generations, "verbose": -9})
    best_x, best_cost = x0, math.inf
    for _ in range(spec.generations):
        unit = es.ask()
        members = [bounds[:, 0] + np.asarray(u) * span for u in unit]
        costs = mapper(objective, members)
        es.tell(unit, costs)
        i = int(np.argmin(costs))
        if costs[i] < best_cost:
            best_x, best_cost = members[i], costs[i]
    return best_x


def gains_document(spec: TuneSpec, outcome: TuneOutcome) -> dict:
    """The gains file's JSON ({"controller", "gains"} as --gains reads it) with the tune's record beside them."""
    return {
        "controller": spec.controller, "gains": outcome.gains,
        "tune": {"profile": spec.profile, "method": spec.method, "start": spec.start,
                 "train_seed": spec.train_seed, "train_cases": spec.train_cases, "duration_s": spec.duration_s,
                 "held_out": f"training cases are study cases 0..{spec.train_cases - 1} of seed {spec.train_seed}; "
                             f"`flightstack study` defaults to seed {STUDY_DEFAULT_SEED} and `flightstack compare` "
                             "judges on profile seeds 1..N (another generator)",
                 "generations": outcome.generations, "population": spec.population, "seed": spec.seed,
                 "evaluations": outcome.evaluations, "start_cost": outcome.start_cost, "cost": outcome.cost,
                 "searched": outcome.searched, "wall_s": outcome.wall_s, "workers": outcome.workers},
    }


def write_gains_file(path: Path, document: dict) -> Path:
    """Write the gains file atomically (a temporary sibling, then a rename)."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(document, indent=2) + "\n", encoding="utf-8")
    with open(tmp, "rb") as handle:
        os.fsync(handle.fileno())
    os.replace(tmp, path)
    return path


__all__ = ["GOALS", "SPACE", "DaskMap", "TrainingCost", "TuneError", "TuneOutcome", "TuneSpec", "check_spec",
           "gains_document", "gains_of", "run_cost", "run_tune", "start_vector", "training_cases",
           "write_gains_file"]
