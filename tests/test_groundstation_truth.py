"""End to end over loopback on the realistic `field` profile: `groundstation fly` logs the vehicle's ground truth
(HIL_STATE_QUATERNION) beside its estimate (the telemetry), and the truth holds the helix within the issue's goal."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from groundstation.cli import main
from groundstation.fly import TRUTH_RATE_HZ
from groundstation.summary import E_ERRORS, E_TRUTH_ERRORS, read_log, summarize

sys.path.insert(0, str(Path(__file__).parent))
from support.vehicle import VehicleProcess, free_udp_port  # noqa: E402
from test_groundstation_e2e import fly, verify  # noqa: E402

#: A held-out case of the field profile (the gains were tuned on others).
FIELD_SEED = "7"
#: Vehicle time per wall time. A mission flies itself: 20. Offboard setpoints must reach the vehicle within
#: COM_OF_LOSS_T (1 s of vehicle time), and the ground station, logging the truth at 50 Hz beside the estimate,
#: stalls for 100 ms now and then: 5 (a CI run at 10x lost OFFBOARD before the helix; `fly` now says so).
SPEEDUP = {"mission": "20", "offboard": "5"}
#: Helix waypoints of the mission (few: the upload is not what is tested here).
MISSION_POINTS = "20"
#: The issue's goal for the truth's cross-track RMS over the helix (m).
TRUTH_RMS_GOAL_M = 0.3
#: Fraction of TRUTH_RATE_HZ (of vehicle time) the logged truth must reach over the helix window.
MIN_RATE_FRACTION = 0.9
#: Wall seconds for the whole ground-station run (a cold compile cache is paid by the vehicle's start, which
#: VehicleProcess waits for; the flight itself is ~5-10 s at SPEEDUP).
FLY_TIMEOUT_S = 240.0
#: Largest time (s) between a truth sample and the estimate it is compared with: half a 50 Hz period.
PAIR_S = 0.5 / TRUTH_RATE_HZ
TRUTH_KEYS = ("truth_samples", "truth_duration_s", "truth_max_cross_track_m", "truth_rms_cross_track_m",
              "truth_mean_cross_track_m", "truth_logged", "truth_status")


@pytest.mark.timeout(600)
@pytest.mark.parametrize("via", ["mission", "offboard"])
def test_a_field_flight_logs_the_truth_beside_the_estimate_and_the_truth_holds_the_helix(tmp_path, via, capsys):
    """GIVEN `flightstack run --profile field --seed 7` (held out; it flies on its EKF's estimate) on loopback
    WHEN `groundstation fly --via {mission,offboard}` flies the default helix
    THEN it exits 0 without a word about missing truth; the .rrd verifies and holds the estimate (world/path,
    errors/cross_track_m) and the truth (world/truth_path at ~50 Hz of vehicle time, errors/truth/cross_track_m),
    which differ; `groundstation summary` recomputes the live truth figures exactly; the truth's cross-track RMS
    over the helix is within the issue's 0.3 m."""
    port = free_udp_port()
    extra = ["--points", MISSION_POINTS] if via == "mission" else []
    with VehicleProcess("--profile", "field", "--seed", FIELD_SEED, "--mavlink", f"udpout:127.0.0.1:{port}",
                        "--speedup", SPEEDUP[via], "--duration", "1800"):
        done = fly(port, tmp_path, "--via", via, *extra, timeout_s=FLY_TIMEOUT_S)
    assert done.returncode == 0, done.stderr
    assert "no ground truth" not in done.stderr
    live = json.loads(done.stdout)
    print(f"\nfield seed {FIELD_SEED} via {via}: estimate max {live['max_cross_track_m']:.3f} m RMS "
          f"{live['rms_cross_track_m']:.3f} m; truth max {live['truth_max_cross_track_m']:.3f} m RMS "
          f"{live['truth_rms_cross_track_m']:.3f} m ({live['truth_samples']} samples over "
          f"{live['truth_duration_s']:.1f} s)")  # the figures, shown with -s
    assert live["ok"] and live["via"] == via and live["truth_logged"] is True
    assert live["truth_status"].startswith("ground truth: HIL_STATE_QUATERNION")
    assert live["truth_rms_cross_track_m"] <= TRUTH_RMS_GOAL_M
    assert live["truth_samples"] >= MIN_RATE_FRACTION * TRUTH_RATE_HZ * live["truth_duration_s"]
    path = live["log"]
    assert verify(path)
    log = read_log(path)
    assert log["times_s"].size > 100 and log["truth_times_s"].size > 100
    for entity in (E_ERRORS, E_TRUTH_ERRORS, "truth/ned", "position/ned"):
        assert log["series"][entity][0].size > 100, entity
    # the estimate is not the truth: each truth sample against the estimate sent nearest in vehicle time (both
    # streams at 50 Hz, maybe out of phase) differs, by the EKF's error (well under a metre)
    t_est, t_truth = log["times_s"], log["truth_times_s"]
    nearest = np.clip(np.searchsorted(t_est, t_truth), 1, t_est.size - 1)
    nearest -= np.abs(t_est[nearest - 1] - t_truth) < np.abs(t_est[nearest] - t_truth)
    near = np.abs(t_est[nearest] - t_truth) <= PAIR_S
    assert near.sum() > 100
    gap = np.linalg.norm(log["positions_ned_m"][nearest[near]] - log["truth_positions_ned_m"][near], axis=1)
    assert gap.max() > 0.0 and gap.max() < 1.0
    again = summarize(path)
    assert {k: again[k] for k in TRUTH_KEYS} == {k: live[k] for k in TRUTH_KEYS}
    assert again["max_cross_track_m"] == live["max_cross_track_m"]
    capsys.readouterr()
    assert main(["summary", path]) == 0
    assert "ground truth (HIL_STATE_QUATERNION): max cross-track" in capsys.readouterr().out
