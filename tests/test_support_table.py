"""The MAVLink support table (flightstack.mavlink.support) against the code it describes and the README's copy.

GIVEN / WHEN / THEN. A handler added without a note, a note left for a removed handler, a command listed as
UNSUPPORTED that the vehicle in fact runs, or a README copy older than the code: each fails here.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from flightstack.app import App, RunConfig
from flightstack.mavlink import support
from flightstack.mavlink.dialect import load
from flightstack.mavlink.server import COMMAND_HANDLERS, MESSAGE_HANDLERS, MavlinkServer
from tests.support.vehicle import ROOT

D = load()


def test_every_handler_has_a_note_and_every_note_a_handler():
    """GIVEN the server's message and command tables WHEN compared with the support notes THEN they name the same
    entries; each is a real MAVLink message / command of the dialect with a method on the server."""
    assert set(support.MESSAGE_NOTES) == set(MESSAGE_HANDLERS)
    assert set(support.COMMAND_NOTES) == set(COMMAND_HANDLERS)
    for name, method in MESSAGE_HANDLERS.items():
        assert hasattr(D, f"MAVLINK_MSG_ID_{name}"), name
        assert callable(getattr(MavlinkServer, method)), method
    for name, method in COMMAND_HANDLERS.items():
        assert hasattr(D, name), name
        assert callable(getattr(MavlinkServer, method)), method
    assert not set(support.UNSUPPORTED_COMMANDS) & set(COMMAND_HANDLERS)


@pytest.fixture(scope="module")
def server():
    app = App(RunConfig(links=[("udpin:127.0.0.1:0", "normal", None)]))
    yield app.server
    app.close(save=False)


def test_listed_unsupported_commands_are_answered_unsupported(server):
    """GIVEN a vehicle WHEN each command the table lists as UNSUPPORTED runs (zero parameters) THEN its result is
    MAV_RESULT_UNSUPPORTED and the vehicle stays disarmed in its mode."""
    ls = server.links[0]
    mode = server.vehicle.mode.name
    for name in support.UNSUPPORTED_COMMANDS:
        assert hasattr(D, name), name
        result = server.run_command(ls, ("127.0.0.1", 9), getattr(D, name), (0.0,) * 7, None)
        assert result == D.MAV_RESULT_UNSUPPORTED, name
    assert not server.vehicle.armed and server.vehicle.mode.name == mode


def test_a_handled_command_is_not_answered_unsupported(server):
    """GIVEN a vehicle WHEN every command of the table runs by COMMAND_INT (MAV_FRAME_GLOBAL_RELATIVE_ALT) with zero
    parameters THEN none is UNSUPPORTED (each reaches its handler; what it answers depends on the parameters)."""
    ls = server.links[0]
    for name in COMMAND_HANDLERS:
        if name == "MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN":
            continue  # param1 0 does nothing, but it is the app that reboots; covered by its own tests
        result = server.run_command(ls, ("127.0.0.1", 9), getattr(D, name), (0.0,) * 7,
                                    D.MAV_FRAME_GLOBAL_RELATIVE_ALT)
        assert result != D.MAV_RESULT_UNSUPPORTED, name
    server.power_request = None


def test_readme_holds_the_generated_table():
    """GIVEN the README WHEN `flightstack support` prints the table THEN the README's text between the markers is
    exactly that output."""
    out = subprocess.run([sys.executable, "-m", "flightstack", "support"], capture_output=True, text=True,
                         timeout=60, cwd=ROOT, check=True).stdout
    readme = (ROOT / "README.md").read_text()
    start = readme.index(support.BEGIN_MARKER)
    end = readme.index(support.END_MARKER) + len(support.END_MARKER) + 1
    assert readme[start:end] == out, "README's support table is stale: paste `flightstack support` into it"
