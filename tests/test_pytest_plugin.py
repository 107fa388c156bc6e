"""The pytest plugin users get with the package (issue 14, item 1): a user's own test file, outside the repository,
using only the `flightstack_vehicle` fixture and pymavlink, run by `python -m pytest` in a subprocess."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pytestmark = pytest.mark.timeout(300)

USER_TEST = '''
import json
import os

import pytest
from pymavlink import mavutil

pytestmark = pytest.mark.flightstack(speedup=10)


def wait(master, kind, predicate=lambda m: True, timeout_s=60):
    while True:
        m = master.recv_match(type=kind, blocking=True, timeout=timeout_s)
        assert m is not None, f"no {kind}"
        if predicate(m):
            return m


def test_arm_take_off_and_land(flightstack_vehicle):
    vehicle = flightstack_vehicle(controller="smc")
    with open(os.environ["PID_FILE"], "a") as f:
        f.write(f"{vehicle.pid}\\n")
    master = mavutil.mavlink_connection(vehicle.mavlink_url, source_system=255)
    master.wait_heartbeat(timeout=30)
    wait(master, "SYS_STATUS", lambda m: m.onboard_control_sensors_health & (1 << 28))
    master.mav.command_long_send(vehicle.sysid, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    wait(master, "HEARTBEAT", lambda m: m.base_mode & 128)
    master.mav.command_long_send(vehicle.sysid, 1, 22, 0, *[float("nan")] * 7)
    wait(master, "LOCAL_POSITION_NED", lambda m: m.z < -2.0)
    master.mav.command_long_send(vehicle.sysid, 1, 21, 0, *[float("nan")] * 7)
    wait(master, "HEARTBEAT", lambda m: not m.base_mode & 128)
    assert vehicle.counters()["sim_time_s"] > 0.0
'''

FAILING_TEST = '''
def test_that_fails(flightstack_vehicle):
    vehicle = flightstack_vehicle(speedup=5)
    assert vehicle.alive()
    assert False, "the user's assertion"
'''


def run_user_tests(tmp_path, source: str) -> tuple[subprocess.CompletedProcess, list[int]]:
    """Write source as a user's test file in tmp_path (outside the repository) and run pytest on it there."""
    folder = tmp_path / "user_project"
    folder.mkdir()
    (folder / "test_user.py").write_text(textwrap.dedent(source))
    pid_file = tmp_path / "pids.txt"
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTEST_ADDOPTS")}
    env["PID_FILE"] = str(pid_file)
    done = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "test_user.py"],
                          cwd=folder, env=env, capture_output=True, text=True, timeout=280)
    pids = [int(p) for p in pid_file.read_text().split()] if pid_file.exists() else []
    return done, pids


def alive(pid: int) -> bool:
    """The process exists and is not a zombie (Linux /proc)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rpartition(")")[2].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_a_users_pymavlink_test_flies_a_vehicle_and_leaves_none_behind(tmp_path):
    """GIVEN a user's test file outside the repository that asks the plugin for a vehicle (marker: speedup 10) and
    flies it with pymavlink (connect, arm, take off, land)
    WHEN `python -m pytest` runs it in a subprocess
    THEN it passes, and the vehicle process it started is gone afterwards."""
    done, pids = run_user_tests(tmp_path, USER_TEST)
    assert done.returncode == 0, done.stdout + done.stderr
    assert len(pids) == 1 and not alive(pids[0])


def readme_examples() -> str:
    """The README's plugin examples (the python blocks after each `<!-- plugin-example` line), as one file."""
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    blocks = []
    for part in text.split("<!-- plugin-example")[1:]:
        code = part.split("```python\n", 1)[1].split("```", 1)[0]
        blocks.append(code)
    return "\n\n".join(blocks)


def test_the_readme_s_user_tests_pass_as_written(tmp_path):
    """GIVEN the README's two example user tests (pymavlink and MAVSDK), copied as they are into a user's file
    WHEN pytest runs it
    THEN both pass."""
    source = readme_examples()
    assert source.count("def test_") == 2
    done, _ = run_user_tests(tmp_path, source)
    assert done.returncode == 0 and "2 passed" in done.stdout, done.stdout + done.stderr


def test_a_failing_users_test_shows_the_vehicles_output(tmp_path):
    """GIVEN a user's test that starts a vehicle and then fails
    WHEN pytest runs it
    THEN the report shows the user's assertion and the vehicle's output (its ready line) in a section of its own."""
    done, _ = run_user_tests(tmp_path, FAILING_TEST)
    assert done.returncode == 1
    assert "the user's assertion" in done.stdout
    assert "flightstack vehicle 0" in done.stdout and "flightstack ready" in done.stdout, done.stdout
