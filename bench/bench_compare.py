"""Wall time of the whole `flightstack compare` (12 runs) as a user runs it, start-up included.

    .venv/bin/python bench/bench_compare.py [--repeat 3]

Goal (issue 2): under 10 s. Each repeat starts a fresh process (import, loading the numba cache, compiling
the three loops, 12 runs, printing). The first repeat after an install also fills the numba cache; it is
printed separately as the cold figure. Besides the process's wall time each line shows what compare's JSON
reports: the one-time kernel load (numba compile or cache load, `load_s`) and the 12 runs without it, with
the slowest and fastest run in x real time.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def once() -> tuple[float, dict]:
    """Seconds for one `python -m flightstack compare --json` in a new process, and its JSON."""
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "flightstack", "compare", "--json"], cwd=ROOT, check=True,
                          stdout=subprocess.PIPE, text=True)
    return time.perf_counter() - start, json.loads(done.stdout)


def describe(wall: float, out: dict) -> str:
    speeds = [r["sim_seconds"] / r["wall_seconds"] for r in out["rows"]]
    return (f"{wall:.2f} s (kernel load {out['load_s']:.2f} s, {len(speeds)} runs {out['runs_wall_seconds']:.2f} s, "
            f"{min(speeds):.0f}x-{max(speeds):.0f}x real time per run)")


def main() -> int:
    """Print cold and warm wall times."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    first = once()
    print(f"compare, first run (may include filling the numba cache): {describe(*first)}", flush=True)
    warm = [once() for _ in range(args.repeat)]
    for run in warm:
        print(f"compare, warm cache: {describe(*run)}", flush=True)
    walls = [w for w, _ in warm]
    print(f"compare, warm cache: best {min(walls):.2f} s, worst {max(walls):.2f} s over {args.repeat} runs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
