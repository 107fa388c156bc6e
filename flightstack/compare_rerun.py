"""`flightstack compare --rerun FILE`: every batch run as its own recording in one .rrd, to compare the
controllers side by side in the viewer (like the seed's figures). Positions are logged in local NED like the
ground station's logs; time is `sim_time`; samples are thinned to LOG_RATE_HZ."""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from flightstack import frames
from flightstack.simulate import SimResult

LOG_RATE_HZ = 100.0


def blueprint() -> rrb.Blueprint:
    """3D view of the path against the reference, error and command series."""
    return rrb.Blueprint(rrb.Horizontal(
        rrb.Spatial3DView(origin="/world", name="helix"),
        rrb.Vertical(rrb.TimeSeriesView(origin="/errors", name="position error (m)"),
                     rrb.TimeSeriesView(origin="/control", name="u1 (N), u2 (N m)"))))


def write_run(path: Path, result: SimResult, wind: bool) -> None:
    """One run as one recording (its id names controller, gains and wind)."""
    run_id = f"{result.controller}-{result.gains}-{'wind' if wind else 'calm'}"
    rec = rr.RecordingStream("flightstack_compare", recording_id=run_id)
    rec.save(str(path), default_blueprint=blueprint())
    rec.send_recording_name(run_id)
    step = max(1, int(round(1.0 / (LOG_RATE_HZ * float(result.time_s[1] - result.time_s[0]))))) \
        if result.time_s.size > 1 else 1
    t = result.time_s[::step]
    pos = frames.enu_to_ned(result.position_m[::step])
    ref = frames.enu_to_ned(result.reference_m)
    rec.log("world", rr.ViewCoordinates.FRD, static=True)
    rec.log("world/reference", rr.LineStrips3D([ref[::10]]), static=True)
    times = [rr.TimeColumn("sim_time", duration=t)]
    rec.send_columns("world/path", times, rr.Points3D.columns(positions=pos))
    err = (result.reference_m - result.position_m)[::step]
    rec.log("errors", rr.SeriesLines(names=["e_x", "e_y", "e_z"]), static=True)
    rec.send_columns("errors", times, rr.Scalars.columns(scalars=err))
    cmd = result.command[::step]
    rec.log("control/thrust_n", rr.SeriesLines(names=["u1"]), static=True)
    rec.send_columns("control/thrust_n", times, rr.Scalars.columns(scalars=cmd[:, 0]))
    rec.log("control/torque_n_m", rr.SeriesLines(names=["tau_x", "tau_y", "tau_z"]), static=True)
    rec.send_columns("control/torque_n_m", times, rr.Scalars.columns(scalars=cmd[:, 1:4]))
    rec.flush()
    rec.disconnect()


def write_all(target: str | Path, runs: list[tuple[SimResult, bool]]) -> Path:
    """All runs into one .rrd at target (each a recording), merged with the rerun CLI of the same wheel."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        parts = []
        for k, (result, wind) in enumerate(runs):
            part = Path(tmp) / f"run{k:02d}.rrd"
            write_run(part, result, wind)
            parts.append(str(part))
        rerun_cli = Path(sys.executable).parent / "rerun"
        done = subprocess.run([str(rerun_cli), "rrd", "merge", *parts, "-o", str(target)], capture_output=True,
                              text=True, timeout=120)
        if done.returncode != 0:
            raise OSError(f"rerun rrd merge failed: {done.stderr.strip()[-300:]}")
    return target


__all__ = ["write_all", "write_run", "np"]
