"""Re-tune a controller's `tuned` gain set the way the thesis did (an evolutionary search), reproducibly.

    python tools/tune.py pd [--maxiter 30] [--popsize 10] [--seed 1] [--json]

scipy's differential_evolution (fixed seed) searches a few structural gains of one controller against the
default helix with and without the seed wind step. The cost is the worst of the error goals, each as a
fraction of its bound (calm: 5 mm and 5 mrad; wind: 50 mm, 50 mrad, 10 mm after settling), plus a small
penalty on the torque's total variation so the search does not buy accuracy with chattering. It prints the
best gains and their figures; copy them into the controller's GainTable (the `tuned` column).

The shipped tuned sets (run with --maxiter 25 --popsize 10 --seed 1 on this model):
- smc: the search's result (position 12 rad/s, observer 40.6 rad/s, lambda 45, K 515) with the boundary layer
  widened from its 0.51 to 1.3 rad/s, so that K / boundary (the loop's gain inside the layer) stays below
  400 1/s, a margin for the 1 kHz loop; the cost rose from 0.132 to 0.136;
- bsc: the search's result (position 14.2 rad/s, observer 22 rad/s, c1..c6 100, c7 = c8 = 10.6);
- pd: the hand-placed poles (position 7 rad/s, attitude 80 rad/s, both critically damped, observer 30 rad/s),
  cost 0.181: the search ended at 0.192 and did not beat them.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from scipy.optimize import differential_evolution

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flightstack.control import controller_module  # noqa: E402
from flightstack.metrics import run_metrics  # noqa: E402
from flightstack.profiles import draw_case, profile  # noqa: E402
from flightstack.simulate import simulate, simulate_case  # noqa: E402
from sitl.wind import WindField  # noqa: E402

# Searched dimensions per controller: (name, low, high, setter). The PD loops are searched as critically
# damped bandwidths (kp = w^2, kd = 2 w) so the search cannot trade damping for a smaller error, and the
# attitude loops are capped (about 100 rad/s, K <= 600 rad/s^2) so the result stays well inside what a
# 1 kHz zero-order-hold loop and real actuators allow; without the caps the search runs to the bounds.


def _pd_pair(kp_names, kd_names):
    def put(values, w):
        for n in kp_names:
            values[n] = w * w
        for n in kd_names:
            values[n] = 2.0 * w
    return put


def _same(*names):
    def put(values, v):
        for n in names:
            values[n] = v
    return put


SPACE = {
    "pd": [
        ("position_bw", 2.0, 15.0, _pd_pair(("kp_x", "kp_y", "kp_z"), ("kd_x", "kd_y", "kd_z"))),
        ("dob", 0.0, 60.0, _same("dob_bw")),
        ("attitude_bw", 25.0, 100.0, _pd_pair(("kp_phi", "kp_theta", "kp_psi"), ("kd_phi", "kd_theta", "kd_psi"))),
    ],
    "smc": [
        ("position_bw", 2.0, 15.0, _pd_pair(("kp_x", "kp_y", "kp_z"), ("kd_x", "kd_y", "kd_z"))),
        ("dob", 0.0, 60.0, _same("dob_bw")),
        ("lambda", 10.0, 100.0, _same("lambda_phi", "lambda_theta", "lambda_psi")),
        ("k", 55.0, 600.0, _same("k_phi", "k_theta", "k_psi")),
        ("boundary", 0.5, 10.0, _same("boundary")),
    ],
    "bsc": [
        ("position_bw", 2.0, 15.0, _pd_pair(("kp_x", "kp_y"), ("kd_x", "kd_y"))),
        ("dob", 0.0, 60.0, _same("dob_bw")),
        ("c_att", 10.0, 100.0, _same("c1", "c2", "c3", "c4", "c5", "c6")),
        ("c_alt", 1.0, 20.0, _same("c7", "c8")),
    ],
}

TV_REFERENCE_N_M_PER_S = 0.01  # torque variation that costs 0.1 in the objective

#: The robust search's space: the same dimensions with the attitude loops allowed far slower (a 30-50 ms rotor lag
#: and a noisy estimate do not allow the ideal model's 80-100 rad/s).
ROBUST_SPACE = {
    "pd": [("position_bw", 1.5, 8.0, SPACE["pd"][0][3]), ("dob", 0.0, 30.0, SPACE["pd"][1][3]),
           ("attitude_bw", 6.0, 40.0, SPACE["pd"][2][3])],
    "smc": [("position_bw", 1.5, 8.0, SPACE["smc"][0][3]), ("dob", 0.0, 30.0, SPACE["smc"][1][3]),
            ("lambda", 3.0, 40.0, SPACE["smc"][2][3]), ("k", 5.0, 300.0, SPACE["smc"][3][3]),
            ("boundary", 0.2, 10.0, SPACE["smc"][4][3])],
    "bsc": [("position_bw", 1.5, 8.0, SPACE["bsc"][0][3]), ("dob", 0.0, 30.0, SPACE["bsc"][1][3]),
            ("c_att", 2.0, 40.0, SPACE["bsc"][2][3]), ("c_alt", 0.5, 20.0, SPACE["bsc"][3][3])],
}

#: The issue's goals per profile, each run's figure over its bound (the robust cost is the worst ratio):
#: lab max error 0.03 m calm / 0.10 m with the wind step; field RMS 0.3 m and max 1.0 m.
ROBUST_GOALS = {"lab": {False: (("max", 0.03),), True: (("max", 0.10),)},
                "field": {False: (("rms", 0.3), ("max", 1.0)), True: (("rms", 0.3), ("max", 1.0))}}


def gains_for(name: str, vector: np.ndarray, space: dict | None = None) -> dict[str, float]:
    """The full gain dict: the current tuned set with the searched dimensions replaced."""
    values = controller_module(name).GAINS.values("tuned")
    for (_, _, _, put), v in zip((space or SPACE)[name], vector, strict=True):
        put(values, float(v))
    return values


def evaluate_robust(name: str, gains: dict[str, float], profiles: list[str], seeds: list[int]) -> dict:
    """The worst goal ratio over every profile x training seed x {calm, wind step}; a diverged run costs 1e3 +."""
    worst, runs, diverged = 0.0, [], 0
    for prof_name in profiles:
        prof = profile(prof_name)
        for seed in seeds:
            case = draw_case(prof, seed)
            for windy in (False, True):
                result = simulate_case(name, gains, case, wind=WindField.seed_step() if windy else WindField.none())
                m = run_metrics(result, 25.0 if windy else None)
                figures = {"max": max(v if v is not None else np.inf for v in m.max_abs_error_m), "rms": m.rms_error_m}
                ratio = max(figures[k] / bound for k, bound in ROBUST_GOALS[prof_name][windy])
                if m.status != "complete":
                    diverged += 1
                    ratio = 1e3 + ratio if np.isfinite(ratio) else 1e6
                worst = max(worst, ratio)
                runs.append({"profile": prof_name, "seed": seed, "wind": windy, "status": m.status,
                             "max_m": figures["max"], "rms_m": figures["rms"]})
    return {"cost": worst, "diverged": diverged, "runs": runs}


def _robust_objective(vector: np.ndarray, name: str, profiles: list[str], seeds: list[int]) -> float:
    return evaluate_robust(name, gains_for(name, vector, ROBUST_SPACE), profiles, seeds)["cost"]


def evaluate(name: str, gains: dict[str, float]) -> dict:
    """Figures of the calm and wind runs and the cost."""
    calm = run_metrics(simulate(name, gains), None)
    wind = run_metrics(simulate(name, gains, wind=WindField.seed_step()), 25.0)
    if calm.status != "complete" or wind.status != "complete":
        return {"cost": 1e6, "calm": calm.as_dict(), "wind": wind.as_dict()}
    ratios = [max(calm.max_abs_error_m) / 0.005, calm.max_abs_yaw_error_rad / 0.005,
              max(wind.max_abs_error_m) / 0.05, wind.max_abs_yaw_error_rad / 0.05,
              max(wind.max_abs_error_after_settle_m) / 0.01]
    cost = max(ratios) + 0.1 * wind.torque_variation_n_m_per_s / TV_REFERENCE_N_M_PER_S
    return {"cost": cost, "calm": calm.as_dict(), "wind": wind.as_dict()}


def _objective(vector: np.ndarray, name: str) -> float:
    return evaluate(name, gains_for(name, vector))["cost"]


def main(argv: list[str] | None = None) -> int:
    """Search and print the best gains."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("controller", choices=sorted(SPACE))
    parser.add_argument("--maxiter", type=int, default=30)
    parser.add_argument("--popsize", type=int, default=10)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--profile", default=None,
                        help="comma-separated realistic profiles (lab,field): tune the robust set against them")
    parser.add_argument("--train-seeds", default="1001,1002,1003",
                        help="case seeds of the robust search (never report on these: compare uses 1.. by default)")
    parser.add_argument("--workers", type=int, default=1, help="processes for the robust search (scipy workers)")
    args = parser.parse_args(argv)
    if args.profile:
        return _main_robust(args)
    bounds = [(lo, hi) for _, lo, hi, _ in SPACE[args.controller]]
    result = differential_evolution(_objective, bounds, args=(args.controller,), seed=args.seed,
                                    maxiter=args.maxiter, popsize=args.popsize, polish=False, tol=1e-3)
    best = gains_for(args.controller, result.x)
    report = evaluate(args.controller, best)
    searched = {dim: float(v) for (dim, _, _, _), v in zip(SPACE[args.controller], result.x, strict=True)}
    if args.json:
        print(json.dumps({"controller": args.controller, "searched": searched, "gains": best, **report}))
    else:
        print(f"{args.controller}: cost {report['cost']:.4f} after {result.nfev} evaluations")
        for dim, v in searched.items():
            print(f"  {dim:10s} {v:.6g}")
        print(f"  calm max |e| {max(report['calm']['max_abs_error_m']):.3g} m, "
              f"wind max |e| {max(report['wind']['max_abs_error_m']):.3g} m, "
              f"settled {max(report['wind']['max_abs_error_after_settle_m']):.3g} m")
    return 0


def _main_robust(args: argparse.Namespace) -> int:
    """The robust search: differential evolution over ROBUST_SPACE against the profiles' goals on training seeds."""
    profiles = [p.strip() for p in args.profile.split(",") if p.strip()]
    seeds = [int(s) for s in args.train_seeds.split(",") if s.strip()]
    for p in profiles:
        if p not in ROBUST_GOALS:
            print(f"tune: --profile takes {', '.join(ROBUST_GOALS)}, not {p!r}", file=sys.stderr)
            return 2
    space = ROBUST_SPACE[args.controller]
    bounds = [(lo, hi) for _, lo, hi, _ in space]
    result = differential_evolution(_robust_objective, bounds, args=(args.controller, profiles, seeds),
                                    seed=args.seed, maxiter=args.maxiter, popsize=args.popsize, polish=False,
                                    tol=1e-3, workers=args.workers, updating="deferred" if args.workers != 1
                                    else "immediate")
    best = gains_for(args.controller, result.x, ROBUST_SPACE)
    report = evaluate_robust(args.controller, best, profiles, seeds)
    searched = {dim: float(v) for (dim, _, _, _), v in zip(space, result.x, strict=True)}
    tuned = controller_module(args.controller).GAINS.values("tuned")
    overrides = {k: v for k, v in best.items() if v != tuned[k]}
    if args.json:
        print(json.dumps({"controller": args.controller, "profiles": profiles, "train_seeds": seeds,
                          "searched": searched, "gains": overrides, "cost": report["cost"],
                          "diverged": report["diverged"], "nfev": result.nfev}))
    else:
        print(f"{args.controller} robust over {profiles} seeds {seeds}: cost {report['cost']:.4f} "
              f"({report['diverged']} diverged) after {result.nfev} evaluations")
        for dim, v in searched.items():
            print(f"  {dim:12s} {v:.6g}")
        print("  gains file: " + json.dumps({"controller": args.controller, "gains": overrides}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
