"""The warm-up before `flightstack ready` reaches every compiled kernel a flight can call (issue 10: no stall).

In a fresh interpreter (so nothing another test compiled is loaded yet): warm_up, then count every numba
compile or cache load (`Dispatcher.compile` runs exactly when a kernel meets a signature it has not loaded)
while a new vehicle flies what users fly: a mission along a spline with CTRL_TYPE switches in flight, offboard
position / velocity / acceleration setpoints, attitude and body-rate setpoints on every controller, hold,
position, takeoff, RTL, an orbit, a reposition, a moved home, land, and every telemetry stream. Any count above zero
is a kernel the warm-up misses, i.e. a stall of seconds on a cold cache.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

SCRIPT = textwrap.dedent("""
    import json
    import numpy as np
    from numba.core import dispatcher
    from flightstack import frames, warmup
    from flightstack.mission import items as mi
    from flightstack.modes import OffboardSetpoint, OrbitPlan
    from flightstack.params import ParamStore
    from flightstack.vehicle import Vehicle

    projection = frames.LocalProjection(47.397742, 8.545594, 488.0)
    warmup.warm_up("tuned", projection)
    loads = []
    original = dispatcher.Dispatcher.compile
    def counting(self, sig):
        loads.append(self.py_func.__module__ + "." + self.py_func.__qualname__)
        return original(self, sig)
    dispatcher.Dispatcher.compile = counting

    params = ParamStore("tuned")
    v = Vehicle(params)
    warmup._streams(v, projection)
    def run(seconds, until=lambda: False):
        end = v.now_s + seconds
        while v.now_s < end and not until():
            v.step(10)
    run(30.0, lambda: v.arm() is None)
    items = [mi.MissionItem(0, mi.FRAME_GLOBAL_RELATIVE_ALT_INT, mi.NAV_TAKEOFF, 1, 1, 0.0, 0.0, 0.0, float("nan"),
                            0, 0, 2.0)]
    for k in range(12):
        lat, lon, _ = projection.to_global_int(3.0 * np.cos(k / 2.0), 2.0 * np.sin(k / 3.0), 0.0)
        items.append(mi.MissionItem(len(items), mi.FRAME_GLOBAL_RELATIVE_ALT_INT, mi.NAV_WAYPOINT, 0, 1,
                                    0.0, 0.0, 0.0, 30.0 * k, lat, lon, 2.0 + 0.1 * k))
    items.append(mi.MissionItem(len(items), mi.FRAME_GLOBAL_RELATIVE_ALT_INT, mi.NAV_RETURN_TO_LAUNCH, 0, 1,
                                0.0, 0.0, 0.0, 0.0, 0, 0, 0.0))
    v.mission.set_mission(items, projection)
    v.set_mode("AUTO.MISSION")
    run(30.0, lambda: v.mission.current_seq >= 4)
    for ctrl in (2, 1, 0, 2):
        params.set("CTRL_TYPE", ctrl)
        run(1.0)
    here = np.array(v.position_m, dtype=float)
    v.offboard.accept(OffboardSetpoint(None, np.array([0.5, -0.2, 0.1]), np.array([0.1, 0.0, 0.0]), None, 0.2,
                                       received_s=v.now_s, valid_from_s=v.now_s))
    v.set_mode("OFFBOARD")
    run(1.0)
    v.offboard.accept(OffboardSetpoint(here, None, None, 1.0, None, received_s=v.now_s, valid_from_s=v.now_s))
    run(1.0)
    # attitude offboard (SET_ATTITUDE_TARGET's path): a roll, then body rates, on every controller and crossfade
    from flightstack.modes import AttitudeSetpoint
    from sitl.rotation import euler_rates_from_body
    q = frames.quat_from_euler_ned(0.1, -0.05, 1.0)
    euler = frames.euler_zxy_from_quat_ned_frd(*(float(c) for c in q))
    rates = frames.body_rates_frd_to_flu(0.1, 0.0, -0.2)
    ff = euler_rates_from_body(euler[0], euler[1], *rates)
    for ctrl in (1, 2, 0):
        params.set("CTRL_TYPE", ctrl)
        for rate_only in (False, True):
            v.offboard.accept(AttitudeSetpoint(euler, ff, rates, v.thrust_n_from_normalised(0.5), rate_only,
                                               v.now_s))
            run(0.4)
    v.offboard.accept(OffboardSetpoint(here, None, None, 1.0, None, received_s=v.now_s, valid_from_s=v.now_s))
    run(1.0)
    for mode in ("AUTO.LOITER", "POSCTL", "AUTO.TAKEOFF", "AUTO.RTL"):
        v.set_mode(mode)
        run(1.0)
    # issue 15: an orbit commanded while moving (approach quintic, then the circle), a reposition at a given
    # speed, a moved home and Return to it
    v.modes["ORBIT"].configure(v, OrbitPlan(v.position_m + np.array([2.0, 1.0, 0.5]), 2.5, False, 1.5, 3))
    v.set_mode("ORBIT")
    run(4.0)
    warmup._streams(v, projection)
    v.set_mode("AUTO.LOITER")
    v.modes["AUTO.LOITER"].hold_at(v, v.position_m + np.array([1.0, -1.0, 0.2]), 0.5, 1.2)
    run(2.0)
    v.set_home(v.position_m + np.array([0.5, 0.5, 0.0]))
    v.set_mode("AUTO.RTL")
    run(1.0)
    v.set_mode("AUTO.LAND")
    run(60.0, lambda: not v.armed)
    warmup._streams(v, projection)
    print(json.dumps({"loads": loads, "landed_disarmed": not v.armed, "sim_s": v.now_s}))
""")


@pytest.mark.timeout(600)
def test_nothing_compiles_after_the_warm_up():
    """GIVEN a fresh interpreter after warm_up WHEN a vehicle flies every mode and controller THEN no kernel is
    compiled or loaded (the flight really ran: it ends landed and disarmed)."""
    env = dict(os.environ, MAVLINK20="1")
    done = subprocess.run([sys.executable, "-c", SCRIPT], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=580)
    assert done.returncode == 0, done.stderr[-3000:]
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert result["landed_disarmed"], result
    assert result["loads"] == [], f"kernels the warm-up misses: {result['loads']}"
