"""The state directory (flightstack.state): atomic documents, crash leftovers, validation of what is read back,
how stored values and command-line options combine, and the mission protocol storing a plan before it is
acknowledged. Unit tests in-process (a forked child stands in for a process killed mid-save), plus a few
`flightstack run` starts for what the command line does with a bad state directory. GIVEN / WHEN / THEN."""

from __future__ import annotations

import json
import math
import os
import stat
import subprocess
import sys

import pytest

from flightstack import frames
from flightstack.mission import items as mi
from flightstack.mission.protocol import MissionProtocol
from flightstack.params import ParamStore
from flightstack.state import (
    FORMAT,
    FORMAT_VERSION,
    PARAMS_FILE,
    PLANS_FILE,
    TMP_MARK,
    StateDir,
    StateError,
    VehicleState,
    plans_document,
)
from tests.support.ready import step_until_ready
from tests.support.vehicle import ROOT
from tests.test_mission_protocol import ADDR, HOME, Client, FakeLinkState, download, upload

pytestmark = pytest.mark.timeout(60)


def temporaries(path) -> list[str]:
    """Names of save-in-progress files in path."""
    return sorted(p for p in os.listdir(path) if TMP_MARK in p)


def envelope(name: str, data, version: int = FORMAT_VERSION) -> str:
    return json.dumps({"format": FORMAT, "version": version, "name": name, "data": data})


# ------------------------------------------------------------------------------------------------ StateDir


def test_json_document_round_trip_and_replace(tmp_path):
    """GIVEN a new state directory (missing, with a missing parent)
    WHEN a document is saved, read, saved again with other data
    THEN the directory was created, a missing document reads as None, each load returns the last saved data
    exactly (floats, -0.0, nesting) and no temporary file is left."""
    d = StateDir(tmp_path / "a" / "state")
    assert d.load_json("doc.json") is None
    first = {"x": [1, 2.5, -0.0, 1e-300], "s": "ü"}
    d.save_json("doc.json", first)
    assert d.load_json("doc.json") == first
    d.save_json("doc.json", {"x": 3})
    assert d.load_json("doc.json") == {"x": 3}
    assert temporaries(d.root) == []
    d.close()


def test_nan_is_refused_on_save_and_the_old_document_stays(tmp_path):
    """GIVEN a saved document
    WHEN data holding NaN is saved
    THEN ValueError (strict JSON), and the old document is unchanged with no temporary file left."""
    d = StateDir(tmp_path)
    d.save_json("doc.json", {"v": 1})
    with pytest.raises(ValueError):
        d.save_json("doc.json", {"v": math.nan})
    assert d.load_json("doc.json") == {"v": 1} and temporaries(tmp_path) == []
    d.close()


def test_a_failing_write_leaves_the_old_document(tmp_path, monkeypatch):
    """GIVEN a saved document
    WHEN the next save fails in fsync (e.g. an I/O error)
    THEN OSError, the old document is intact and the temporary file is removed."""
    d = StateDir(tmp_path)
    d.save_json("doc.json", {"v": 1})

    def broken_fsync(fd):
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(os, "fsync", broken_fsync)
    with pytest.raises(OSError):
        d.save_json("doc.json", {"v": 2})
    monkeypatch.undo()
    assert d.load_json("doc.json") == {"v": 1} and temporaries(tmp_path) == []
    d.close()


@pytest.mark.parametrize("crash_in,survivor", [
    ("write", 1),            # the temporary file is written, not yet fsynced
    ("replace", 1),          # fsynced, killed before the rename
    ("directory fsync", 2),  # renamed, killed before the directory is fsynced
])
def test_a_process_killed_mid_save_leaves_the_old_or_the_new_document(tmp_path, crash_in, survivor):
    """GIVEN a saved document {"v": 1}
    WHEN a process saving {"v": 2} dies at once (os._exit, no clean-up: as kill -9) in the given step
    THEN the file holds the complete old document before the rename and the complete new one after it; the
    temporary file it left (before the rename) is removed when the directory is opened again."""
    d = StateDir(tmp_path)
    d.save_json("doc.json", {"v": 1, "pad": "x" * 100_000})
    d.close()
    pid = os.fork()
    if pid == 0:  # the child: die inside the save
        try:
            child = StateDir(tmp_path)
            real_fsync, calls = os.fsync, []

            def fsync(fd):
                calls.append(fd)
                if crash_in == "write" or (crash_in == "directory fsync" and len(calls) == 2):
                    os._exit(0)
                real_fsync(fd)

            def replace(*_):
                os._exit(0)

            os.fsync = fsync
            if crash_in == "replace":
                os.replace = replace
            child.save_json("doc.json", {"v": 2, "pad": "y" * 100_000})
        finally:
            os._exit(3)  # the save returned: the crash point was never reached
    _, status = os.waitpid(pid, 0)
    assert os.WEXITSTATUS(status) == 0, "the child did not die inside the save"
    left = temporaries(tmp_path)
    assert len(left) == (1 if survivor == 1 else 0), left
    d = StateDir(tmp_path)
    assert d.removed_temporaries == left
    assert temporaries(tmp_path) == []
    assert d.load_json("doc.json")["v"] == survivor
    d.close()


@pytest.mark.parametrize("content,why", [
    (b"{\"format\": \"flightstack-state\", \"vers", "corrupt (not valid JSON"),
    (b"\xff\xfe\x00garbage", "corrupt (not valid JSON"),
    (b"", "corrupt (not valid JSON"),
    (envelope("doc.json", {"v": 1}).replace("1}", "NaN}").encode(), "NaN is not allowed"),
    (b"[1, 2, 3]", "not a flightstack-state document"),
    (envelope("doc.json", {}, version=2).encode(), "format version 2, this flightstack reads version 1"),
    (envelope("other.json", {}).encode(), "not the doc.json document"),
])
def test_a_corrupt_document_is_a_one_line_error_naming_the_file(tmp_path, content, why):
    """GIVEN a document that is truncated, not UTF-8, empty, non-strict JSON, not ours, of another version or
    another document's
    WHEN it is loaded
    THEN StateError: one line naming the file and saying why; the file is not touched."""
    (tmp_path / "doc.json").write_bytes(content)
    d = StateDir(tmp_path)
    with pytest.raises(StateError) as err:
        d.load_json("doc.json")
    text = str(err.value)
    assert "\n" not in text and str(tmp_path / "doc.json") in text and why in text, text
    assert (tmp_path / "doc.json").read_bytes() == content
    d.close()


def test_an_unreadable_document_is_a_one_line_error_naming_the_file(tmp_path):
    """GIVEN a directory where the document's file should be (it cannot be read as a file)
    WHEN it is loaded
    THEN StateError naming the file: cannot read it."""
    (tmp_path / "doc.json").mkdir()
    d = StateDir(tmp_path)
    with pytest.raises(StateError, match=f"state file {tmp_path / 'doc.json'}: cannot read it"):
        d.load_json("doc.json")
    d.close()


def test_save_bytes_is_owner_only_whatever_the_umask(tmp_path):
    """GIVEN a state directory and a umask of 0
    WHEN bytes are saved (the signing key's use) twice
    THEN load_bytes returns the last bytes and the file's mode is 0600."""
    d = StateDir(tmp_path)
    old = os.umask(0)
    try:
        d.save_bytes("key", b"\x00" * 32)
        d.save_bytes("key", bytes(range(32)))
    finally:
        os.umask(old)
    assert d.load_bytes("key") == bytes(range(32))
    assert stat.S_IMODE(os.stat(tmp_path / "key").st_mode) == 0o600
    assert d.load_bytes("missing") is None
    d.close()


def test_a_directory_is_used_by_one_process_at_a_time(tmp_path):
    """GIVEN an open state directory
    WHEN it is opened a second time
    THEN StateError "in use"; once the first is closed it opens."""
    first = StateDir(tmp_path)
    with pytest.raises(StateError, match="in use by another flightstack process"):
        StateDir(tmp_path)
    first.close()
    StateDir(tmp_path).close()


def test_a_path_that_cannot_be_a_state_directory_is_an_error(tmp_path):
    """GIVEN a regular file
    WHEN it, or a path below it, is opened as a state directory
    THEN StateError saying it is not a directory / cannot be created."""
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(StateError, match="not a directory"):
        StateDir(f)
    with pytest.raises(StateError, match="cannot create it"):
        StateDir(f / "sub")


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write into a read-only directory")
def test_a_read_only_directory_is_an_error(tmp_path):
    """GIVEN a directory without write permission
    WHEN it is opened as a state directory
    THEN StateError "not writable"."""
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        with pytest.raises(StateError, match="not writable"):
            StateDir(ro)
    finally:
        ro.chmod(0o700)


# ------------------------------------------------------------------------------------------------ VehicleState


def test_parameters_combine_stored_values_and_given_options(tmp_path):
    """GIVEN a state directory whose parameters were changed (MPC_XY_CRUISE, CTRL_TYPE, a PD gain)
    WHEN it is opened again without options, with CTRL_TYPE given, and with another gain set given
    THEN without options every stored value comes back; a given option wins over the stored value (the rest
    stays); another gain set drops the stored gains (its own defaults) but keeps the other parameters. Only
    the changed values are stored."""
    state = VehicleState(tmp_path)
    store = state.load_params("tuned", False, {})
    store.update({"MPC_XY_CRUISE": 7.25, "CTRL_TYPE": 2, "PD_KP_X": 3.5})
    state.flush()
    state.close()
    doc = json.loads((tmp_path / PARAMS_FILE).read_text())
    assert doc["data"] == {"gain_set": "tuned", "values": {"CTRL_TYPE": 2, "MPC_XY_CRUISE": 7.25, "PD_KP_X": 3.5}}

    state = VehicleState(tmp_path)
    again = state.load_params("tuned", False, {})
    assert again.values() == store.values()
    state.close()

    state = VehicleState(tmp_path)
    given = state.load_params("tuned", False, {"CTRL_TYPE": 1})
    assert given.get("CTRL_TYPE") == 1 and given.get("MPC_XY_CRUISE") == 7.25 and given.get("PD_KP_X") == 3.5
    state.flush()  # the given option is now the stored value
    state.close()

    state = VehicleState(tmp_path)
    seed = state.load_params("seed", True, {})
    assert seed.gain_set == "seed" and seed.get("PD_KP_X") == ParamStore("seed").get("PD_KP_X")
    assert seed.get("MPC_XY_CRUISE") == 7.25 and seed.get("CTRL_TYPE") == 1
    state.close()


def test_parameters_are_saved_at_most_once_per_flush_and_only_when_changed(tmp_path):
    """GIVEN a state directory holding the parameters
    WHEN five parameters change before one flush, then flushes follow without a change
    THEN one save for the five changes, none for the idle flushes."""
    state = VehicleState(tmp_path)
    store = state.load_params("tuned", False, {})
    state.flush()  # the first start stores the (default) document
    base = state.saves["params"]
    for k in range(5):
        store.set("MPC_XY_CRUISE", 4.0 + k)
    state.flush()
    state.flush()
    state.flush()
    assert state.saves["params"] == base + 1
    state.close()


@pytest.mark.parametrize("values,why", [
    ({"MPC_XY_CRUISE": 99.0}, "MPC_XY_CRUISE: 99.0 outside [3.0, 20.0]"),
    ({"COM_OBL_RC_ACT": 2.5}, "COM_OBL_RC_ACT is INT32"),
    ({"COM_OBL_RC_ACT": True}, "COM_OBL_RC_ACT is INT32"),
    ({"MPC_XY_CRUISE": "5"}, "MPC_XY_CRUISE is REAL32"),
    ({"NO_SUCH_PARAM": 1}, "unknown parameter 'NO_SUCH_PARAM'"),
])
def test_a_stored_parameter_out_of_range_or_of_the_wrong_type_is_refused(tmp_path, values, why):
    """GIVEN a parameters document with an out-of-range, non-integer INT32, boolean, string or unknown value
    WHEN the state directory is opened
    THEN StateError naming the file and the parameter; the file is unchanged."""
    text = envelope(PARAMS_FILE, {"gain_set": "tuned", "values": values})
    (tmp_path / PARAMS_FILE).write_text(text)
    with pytest.raises(StateError) as err:
        VehicleState(tmp_path)
    assert str(tmp_path / PARAMS_FILE) in str(err.value) and why in str(err.value), str(err.value)
    assert (tmp_path / PARAMS_FILE).read_text() == text


def _item(seq: int, north: float, mission_type: int = mi.TYPE_MISSION, command: int = mi.NAV_WAYPOINT,
          **change) -> mi.MissionItem:
    lat, lon, _ = frames.LocalProjection(*HOME).to_global_int(north, 2.0, 0.0)
    fields = dict(seq=seq, frame=mi.FRAME_GLOBAL_RELATIVE_ALT_INT, command=command, current=int(seq == 0),
                  autocontinue=1, param1=0.5, param2=0.0, param3=-0.0, param4=math.nan, x=lat, y=lon, z=12.5,
                  mission_type=mission_type)
    fields.update(change)
    return mi.MissionItem(**fields)


def _plans_text(mission: list[mi.MissionItem], edit=None) -> str:
    data = plans_document({mi.TYPE_MISSION: mission, mi.TYPE_FENCE: [], mi.TYPE_RALLY: []})
    if edit is not None:
        edit(data)
    return envelope(PLANS_FILE, data)


def test_plans_round_trip_with_their_ids(tmp_path):
    """GIVEN a protocol whose mission, fence and rally plans were stored (NaN, -0.0 parameters)
    WHEN a new protocol gets them back from the directory
    THEN every item is equal field by field (NaN as NaN) and the plan ids are the same."""
    plans = {mi.TYPE_MISSION: [_item(k, 3.0 * k) for k in range(20)],
             mi.TYPE_FENCE: [_item(0, 1.0, mi.TYPE_FENCE, mi.FENCE_CIRCLE_EXCLUSION, param1=5.0, param4=0.0)],
             mi.TYPE_RALLY: [_item(0, 2.0, mi.TYPE_RALLY, mi.RALLY_POINT)]}
    (tmp_path / PLANS_FILE).write_text(envelope(PLANS_FILE, plans_document(plans)))
    state = VehicleState(tmp_path)
    proto = MissionProtocol(frames.LocalProjection(*HOME))
    state.attach_missions(proto)
    for t, items in plans.items():
        assert [repr(it) for it in proto.plans[t]] == [repr(it) for it in items]  # repr: NaN == NaN
        assert proto.ids[t] == mi.mission_id(items)
    state.close()


@pytest.mark.parametrize("edit,why", [
    (lambda d: d["mission"]["items"][1].__setitem__(9, 950_000_000),
     "mission item 1 is invalid (MAV_MISSION_INVALID_PARAM5_X)"),
    (lambda d: d["mission"]["items"][0].__setitem__(2, 9999), "mission item 0 is invalid (MAV_MISSION_UNSUPPORTED)"),
    (lambda d: d["mission"]["items"][1].__setitem__(0, 5), "mission item 1 has seq 5"),
    (lambda d: d["mission"]["items"][1].__setitem__(11, None), "mission item 1 z None is not a number"),
    (lambda d: d["mission"]["items"][1].__setitem__(9, 2**40), "mission item 1 x 1099511627776 is not an integer"),
    (lambda d: d["mission"]["items"][1].pop(), "mission item 1 is not a list of 12 fields"),
    (lambda d: d["mission"].__setitem__("id", 12345), "mission id 12345 does not match its items"),
    (lambda d: d["fence"].__setitem__("items", [[0] * 12] * 257), "fence has 257 items, at most 256"),
    (lambda d: d.pop("rally"), "expected the fields"),
])
def test_a_stored_plan_that_is_invalid_or_inconsistent_is_refused(tmp_path, edit, why):
    """GIVEN a plans document with an item the vehicle cannot fly, a wrong seq, a missing or too large field, a
    wrong id, too many items or a missing plan
    WHEN the state directory is opened
    THEN StateError naming the file and saying what is wrong; the file is unchanged."""
    text = _plans_text([_item(k, 3.0 * k) for k in range(3)], edit)
    (tmp_path / PLANS_FILE).write_text(text)
    with pytest.raises(StateError) as err:
        VehicleState(tmp_path)
    assert str(tmp_path / PLANS_FILE) in str(err.value) and why in str(err.value), str(err.value)
    assert (tmp_path / PLANS_FILE).read_text() == text


def test_a_plan_is_stored_before_it_is_acknowledged(tmp_path):
    """GIVEN a mission protocol attached to a state directory
    WHEN a 4-item mission is uploaded, MISSION_COUNT 0 clears it, a 2-item one is uploaded, MISSION_CLEAR_ALL
    (all plans) clears it
    THEN at each MISSION_ACK ACCEPTED the plans file already holds the new plan with the acknowledged id."""
    state = VehicleState(tmp_path)
    proto = MissionProtocol(frames.LocalProjection(*HOME))
    state.attach_missions(proto)
    ls, client = FakeLinkState(), Client()
    seen = []
    real_send = ls.link.send_to

    def send_to(msg, addr):
        if msg.get_type() == "MISSION_ACK" and msg.type == mi.ACCEPTED:
            data = json.loads((tmp_path / PLANS_FILE).read_text())["data"]
            plan = data["mission"]
            seen.append(("mission", len(plan["items"]), plan["id"] == msg.opaque_id))
        real_send(msg, addr)

    ls.link.send_to = send_to
    upload(proto, ls, client, 4)
    proto.on_count(ls, client.msg("mission_count", 1, 1, 0, 0), ADDR, 0.0)
    upload(proto, ls, client, 2)
    proto.on_clear_all(ls, client.msg("mission_clear_all", 1, 1, mi.TYPE_ALL), ADDR)
    assert seen == [("mission", 4, True), ("mission", 0, True), ("mission", 2, True), ("mission", 0, True)]
    state.close()


def test_a_plan_that_cannot_be_stored_is_refused_and_the_old_one_stays(tmp_path, monkeypatch):
    """GIVEN an accepted and stored 3-item mission
    WHEN the disk fails (the save raises OSError) during a 5-item upload and a MISSION_CLEAR_ALL
    THEN both end with MISSION_ACK ERROR, the vehicle still holds (download) and stores the 3-item mission,
    and the failure is reported once."""
    reports = []
    state = VehicleState(tmp_path, report=reports.append)
    proto = MissionProtocol(frames.LocalProjection(*HOME))
    state.attach_missions(proto)
    ls, client = FakeLinkState(), Client()
    assert upload(proto, ls, client, 3).type == mi.ACCEPTED
    stored = (tmp_path / PLANS_FILE).read_bytes()

    def full(*_args, **_kw):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(state.dir, "save_json", full)
    assert upload(proto, ls, client, 5, alt=20.0).type == mi.ERROR
    proto.on_clear_all(ls, client.msg("mission_clear_all", 1, 1, mi.TYPE_ALL), ADDR)
    assert ls.link.sent[-1].get_type() == "MISSION_ACK" and ls.link.sent[-1].type == mi.ERROR
    assert [m.z for m in download(proto, ls, client)] == [10.0] * 3
    assert (tmp_path / PLANS_FILE).read_bytes() == stored
    assert reports == ["plans not saved: No space left on device"]
    state.close()


def test_the_app_takes_controller_and_system_id_from_the_state_unless_given(tmp_path):
    """GIVEN a state directory written by a run with --controller smc --sysid 7
    WHEN the app starts again without options, then with --sysid 3 only
    THEN without options it runs controller smc as system 7 (the stored CTRL_TYPE and MAV_SYS_ID); with --sysid
    3 it is system 3 and keeps the stored controller."""
    from flightstack.app import App, RunConfig

    def app(**kw) -> App:
        return App(RunConfig(links=[("udpin:127.0.0.1:0", "normal", None)], state_dir=str(tmp_path), **kw))

    first = app(controller="smc", system_id=7, given=frozenset({"controller", "sysid"}))
    first.close()
    again = app()
    assert (again.config.controller, again.config.system_id, again.server.system_id) == ("smc", 7, 7)
    assert again.vehicle.bank.active == "smc"
    again.close()
    third = app(system_id=3, given=frozenset({"sysid"}))
    assert (third.config.controller, third.server.system_id, third.params.get("MAV_SYS_ID")) == ("smc", 3, 3)
    third.close()


def test_a_restart_with_the_state_is_a_fresh_boot_waiting_for_its_gps_fix(tmp_path):
    """GIVEN a run with a state directory that got its GPS fix, set SIM_GPS_FIX_T to 2 s (stored) and was stopped
    WHEN the app starts again with the same state
    THEN it boots at sim time 0 not ready to arm (no fix, no home) and gets its fix again at the stored 2 s."""
    from flightstack.app import App, RunConfig

    def app() -> App:
        return App(RunConfig(links=[("udpin:127.0.0.1:0", "normal", None)], state_dir=str(tmp_path)))

    first = app()
    assert first.params.set("SIM_GPS_FIX_T", 2.0).accepted
    step_until_ready(first.vehicle)
    assert first.vehicle.home_set
    first.close()
    again = app()
    v = again.vehicle
    assert v.now_s == 0.0 and not v.gps_fixed and not v.ready_to_arm and v.param("SIM_GPS_FIX_T") == 2.0
    assert v.arm() is not None
    assert 2.0 <= step_until_ready(v) <= 2.0 + 0.01 + 1e-9
    assert v.arm() is None
    again.close()


# ------------------------------------------------------------------------------------------------ command line


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "flightstack", "run", "--mavlink", "udpin:127.0.0.1:0",
                           "--duration", "0.05", "--speedup", "100", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=60)


@pytest.mark.parametrize("name,content,why", [
    (PARAMS_FILE, b"{\"format\": \"flightst", "corrupt (not valid JSON"),
    (PARAMS_FILE, envelope(PARAMS_FILE, {"gain_set": "tuned", "values": {}}, version=7).encode(),
     "format version 7"),
    (PLANS_FILE, _plans_text([_item(0, 1.0, x=950_000_000)]).encode(), "mission item 0 is invalid"),
])
def test_flightstack_run_with_a_bad_state_file_exits_2_with_one_line(tmp_path, name, content, why):
    """GIVEN a state directory with a truncated, wrong-version or invalid state file
    WHEN `flightstack run --state-dir` starts
    THEN it exits 2 printing one line `flightstack: error: state file PATH: ...` (no traceback) and the file
    is unchanged."""
    (tmp_path / name).write_bytes(content)
    done = run_cli("--state-dir", str(tmp_path))
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"flightstack: error: state file {tmp_path / name}: "), lines
    assert why in lines[0] and "Traceback" not in done.stderr
    assert (tmp_path / name).read_bytes() == content


def test_flightstack_run_with_an_unusable_state_dir_exits_2(tmp_path):
    """GIVEN a --state-dir below a regular file
    WHEN `flightstack run` starts
    THEN it exits 2 with one line naming the directory."""
    (tmp_path / "file").write_text("x")
    done = run_cli("--state-dir", str(tmp_path / "file" / "state"))
    assert done.returncode == 2 and done.stderr.strip().count("\n") == 0, done.stderr
    assert f"state directory {tmp_path / 'file' / 'state'}: cannot create it" in done.stderr


def test_without_state_dir_nothing_is_written(tmp_path):
    """GIVEN an empty working directory
    WHEN `flightstack run` runs without --state-dir
    THEN the directory stays empty."""
    done = subprocess.run([sys.executable, "-m", "flightstack", "run", "--mavlink", "udpin:127.0.0.1:0",
                           "--duration", "0.05", "--speedup", "100"], cwd=tmp_path, capture_output=True, text=True,
                          timeout=60, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert done.returncode == 0, done.stderr
    assert os.listdir(tmp_path) == []
