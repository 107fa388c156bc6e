"""The README's demo path on an empty compile cache, as a new user's first run: no loop stall after ready.

Regression (issue 10): on a fresh machine the vehicle compiled its mission-path kernels when AUTO.MISSION first
started and its loop stopped for seconds (no HEARTBEAT: `groundstation fly` failed with "link lost"). Every
test after the first ran with a warm cache, so the suite never saw it. Each test here gets its own empty
FLIGHTSTACK_CACHE; the vehicle must do all its compiling before its ready line, and its counters' longest gap
between two loop iterations after ready (`max_loop_gap_ms`) must stay <= 50 ms through a mission flight with
CTRL_TYPE switches in flight, and through an offboard flight.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from support.mavclient import MavClient  # noqa: E402
from support.vehicle import ROOT, VehicleProcess, free_udp_port  # noqa: E402

MAX_LOOP_GAP_MS = 50.0


def gap_report(counters: dict) -> str:
    """The longest loop gap and the CPU the vehicle used in it (little CPU: it was not running, not stalled)."""
    return f"max loop gap {counters['max_loop_gap_ms']} ms, {counters['max_loop_gap_cpu_ms']} ms of it on the CPU"


def cold_env(cache: Path) -> dict[str, str]:
    """The environment with an empty compile cache of its own (and no NUMBA_CACHE_DIR that would win over it)."""
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["FLIGHTSTACK_CACHE"] = str(cache)
    env["MAVLINK20"] = "1"
    return env


def start_fly(env: dict[str, str], port: int, log_dir: Path, *extra: str) -> subprocess.Popen:
    """`groundstation fly` as the demo runs it (its own process)."""
    return subprocess.Popen([sys.executable, "-m", "groundstation", "fly", "--connect", f"udpin:127.0.0.1:{port}",
                             "--log-dir", str(log_dir), "--json", *extra], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def cold_vehicle(env: dict[str, str], fly_port: int, control_port: int) -> VehicleProcess:
    """The emulator at the demo's speedup, sending to the ground station, plus a link for a second client."""
    return VehicleProcess("--mavlink", f"udpout:127.0.0.1:{fly_port}", "--mavlink",
                          f"udpin:127.0.0.1:{control_port}", "--speedup", "10", "--duration", "1000", env=env)


@pytest.mark.timeout(400)
def test_cold_cache_mission_flight_with_controller_switches_never_stalls(tmp_path):
    """GIVEN an empty compile cache WHEN the vehicle starts, `groundstation fly` flies the helix mission and a
    second client switches CTRL_TYPE pd -> smc -> bsc in flight THEN the flight succeeds (exit 0, within 5 cm),
    the vehicle said it was compiling before ready, and no loop iteration after ready waited > 50 ms."""
    env = cold_env(tmp_path / "cache")
    fly_port, control_port = free_udp_port(), free_udp_port()
    v = cold_vehicle(env, fly_port, control_port)
    try:
        fly = start_fly(env, fly_port, tmp_path)  # the whole 50 s helix (200 waypoints), as the demo flies it
        gcs = MavClient(control_port)
        try:
            gcs.connect(timeout_s=60)
            gcs.wait_mode("AUTO.MISSION", timeout_s=120)
            for ctrl_type in (1, 2):  # smc, then bsc, a few sim seconds apart, during the helix
                gcs.wait_sim(3.0)
                gcs.set_param_int("CTRL_TYPE", ctrl_type)
        finally:
            gcs.close()
        out, err = fly.communicate(timeout=200)
        assert fly.returncode == 0, err[-2000:]
        result = json.loads(out)
        assert result["ok"] and result["max_cross_track_m"] <= 0.05
        counters = v.counters()
    finally:
        v.stop()
    assert "flightstack: compiling (first run" in v.stderr_text  # said so, on the cold cache
    assert counters["max_loop_gap_ms"] <= MAX_LOOP_GAP_MS, gap_report(counters)
    assert counters["server"]["handler_errors"] == 0


@pytest.mark.timeout(400)
def test_cold_cache_offboard_flight_never_stalls(tmp_path):
    """GIVEN an empty compile cache WHEN `groundstation fly --via offboard` flies the helix THEN exit 0 within 5 cm
    and no loop iteration after ready waited > 50 ms."""
    env = cold_env(tmp_path / "cache")
    fly_port, control_port = free_udp_port(), free_udp_port()
    v = cold_vehicle(env, fly_port, control_port)
    try:
        fly = start_fly(env, fly_port, tmp_path, "--via", "offboard", "--duration", "15")
        out, err = fly.communicate(timeout=200)
        assert fly.returncode == 0, err[-2000:]
        assert json.loads(out)["max_cross_track_m"] <= 0.05
        counters = v.counters()
    finally:
        v.stop()
    assert counters["max_loop_gap_ms"] <= MAX_LOOP_GAP_MS, gap_report(counters)
