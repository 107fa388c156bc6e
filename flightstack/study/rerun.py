"""`flightstack study --rerun-worst FILE.rrd`: the worst run of each controller x gain set, flown again here with
`compare --rerun`'s full logging (flightstack.compare_rerun), one recording per run in one .rrd.

The worst run of a group is a diverged one (the earliest divergence) if any, else the one with the largest max
error; flying it again from its case description gives the same flight (a study's run is a pure function of it).
"""

from __future__ import annotations

import math
from pathlib import Path

from flightstack.study.cases import CaseDescription, Gains


def _badness(row: dict) -> tuple[int, float]:
    """Sort key, larger is worse: diverged first (earlier worse), then the max error (NaN counts as infinite)."""
    if row["diverged"]:
        at = row["diverged_at_s"]
        return 1, -(at if math.isfinite(at) else 0.0)
    err = row["max_error_m"]
    return 0, err if math.isfinite(err) else math.inf


def worst_runs(rows: list[dict]) -> list[dict]:
    """The worst row of each (controller, gains) group, in the order the groups first appear."""
    worst: dict[tuple[str, str], dict] = {}
    for row in rows:
        key = (row["controller"], row["gains"])
        if key not in worst or _badness(row) > _badness(worst[key]):
            worst[key] = row
    return list(worst.values())


def check_target(path: str) -> Path:
    """The .rrd target if it can be written (ends in .rrd, its folder exists); ValueError with one line otherwise."""
    target = Path(path)
    if target.suffix != ".rrd":
        raise ValueError(f"--rerun-worst {path}: the recording file must end in .rrd")
    if target.is_dir() or not target.parent.is_dir():
        raise ValueError(f"--rerun-worst {path}: not a file in an existing folder")
    return target


def rerun_worst(rows: list[dict], gains_for, target: Path) -> tuple[Path, list[dict]]:
    """Fly the worst run of each group again and write them to target (one recording each, named
    controller-gains-case k); (target, the rows re-flown). gains_for(controller, label) gives what a task carries."""
    import dataclasses

    from flightstack.compare_rerun import write_all
    from flightstack.simulate import simulate_case

    picked = worst_runs(rows)
    runs = []
    for row in picked:
        desc = CaseDescription.from_dict(row)
        gains: Gains = gains_for(row["controller"], row["gains"])
        label, values = (gains, gains) if isinstance(gains, str) else gains
        result = simulate_case(row["controller"], values, desc.sim_case(), helix=desc.reference(), wind=desc.wind(),
                               gains_label=label)
        # the recording's id names controller, gains and case (compare_rerun names the wind; the case says more)
        result = dataclasses.replace(result, gains=f"{label}-case{desc.case}")
        runs.append((result, desc.wind_kind != "none"))
    return write_all(target, runs), picked


__all__ = ["check_target", "rerun_worst", "worst_runs"]
