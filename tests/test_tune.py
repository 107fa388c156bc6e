"""`flightstack tune` over a local Dask cluster: a tiny search writes a gains file that --gains takes and whose
training cost is no worse than the start's; bad input is one line and exit 2, writing nothing."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from flightstack.cli import main
from flightstack.control.gains_file import load_gains_file
from flightstack.study.tune import (
    FAIL_COST,
    SPACE,
    TrainingCost,
    TuneSpec,
    gains_of,
    run_cost,
    start_vector,
    training_cases,
)

#: The tiny search: 2 generations of 5 members (differential evolution's least) on 2 cases of a 3 s lab flight.
TINY = ["--profile", "lab", "--train-cases", "2", "--generations", "2", "--population", "5", "--duration", "3",
        "--workers", "1"]


def test_a_tiny_tune_writes_a_gains_file_no_worse_than_the_start(tmp_path, capsys):
    """GIVEN pd's tuned set (which crashes the lab vehicle) as the start WHEN a tiny tune runs on a local cluster
    THEN it names its training seed as held out from the study's, the gains file loads as --gains does, its
    training cost (recomputed here from the file's gains) is <= the start's, the start diverged and the result not,
    and compare flies the file."""
    from flightstack.control import controller_module

    out = tmp_path / "pd.json"
    assert main(["tune", "pd", *TINY, "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "seed 1001" in text and "held out" in text
    controller, gains = load_gains_file(out)
    doc = json.loads(out.read_text())
    assert controller == "pd" and doc["tune"]["train_seed"] == 1001 and doc["tune"]["cost"] <= doc["tune"]["start_cost"]
    spec = TuneSpec("pd", "lab", 2, 1001, "de", 2, 5, 1, 3.0)
    start = controller_module("pd").GAINS.values("tuned")
    cost = TrainingCost("pd", start, tuple(training_cases(spec)))
    start_rows = cost.rows(start_vector("pd", start))
    assert any(r["diverged"] for r in start_rows) and max(map(run_cost, start_rows)) == doc["tune"]["start_cost"]
    rows = cost.rows(start_vector("pd", gains))
    assert gains_of("pd", start, start_vector("pd", gains)) == pytest.approx(gains)
    assert not any(r["diverged"] for r in rows)
    assert max(map(run_cost, rows)) == pytest.approx(doc["tune"]["cost"])
    assert doc["tune"]["cost"] < doc["tune"]["start_cost"]
    assert main(["compare", "--profile", "lab", "--controllers", "pd", "--gains", str(out), "--seeds", "1",
                 "--duration", "3", "--ramp", "1.5", "--json"]) == 0
    compared = json.loads(capsys.readouterr().out)["rows"]
    assert {r["gains"] for r in compared} == {str(out)}


def test_the_cost_counts_divergence_as_failure_and_penalises_effort_yaw_and_saturation():
    """GIVEN a lab run's row WHEN its cost is taken THEN it is the goal ratio plus the penalties, each penalty
    raises it, and a diverged run costs more than FAIL_COST, an earlier divergence more."""
    row = {"duration_s": 10.0, "diverged": False, "diverged_at_s": float("nan"), "wind_kind": "none",
           "profile": "lab", "max_error_m": 0.015, "rms_error_m": 0.01, "max_yaw_error_rad": 0.0,
           "torque_variation_n_m_per_s": 0.0, "saturation_s": 0.0}
    assert run_cost(row) == pytest.approx(0.5)
    for key, value in (("max_yaw_error_rad", 0.5), ("torque_variation_n_m_per_s", 1.0), ("saturation_s", 5.0)):
        assert run_cost({**row, key: value}) > run_cost(row)
    assert run_cost({**row, "wind_kind": "step"}) == pytest.approx(0.15)
    late, early = ({**row, "diverged": True, "diverged_at_s": t} for t in (8.0, 2.0))
    assert FAIL_COST < run_cost(late) < run_cost(early)
    assert set(SPACE) == {"pd", "smc", "bsc"}


@pytest.mark.parametrize("args,needle", [
    (["pd", "--train-seed", "1"], "must not be the study's default seed 1"),
    (["xyz"], "unknown controller 'xyz'"),
    (["pd", "--profile", "moon"], "unknown profile 'moon'"),
    (["pd", "--method", "ga"], "unknown --method 'ga'"),
    (["pd", "--population", "4"], "--population must be between 5"),
    (["pd", "--train-cases", "0"], "--train-cases must be between 1"),
    (["pd", "--generations", "0"], "--generations must be between 1"),
    (["pd", "--duration", "0.1"], "--duration"),
    (["pd", "--scheduler", "udp://1.2.3.4"], "--scheduler must be local"),
    (["pd", "--scheduler", "tls://127.0.0.1:1"], "a tls:// scheduler needs --tls-ca, --tls-cert and --tls-key"),
    (["pd", "--tls-ca", "ca.pem"], "go together"),
    (["pd", "--out", "gains.txt"], "must end in .json"),
    (["pd", "--out", "no/such/folder/g.json"], "no folder"),
])
def test_bad_input_is_one_line_and_exit_2(capsys, tmp_path, monkeypatch, args, needle):
    """GIVEN a training seed that is the study's, an unknown controller, profile or method, a population below
    differential evolution's 5, no cases or generations, a too short flight, a bad scheduler or a gains file name
    that --gains would not take WHEN tune starts THEN it exits 2 with one line naming the problem and writes
    nothing."""
    monkeypatch.chdir(tmp_path)
    assert main(["tune", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0] and "Traceback" not in err[0], err
    assert list(Path(tmp_path).iterdir()) == []


def test_cmaes_without_the_cma_package_is_refused_in_one_line(capsys, tmp_path, monkeypatch):
    """GIVEN no cma package (the import fails) WHEN tune is asked for --method cmaes THEN one line says what to
    install or use instead, exit 2."""
    import builtins

    real_import = builtins.__import__

    def no_cma(name, *args, **kwargs):
        if name == "cma":
            raise ImportError("no cma")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_cma)
    monkeypatch.chdir(tmp_path)
    assert main(["tune", "pd", "--method", "cmaes"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "needs the cma package" in err[0] and "--method de" in err[0]
