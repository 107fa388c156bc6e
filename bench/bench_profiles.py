"""Speed of one batch helix run (50 s at 1 kHz) per vehicle profile, in x real time (issue 11).

    .venv/bin/python bench/bench_profiles.py [--repeat 5] [--controller pd]

Goals (issue 11): the `seed` profile >= 800x real time; `field` (rotors, sensors, the EKF, turbulence) >= 300x.
The field run's 10 s preflight (the vehicle standing while the estimator aligns and the GPS gets its fix) is sim
time too: the figure is (preflight + flight) sim seconds over the run's wall time, and the flight alone is
printed beside it. Kernels are loaded first (not timed); the best of --repeat runs is reported, with the
yardstick (20,000 pymavlink HEARTBEAT encode+parse, as bench_latency prints) measured in the same process.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MAVLINK20", "1")

from flightstack.profiles import PROFILES, draw_case  # noqa: E402
from flightstack.reference.helix import Helix  # noqa: E402
from flightstack.simulate import load_kernel, load_profile_kernel, simulate_case  # noqa: E402
from sitl.wind import WindField  # noqa: E402

GOALS = {"seed": 800.0, "lab": None, "field": 300.0}


def yardstick_ms() -> float:
    """Milliseconds for 20,000 pymavlink HEARTBEAT encode+parse (this machine's pure-Python speed)."""
    from pymavlink.dialects.v20 import common as mavlink

    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    start = time.perf_counter()
    for _ in range(20000):
        buf = mav.heartbeat_encode(2, 12, 0, 0, 4).pack(mav)
        mav.parse_char(buf)
    return 1000 * (time.perf_counter() - start)


def main() -> int:
    """Print each profile's best x real time."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--controller", default="pd")
    args = parser.parse_args()
    print(f"yardstick: 20,000 pymavlink HEARTBEAT encode+parse in {yardstick_ms():.0f} ms")
    helix = Helix()
    for name, prof in PROFILES.items():
        load_kernel(args.controller)
        load_profile_kernel(args.controller, name)
        best = None
        for k in range(args.repeat):
            result = simulate_case(args.controller, "seed", draw_case(prof, 1 + k), helix=helix,
                                   wind=WindField.seed_step())
            if best is None or result.wall_seconds < best.wall_seconds:
                best = result
        flight_s = best.sim_seconds
        total_s = flight_s + prof.preflight_s
        goal = GOALS.get(name)
        speed = total_s / best.wall_seconds
        verdict = "" if goal is None else f" (goal >= {goal:g}x: {'met' if speed >= goal else 'NOT met'})"
        print(f"{name}: {total_s / best.wall_seconds:.0f}x real time ({total_s:g} sim s in {best.wall_seconds:.3f} s; "
              f"the flight alone {flight_s / best.wall_seconds:.0f}x){verdict}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
