"""A 10 deg roll step on the attitude path, per controller and gain set: over MAVLink and offline, side by side.

Over MAVLink: a `flightstack run --controller C --gains G --speedup S` takes off, goes OFFBOARD on level
SET_ATTITUDE_TARGET setpoints with the hover thrust, and is asked for 10 deg of roll (NED/FRD); the response is
read from ATTITUDE (asked for every 1 ms of sim time; the vehicle sends it once per 10 ms I/O tick). The step's
time zero is the I/O tick that applied it: the first ATTITUDE_TARGET showing the new setpoint is stamped at the
end of that tick. Offline: the same step on the same law with no MAVLink (flightstack.attitude_step), sampled
every 1 ms. Both give rise time (10-90 %), overshoot and settling time (5 % band); they agree within the
telemetry's 10 ms sampling.

    .venv/bin/python bench/bench_attitude_step.py [--speedup 5] [--controllers pd,smc,bsc] [--gains seed,tuned]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

from support.mavclient import (  # noqa: E402
    MASK_ATTITUDE,
    AttitudeTargetStreamer,
    mavlink,
    set_interval,
    takeoff,
    vehicle_and_client,
)

from flightstack import frames  # noqa: E402
from flightstack.attitude_step import offline_roll_step, step_figures  # noqa: E402

STEP_DEG = 10.0
HOVER = 0.5  # MPC_THR_HOVER default
EAST_NED_RAD = math.pi / 2
#: The vehicle's I/O tick (sim s): a setpoint applies at its start, its telemetry is stamped at its end.
IO_TICK_S = 0.01
RECORD_S = 2.0
#: Ask for ATTITUDE and ATTITUDE_TARGET this often (us of sim time).
INTERVAL_US = 1000


def quat(roll_deg: float) -> list[float]:
    """FRD-to-NED quaternion of a roll with the boot heading."""
    return [float(c) for c in frames.quat_from_euler_ned(math.radians(roll_deg), 0.0, EAST_NED_RAD)]


def mavlink_step(controller: str, gains: str, speedup: float):
    """(t s, roll deg) of the step flown by a real vehicle, t from the tick that applied it."""
    with vehicle_and_client("--controller", controller, "--gains", gains, speedup=speedup) as (_proc, c):
        c.set_param_real("COM_OF_LOSS_T", 5.0)
        for msg_id in (mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET):
            set_interval(c, msg_id, INTERVAL_US)
        takeoff(c)
        sp = AttitudeTargetStreamer(c)
        sp.set_attitude(MASK_ATTITUDE, quat(0.0), (0.0, 0.0, 0.0), HOVER)
        sp.start()
        c.wait_sim(0.3)
        assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0).result == mavlink.MAV_RESULT_ACCEPTED
        c.wait_mode("OFFBOARD", 3.0)
        c.wait_sim(0.5)
        sp.set_attitude(MASK_ATTITUDE, quat(STEP_DEG), (0.0, 0.0, 0.0), HOVER)
        sp.send_now()
        got = c.collect(["ATTITUDE", "ATTITUDE_TARGET"], RECORD_S, timeout_s=30.0)
        stepped = [m for m in got["ATTITUDE_TARGET"]
                   if frames.euler_ned_from_quat_wxyz(*m.q)[0] > math.radians(STEP_DEG / 2)]
        t0_ms = stepped[0].time_boot_ms - IO_TICK_S * 1000
        t = [(m.time_boot_ms - t0_ms) / 1000 for m in got["ATTITUDE"]]
        roll = [math.degrees(m.roll) for m in got["ATTITUDE"]]
        return t, roll


def main(argv: list[str] | None = None) -> int:
    """Print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speedup", type=float, default=5.0)
    ap.add_argument("--controllers", default="pd,smc,bsc")
    ap.add_argument("--gains", default="seed,tuned")
    args = ap.parse_args(argv)
    print(f"10 deg roll step (NED), hover thrust; rise 10-90 %, settling 5 % band; MAVLink at speedup {args.speedup:g}")
    print(f"{'controller':10} {'gains':6} | {'rise ms':>8} {'overshoot %':>11} {'settle ms':>9} | "
          f"{'rise ms':>8} {'overshoot %':>11} {'settle ms':>9} | roll at 1 s")
    print(f"{'':17} | {'offline (1 ms samples)':^31} | {'MAVLink ATTITUDE (10 ms samples)':^31} |")
    for controller in args.controllers.split(","):
        for gains in args.gains.split(","):
            t_off, r_off = offline_roll_step(controller, gains, STEP_DEG, RECORD_S)
            off = step_figures(t_off, r_off, STEP_DEG)
            t_ml, r_ml = mavlink_step(controller, gains, args.speedup)
            ml = step_figures(t_ml, r_ml, STEP_DEG)
            at_1s = next(r for tt, r in zip(t_ml, r_ml, strict=True) if tt >= 1.0)
            print(f"{controller:10} {gains:6} | {off.rise_s * 1e3:8.0f} {off.overshoot_pct:11.2f} "
                  f"{off.settling_s * 1e3:9.0f} | {ml.rise_s * 1e3:8.0f} {ml.overshoot_pct:11.2f} "
                  f"{ml.settling_s * 1e3:9.0f} | {at_1s:.2f} deg", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
