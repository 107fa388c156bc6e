"""`flightstack compare`: the seed's Table 4.3 regenerated, every controller x {seed, tuned} x {calm, wind}."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from flightstack import warmup
from flightstack.control import controller_modules
from flightstack.control.common import wrap_pi_array
from flightstack.control.gains_file import resolve_gains
from flightstack.metrics import run_metrics
from flightstack.reference.helix import Helix
from flightstack.simulate import load_kernel, load_profile_kernel, simulate, simulate_case
from sitl.params import QuadrotorParams
from sitl.wind import WindField

#: Table 4.3 of the thesis: max |e_x|, |e_y|, |e_z| (m), |e_psi| (rad) and the control remark;
#: None where the thesis reports divergence.
PUBLISHED = {
    ("pd", False): (0.0747, 0.0747, 0.0, 0.016, "low and smooth"),
    ("smc", False): (0.01, 0.03, 0.0, 0.123, "discontinuous"),
    ("bsc", False): (0.0151, 0.0151, 0.0, 0.0, "low and smooth"),
    ("pd", True): (None, None, 0.0, None, "saturated (diverges)"),
    ("smc", True): (0.03, 0.08, 0.06, 0.15, "discontinuous"),
    ("bsc", True): (0.5, 0.5, 5.0, 0.0, "low and smooth"),
}


@dataclass(frozen=True)
class CompareConfig:
    """What to compare: controllers, gain sets (names or gains files, flightstack.control.gains_file), the helix,
    the wind used for the wind cases, plant, rate."""

    controllers: tuple[str, ...] = ("pd", "smc", "bsc")
    gain_sets: tuple[str, ...] = ("seed", "tuned")
    helix: Helix = Helix()
    wind: WindField = WindField.seed_step()
    params: QuadrotorParams = QuadrotorParams()
    rate_hz: float = 1000.0
    #: flightstack.profiles name; a realistic profile flies every seed in `seeds` and reports the worst
    profile: str = "seed"
    seeds: tuple[int, ...] = tuple(range(1, 11))
    #: the plant's mass and inertia over the controllers' model (params); a realistic profile's draw on top
    plant_mass_scale: float = 1.0
    plant_inertia_scale: float = 1.0


@dataclass
class CompareOutcome:
    """The rows of a comparison and the one-time kernel load that came before them (wall s)."""

    rows: list[dict]
    load_s: float
    load_s_by_controller: dict[str, float] = field(default_factory=dict)


def compare(config: CompareConfig, keep_results: list | None = None,
            clock: Callable[[], float] = time.perf_counter) -> CompareOutcome:
    """Load every controller's compiled loop first (numba compile or cache load, timed as load_s), then one row
    per run (controller x gains x {no wind, wind}), JSON-ready, whose wall_seconds (simulate + metrics) holds
    no load; the SimResults go to keep_results."""
    known = controller_modules()
    for name in config.controllers:
        if name not in known:
            raise ValueError(f"unknown controller {name!r} (choose from {', '.join(known)})")
    loads = {}
    kernels = f"compare-{config.profile}"  # compare's loops have a warm-up marker of their own
    cold = warmup.is_cold(kernels)
    if cold:
        print(f"flightstack: compiling (first run after an install or edit, ~{warmup.COLD_ESTIMATE_S} s)",
              file=sys.stderr, flush=True)
    for name in config.controllers:
        start = clock()
        load_kernel(name)
        load_profile_kernel(name, config.profile)
        loads[name] = clock() - start
    if cold:
        warmup.mark_warm(kernels)
        print(f"flightstack: compiled in {sum(loads.values()):.1f} s", file=sys.stderr, flush=True)
    from flightstack.profiles import profile as profile_named
    from flightstack.profiles import scaled_plant

    prof = profile_named(config.profile)
    plant = scaled_plant(config.params, config.plant_mass_scale, config.plant_inertia_scale)
    if prof.realistic:
        return CompareOutcome(_profile_rows(config, prof, keep_results), sum(loads.values()), loads)
    rows = []
    for name in config.controllers:
        for gains in config.gain_sets:
            values = resolve_gains(name, gains)
            if values is None:
                continue  # a gains file of another controller
            for windy in (False, True):
                wind = config.wind if windy else WindField.none()
                start = clock()
                result = simulate(name, values, helix=config.helix, wind=wind, params=plant, model=config.params,
                                  rate_hz=config.rate_hz, gains_label=gains)
                metrics = run_metrics(result, config.wind.step_time_s if windy else None)
                row = {"controller": name, "gains": gains, "wind": windy}
                row.update(metrics.as_dict())
                row["wall_seconds"] = clock() - start  # the run and its metrics; the kernel was loaded before
                if keep_results is not None:
                    keep_results.append((result, windy))
                published = PUBLISHED.get((name, windy))
                if published is not None:
                    row["published"] = {"max_abs_error_m": list(published[:3]),
                                        "max_abs_yaw_error_rad": published[3], "control": published[4]}
                rows.append(row)
    return CompareOutcome(rows, sum(loads.values()), loads)


def estimator_errors(result) -> tuple[float, float]:
    """(RMS position error of the estimate to the truth, m; largest Euler-angle error of the estimate, deg)."""
    err = result.estimate_m - result.position_m
    rms = float(np.sqrt(np.mean(np.sum(err * err, axis=1)))) if err.size else 0.0
    att = wrap_pi_array(result.estimate_euler_rad - result.euler_rad)
    return rms, float(np.degrees(np.abs(att).max())) if att.size else 0.0


def _worst(values: list) -> float | None:
    finite = [v for v in values if v is not None]
    return max(finite) if finite else None


def _profile_rows(config: CompareConfig, prof, keep_results: list | None) -> list[dict]:
    """One row per controller x gains x {no wind, wind} over every seed of a realistic profile: the worst seed's
    figures (errors to the truth), how many diverged, and the estimator's own error."""
    from flightstack.profiles import draw_case

    rows = []
    for name in config.controllers:
        for gains in config.gain_sets:
            values = resolve_gains(name, gains)
            if values is None:
                continue
            for windy in (False, True):
                wind = config.wind if windy else WindField.none()
                start = time.perf_counter()
                per_seed, est_rms, est_att, diverged = [], [], [], 0
                for seed in config.seeds:
                    case = draw_case(prof, seed, config.params, config.plant_mass_scale, config.plant_inertia_scale)
                    result = simulate_case(name, values, case, helix=config.helix, wind=wind,
                                           rate_hz=config.rate_hz, gains_label=gains)
                    metrics = run_metrics(result, config.wind.step_time_s if windy else None)
                    per_seed.append(metrics)
                    diverged += metrics.status != "complete"
                    rms, att = estimator_errors(result)
                    est_rms.append(rms)
                    est_att.append(att)
                    if keep_results is not None:
                        keep_results.append((result, windy))
                row = {"controller": name, "gains": gains, "wind": windy, "profile": prof.name,
                       "seeds": list(config.seeds), "diverged": diverged}
                row["max_abs_error_m"] = [_worst([m.max_abs_error_m[i] for m in per_seed]) for i in range(3)]
                row["max_abs_yaw_error_rad"] = max(m.max_abs_yaw_error_rad for m in per_seed)
                row["rms_error_m"] = max(m.rms_error_m for m in per_seed)
                row["max_abs_error_after_settle_m"] = [
                    _worst([m.max_abs_error_after_settle_m[i] for m in per_seed]) for i in range(3)]
                row["settle_from_s"] = per_seed[0].settle_from_s
                row["thrust_variation_n_per_s"] = max(m.thrust_variation_n_per_s for m in per_seed)
                row["torque_variation_n_m_per_s"] = max(m.torque_variation_n_m_per_s for m in per_seed)
                row["saturation_s"] = max(m.saturation_s for m in per_seed)
                row["sim_seconds"] = min(m.sim_seconds for m in per_seed)
                row["estimator_rms_error_m"] = max(est_rms)
                row["estimator_max_attitude_error_deg"] = max(est_att)
                row["status"] = ("complete" if not diverged else
                                 f"{diverged} of {len(config.seeds)} seeds diverged or crashed")
                row["wall_seconds"] = time.perf_counter() - start
                rows.append(row)
    return rows


def run_compare(config: CompareConfig, keep_results: list | None = None) -> list[dict]:
    """compare()'s rows only."""
    return compare(config, keep_results).rows


def _fmt(v, width: int = 9, missing: str = "diverges") -> str:
    if v is None:
        return missing.rjust(width)
    if isinstance(v, str):
        return v.rjust(width)
    return " " + f"{v:.3g}".rjust(width - 1)


def _seed_text(seeds: tuple[int, ...]) -> str:
    seeds = tuple(seeds)
    if len(seeds) > 2 and seeds == tuple(range(seeds[0], seeds[0] + len(seeds))):
        return f"{seeds[0]}..{seeds[-1]}"
    return ",".join(map(str, seeds))


def format_table(rows: list[dict], config: CompareConfig) -> str:
    """A text table in the shape of Table 4.3, the thesis's figures above ours for each case."""
    h = config.helix
    w = config.wind
    realistic = bool(rows) and "profile" in rows[0]
    lines = [f"Profile {config.profile}: worst of seeds {_seed_text(config.seeds)}; errors to the truth, est = the "
             "estimator's RMS position error (m) and largest attitude error (deg)"] if realistic else []
    lines += [
        f"Helix: R = {h.radius_m:g} m, period {h.period_s:g} s, climb {h.climb_m_s:g} m/s, z0 {h.z0_m:g} m, "
        f"{h.duration_s:g} s at {config.rate_hz:g} Hz; wind case: {tuple(w.after_m_s)} m/s from "
        f"{w.step_time_s:g} s; drag {config.params.drag_n_s_per_m:g} N s/m",
        "errors are reference - vehicle; 'settled' = max |e| from 5 s after the wind step (or after 5 s); "
        "TV = total variation per second; sat = time with a clipped command",
        "",
        f"{'case':<26}{'|e_x| m':>9}{'|e_y| m':>9}{'|e_z| m':>9}{'|e_psi|':>9}{'RMS m':>9}"
        f"{'settled m':>10}{'TV u1':>9}{'TV u2':>9}{'sat s':>7}"
        + (f"{'est RMS':>9}{'est deg':>9}" if realistic else "") + "  control / status",
    ]
    for row in rows:
        case = f"{'wind' if row['wind'] else 'no wind'} {row['controller'].upper()}"
        pub = row.get("published")
        if pub and row["gains"] == config.gain_sets[0]:
            e = pub["max_abs_error_m"]
            lines.append(f"{case + ' thesis':<26}{_fmt(e[0])}{_fmt(e[1])}{_fmt(e[2])}"
                         f"{_fmt(pub['max_abs_yaw_error_rad'])}{'':>9}{'':>10}{'':>9}{'':>9}{'':>7}"
                         f"  {pub['control']}")
        e = row["max_abs_error_m"]
        settled = row["max_abs_error_after_settle_m"]
        settled_max = max((s for s in settled if s is not None), default=None)
        lines.append(
            f"{case + ' ' + row['gains']:<26}{_fmt(e[0])}{_fmt(e[1])}{_fmt(e[2])}"
            f"{_fmt(row['max_abs_yaw_error_rad'])}{_fmt(row['rms_error_m'])}{_fmt(settled_max, 10, 'n/a')}"
            f"{_fmt(row['thrust_variation_n_per_s'])}{_fmt(row['torque_variation_n_m_per_s'])}"
            f"{row['saturation_s']:7.2f}"
            + (f"{_fmt(row['estimator_rms_error_m'])}{_fmt(row['estimator_max_attitude_error_deg'])}" if realistic
               else "") + f"  {row['status']}")
    return "\n".join(lines)
