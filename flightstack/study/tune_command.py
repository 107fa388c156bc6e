"""`flightstack tune`: the command line of the robust gain search (flightstack.study.tune does the work)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from flightstack.study.command import add_cluster_arguments, cluster_options
from flightstack.study.tune import DEFAULT_TRAIN_SEED, METHODS, MIN_POPULATION

#: Defaults of the search's budget: a few generations of a small population on a few cases, ~2 minutes on 2 workers
#: here (README; with 4 cases a PD search missed the lab wind goal on a held-out seed).
DEFAULT_TRAIN_CASES = 8
DEFAULT_GENERATIONS = 5
DEFAULT_POPULATION = 8


def add_parser(sub) -> None:
    """Register `flightstack tune` on the subcommands of flightstack's parser."""
    p = sub.add_parser("tune", help="search robust gains of one controller over training cases, on Dask",
                       description="Differential evolution (or CMA-ES with the cma package) from the `tuned` set over "
                                   "training cases of a study's distribution (a training seed, never the study's "
                                   "default), each generation flown in parallel on a Dask cluster; writes a gains "
                                   "file that --gains reads.")
    p.add_argument("controller", metavar="CONTROLLER", help="pd, smc or bsc")
    p.add_argument("--profile", default="lab", help="vehicle profile: lab (default), field or seed")
    p.add_argument("--train-cases", type=int, default=DEFAULT_TRAIN_CASES,
                   help=f"training cases N (default {DEFAULT_TRAIN_CASES})")
    p.add_argument("--train-seed", type=int, default=DEFAULT_TRAIN_SEED,
                   help=f"study seed of the training cases (default {DEFAULT_TRAIN_SEED}; not 1, the study's)")
    p.add_argument("--method", default="de", help=f"search: {' or '.join(METHODS)} (cmaes needs the cma package)")
    p.add_argument("--generations", type=int, default=DEFAULT_GENERATIONS,
                   help=f"generations after the first (default {DEFAULT_GENERATIONS})")
    p.add_argument("--population", type=int, default=DEFAULT_POPULATION,
                   help=f"members per generation, the start set among the first (default {DEFAULT_POPULATION}; "
                        f"at least {MIN_POPULATION})")
    p.add_argument("--seed", type=int, default=1, help="the search's own seed (default 1)")
    p.add_argument("--duration", type=float, default=None, help="flight time of every case, s (default the helix's)")
    add_cluster_arguments(p)
    p.add_argument("--out", default=None, metavar="FILE.json",
                   help="the gains file to write (default tuned-CONTROLLER-PROFILE.json)")
    p.set_defaults(func=cmd_tune)


def _check_out(path: Path) -> Path:
    from flightstack.cli import CliError

    if path.suffix.lower() != ".json":
        raise CliError(f"--out {path}: a gains file must end in .json (what --gains takes for a file)")
    if path.is_dir():
        raise CliError(f"--out {path} is a folder")
    if not path.parent.is_dir():
        raise CliError(f"--out {path}: no folder {path.parent}")
    return path


def cmd_tune(args: argparse.Namespace) -> int:
    """Run the search, write the gains file and print the outcome."""

    from flightstack.cli import CliError
    from flightstack.reference.helix import Helix
    from flightstack.study.runner import StudyError
    from flightstack.study.tune import TuneError, TuneSpec, check_spec, gains_document, run_tune, write_gains_file

    def say(text: str) -> None:
        print(text, flush=True)

    def warn(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    out = _check_out(Path(args.out or f"tuned-{args.controller}-{args.profile}.json"))
    try:
        spec = check_spec(TuneSpec(controller=args.controller, profile=args.profile, train_cases=args.train_cases,
                                   train_seed=args.train_seed, method=args.method, generations=args.generations,
                                   population=args.population, seed=args.seed,
                                   duration_s=Helix().duration_s if args.duration is None else args.duration))
        say(f"training cases: study cases 0..{spec.train_cases - 1} of seed {spec.train_seed} on {spec.profile}, the "
            "odd ones in the seed's wind step (held out: `flightstack study` defaults to seed 1, `flightstack "
            "compare` judges on profile seeds 1..N)")
        workers, tls = cluster_options(args)
        outcome = run_tune(spec, args.scheduler, workers, say=say, warn=warn, tls=tls)
    except (TuneError, StudyError) as exc:
        raise CliError(str(exc)) from None
    try:
        write_gains_file(out, gains_document(spec, outcome))
    except OSError as exc:
        raise CliError(f"cannot write {out}: {exc.strerror or exc}") from None
    worst = max(outcome.rows, key=lambda r: r["max_error_m"] if r["max_error_m"] == r["max_error_m"] else 1e9)
    print(f"{spec.controller} on {spec.profile}: training cost {outcome.start_cost:.4g} ({spec.start}) -> "
          f"{outcome.cost:.4g} after {outcome.evaluations} evaluations, {outcome.generations} generations, "
          f"{outcome.wall_s:.1f} s wall on {outcome.workers} worker(s)")
    print("  searched: " + ", ".join(f"{k} {v:.4g}" for k, v in outcome.searched.items()))
    print(f"  training cases: worst max error {worst['max_error_m']:.3g} m (case {worst['case']}), "
          f"{sum(r['diverged'] for r in outcome.rows)} of {len(outcome.rows)} diverged")
    print(f"gains file: {out}  (judge it on held-out seeds: flightstack compare --profile {spec.profile} "
          f"--controllers {spec.controller} --gains {out} --seeds 20)")
    return 0
