"""The real MAVProxy's `ftp` module against a real `flightstack run`: it lists the vehicle's MAVLink FTP file
system and fetches the parameter metadata file, byte for byte what the vehicle serves.

MAVProxy (a process scripted through its standard input, see tests/support/mavproxy_process.py) picks its own
FTP session ids and routes replies by them, unlike QGC (session 0, read back from the ACK); both must work.
Every wait is bounded; MAVProxy's process group is killed and the vehicle stopped at the end. GIVEN / WHEN / THEN.
"""

from __future__ import annotations

import json

import pytest

from flightstack.param_metadata import GENERAL_PATH, PARAMETERS_PATH, metadata_fs
from tests.support.mavproxy_process import MavproxyProcess, Observer
from tests.support.vehicle import VehicleProcess, free_udp_port

pytestmark = pytest.mark.timeout(90)


def test_mavproxy_ftp_lists_and_fetches_the_metadata(tmp_path):
    """GIVEN a vehicle sending to MAVProxy's udpin port, MAVProxy connected with its ftp module loaded
    WHEN it runs `ftp list /`, `ftp list /metadata` and `ftp get /metadata/parameters.json <file>`
    THEN the root lists the metadata folder, the folder lists general.json and parameters.json with their sizes,
    the fetched file is byte for byte the vehicle's parameter metadata (valid JSON naming every parameter), and the
    vehicle counted no handler error."""
    fs, _ = metadata_fs()
    expected = fs.file(PARAMETERS_PATH)
    port = free_udp_port()
    with Observer() as obs, VehicleProcess("--speedup", "2", "--duration", "300",
                                           "--mavlink", f"udpout:127.0.0.1:{port}",
                                           "--mavlink", f"udpout:127.0.0.1:{obs.port}") as vehicle:
        obs.wait(lambda m: m.get_type() == "HEARTBEAT", 10, "first HEARTBEAT")
        with MavproxyProcess(port, tmp_path) as mp:
            mp.expect(r"Detected vehicle 1:1", 20, "vehicle detection")
            mp.send("module load ftp")
            mp.send("ftp list /")
            mp.expect(r"^\s*D metadata\s*$", 15, "the metadata folder in the root listing")
            mp.send("ftp list /metadata")
            got = {}
            for name in ("general.json", "parameters.json"):
                m = mp.expect(rf"^\s+{name}\t(\d+)\s*$", 15, f"{name} in the folder listing")
                got[name] = int(m.group(1))
            assert got == {"general.json": len(fs.file(GENERAL_PATH)), "parameters.json": len(expected)}
            local = tmp_path / "parameters.json"
            mp.send(f"ftp get /{PARAMETERS_PATH} {local}")
            mp.expect(rf"Wrote {len(expected)} bytes to", 30, "the download finished")
            for _ in range(20):  # "Wrote" comes before MAVProxy ends the session and drops (closes) the file
                mp.send("ftp status")
                if mp.expect(r"No transfer in progress|FTP session \d+", 10, "ftp status").group(0)[0] == "N":
                    break
            got_bytes = local.read_bytes()
            assert got_bytes == expected, f"{len(got_bytes)} bytes fetched, {len(expected)} served"
            assert len(json.loads(expected)["parameters"]) == obs.read_param("SYS_AUTOSTART").param_count
            counters = vehicle.counters()
            assert counters["server"]["handler_errors"] == 0
            assert counters["ftp"]["sessions_opened"] >= 1 and counters["ftp"]["acks"] > 0


def test_mavproxy_with_parameter_ftp_on_falls_back_to_the_parameter_protocol(tmp_path):
    """GIVEN a vehicle whose FTP has no @PARAM/param.pck (PX4's packed parameter file) WHEN MAVProxy starts with
    `set param_ftp 1` (its default: parameters over FTP first) THEN the FTP fetch is refused (FileNotFound) and
    MAVProxy downloads the parameters with PARAM_REQUEST_LIST instead: exactly the vehicle's param_count."""
    port = free_udp_port()
    with Observer() as obs, VehicleProcess("--speedup", "2", "--duration", "300",
                                           "--mavlink", f"udpout:127.0.0.1:{port}",
                                           "--mavlink", f"udpout:127.0.0.1:{obs.port}") as vehicle:
        obs.wait(lambda m: m.get_type() == "HEARTBEAT", 10, "first HEARTBEAT")
        with MavproxyProcess(port, tmp_path, "--cmd", "set param_ftp 1") as mp:
            received = int(mp.expect(r"Received (\d+) parameters", 40, "parameter download").group(1))
            assert received == obs.read_param("SYS_AUTOSTART").param_count
            counters = vehicle.counters()
            assert counters["ftp"]["by_error"].get("FILE_NOT_FOUND", 0) >= 1
            assert counters["server"]["handler_errors"] == 0
