"""The real MAVProxy (1.8.x, as a process scripted through its standard input) against a real `flightstack run`.

The vehicle gets two GCS-profile links: `udpout` to MAVProxy's `--master=udpin:127.0.0.1:PORT` and `udpout` to an
independent observer (pymavlink's MAVLink 2 parser on its own socket) that checks what the vehicle really did:
HEARTBEAT mode and armed flag, LOCAL_POSITION_NED, parameter values. MAVProxy is told `set param_ftp 0` (no
MAVLink FTP) and PX4 modes are set with `long DO_SET_MODE 1 <main> <sub>` (MAVLINK.md: setting a PX4 mode by name
fails in this MAVProxy/pymavlink pair). Every wait is bounded; MAVProxy's process group is killed at the end.
Every test is written GIVEN / WHEN / THEN.
"""

from __future__ import annotations

import contextlib
import hashlib
import math

import pytest

from tests.support.mavproxy_process import MavproxyProcess, Observer
from tests.support.vehicle import VehicleProcess, free_udp_port

SPEEDUP = 2.0
VEHICLE_MAX_SIM_S = 300.0  # safety net: the vehicle stops by itself even if the test run is killed
ARMED_FLAG = 128  # MAV_MODE_FLAG_SAFETY_ARMED
REAL32 = 9  # MAV_PARAM_TYPE_REAL32

pytestmark = pytest.mark.timeout(90)


@contextlib.contextmanager
def vehicle_with_mavproxy(tmp_path):
    """(vehicle, MAVProxy, observer): MAVProxy connected and its parameter download finished."""
    port = free_udp_port()
    with Observer() as obs, VehicleProcess("--speedup", f"{SPEEDUP:g}", "--duration", f"{VEHICLE_MAX_SIM_S:g}",
                                           "--mavlink", f"udpout:127.0.0.1:{port}",
                                           "--mavlink", f"udpout:127.0.0.1:{obs.port}") as vehicle:
        obs.wait(lambda m: m.get_type() == "HEARTBEAT", 10, "first HEARTBEAT")
        with MavproxyProcess(port, tmp_path) as mp:
            yield vehicle, mp, obs


def modes(hb) -> tuple[int, int]:
    """(main, sub) PX4 mode of a HEARTBEAT."""
    return (hb.custom_mode >> 16) & 0xFF, (hb.custom_mode >> 24) & 0xFF


def is_heartbeat(m) -> bool:
    return m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1


def command(mp: MavproxyProcess, obs: Observer, line: str) -> None:
    """Forget what the observer has queued so far, then type `line` into MAVProxy."""
    obs.drain()
    mp.send(line)


def expect_ack(mp: MavproxyProcess, name: str, result: str = "ACCEPTED") -> str:
    m = mp.expect(rf"Got COMMAND_ACK: {name}: (\w+)", 10, f"COMMAND_ACK {name}")
    assert m.group(1) == result, f"{name} answered {m.group(1)}, expected {result}; {mp.tail()}"
    return m.group(1)


def show_param(mp: MavproxyProcess, name: str) -> float:
    mp.send(f"param show {name}")
    return float(mp.expect(rf"\b{name}\s+(\S+)", 10, f"param show {name}").group(1))


def climb_to(obs: Observer, altitude_m: float, timeout_s: float = 30.0):
    """The first HEARTBEAT after the vehicle reached altitude_m and settled in AUTO.LOITER (takeoff complete)."""
    obs.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED" and -m.z > altitude_m - 0.1, timeout_s,
             f"climb to {altitude_m} m")
    hb = obs.wait(lambda m: is_heartbeat(m) and modes(m) == (4, 3), timeout_s, "AUTO.LOITER after the takeoff")
    lp = obs.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED", 5, "LOCAL_POSITION_NED")
    assert abs(-lp.z - altitude_m) < 0.1, f"holding at {-lp.z:.2f} m, takeoff altitude {altitude_m} m"
    assert math.hypot(lp.x, lp.y) < 0.05, "drifted sideways in the takeoff"
    return hb


# ---------------------------------------------------------------------------------------------------------------


def test_mavproxy_connects_and_reads_and_sets_parameters(tmp_path):
    """GIVEN a vehicle on the ground sending to MAVProxy's udpin port
    WHEN MAVProxy starts, downloads the parameters, `param show`s MIS_TAKEOFF_ALT and SYS_AUTOSTART and runs
    `param set MIS_TAKEOFF_ALT 3.5`
    THEN it detects vehicle 1:1 from its HEARTBEAT and prints the mode (LOITER, PX4 AUTO.LOITER), receives
    exactly the vehicle's param_count parameters, shows 2.5 and 10016 (int32 read bit-for-bit), and after the
    set the vehicle itself holds 3.5 as REAL32 (read by the observer) and MAVProxy shows 3.5."""
    with vehicle_with_mavproxy(tmp_path) as (_vehicle, mp, obs):
        mp.expect(r"Detected vehicle 1:1", 20, "vehicle detection")
        mp.expect(r"Mode LOITER", 10, "mode from the HEARTBEAT")
        received = int(mp.expect(r"Received (\d+) parameters", 30, "parameter download").group(1))
        expected = obs.read_param("MIS_TAKEOFF_ALT")
        assert received == expected.param_count

        assert show_param(mp, "MIS_TAKEOFF_ALT") == pytest.approx(2.5)
        assert show_param(mp, "SYS_AUTOSTART") == 10016

        command(mp, obs, "param set MIS_TAKEOFF_ALT 3.5")
        echo = obs.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "MIS_TAKEOFF_ALT", 10,
                        "PARAM_VALUE echo of the set")
        assert (echo.param_value, echo.param_type) == (pytest.approx(3.5), REAL32)
        on_vehicle = obs.read_param("MIS_TAKEOFF_ALT")
        assert (on_vehicle.param_value, on_vehicle.param_type) == (pytest.approx(3.5), REAL32)
        shown = [show_param(mp, "MIS_TAKEOFF_ALT")]
        while shown[-1] != pytest.approx(3.5) and len(shown) < 10:  # MAVProxy's cache follows the echo: ask again
            shown.append(show_param(mp, "MIS_TAKEOFF_ALT"))
        assert shown[-1] == pytest.approx(3.5), f"MAVProxy kept showing {shown}"


def test_mavproxy_mode_change_arm_and_takeoff(tmp_path):
    """GIVEN a vehicle on the ground connected to MAVProxy
    WHEN MAVProxy sets MIS_TAKEOFF_ALT to 3.5, sends `long DO_SET_MODE 1 3 0` (POSCTL), `long DO_SET_MODE 1 4 3`
    (AUTO.LOITER), `arm throttle` and `long NAV_TAKEOFF 0 0 0 0 0 0 nan` (no altitude: MIS_TAKEOFF_ALT)
    THEN each command is ACCEPTED, MAVProxy prints each new mode, the observer sees the HEARTBEAT follow (3/0,
    then 4/3), the vehicle arm and climb vertically to 3.5 m (the value MAVProxy set) and settle in AUTO.LOITER,
    still armed."""
    with vehicle_with_mavproxy(tmp_path) as (_vehicle, mp, obs):
        mp.expect(r"Received \d+ parameters", 30, "parameter download")
        command(mp, obs, "param set MIS_TAKEOFF_ALT 3.5")
        obs.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "MIS_TAKEOFF_ALT"
                 and m.param_value == pytest.approx(3.5), 10, "MIS_TAKEOFF_ALT = 3.5 echoed by the vehicle")

        command(mp, obs, "long DO_SET_MODE 1 3 0")
        expect_ack(mp, "DO_SET_MODE")
        mp.expect(r"Mode POSCTL", 10, "POSCTL shown")
        obs.wait(lambda m: is_heartbeat(m) and modes(m) == (3, 0), 10, "HEARTBEAT in POSCTL")

        command(mp, obs, "long DO_SET_MODE 1 4 3")
        expect_ack(mp, "DO_SET_MODE")
        mp.expect(r"Mode LOITER", 10, "LOITER shown")
        obs.wait(lambda m: is_heartbeat(m) and modes(m) == (4, 3), 10, "HEARTBEAT in AUTO.LOITER")

        obs.wait_ready()

        command(mp, obs, "arm throttle")
        expect_ack(mp, "COMPONENT_ARM_DISARM")
        obs.wait(lambda m: is_heartbeat(m) and m.base_mode & ARMED_FLAG, 10, "armed HEARTBEAT")

        command(mp, obs, "long NAV_TAKEOFF 0 0 0 0 0 0 nan")
        expect_ack(mp, "NAV_TAKEOFF")
        hb = climb_to(obs, 3.5)
        assert hb.base_mode & ARMED_FLAG, "disarmed after the takeoff"
        mp.expect(r"Mode LOITER", 20, "LOITER shown after the takeoff")


def test_mavproxy_takeoff_command_altitude_is_amsl(tmp_path):
    """GIVEN an armed vehicle on the ground connected to MAVProxy, home at 488 m AMSL
    WHEN MAVProxy's `takeoff 3` is typed (it puts 3 in NAV_TAKEOFF param7, which PX4 reads as an AMSL altitude,
    485 m below home) and then `takeoff <home AMSL + 3>`
    THEN the first is answered (COMMAND_ACK) and does not make the vehicle leave the ground, and the second is
    ACCEPTED and the vehicle climbs to 3 m above home and settles in AUTO.LOITER, armed."""
    with vehicle_with_mavproxy(tmp_path) as (_vehicle, mp, obs):
        mp.expect(r"Received \d+ parameters", 30, "parameter download")
        gp = obs.wait(lambda m: m.get_type() == "GLOBAL_POSITION_INT", 10, "GLOBAL_POSITION_INT")
        home_amsl = (gp.alt - gp.relative_alt) / 1000.0

        obs.wait_ready()

        command(mp, obs, "arm throttle")
        expect_ack(mp, "COMPONENT_ARM_DISARM")
        obs.wait(lambda m: is_heartbeat(m) and m.base_mode & ARMED_FLAG, 10, "armed HEARTBEAT")

        command(mp, obs, "takeoff 3")
        mp.expect(r"Got COMMAND_ACK: NAV_TAKEOFF: \w+", 10, "an answer to takeoff 3")
        ground = obs.collect("LOCAL_POSITION_NED", 10, lambda ms: ms[-1].time_boot_ms - ms[0].time_boot_ms >= 1000)
        assert max(-m.z for m in ground) < 0.05, "`takeoff 3` (3 m AMSL) lifted the vehicle"

        command(mp, obs, f"takeoff {home_amsl + 3.0:.3f}")
        expect_ack(mp, "NAV_TAKEOFF")
        hb = climb_to(obs, 3.0)
        assert hb.base_mode & ARMED_FLAG, "disarmed after the takeoff"


def test_mavproxy_signing_setup_turns_signing_on_and_keeps_working(tmp_path):
    """GIVEN a vehicle without a signing key, MAVProxy and an unsigned observer connected
    WHEN MAVProxy runs `signing setup <passphrase>` (SETUP_SIGNING with sha256(passphrase), then signs itself)
    THEN the vehicle signs its HEARTBEATs, an unsigned PARAM_REQUEST_READ gets no answer, and MAVProxy's next
    `param set MIS_TAKEOFF_ALT 3.5` is taken (read back by the observer once it signs with the same key)."""
    passphrase = "flightstack-test"
    key = hashlib.sha256(passphrase.encode()).digest()
    with vehicle_with_mavproxy(tmp_path) as (vehicle, mp, obs):
        mp.expect(r"Received (\d+) parameters", 30, "parameter download")
        command(mp, obs, f"signing setup {passphrase}")
        obs.wait(lambda m: is_heartbeat(m) and bytes(m.get_msgbuf())[2] & 1, 10, "a signed HEARTBEAT")
        assert vehicle.counters()["server"]["signing_refused"] == 0
        with pytest.raises(AssertionError):
            obs.read_param("MIS_TAKEOFF_ALT", timeout_s=1.5)  # unsigned: rejected by the vehicle
        command(mp, obs, "param set MIS_TAKEOFF_ALT 3.5")
        obs.enable_signing(key)
        reads = [obs.read_param("MIS_TAKEOFF_ALT")]
        for _ in range(30):  # MAVProxy's set may still be on its way: read again, once per vehicle HEARTBEAT
            # regression: ten reads back to back took 5 ms once the vehicle answered as requests arrive, less than
            # MAVProxy takes to read its command, so the check ran before the set was even sent
            if reads[-1].param_value == pytest.approx(3.5):
                break
            obs.wait(is_heartbeat, 10, "the next HEARTBEAT")
            reads.append(obs.read_param("MIS_TAKEOFF_ALT"))
        assert reads[-1].param_value == pytest.approx(3.5), mp.tail()
        links = vehicle.counters()["links"].values()
        assert sum(link["signed_ok"] for link in links) > 0 and sum(link["rejected_unsigned"] for link in links) > 0
