"""Re-tune a controller's `tuned` gain set the way the thesis did (an evolutionary search), reproducibly.

    python tools/tune.py pd [--maxiter 30] [--popsize 10] [--seed 1] [--json]
    python tools/tune.py pd --profile lab [--maxiter G] [--popsize N]   # = flightstack tune pd --profile lab

The robust search (`--profile`) is `flightstack tune` (flightstack/study/tune.py: Dask, training cases of a study's
distribution, a gains file out); this script keeps the ideal-model search that made the `tuned` sets.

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
from flightstack.simulate import simulate  # noqa: E402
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

def gains_for(name: str, vector: np.ndarray, space: dict | None = None) -> dict[str, float]:
    """The full gain dict: the current tuned set with the searched dimensions replaced."""
    values = controller_module(name).GAINS.values("tuned")
    for (_, _, _, put), v in zip((space or SPACE)[name], vector, strict=True):
        put(values, float(v))
    return values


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
                        help="a realistic profile (lab or field): the robust search, `flightstack tune` on Dask")
    parser.add_argument("--workers", type=int, default=None, help="Dask worker processes of the robust search")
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
    """The robust search is `flightstack tune` (on Dask, over training cases of a study): run it for the profile."""
    from flightstack.cli import main as flightstack_main

    profiles = [p.strip() for p in args.profile.split(",") if p.strip()]
    if len(profiles) != 1:
        print("tune: --profile takes one profile now (the robust search is `flightstack tune CONTROLLER --profile "
              "P`; run it once per profile)", file=sys.stderr)
        return 2
    return flightstack_main(["tune", args.controller, "--profile", profiles[0], "--generations", str(args.maxiter),
                             "--population", str(args.popsize), "--seed", str(args.seed),
                             *(["--workers", str(args.workers)] if args.workers else [])])


if __name__ == "__main__":
    sys.exit(main())
