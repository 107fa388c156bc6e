"""`flightstack compare` as a user runs it: JSON keys, bad input, and --rerun (one recording per run)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import rerun as rr

from flightstack import compare as compare_module
from flightstack.control import controller_module
from flightstack.reference.helix import Helix
from flightstack.simulate import _runner, load_kernel, simulate
from sitl.wind import WindField

ROOT = Path(__file__).resolve().parents[1]


def compare(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "flightstack", "compare", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)


def test_json_has_one_row_per_run_with_the_issue_keys():
    done = compare("--json", "--controllers", "pd,bsc", "--duration", "35")
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    rows = out["rows"]
    assert set(out["load_s_by_controller"]) == {"pd", "bsc"}
    assert out["load_s"] == pytest.approx(sum(out["load_s_by_controller"].values())) and out["load_s"] >= 0
    assert out["runs_wall_seconds"] == pytest.approx(sum(r["wall_seconds"] for r in rows))
    assert out["total_wall_seconds"] >= out["load_s"] + out["runs_wall_seconds"]
    assert [(r["controller"], r["gains"], r["wind"]) for r in rows] == [
        (c, g, w) for c in ("pd", "bsc") for g in ("seed", "tuned") for w in (False, True)]
    for r in rows:
        for key in ("max_abs_error_m", "max_abs_yaw_error_rad", "rms_error_m", "max_abs_error_after_settle_m",
                    "sim_seconds", "wall_seconds"):
            assert key in r
        assert len(r["max_abs_error_m"]) == 3 and r["sim_seconds"] == pytest.approx(35.0)


@pytest.mark.parametrize("args,needle", [
    (["--radius", "-1"], "radius"), (["--controllers", "lqr"], "unknown controller"),
    (["--wind", "1,nan,2"], "finite"), (["--period", "0"], "period"), (["--rate", "7"], "rate"),
])
def test_bad_input_is_one_line_and_exit_2(args, needle):
    done = compare(*args)
    assert done.returncode == 2 and needle in done.stderr and "Traceback" not in done.stderr


def test_rerun_writes_one_recording_per_run(tmp_path):
    path = tmp_path / "compare.rrd"
    done = compare("--controllers", "smc", "--duration", "10", "--rerun", str(path))
    assert done.returncode == 0, done.stderr
    assert "kernel load (numba compile or cache load" in done.stdout and "4 runs in " in done.stdout
    recordings = rr.chunk.RrdReader(str(path)).recordings()
    assert len(recordings) == 4
    verify = subprocess.run([str(Path(sys.executable).parent / "rerun"), "rrd", "verify", str(path)],
                            capture_output=True, timeout=60)
    assert verify.returncode == 0


class FakeClock:
    """A clock that only moves when the test says so; every reading is logged with what happened before it."""

    def __init__(self) -> None:
        self.now = 0.0
        self.events: list[str] = []

    def __call__(self) -> float:
        self.events.append(f"clock {self.now:g}")
        return self.now


def test_per_run_times_exclude_the_kernel_load(monkeypatch):
    """GIVEN a kernel load that takes 100 s and runs that take 1 s (a fake clock moved by the fakes)
    WHEN compare() runs two controllers THEN both loads come before the first run, load_s is 200 s (100 s per
    controller) and every row's wall_seconds is exactly 1 s: no run is charged any of the load."""
    clock = FakeClock()
    real_simulate = compare_module.simulate

    def slow_load(name):
        clock.events.append(f"load {name}")
        clock.now += 100.0

    def one_second_run(name, gains, **kwargs):
        clock.events.append(f"run {name}")
        clock.now += 1.0
        return real_simulate(name, gains, **kwargs)

    monkeypatch.setattr(compare_module, "load_kernel", slow_load)
    monkeypatch.setattr(compare_module, "simulate", one_second_run)
    config = compare_module.CompareConfig(controllers=("pd", "bsc"), helix=Helix(duration_s=1.0, ramp_s=0.5))
    outcome = compare_module.compare(config, clock=clock)
    kinds = [e.split()[0] for e in clock.events if not e.startswith("clock")]
    assert kinds == ["load"] * 2 + ["run"] * 8, clock.events
    assert outcome.load_s_by_controller == {"pd": 100.0, "bsc": 100.0} and outcome.load_s == 200.0
    assert [r["wall_seconds"] for r in outcome.rows] == [1.0] * 8


def test_the_loaded_kernel_is_the_one_the_runs_use():
    """GIVEN load_kernel(c) WHEN simulate(c) flies the default helix THEN numba compiles no new specialisation
    of the loop: the load really took the first run's one-time cost (the argument types match)."""
    for name in ("pd", "smc", "bsc"):
        load_kernel(name)
        loop = _runner(controller_module(name))
        before = list(loop.signatures)
        assert before, f"load_kernel({name!r}) compiled nothing"
        simulate(name, "seed", helix=Helix(duration_s=1.0, ramp_s=0.5), wind=WindField.seed_step())
        assert list(loop.signatures) == before, f"simulate({name!r}) compiled another specialisation"
