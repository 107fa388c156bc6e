"""The MAVLink vehicle on a realistic profile (issue 11, `flightstack run --profile lab|field [--seed N]`).

In-process vehicles stepped on sim time (no sleeps), and one loopback test against a real `flightstack run
--profile field`: the estimate is what the autopilot flies and sends, the truth only HIL_STATE_QUATERNION on
request. The robust gain set (the realistic profiles' default on `flightstack run`) flies them.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack import frames
from flightstack.params import ParamStore
from flightstack.vehicle import ARM_DENIED_EKF, Vehicle
from sitl.dynamics import O_SIZE, observe
from tests.support.ready import step_until_ready

pytestmark = pytest.mark.timeout(120)

TICKS = 10  # physics ticks per step (the app's I/O tick at 1 kHz)


def field_vehicle(seed: int = 1, gains: str = "robust", profile: str = "field") -> Vehicle:
    params = ParamStore(gains)
    params.set("SIM_GPS_FIX_T", 0.0)  # the vehicle's own GPS gate out of the way: only the EKF decides
    return Vehicle(params, profile=profile, seed=seed)


def run_for(v: Vehicle, sim_s: float, each=None) -> None:
    end = v.now_s + sim_s
    while v.now_s < end - 1e-9:
        v.step(TICKS)
        if each is not None:
            each(v)


def align_and_arm(v: Vehicle, max_s: float = 30.0) -> float:
    """Step disarmed until arming is accepted; the sim time of the first healthy estimate (s)."""
    end = v.now_s + max_s
    while not v.estimator_healthy:
        assert v.now_s < end, "EKF not healthy in time"
        v.step(TICKS)
    healthy_s = v.now_s
    assert v.arm() is None
    return healthy_s


def take_off(v: Vehicle) -> None:
    assert v.set_mode("AUTO.TAKEOFF") is None
    end = v.now_s + 30.0
    while v.mode.name != "AUTO.LOITER":
        assert v.now_s < end, "takeoff did not finish"
        v.step(TICKS)


def test_field_vehicle_aligns_disarmed_and_refuses_arming_until_the_ekf_is_healthy():
    """GIVEN a field-profile vehicle booted on the ground (GPS fix gate at boot)
    WHEN it stands disarmed
    THEN arming is refused with the estimator's reason until ST_HEALTHY, which comes within 10 s of sim time;
    SYS_STATUS's readiness follows it; standing still the truth does not move and the estimate stays within
    0.3 m of it."""
    v = field_vehicle()
    while not v.gps_fixed:  # the receiver's first fix (SIM_GPS_FIX_T 0: its first solution, GPS latency late)
        assert v.now_s < 1.0, "no GPS fix"
        v.step(TICKS)
    assert not v.estimator_healthy and not v.ready_to_arm
    assert v.arm() == ARM_DENIED_EKF
    healthy_s = align_and_arm(v, 10.0)
    print(f"EKF healthy after {healthy_s:.2f} s of sim time")
    assert v.armed and np.all(v.truth_x[:3] == 0.0)
    assert float(np.linalg.norm(v.state_x[:3] - v.truth_x[:3])) < 0.3


def test_sys_status_health_follows_the_ekf():
    """GIVEN a field vehicle at boot (the EKF not yet healthy)
    WHEN SYS_STATUS is filled before and after the EKF turns healthy (standing disarmed)
    THEN the AHRS, position-control and pre-arm health bits are clear before and set after; the other bits stay."""
    from flightstack.mavlink import dialect
    from flightstack.mavlink.streams import SENSOR_AHRS, SENSOR_PREARM_CHECK, SENSORS, SysStatusStream, take_snapshot

    mav = dialect.load().MAVLink(None, srcSystem=1, srcComponent=1)
    projection = frames.LocalProjection(47.397742, 8.545594, 488.0)
    v = field_vehicle()
    stream = SysStatusStream(1_000_000)
    before = stream.build(mav, v, take_snapshot(v, projection)).onboard_control_sensors_health
    align_and_arm(v, 10.0)
    assert v.disarm() is None
    after = stream.build(mav, v, take_snapshot(v, projection)).onboard_control_sensors_health
    assert not before & (SENSOR_AHRS | SENSOR_PREARM_CHECK)
    assert after == SENSORS


@pytest.fixture(scope="module")
def hover():
    """A field vehicle (seed 1) taken off to MIS_TAKEOFF_ALT and holding 10 s, sampled every I/O tick."""
    v = field_vehicle()
    align_and_arm(v)
    take_off(v)
    setpoint = np.array(v.ref[:3])
    samples = []
    truth_obs = np.zeros(O_SIZE)

    def sample(x: Vehicle) -> None:
        observe(x.truth_x, truth_obs)
        samples.append((x.truth_x[:3].copy(), x.state_x[:3].copy(), float(np.abs(x.obs - truth_obs).max())))

    run_for(v, 10.0, sample)
    return v, setpoint, samples


def test_field_takeoff_and_hold_tracks_the_setpoint_on_the_estimate(hover):
    """GIVEN the field vehicle holding after its takeoff
    WHEN it holds for 10 s of sim time (light turbulence, rotor lag, model error, noisy sensors)
    THEN the truth stays within 0.5 m of the hold setpoint, the estimate within 0.3 m of the truth, and what the
    controller reads (vehicle.obs) is the estimate, not the truth."""
    v, setpoint, samples = hover
    truth_err = max(float(np.linalg.norm(t - setpoint)) for t, _e, _d in samples)
    est_err = max(float(np.linalg.norm(t - e)) for t, e, _d in samples)
    print(f"hold at {setpoint}: truth to setpoint max {truth_err:.3f} m, estimate to truth max {est_err:.3f} m")
    assert setpoint[2] > 1.0
    assert truth_err < 0.5
    assert est_err < 0.3
    assert all(d > 0.0 for _t, _e, d in samples)


def test_crossfade_and_attitude_path_on_the_realistic_plant(hover):
    """GIVEN the field vehicle holding
    WHEN the controller is switched (the per-tick crossfade path) and then flown by itself again
    THEN it keeps holding within 0.5 m (truth) of the setpoint."""
    v, setpoint, _ = hover
    errs = []
    v.params.set("CTRL_TYPE", 1)
    run_for(v, 3.0, lambda x: errs.append(float(np.linalg.norm(x.truth_x[:3] - setpoint))))
    assert v.bank.active == "smc" and max(errs) < 0.5, max(errs)


def test_attitude_path_on_the_realistic_plant():
    """GIVEN a field vehicle (pd) holding after its takeoff
    WHEN OFFBOARD attitude setpoints ask for level flight at the nominal hover thrust for 1 s (the compiled
    realistic attitude chunk)
    THEN the truth's tilt stays under 10 deg (the switch from the tilted hold goes through the 50 ms rotor lag) and
    ends within 3 deg of level (the EKF's attitude error is ~1.5 deg here), drifting less than 1 m."""
    from flightstack.modes import AttitudeSetpoint

    v = field_vehicle()
    align_and_arm(v)
    take_off(v)
    run_for(v, 2.0)
    start = v.truth_x[:3].copy()
    yaw = float(v.obs[8])
    thrust_n = v.thrust_n_from_normalised(v.param("MPC_THR_HOVER"))
    tilts = []

    def feed(x: Vehicle) -> None:
        x.offboard.accept(AttitudeSetpoint((0.0, 0.0, yaw), thrust_n=thrust_n, received_s=x.now_s))
        q = x.truth_x[6:10]
        tilts.append(math.degrees(math.acos(min(1.0, 1.0 - 2.0 * (q[1] ** 2 + q[2] ** 2)))))

    feed(v)
    assert v.set_mode("OFFBOARD") is None
    run_for(v, 1.0, feed)
    assert v.active_aref is not None and v.bank.blend_left_s == 0.0
    drift = float(np.linalg.norm(v.truth_x[:3] - start))
    print(f"attitude hold: max tilt {max(tilts):.2f} deg, final {tilts[-1]:.2f} deg, drift {drift:.3f} m")
    assert max(tilts) < 10.0 and tilts[-1] < 3.0 and drift < 1.0


def _flight(v: Vehicle) -> list[np.ndarray]:
    out = []
    if v.profile.realistic:
        align_and_arm(v)
    else:
        step_until_ready(v)
        assert v.arm() is None
    assert v.set_mode("AUTO.TAKEOFF") is None
    run_for(v, 6.0, lambda x: out.append(np.concatenate([x.truth_x, x.state_x, x.command])))
    return out


def test_seed_profile_is_todays_vehicle_bit_for_bit():
    """GIVEN a vehicle built without a profile and one with profile seed and another seed number
    WHEN both take off for 6 s of sim time
    THEN every sample of truth, telemetry state and command is identical, and the telemetry state is the truth."""
    a = Vehicle(ParamStore("tuned"))
    b = Vehicle(ParamStore("tuned"), profile="seed", seed=7)
    assert b.realistic is None and b.state_x is b.quad.x
    fa, fb = _flight(a), _flight(b)
    assert len(fa) == len(fb) and all(np.array_equal(x, y) for x, y in zip(fa, fb, strict=True))


def test_same_seed_same_flight_and_another_seed_another():
    """GIVEN three lab-profile vehicles, two of seed 3 and one of seed 4
    WHEN each aligns, arms and takes off for 6 s of sim time
    THEN the two of seed 3 fly bit for bit the same flight (truth, estimate, command), seed 4 a different one."""
    f1, f2, f3 = (_flight(field_vehicle(seed, profile="lab")) for seed in (3, 3, 4))
    assert len(f1) == len(f2) and all(np.array_equal(x, y) for x, y in zip(f1, f2, strict=True))
    assert not all(np.array_equal(x, y) for x, y in zip(f1, f3, strict=True))


def test_loopback_field_vehicle_sends_the_estimate_and_the_truth_on_request():
    """GIVEN a real `flightstack run --profile field` on a loopback link, ready to arm (the pre-arm bit follows
    the EKF)
    WHEN HIL_STATE_QUATERNION is asked for at 50 Hz (SET_MESSAGE_INTERVAL) and 2 s of sim time are collected
    THEN LOCAL_POSITION_NED (the estimate) is not the truth: it differs from HIL_STATE_QUATERNION's position by
    noise, never 0 and always under 0.5 m, each truth sample against the estimate sent nearest in vehicle time
    (both 50 Hz; within 10 ms)."""
    from support.mavclient import HOME, MavClient, free_udp_port, mavlink
    from support.vehicle import VehicleProcess

    port = free_udp_port()
    proc = VehicleProcess("--profile", "field", "--seed", "2", "--mavlink", f"udpin:127.0.0.1:{port}",
                          "--speedup", "10")
    client = MavClient(port)
    try:
        assert "profile field seed 2" in proc.ready
        client.connect()
        client.wait_ready(20.0)
        ack = client.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION,
                             20000)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        got = client.collect(["LOCAL_POSITION_NED", "HIL_STATE_QUATERNION"], 2.0, timeout_s=20.0)
    finally:
        client.close()
        proc.stop()
    projection = frames.LocalProjection(*HOME)
    est_ms = np.array([m.time_boot_ms for m in got["LOCAL_POSITION_NED"]])
    est = [(m.x, m.y, m.z) for m in got["LOCAL_POSITION_NED"]]
    diffs = []
    for m in got["HIL_STATE_QUATERNION"]:
        k = int(np.argmin(np.abs(est_ms - m.time_usec // 1000)))
        if abs(int(est_ms[k]) - m.time_usec // 1000) <= 10:
            truth = [float(c) for c in projection.to_local(m.lat * 1e-7, m.lon * 1e-7, m.alt / 1000.0)]
            diffs.append(math.dist(est[k], truth))
    print(f"{len(diffs)} matched samples: estimate - truth {min(diffs):.3f} .. {max(diffs):.3f} m")
    assert len(diffs) >= 20
    assert min(diffs) > 0.0 and max(diffs) < 0.5


@pytest.mark.timeout(600)
def test_warm_up_reaches_the_realistic_kernels():
    """GIVEN a fresh interpreter after warm_up of profile field (the robust set, as `flightstack run --profile
    field` warms up)
    WHEN a field vehicle flies test_warmup's flight (every mode, controller, crossfade, attitude path, stream)
    THEN no kernel is compiled or loaded, and the flight ends landed and disarmed."""
    import json
    import os
    import subprocess
    import sys

    from tests.test_warmup import ROOT, SCRIPT

    script = SCRIPT
    for old, new in (('warmup.warm_up("tuned", projection)', 'warmup.warm_up("robust", projection, "field", 1)'),
                     ('params = ParamStore("tuned")\nv = Vehicle(params)',
                      'params = ParamStore("robust")\nv = Vehicle(params, profile="field", seed=1)')):
        assert old in script
        script = script.replace(old, new)
    env = dict(os.environ, MAVLINK20="1")
    done = subprocess.run([sys.executable, "-c", script], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=580)
    assert done.returncode == 0, done.stderr[-3000:]
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert result["loads"] == [], f"kernels the warm-up misses: {result['loads']}"
    assert result["landed_disarmed"], result


def test_the_tick_s_one_call_for_the_checks_estimate_and_status_is_the_separate_ones():
    """GIVEN a field vehicle's truth and EKF in flight-like states, with the truth, the estimate or obs holding NaN or
    an infinity, or finite values whose sum overflows WHEN finite_and_estimate (one compiled call per vehicle tick)
    tests the truth and refills the estimate and the status THEN the truth's verdict is all_finite's, the estimate
    is estimated_x's, its verdict math.isfinite(sum(estimate) + sum(obs)) as the Python sums give it, and the status
    and the hysteresis' state are estimator_status's when the estimate is finite, untouched when not."""
    from flightstack.realistic import AUX_GYRO, AUX_VALID, estimated_x, estimator_status, finite_and_estimate
    from flightstack.vehicle import all_finite

    v = Vehicle(ParamStore("robust"), profile="field", seed=3)
    step_until_ready(v)
    rp = v.realistic
    rng = np.random.default_rng(7)
    cases = []
    for k in range(80):
        x, ekf_x, aux, obs = v.quad.x.copy(), rp.ekf_x.copy(), rp.aux.copy(), v.obs.copy()
        x += rng.normal(0.0, 0.1, x.shape)
        ekf_x += rng.normal(0.0, 0.1, ekf_x.shape)
        aux[AUX_GYRO:AUX_GYRO + 3] = rng.normal(0.0, 0.5, 3)
        aux[AUX_VALID] = float(k % 2)
        kind = k % 8
        if kind == 1:
            ekf_x[rng.integers(0, 10)] = math.nan
        elif kind == 2:
            obs[rng.integers(0, obs.shape[0])] = math.inf * rng.choice((-1.0, 1.0))
        elif kind == 3:  # finite values whose sums overflow
            ekf_x[0] = ekf_x[1] = 1.7e308
        elif kind == 4:
            obs[0] = obs[1] = -1.7e308
        elif kind == 5:
            x[rng.integers(0, x.shape[0])] = rng.choice((math.nan, math.inf, -math.inf))
        elif kind == 6:  # the truth's finite values overflow a sum: still finite
            x[0] = x[1] = 1.7e308
        cases.append((x, ekf_x, aux, obs))
    seen = set()
    for x, ekf_x, aux, obs in cases:
        est, status, aux_one = np.full(13, -7.0), np.full(rp.status.shape, -7.0), aux.copy()
        truth_finite, finite = finite_and_estimate(x, ekf_x, rp.ekf_p, rp.ekf_spec, aux_one, obs, est, status)
        assert truth_finite == all_finite(x.tolist()) == all(map(math.isfinite, x.tolist()))
        want_est = np.zeros(13)
        estimated_x(ekf_x, aux, want_est)
        assert est.tobytes() == want_est.tobytes()
        assert finite == math.isfinite(sum(want_est.tolist()) + sum(obs.tolist()))
        seen.add((truth_finite, finite))
        want_status, aux_two = np.full(rp.status.shape, -7.0), aux.copy()
        if finite:
            estimator_status(ekf_x, rp.ekf_p, rp.ekf_spec, aux_two, want_status)
        assert status.tobytes() == want_status.tobytes() and aux_one.tobytes() == aux_two.tobytes()
    assert seen == {(True, True), (True, False), (False, True)}
