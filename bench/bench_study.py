"""`flightstack study` throughput: runs per second per core for 50 s `lab` runs on a local Dask cluster of 1 and of 2
worker processes, the 1 -> 2 speed-up, and Dask's share of the wall time, beside a yardstick measured in the same
run (a fixed numpy + numba workload) so that figures from a loaded or another machine can be read against it.

Each measurement is a fresh study (robust gains, which fly the whole 50 s; pd, smc and bsc per case) in a temporary
folder. The kernels are loaded on every worker before the tasks (flightstack.study.runner), so "tasks" is the time
from the first task submitted to the last rows file written; Dask's share is the part of workers x tasks time not
spent inside the runs themselves (scheduling, serialisation, rows writing, the last tasks' tail).

    nice -n 10 .venv/bin/python bench/bench_study.py [--runs-per-worker 48] [--batch-runs 6]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

#: The yardstick: YARD_STEPS steps of a damped oscillator in numba plus YARD_MATMULS 200 x 200 products in numpy.
YARD_STEPS = 20_000_000
YARD_MATMULS = 200
YARD_SIZE = 200
YARD_SEED = 7
#: Controllers and gain set of the measured study.
CONTROLLERS = ("pd", "smc", "bsc")
GAINS = ("robust",)
PROFILE = "lab"
DURATION_S = 50.0


@njit(cache=True)
def _oscillator(steps: int) -> float:
    x, v, dt = 1.0, 0.0, 1e-4
    for _ in range(steps):
        a = -4.0 * x - 0.1 * v
        v += a * dt
        x += v * dt
    return x


#: The yardstick is the best of this many repetitions (the machine is shared: the others only add).
YARD_REPEATS = 3


def yardstick_ms() -> float:
    """Wall time of the fixed numba + numpy workload, best of YARD_REPEATS, ms (compiled before timing)."""
    _oscillator(10)
    rng = np.random.default_rng(YARD_SEED)
    m = rng.normal(size=(YARD_SIZE, YARD_SIZE))
    best = float("inf")
    for _ in range(YARD_REPEATS):
        start = time.perf_counter()
        _oscillator(YARD_STEPS)
        acc = m
        for _ in range(YARD_MATMULS):
            acc = np.tanh(acc @ m / YARD_SIZE)
        best = min(best, time.perf_counter() - start)
    return best * 1e3


def measure(workers: int, runs_per_worker: int, batch_runs: int) -> dict:
    """One fresh study of workers x runs_per_worker runs on a local cluster; its figures."""
    from flightstack.study.runner import make_spec, run_study

    cases = max(1, (workers * runs_per_worker) // len(CONTROLLERS))
    spec = make_spec(PROFILE, cases, 1, CONTROLLERS, GAINS, DURATION_S)
    with tempfile.TemporaryDirectory(prefix="bench-study-") as folder:
        outcome = run_study(spec, Path(folder) / "study", "local", workers, batch_runs=batch_runs,
                            say=lambda _text: None, warn=print)
    runs = outcome.flown
    busy = outcome.runs_wall_s / (outcome.workers * outcome.tasks_wall_s)
    return {"workers": outcome.workers, "runs": runs, "tasks": outcome.batches, "batch_runs": outcome.batch_runs,
            "wall_s": outcome.wall_s, "engine_start_s": outcome.engine_start_s,
            "kernel_load_s": outcome.kernel_load_s, "tasks_s": outcome.tasks_wall_s,
            "runs_own_s": outcome.runs_wall_s,
            "runs_per_s_per_core": runs / outcome.tasks_wall_s / outcome.workers,
            "runs_per_s_per_core_end_to_end": runs / outcome.wall_s / outcome.workers,
            "ms_per_run": 1e3 * outcome.runs_wall_s / runs, "cpu_ms_per_run": 1e3 * outcome.runs_cpu_s / runs,
            "dask_share": 1.0 - busy}


def main() -> int:
    """Measure 1 and 2 workers and print the figures beside the yardstick."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs-per-worker", type=int, default=48, help="runs per worker of each study")
    parser.add_argument("--batch-runs", type=int, default=6, help="runs per Dask task")
    args = parser.parse_args()
    from flightstack.simulate import load_kernel, load_profile_kernel

    for name in CONTROLLERS:  # fill numba's cache, so the workers only load
        load_kernel(name)
        load_profile_kernel(name, PROFILE)
    before = yardstick_ms()
    results = [measure(w, args.runs_per_worker, args.batch_runs) for w in (1, 2)]
    after = yardstick_ms()
    print(f"yardstick: {YARD_STEPS:,} numba oscillator steps + {YARD_MATMULS} numpy {YARD_SIZE}x{YARD_SIZE} "
          f"matmul+tanh, best of {YARD_REPEATS}: {before:.0f} ms before, {after:.0f} ms after the studies")
    print(f"{PROFILE} runs of {DURATION_S:g} s, controllers {','.join(CONTROLLERS)}, gains {','.join(GAINS)}, "
          f"{args.batch_runs} runs per task")
    header = (f"{'workers':>7}{'runs':>6}{'tasks':>6}{'ms/run':>8}{'CPU ms':>8}{'runs/s/core':>12}{'(end-to-end)':>13}"
              f"{'Dask share':>11}{'tasks s':>9}{'engine s':>9}{'kernels s':>10}{'wall s':>8}")
    print(header)
    for r in results:
        print(f"{r['workers']:>7}{r['runs']:>6}{r['tasks']:>6}{r['ms_per_run']:>8.1f}{r['cpu_ms_per_run']:>8.1f}"
              f"{r['runs_per_s_per_core']:>12.2f}{r['runs_per_s_per_core_end_to_end']:>13.2f}"
              f"{100 * r['dask_share']:>10.1f}%{r['tasks_s']:>9.2f}{r['engine_start_s']:>9.2f}"
              f"{r['kernel_load_s']:>10.2f}{r['wall_s']:>8.2f}")
    one, two = results
    speedup = (two["runs"] / two["tasks_s"]) / (one["runs"] / one["tasks_s"])
    print(f"1 -> 2 workers speed-up (runs/s in the tasks phase): {speedup:.2f}x")
    cpu_rate = 1e3 / two["cpu_ms_per_run"]
    print(f"per CPU second of a worker's thread: {cpu_rate:.2f} runs/s ({cpu_rate * DURATION_S:.0f}x real time); "
          "ms/run is wall time, CPU ms its worker thread's CPU time (the gap: other processes on the cores)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
