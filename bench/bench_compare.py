"""Wall time of the whole `flightstack compare` (12 runs) as a user runs it, start-up included.

    .venv/bin/python bench/bench_compare.py [--repeat 3]

Goal (issue 2): under 10 s. Each repeat starts a fresh process (import, loading the numba cache, compiling
the three loops, 12 runs, printing). The first repeat after an install also fills the numba cache; it is
printed separately as the cold figure.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def once() -> float:
    """Seconds for one `python -m flightstack compare --json` in a new process."""
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "flightstack", "compare", "--json"], cwd=ROOT, check=True,
                   stdout=subprocess.DEVNULL)
    return time.perf_counter() - start


def main() -> int:
    """Print cold and warm wall times."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    first = once()
    warm = [once() for _ in range(args.repeat)]
    print(f"compare, first run (may include filling the numba cache): {first:.2f} s")
    print(f"compare, warm cache: best {min(warm):.2f} s, worst {max(warm):.2f} s over {args.repeat} runs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
