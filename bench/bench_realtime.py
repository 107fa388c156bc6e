"""Real-time factor of one 50 s default-helix run at 1 kHz per controller (tuned gains), single process.

    .venv/bin/python bench/bench_realtime.py

Goal (issue 2): at least 200x real time per run on a 2-core machine. The first run of each controller
compiles its loop and is not counted; the figure is the best of five.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flightstack.control import controller_modules  # noqa: E402
from flightstack.simulate import simulate  # noqa: E402
from sitl.wind import WindField  # noqa: E402


def main() -> int:
    """Print the real-time factor per controller."""
    print(f"{'controller':<12}{'sim s':>8}{'wall s':>10}{'x real time':>14}")
    for name in controller_modules():
        simulate(name, "tuned")  # compile
        runs = [simulate(name, "tuned", wind=WindField.seed_step()) for _ in range(5)]
        best = min(r.wall_seconds for r in runs)
        print(f"{name:<12}{runs[0].sim_seconds:8.1f}{best:10.4f}{runs[0].sim_seconds / best:14.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
