"""Gains files (`--gains FILE.json`): the named gains of one controller, merged over the tuned set, checked."""

from __future__ import annotations

import json

import pytest

from flightstack.cli import main
from flightstack.control import controller_module
from flightstack.control.gains_file import GainsFileError, load_gains_file, resolve_gains


def write(tmp_path, data, name="gains.json"):
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else json.dumps(data))
    return str(path)


def test_a_file_overrides_its_names_and_keeps_tuned_for_the_rest(tmp_path):
    """GIVEN a pd file with one gain WHEN it is loaded THEN that gain has the file's value, the others tuned's."""
    path = write(tmp_path, {"controller": "pd", "gains": {"kp_x": 30}})
    name, values = load_gains_file(path)
    tuned = controller_module("pd").GAINS.values("tuned")
    assert name == "pd" and values["kp_x"] == 30.0
    assert {k: v for k, v in values.items() if k != "kp_x"} == {k: v for k, v in tuned.items() if k != "kp_x"}
    assert resolve_gains("pd", path) == values and resolve_gains("smc", path) is None


@pytest.mark.parametrize("data,needle", [
    ("{not json", "not a JSON"),
    ({"gains": {"kp_x": 1}}, "expected"),
    ({"controller": "lqr", "gains": {}}, "unknown controller"),
    ({"controller": "pd", "gains": {"kp_q": 1}}, "no gain 'kp_q'"),
    ({"controller": "pd", "gains": {"kp_x": "big"}}, "finite number"),
    ({"controller": "pd", "gains": {"kp_x": True}}, "finite number"),
    ({"controller": "pd", "gains": {"kp_x": -5}}, "outside"),
])
def test_bad_files_are_refused_with_the_reason(tmp_path, data, needle):
    with pytest.raises(GainsFileError, match=needle):
        load_gains_file(write(tmp_path, data))


def test_compare_flies_a_gains_file_for_its_controller_only(tmp_path, capsys):
    """GIVEN a bsc gains file WHEN compare flies pd,bsc with --gains tuned,FILE THEN the file's rows are bsc's only,
    labelled by the file, and differ from tuned where the file changed a gain."""
    path = write(tmp_path, {"controller": "bsc", "gains": {"kp_x": 4.0, "kd_x": 4.0}})
    assert main(["compare", "--json", "--controllers", "pd,bsc", "--gains", f"tuned,{path}", "--duration", "12"]) == 0
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert [(r["controller"], r["gains"]) for r in rows] == [
        ("pd", "tuned"), ("pd", "tuned"), ("bsc", "tuned"), ("bsc", "tuned"), ("bsc", path), ("bsc", path)]
    assert rows[4]["max_abs_error_m"][0] > rows[2]["max_abs_error_m"][0]


@pytest.mark.parametrize("gains,needle", [("fastest", "unknown gain set"), ("missing.json", "cannot read"),
                                         ("", "at least one")])
def test_compare_refuses_bad_gains_in_one_line(tmp_path, capsys, gains, needle):
    assert main(["compare", "--gains", gains if gains != "missing.json" else str(tmp_path / gains)]) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err


def test_compare_and_study_check_a_gains_list_with_the_same_lines(tmp_path, capsys):
    """GIVEN a gains file of bsc, an unknown set and a repeated name WHEN compare and study get them with
    --controllers pd THEN both exit 2 with the same line (one check, check_gain_list, serves both), and the check
    returns the file's controller and values when its controller is flown."""
    from flightstack.control.gains_file import check_gain_list

    path = write(tmp_path, {"controller": "bsc", "gains": {"kp_x": 4.0}})
    for gains, needle in ((f"tuned,{path}", "holds gains of bsc, which --controllers does not fly"),
                          ("tuned,fastest", "unknown gain set 'fastest'"), ("seed,seed", "must not repeat")):
        lines = []
        for command in (["compare"], ["study", "--out", str(tmp_path / "study")]):
            assert main([*command, "--controllers", "pd", "--gains", gains]) == 2
            err = capsys.readouterr().err.strip().splitlines()
            assert len(err) == 1 and needle in err[0], err
            lines.append(err[0])
        assert lines[0] == lines[1]
        assert not (tmp_path / "study").exists()
    files = check_gain_list(("seed", path), ("pd", "bsc"))
    assert list(files) == [path] and files[path][0] == "bsc" and files[path][1]["kp_x"] == 4.0
