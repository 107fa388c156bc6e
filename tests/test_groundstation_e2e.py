"""End to end over loopback: `flightstack run` and `groundstation fly` as real processes, the .rrd read back."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from groundstation.summary import read_log, summarize

sys.path.insert(0, str(Path(__file__).parent))
from support.vehicle import ROOT, VehicleProcess, free_udp_port  # noqa: E402

HELIX_ARGS = ["--duration", "15"]
RERUN = Path(sys.executable).parent / "rerun"


def fly(port: int, log_dir: Path, *extra: str, timeout_s: float = 120.0) -> subprocess.CompletedProcess:
    env = dict(os.environ, MAVLINK20="1")
    return subprocess.run([sys.executable, "-m", "groundstation", "fly", "--connect", f"udpin:127.0.0.1:{port}",
                           "--log-dir", str(log_dir), "--json", *extra], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=timeout_s)


def verify(path: str) -> bool:
    return subprocess.run([str(RERUN), "rrd", "verify", path], capture_output=True, timeout=60).returncode == 0


@pytest.mark.timeout(180)
@pytest.mark.parametrize("via", ["mission", "offboard"])
def test_fly_the_helix_and_the_log_holds_the_flight(tmp_path, via):
    """The emulator and `groundstation fly --via {mission,offboard}` exit 0; the .rrd verifies and, read back
    with rerun's reader, holds positions on sim_time, the reference, the inner-loop outputs and the mode changes;
    `groundstation summary` recomputes exactly the figures printed live; the helix is held within 5 cm; no ground
    truth is logged (the seed profile refuses it) and the flight says so once."""
    port = free_udp_port()
    with VehicleProcess("--mavlink", f"udpout:127.0.0.1:{port}", "--speedup", "10", "--duration", "1800"):
        done = fly(port, tmp_path, "--via", via, *HELIX_ARGS)
    assert done.returncode == 0, done.stderr
    live = json.loads(done.stdout)
    assert live["ok"] and live["via"] == via and live["controller"] == "pd"
    assert live["max_cross_track_m"] <= 0.05
    path = live["log"]
    assert Path(path).name.endswith(f"-pd-{via}.rrd") and verify(path)
    log = read_log(path)
    times = log["times_s"]
    assert len(times) > 100 and times[-1] - times[0] > 15.0  # sim time, not wall time (the run took ~3 s)
    assert log["reference_ned_m"].shape[0] > 100
    assert len(log["control"]["thrust_n"]) > 100 and log["control"]["torque_n_m"].shape[1] == 3
    modes = [mode for _, mode, _armed in log["mode_changes"]]
    expected = ["AUTO.MISSION"] if via == "mission" else ["AUTO.TAKEOFF", "OFFBOARD", "AUTO.LAND"]
    assert all(mode in modes for mode in expected)
    assert log["mode_changes"][-1][2] is False or not log["mode_changes"][-1][2]  # ends disarmed
    again = summarize(path)
    for key in ("max_cross_track_m", "rms_cross_track_m", "samples", "duration_s"):
        assert again[key] == live[key]
    text = subprocess.run([sys.executable, "-m", "groundstation", "summary", path, "--json"], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert json.loads(text.stdout)["max_cross_track_m"] == live["max_cross_track_m"]
    # the seed vehicle's telemetry is the truth: it refuses the truth stream; the flight says so once, logs none
    assert done.stderr.count("no ground truth") == 1, done.stderr
    assert live["truth_logged"] is False and live["truth_samples"] == 0 and live["truth_max_cross_track_m"] is None
    assert log["truth_times_s"].size == 0 and again["truth_status"].startswith("no ground truth")
    check_tlog(Path(live["tlog"]), Path(path))


def tlog_records(path: Path) -> list[tuple[int, bytes]]:
    """(time stamp us, frame) of every record of a .tlog, walked by MAVLink framing (independently of pymavlink)."""
    data = path.read_bytes()
    out, at = [], 0
    while at < len(data):
        stamp = int.from_bytes(data[at:at + 8], "big")
        magic, length = data[at + 8], data[at + 9]
        size = 12 + length + (13 if data[at + 10] & 1 else 0) if magic == 0xFD else 8 + length
        assert magic in (0xFD, 0xFE), f"record at byte {at} does not start a MAVLink frame"
        out.append((stamp, data[at + 8:at + 8 + size]))
        at += 8 + size
    assert at == len(data)
    return out


def check_tlog(tlog: Path, rrd: Path) -> None:
    """The .tlog beside the .rrd holds both directions (the vehicle's frames and ours) in time order, and pymavlink
    reads it to its last frame."""
    from pymavlink import mavutil

    assert tlog == rrd.with_suffix(".tlog") and tlog.exists()
    records = tlog_records(tlog)
    stamps = [s for s, _ in records]
    assert len(records) > 1000 and stamps == sorted(stamps)
    assert abs(stamps[0] / 1e6 - time.time()) < 600  # wall clock, microseconds since the epoch
    conn = mavutil.mavlink_connection(str(tlog), dialect="common")
    read, sources, kinds = 0, set(), set()
    while (m := conn.recv_match()) is not None:
        if m.get_type() == "BAD_DATA":
            continue
        read += 1
        sources.add(m.get_srcSystem())
        kinds.add(m.get_type())
    conn.close()
    assert read == len(records), (read, len(records))
    assert {1, 255} <= sources  # the vehicle's frames and the ground station's own
    assert {"HEARTBEAT", "COMMAND_LONG", "COMMAND_ACK", "LOCAL_POSITION_NED"} <= kinds


@pytest.mark.timeout(60)
def test_no_vehicle_is_a_clear_error_and_a_readable_log(tmp_path):
    port = free_udp_port()
    done = fly(port, tmp_path, "--timeout", "1")
    assert done.returncode != 0
    out = json.loads(done.stdout)
    assert not out["ok"] and "HEARTBEAT" in out["error"] and "Traceback" not in done.stderr
    assert verify(out["log"])
    texts = read_log(out["log"])["texts"]
    assert any("flight failed" in text for entries in texts.values() for _, text, _level in entries)


@pytest.mark.timeout(120)
def test_a_rejected_mission_is_a_clear_error_and_a_readable_log(tmp_path):
    """A helix 20 km up is refused by the vehicle (INVALID_PARAM7): nonzero exit naming the refusal."""
    port = free_udp_port()
    with VehicleProcess("--mavlink", f"udpout:127.0.0.1:{port}", "--speedup", "10", "--duration", "1200"):
        done = fly(port, tmp_path, "--altitude", "20000", "--duration", "10")
    assert done.returncode != 0
    out = json.loads(done.stdout)
    assert "rejected the mission" in out["error"] and "INVALID_PARAM7" in out["error"]
    assert verify(out["log"])


class FlightInProgress:
    """A vehicle (with an observer link) and a `groundstation fly` process; `wait_armed` waits on HEARTBEATs."""

    def __init__(self, log_dir: Path, ignore_sigint: bool = False) -> None:
        import signal

        from pymavlink import mavutil

        port, observer_port = free_udp_port(), free_udp_port()
        self.vehicle = VehicleProcess("--mavlink", f"udpout:127.0.0.1:{port}", "--mavlink",
                                      f"udpin:127.0.0.1:{observer_port}", "--speedup", "5", "--duration", "600")
        self.observer = mavutil.mavlink_connection(f"udpout:127.0.0.1:{observer_port}", source_system=254,
                                                   source_component=190)
        self.gs = subprocess.Popen([sys.executable, "-m", "groundstation", "fly", "--connect",
                                    f"udpin:127.0.0.1:{port}", "--log-dir", str(log_dir), "--json", "--duration",
                                    "30"], cwd=ROOT, env=dict(os.environ, MAVLINK20="1"), stdout=subprocess.PIPE,
                                   stderr=subprocess.PIPE, text=True,
                                   # as a background job of a script starts it: SIGINT ignored from birth
                                   preexec_fn=(lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
                                   if ignore_sigint else None)

    def wait_armed(self, main_mode: int | None = None, timeout_s: float = 60.0) -> bool:
        """True once the vehicle's HEARTBEAT says armed (and, if given, in that PX4 AUTO sub mode)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.observer.mav.heartbeat_send(6, 8, 0, 0, 0)
            hb = self.observer.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if hb is not None and hb.base_mode & 128 and (main_mode is None or (hb.custom_mode >> 24) & 0xFF ==
                                                           main_mode):
                return True
        return False

    def finish(self, timeout_s: float = 60.0) -> tuple[int, dict, str]:
        """(exit code, JSON summary, stderr) of `fly`."""
        stdout, stderr = self.gs.communicate(timeout=timeout_s)
        return self.gs.returncode, json.loads(stdout), stderr

    def close(self) -> None:
        self.observer.close()
        self.vehicle.stop()
        if self.gs.poll() is None:
            self.gs.kill()
            self.gs.wait(timeout=10)


@pytest.mark.timeout(120)
def test_a_link_cut_mid_flight_is_a_clear_error_and_a_readable_log(tmp_path):
    """The vehicle process dies during the flight: `fly` says the link was lost, exits nonzero, log readable."""
    flight = FlightInProgress(tmp_path)
    try:
        assert flight.wait_armed(main_mode=4)  # flying the mission
        flight.vehicle.proc.kill()
        code, out, stderr = flight.finish()
    finally:
        flight.close()
    assert code != 0
    assert "link lost" in out["error"] and "Traceback" not in stderr
    assert verify(out["log"])


@pytest.mark.timeout(120)
@pytest.mark.parametrize("sig", ["SIGTERM", "SIGINT", "SIGINT-ignored-at-start"])
def test_a_signal_mid_flight_finishes_the_log_properly(tmp_path, sig):
    """SIGTERM / SIGINT during the flight: `fly` stops, says so, exits nonzero, and `rerun rrd verify` passes.
    Regression (SIGINT-ignored-at-start): started as a script's background job starts it (SIGINT ignored from
    birth, which Python keeps), `fly` ignored SIGINT and flew on to exit 0; it installs its handler itself now."""
    import signal

    flight = FlightInProgress(tmp_path, ignore_sigint=sig.endswith("ignored-at-start"))
    sig = sig.split("-")[0]
    try:
        assert flight.wait_armed()
        flight.gs.send_signal(getattr(signal, sig))
        code, out, stderr = flight.finish()
    finally:
        flight.close()
    assert code != 0
    assert "interrupted" in out["error"] and "Traceback" not in stderr
    assert verify(out["log"])


@pytest.mark.timeout(240)
def test_a_faulty_link_slows_the_whole_helix_flight_but_does_not_fail_it(tmp_path):
    """10% of the datagrams lost and 5% duplicated each way plus 0-50 ms jitter (the seeded fault proxy): the
    mission upload, read-back, commands and parameter read all retry, and `groundstation fly` still flies the
    whole 50 s helix within 5 cm and exits 0."""
    from support.fault_proxy import FaultProxy, Faults

    faults = Faults(loss=0.10, duplicate=0.05, delay_min_s=0.0, delay_max_s=0.050)
    gs_port = free_udp_port()
    with FaultProxy(gs_port, vehicle_side="client", to_vehicle=faults, to_gs=faults, seed=7) as proxy:
        with VehicleProcess("--mavlink", f"udpout:127.0.0.1:{proxy.port}", "--speedup", "10", "--duration", "2400"):
            done = fly(gs_port, tmp_path, "--points", "60", timeout_s=220)
        counters = proxy.counters()
    assert done.returncode == 0, done.stdout + done.stderr
    out = json.loads(done.stdout)
    assert out["ok"] and out["max_cross_track_m"] <= 0.05 and out["duration_s"] >= 45.0
    for direction in ("to_vehicle", "to_gs"):  # the faults really happened both ways
        assert counters[direction]["dropped"] > 5 and counters[direction]["duplicated"] > 0, counters
