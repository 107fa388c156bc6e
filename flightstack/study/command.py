"""`flightstack study`: the command line of a robustness study (flightstack.study.runner does the work)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from flightstack.study.cases import MAX_DURATION_S, MIN_DURATION_S

#: Default study folder.
DEFAULT_OUT = "study"


def add_cluster_arguments(p) -> None:
    """--scheduler, --tls-ca / --tls-cert / --tls-key and --workers: the Dask cluster a study or a tuning runs on."""
    p.add_argument("--scheduler", default="local",
                   help="local (a cluster of worker processes on 127.0.0.1, default), or tcp://HOST:PORT or "
                        "tls://HOST:PORT (with --tls-ca/--tls-cert/--tls-key) of a running `dask scheduler`")
    p.add_argument("--tls-ca", default=None, metavar="FILE",
                   help="tls:// scheduler: the CA certificate (PEM) that signed the cluster's certificates")
    p.add_argument("--tls-cert", default=None, metavar="FILE", help="tls:// scheduler: this client's certificate")
    p.add_argument("--tls-key", default=None, metavar="FILE", help="tls:// scheduler: this client's private key")
    p.add_argument("--workers", type=int, default=None,
                   help="worker processes of the local cluster (default: the CPU count)")


def cluster_options(args) -> tuple[int, object]:
    """(worker processes, runner.TlsFiles or None) of add_cluster_arguments' options; StudyError when the three TLS
    files are not given together."""
    import os

    from flightstack.study.runner import StudyError, TlsFiles

    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    given = [args.tls_ca, args.tls_cert, args.tls_key]
    if any(given) and not all(given):
        raise StudyError("--tls-ca, --tls-cert and --tls-key go together")
    return workers, TlsFiles(*given) if all(given) else None


def add_parser(sub) -> None:
    """Register `flightstack study` on the subcommands of flightstack's parser."""
    p = sub.add_parser("study", help="fly many cases x controllers x gain sets on Dask, rows to Parquet",
                       description="Draw N cases of a profile (wind, turbulence, model error, sensor seed, helix "
                                   "variations; flightstack.study.cases), fly each with every controller x gain set "
                                   "in batch on a Dask cluster, write one Parquet file per finished batch under "
                                   "--out, and print the summary (also summary.json and errors.png there).")
    p.add_argument("--profile", default="lab", help="vehicle profile: seed, lab (default) or field")
    p.add_argument("--cases", type=int, default=20, help="number of cases N (default 20)")
    p.add_argument("--seed", type=int, default=1, help="study seed S: case k is drawn from (S, k) alone (default 1)")
    p.add_argument("--controllers", default="pd,smc,bsc", help="comma-separated subset of pd,smc,bsc")
    p.add_argument("--gains", default="seed,tuned,robust",
                   help="comma-separated gain sets: seed, tuned, robust or FILE.json (default seed,tuned,robust)")
    p.add_argument("--duration", type=float, default=None,
                   help=f"flight time of every case, s ({MIN_DURATION_S:g} .. {MAX_DURATION_S:g}; default the "
                        "helix's 50 s)")
    p.add_argument("--trajectories", default="helix",
                   help="comma-separated shapes the cases pick among: helix (default), lemniscate (figure eight)")
    add_cluster_arguments(p)
    p.add_argument("--batch-runs", type=int, default=None,
                   help="runs per Dask task (default: about 1000 simulated seconds, at least 4 tasks per worker)")
    p.add_argument("--out", default=DEFAULT_OUT, help=f"study folder (default ./{DEFAULT_OUT})")
    p.add_argument("--rerun-worst", default=None, metavar="FILE.rrd",
                   help="fly the worst run of each controller x gain set again with compare --rerun's logging, one "
                        "recording each in FILE.rrd")
    p.add_argument("--resume", action="store_true",
                   help="finish the study in --out: fly only the runs without a row")
    p.set_defaults(func=cmd_study)


def _names(text: str) -> tuple[str, ...]:
    return tuple(part.strip() for part in text.split(",") if part.strip())


def cmd_study(args: argparse.Namespace) -> int:
    """Run the study and print its summary."""

    from flightstack.cli import CliError
    from flightstack.reference.helix import Helix
    from flightstack.study import report
    from flightstack.study.runner import StudyError, make_spec, run_study

    def warn(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    def say(text: str) -> None:
        print(text, flush=True)

    try:
        spec = make_spec(args.profile, args.cases, args.seed, _names(args.controllers), _names(args.gains),
                         Helix().duration_s if args.duration is None else args.duration, _names(args.trajectories))
        workers, tls = cluster_options(args)
        target = None
        if args.rerun_worst is not None:
            from flightstack.study.rerun import check_target

            try:
                target = check_target(args.rerun_worst)
            except ValueError as exc:
                raise StudyError(str(exc)) from None
        outcome = run_study(spec, Path(args.out), args.scheduler, workers, args.resume, args.batch_runs,
                            say=say, warn=warn, tls=tls)
    except StudyError as exc:
        raise CliError(str(exc)) from None
    summary = report.summarise(outcome.rows, spec.controllers, spec.gains)
    out = Path(args.out)
    report.write_summary(out, summary, spec.manifest())
    report.draw_figure(out, outcome.rows, summary)
    print(report.format_summary(summary))
    runs_text = f"{outcome.flown} runs flown in this session" + (
        f" ({outcome.already} were done before)" if outcome.already else "")
    rate = outcome.flown / outcome.wall_s if outcome.wall_s > 0 else 0.0
    print(f"\n{runs_text}, {outcome.wall_s:.1f} s wall ({rate:.1f} runs/s; engine start "
          f"{outcome.engine_start_s:.1f} s, kernel load {outcome.kernel_load_s:.1f} s, tasks "
          f"{outcome.tasks_wall_s:.1f} s on {outcome.workers} worker(s); runs' own time {outcome.runs_wall_s:.1f} s)")
    print(f"rows: {out}/rows-*.parquet; summary: {out / report.SUMMARY_FILE}; figure: {out / report.FIGURE_FILE}")
    if target is not None and outcome.rows:
        from flightstack.study.rerun import rerun_worst

        try:
            _path, picked = rerun_worst(outcome.rows, spec.gains_for, target)
        except OSError as exc:
            raise CliError(f"cannot write {target}: {exc}") from None
        worst = ", ".join(f"{r['controller']} {r['gains']} case {r['case']}" for r in picked)
        print(f"worst runs flown again ({worst}): {target} (one recording each): .venv/bin/rerun {target}")
    return 0
