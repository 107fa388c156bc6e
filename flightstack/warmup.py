"""One-time work before `flightstack run` says ready: every compiled kernel and lazy import the vehicle can reach.

numba compiles (or loads from its cache) a kernel on its first call, and scipy's spline module is imported when
the first mission path is built. Done inside the paced loop, either stops HEARTBEAT and telemetry for seconds on
a cold cache (a fresh install or an edit). `warm_up` flies a short scripted flight on a scratch vehicle of its
own (its own parameters, nothing shared with the real one) that reaches every mode, a mission path, an offboard
setpoint, every controller and the crossfade between them, an orbit, and fills every telemetry stream once
(ORBIT_EXECUTION_STATUS while orbiting).

A marker file in numba's cache folder says that a warm-up has completed with these sources: without it the
cache is cold and the caller says so on stderr before waiting.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from flightstack import frames
from flightstack.mission import items as mi
from flightstack.params import ParamStore
from flightstack.vehicle import CONTROLLER_BLEND_S, CONTROLLER_ORDER, Vehicle

#: The marker file in NUMBA_CACHE_DIR written after a completed warm-up.
MARKER = "warm-up-done"
#: What a cold warm-up took on the 2-core development machine (s), said to the user while it happens.
COLD_ESTIMATE_S = 30
#: Bound on the scripted flight (sim s): the warm-up gives up a mode that has not finished by then.
MAX_PHASE_S = 30.0
#: Sim time per step of the scripted flight (physics ticks), as the app's I/O tick.
STEP_TICKS = 10


def cache_folder() -> Path | None:
    """numba's cache folder for these sources (sitl sets NUMBA_CACHE_DIR on import), None if unset."""
    folder = os.environ.get("NUMBA_CACHE_DIR")
    return Path(folder) if folder else None


def _marker(profile: str) -> str:
    """The marker's file name: MARKER for the seed profile, MARKER-<profile> for a realistic one (its kernels)."""
    return MARKER if profile == "seed" else f"{MARKER}-{profile}"


def is_cold(profile: str = "seed") -> bool:
    """True when no warm-up of this vehicle profile has completed with these sources (a fresh install or an
    edit; a realistic profile's kernels are their own)."""
    folder = cache_folder()
    return folder is None or not (folder / _marker(profile)).exists()


def mark_warm(profile: str = "seed") -> None:
    """Note that this profile's kernels (or a named set of kernels, e.g. compare's) are compiled and cached."""
    folder = cache_folder()
    if folder is None:
        return
    try:
        folder.mkdir(parents=True, exist_ok=True)
        (folder / _marker(profile)).write_text(f"{time.time():.0f}\n")
    except OSError:
        pass  # a read-only cache: every start is a cold one, and says so


def _run_until(v: Vehicle, done, max_s: float = MAX_PHASE_S) -> None:
    end = v.now_s + max_s
    while v.now_s < end and not done():
        v.step(STEP_TICKS)


def _mission(projection: frames.LocalProjection) -> list[mi.MissionItem]:
    """Takeoff, a speed change, eight waypoints on a small circle (a quintic spline path), a land."""
    out = [mi.MissionItem(0, mi.FRAME_GLOBAL_RELATIVE_ALT_INT, mi.NAV_TAKEOFF, 1, 1, 0.0, 0.0, 0.0, float("nan"),
                          0, 0, 1.0),
           mi.MissionItem(1, mi.FRAME_MISSION, mi.DO_CHANGE_SPEED, 0, 1, 1.0, 1.0, -1.0, 0.0, 0, 0, 0.0)]
    for k in range(8):
        angle = 2.0 * np.pi * k / 8
        lat, lon, _ = projection.to_global_int(float(np.cos(angle)) - 1.0, float(np.sin(angle)), 0.0)
        out.append(mi.MissionItem(len(out), mi.FRAME_GLOBAL_RELATIVE_ALT_INT, mi.NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0,
                                  0.0, lat, lon, 1.0 + 0.05 * k))
    out.append(mi.MissionItem(len(out), mi.FRAME_GLOBAL_RELATIVE_ALT_INT, mi.NAV_LAND, 0, 1, 0.0, 0.0, 0.0,
                              float("nan"), 0, 0, 0.0))
    return out


def _streams(v: Vehicle, projection: frames.LocalProjection) -> None:
    """Fill every telemetry stream once (their first fill builds the message objects), the compiled ones on their
    per-tick path too."""
    from flightstack.mavlink import compiled
    from flightstack.mavlink import dialect as dialect_module
    from flightstack.mavlink.streams import streams_for, take_snapshot

    dialect = dialect_module.load()
    mav = dialect.MAVLink(None, srcSystem=1, srcComponent=1)
    compiled.warm_up(v, projection, dialect)
    snap = take_snapshot(v, projection)
    for profile in ("normal", "onboard"):
        for stream in streams_for(profile).values():
            msg = stream.build(mav, v, snap)
            if msg is not None:
                msg.pack(mav)


def _attitude_offboard(v: Vehicle, params: ParamStore) -> None:
    """OFFBOARD attitude and body-rate setpoints (SET_ATTITUDE_TARGET's conversions included) on every controller,
    each switch's crossfade on the attitude path too."""
    from flightstack.modes import AttitudeSetpoint
    from sitl.rotation import euler_rates_from_body

    q = frames.quat_from_euler_ned(0.05, 0.0, 1.5)
    euler = frames.euler_zxy_from_quat_ned_frd(*(float(c) for c in q))
    rates = frames.body_rates_frd_to_flu(0.0, 0.0, 0.1)
    feed_forward = euler_rates_from_body(euler[0], euler[1], *rates)
    thrust_n = v.thrust_n_from_normalised(v.param("MPC_THR_HOVER"))
    for name in (*CONTROLLER_ORDER[1:], CONTROLLER_ORDER[0]):
        params.set("CTRL_TYPE", CONTROLLER_ORDER.index(name))
        for rate_only in (False, True):
            v.offboard.accept(AttitudeSetpoint(euler, feed_forward, rates, thrust_n, rate_only, v.now_s))
            _run_until(v, lambda: False, CONTROLLER_BLEND_S / 2 + 0.1)


def scripted_flight(gain_set: str, projection: frames.LocalProjection, profile: str = "seed",
                    seed: int = 1) -> Vehicle:
    """Fly a scratch vehicle of the profile (flightstack.profiles) through every mode and controller (the warm-up's
    flight, a few sim seconds; on a realistic profile its kernels: the realistic tick, idle and chunk loops)."""
    from flightstack.modes import OffboardSetpoint

    params = ParamStore(gain_set)
    v = Vehicle(params, profile=profile, seed=seed)
    _streams(v, projection)
    _run_until(v, lambda: v.arm() is None)  # waits out any pre-arm condition (sim time)
    v.mission.set_mission(_mission(projection), projection)
    v.set_mode("AUTO.MISSION")
    _run_until(v, lambda: v.mission.current_seq >= 3)  # takeoff done, the spline path under way
    # every controller after another: each crossfade (both laws) and then its own compiled loop
    for name in (*CONTROLLER_ORDER[1:], CONTROLLER_ORDER[0]):
        params.set("CTRL_TYPE", CONTROLLER_ORDER.index(name))
        _run_until(v, lambda: False, CONTROLLER_BLEND_S + 0.1)
    here = np.array(v.position_m, dtype=float)
    v.offboard.accept(OffboardSetpoint(here + np.array([0.2, 0.0, 0.0]), None, None, 0.1, None,
                                       received_s=v.now_s, valid_from_s=v.now_s))
    v.set_mode("OFFBOARD")
    _run_until(v, lambda: False, 0.3)
    _attitude_offboard(v, params)
    for mode in ("POSCTL", "ORBIT", "AUTO.TAKEOFF", "AUTO.LOITER", "AUTO.RTL", "AUTO.LAND"):
        v.set_mode(mode)
        _run_until(v, lambda: False, 0.3)
        if mode == "ORBIT":  # an orbit on its circle too (the approach is a quintic from the current motion)
            _streams(v, projection)
            _run_until(v, lambda: False, 1.5)
    _streams(v, projection)
    return v


def warm_up(gain_set: str, projection: frames.LocalProjection, profile: str = "seed", seed: int = 1) -> float:
    """Compile or load every kernel the vehicle can reach and do its lazy imports; the wall time it took, s. The
    scripted flight is flown by a vehicle of the run's profile and seed (a realistic one reaches the realistic
    kernels; its constructor loads the seed's chunk loops too)."""
    start = time.monotonic()
    scripted_flight(gain_set, projection, profile, seed)
    mark_warm(profile)
    return time.monotonic() - start
