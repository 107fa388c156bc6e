"""`flightstack compare` as a user runs it: JSON keys, bad input, and --rerun (one recording per run)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import rerun as rr

ROOT = Path(__file__).resolve().parents[1]


def compare(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "flightstack", "compare", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)


def test_json_has_one_row_per_run_with_the_issue_keys():
    done = compare("--json", "--controllers", "pd,bsc", "--duration", "35")
    assert done.returncode == 0, done.stderr
    rows = json.loads(done.stdout)["rows"]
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
    recordings = rr.chunk.RrdReader(str(path)).recordings()
    assert len(recordings) == 4
    verify = subprocess.run([str(Path(sys.executable).parent / "rerun"), "rrd", "verify", str(path)],
                            capture_output=True, timeout=60)
    assert verify.returncode == 0
