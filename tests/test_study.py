"""`flightstack study` over a real Dask cluster on loopback: a `dask scheduler` and two `dask worker` processes
shared by the module, the same rows as a local cluster of one worker, kill -9 of the study and of a worker, bad
input, and case k independent of the study's size."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from flightstack.cli import main
from flightstack.study import progress as progress_module
from flightstack.study import report
from flightstack.study.cases import BOUNDS, RUN_COLUMNS, CaseDescription, draw_case, fly
from flightstack.study.runner import SourceMismatch, exposure_warning, fly_batch, make_spec, plan, source_hash

ROOT = Path(__file__).resolve().parents[1]
#: Bounds of every wait on a process or a file, s (a cold numba cache compiles the kernels first).
START_TIMEOUT_S = 120.0
STUDY_TIMEOUT_S = 180.0
#: How often a bounded wait looks again, s.
POLL_S = 0.005
#: The controllers and flight of the cheap studies (robust gains fly the whole lab flight).
CONTROLLERS = "pd,bsc"
SHORT_S = "5"


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(proc: subprocess.Popen) -> None:
    """Stop a process this module started and everything in its session (its own process group)."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait(timeout=10)


@pytest.fixture(scope="module")
def scheduler(request) -> str:
    """A `dask scheduler` and two `dask worker` processes on 127.0.0.1 (kernels loaded into numba's cache first,
    so the workers only load them); its address."""
    from dask.distributed import Client

    from flightstack.simulate import load_kernel, load_profile_kernel

    for name in CONTROLLERS.split(","):
        load_kernel(name)
        load_profile_kernel(name, "lab")
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs: list[subprocess.Popen] = []

    def stop_all() -> None:
        for proc in reversed(procs):
            _stop(proc)

    request.addfinalizer(stop_all)
    procs.append(subprocess.Popen(
        [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", str(port),
         "--no-dashboard"], env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        start_new_session=True))
    for i in range(2):
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1", "--host",
             "127.0.0.1", "--no-dashboard", "--name", f"w{i}", "--memory-limit", "0"], env=_env(),
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True))
    with Client(address, timeout=START_TIMEOUT_S) as client:
        client.wait_for_workers(2, timeout=START_TIMEOUT_S)
    return address


def study(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "flightstack", "study", *args], cwd=ROOT, env=_env(),
                          capture_output=True, text=True, timeout=STUDY_TIMEOUT_S)


def read_rows(out: Path) -> list[dict]:
    rows = []
    for path in sorted(out.glob("rows-*.parquet")):
        rows.extend(pq.read_table(path).to_pylist())
    return rows


def keyed(rows: list[dict]) -> dict[tuple, dict]:
    """Rows by (case, controller, gains), without the columns that say where and when they ran; no key twice."""
    out = {}
    for row in rows:
        key = (row["case"], row["controller"], row["gains"])
        assert key not in out, f"run {key} twice"
        out[key] = {k: "NaN" if isinstance(v, float) and math.isnan(v) else v for k, v in row.items()
                    if k not in RUN_COLUMNS}
    return out


def small_study(out: Path, *extra: str) -> list[str]:
    return ["--profile", "lab", "--cases", "3", "--seed", "5", "--controllers", CONTROLLERS, "--gains",
            "robust,tuned", "--duration", SHORT_S, "--out", str(out), *extra]


@pytest.fixture(scope="module")
def local_rows(tmp_path_factory) -> tuple[Path, dict]:
    """The small study flown on a local cluster of one worker: its folder and keyed rows."""
    out = tmp_path_factory.mktemp("local") / "study"
    done = study(*small_study(out, "--scheduler", "local", "--workers", "1", "--rerun-worst",
                              str(out.parent / "worst.rrd")))
    assert done.returncode == 0, done.stderr
    assert "worst runs flown again (" in done.stdout and "one recording each" in done.stdout
    return out, keyed(read_rows(out))


def test_rows_on_two_remote_workers_are_the_rows_of_one_local_worker(scheduler, local_rows, tmp_path, capsys):
    """GIVEN a scheduler and two worker processes on loopback, and the same study flown on a local cluster of one
    worker WHEN the study runs against the scheduler, one run per task THEN every (case, controller, gains) row is
    there once and identical to the local one, column for column (only where and when it ran differ)."""
    out = tmp_path / "remote"
    assert main(["study", *small_study(out, "--scheduler", scheduler, "--batch-runs", "1")]) == 0
    done = capsys.readouterr()
    remote = keyed(read_rows(out))
    local = local_rows[1]
    assert len(local) == 3 * 2 * 2 and set(remote) == set(local)
    for key, row in local.items():
        assert remote[key] == row, key
    assert {r["diverged"] for r in local.values()} == {True, False}  # tuned diverges on the lab vehicle, robust not
    summary = json.loads((out / "summary.json").read_text())["summary"]
    assert [(e["controller"], e["gains"], e["runs"]) for e in summary] == [
        ("pd", "robust", 3), ("pd", "tuned", 3), ("bsc", "robust", 3), ("bsc", "tuned", 3)]
    assert (out / "errors.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "warning" not in done.err  # a loopback scheduler is not warned about


def _wait_for_rows(out: Path, proc: subprocess.Popen) -> list[Path]:
    deadline = time.monotonic() + STUDY_TIMEOUT_S
    while time.monotonic() < deadline:
        found = sorted(out.glob("rows-*.parquet")) if out.exists() else []
        if found:
            return found
        assert proc.poll() is None, "the study ended before writing a row"
        time.sleep(POLL_S)
    raise AssertionError("no rows file appeared")


#: The interrupted studies: enough one-run tasks that they are still flying when the first file appears.
LONG_STUDY = ("--profile", "lab", "--cases", "30", "--seed", "9", "--controllers", CONTROLLERS, "--gains", "robust",
              "--duration", "10", "--batch-runs", "1")


def _self_signed(folder: Path) -> tuple[Path, Path]:
    """A self-signed certificate (its own CA) and its key, made by openssl for one day."""
    cert, key = folder / "cert.pem", folder / "key.pem"
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", str(key), "-out",
                    str(cert), "-days", "1", "-subj", "/CN=localhost", "-addext", "basicConstraints=critical,CA:TRUE"],
                   check=True, capture_output=True, timeout=60)
    return cert, key


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs openssl to make a certificate")
def test_a_tls_scheduler_gives_the_same_rows(local_rows, tmp_path, capsys):
    """GIVEN a `dask scheduler` and a worker speaking TLS only, with one certificate WHEN the study runs against
    tls://127.0.0.1:PORT with --tls-ca/--tls-cert/--tls-key THEN its rows are those of the local study, no warning
    is printed; without the certificate files it is one error line and exit 2."""
    cert, key = _self_signed(tmp_path)
    port = _free_port()
    address = f"tls://127.0.0.1:{port}"
    tls = ["--tls-ca-file", str(cert), "--tls-cert", str(cert), "--tls-key", str(key)]
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                               "--port", str(port), "--protocol", "tls", "--no-dashboard", *tls], env=_env(),
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)]
    try:
        procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads",
                                       "1", "--host", "127.0.0.1", "--no-dashboard", "--memory-limit", "0", *tls],
                                      env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                      start_new_session=True))
        out = tmp_path / "tls"
        assert main(["study", *small_study(out, "--scheduler", address, "--tls-ca", str(cert), "--tls-cert",
                                           str(cert), "--tls-key", str(key))]) == 0
        assert keyed(read_rows(out)) == local_rows[1] and "warning" not in capsys.readouterr().err
    finally:
        for proc in reversed(procs):
            _stop(proc)


def test_kill_9_of_the_study_then_resume_flies_each_missing_run_once(scheduler, tmp_path, capsys):
    """GIVEN a study of 60 one-run tasks on the cluster WHEN the study process is killed with SIGKILL as soon as its
    first rows file appears, and the study is run again with --resume THEN it completes with every run exactly once,
    the files written before the kill are untouched, and the resumed session flew exactly the runs that had no
    row (its rows say session 1, the earlier ones session 0)."""
    out = tmp_path / "study"
    proc = subprocess.Popen([sys.executable, "-m", "flightstack", "study", *LONG_STUDY, "--scheduler", scheduler,
                             "--out", str(out)], cwd=ROOT, env=_env(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        _wait_for_rows(out, proc)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        _stop(proc)
    before = {p.name: p.read_bytes() for p in out.glob("rows-*.parquet")}
    first = keyed(read_rows(out))
    total = 30 * 2
    assert 0 < len(first) < total, "the study was not interrupted mid-way"
    assert main(["study", *LONG_STUDY, "--scheduler", scheduler, "--out", str(out), "--resume"]) == 0
    stdout = capsys.readouterr().out
    assert f"{total - len(first)} runs flown in this session ({len(first)} were done before)" in stdout
    for name, data in before.items():
        assert (out / name).read_bytes() == data
    rows = read_rows(out)
    assert len(keyed(rows)) == total
    sessions = {(r["case"], r["controller"], r["gains"]): r["session"] for r in rows}
    assert {k for k, s in sessions.items() if s == 0} == set(first)
    assert {k for k, s in sessions.items() if s == 1} == set(keyed(rows)) - set(first)


def _cli(capsys, *args: str) -> tuple[int, list[str]]:
    rc = main(["study", *args])
    err = capsys.readouterr().err
    return rc, [line for line in err.splitlines() if line.strip()]


@pytest.mark.parametrize("args,needle", [
    (["--controllers", "lqr"], "unknown controller 'lqr'"),
    (["--gains", "best"], "unknown gain set 'best'"),
    (["--profile", "moon"], "unknown profile 'moon'"),
    (["--cases", "0"], "--cases must be a positive"),
    (["--cases", "-4"], "--cases must be a positive"),
    (["--scheduler", "udp://1.2.3.4"], "--scheduler must be local, tcp://HOST:PORT or tls://HOST:PORT"),
    (["--scheduler", "tls://127.0.0.1:1"], "a tls:// scheduler needs --tls-ca, --tls-cert and --tls-key"),
    (["--tls-ca", "ca.pem"], "go together"),
    (["--duration", "0.1"], "duration"),
    (["--trajectories", "helix,circle"], "--trajectories takes a comma-separated subset of helix,lemniscate"),
    (["--trajectories", "helix,helix"], "each once"),
    (["--rerun-worst", "worst.txt"], "must end in .rrd"),
    (["--rerun-worst", "no/such/folder/worst.rrd"], "not a file in an existing folder"),
])
def test_bad_input_is_one_line_and_exit_2(capsys, tmp_path, args, needle):
    """GIVEN an unknown controller, gain set, profile or scheduler, a case count <= 0 or a too short flight WHEN the
    study starts THEN it exits 2 with one line naming the problem, no traceback, and writes nothing."""
    out = tmp_path / "out"
    rc, lines = _cli(capsys, "--out", str(out), *args)
    assert rc == 2 and len(lines) == 1 and needle in lines[0] and "Traceback" not in lines[0]
    assert not out.exists()


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_a_foreign_corrupt_or_other_study_folder_is_one_line_exit_2_nothing_overwritten(capsys, tmp_path,
                                                                                         local_rows):
    """GIVEN a finished study's folder WHEN it is resumed with other arguments, run again without --resume, resumed
    after one rows file was truncated or after a foreign Parquet file was put there, or a study is pointed at a
    folder of other files THEN each is one error line and exit 2, and no file in the folder changed."""
    folder = tmp_path / "study"
    shutil.copytree(local_rows[0], folder)
    same = small_study(folder, "--scheduler", "local", "--workers", "1")
    cases: list[tuple[list[str], str]] = [
        ([*same[:-4], "--seed", "6", *same[-4:], "--resume"], "holds another study (its seed, study_id differ)"),
        (same, "holds this study already; add --resume"),
    ]
    for args, needle in cases:
        before = _snapshot(folder)
        rc, lines = _cli(capsys, *args)
        assert rc == 2 and len(lines) == 1 and needle in lines[0], lines
        assert _snapshot(folder) == before
    victim = sorted(folder.glob("rows-*.parquet"))[0]
    good = victim.read_bytes()
    victim.write_bytes(good[: len(good) // 2])
    before = _snapshot(folder)
    rc, lines = _cli(capsys, *same, "--resume")
    assert rc == 2 and len(lines) == 1 and "not a readable Parquet file" in lines[0], lines
    assert _snapshot(folder) == before
    victim.write_bytes(good)
    for name, needle in (("rows-foreign.parquet", "not a rows file of study"), ("data.parquet", "foreign")):
        pq.write_table(pa.table({"case": [0], "x": [1.0]}), folder / name)
        before = _snapshot(folder)
        rc, lines = _cli(capsys, *same, "--resume")
        assert rc == 2 and len(lines) == 1 and needle in lines[0], lines
        assert _snapshot(folder) == before
        (folder / name).unlink()
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine\n")
    rc, lines = _cli(capsys, *small_study(other))
    assert rc == 2 and len(lines) == 1 and "not empty and holds no study" in lines[0], lines
    assert _snapshot(other) == {"notes.txt": b"mine\n"}


def test_case_k_is_the_same_whatever_the_study_size_and_order():
    """GIVEN a profile and a study seed WHEN case k is drawn in studies of 1, 5 or 40 cases, in any order, and flown
    alone or in a batch of other runs THEN its description and row (figures) are the same; another seed or profile
    draws another case, every draw lies in the table's bounds, and a description round-trips through JSON."""
    ks = [0, 3, 17, 39]
    alone = {k: draw_case("field", 11, k) for k in ks}
    for n in (1, 5, 40):
        spec = make_spec("field", n, 11, ("pd",), ("robust",), 50.0)
        assert {k for k, _c, _g in plan(spec)} == set(range(n))
    for k in reversed(ks):
        assert draw_case("field", 11, k) == alone[k]
    assert draw_case("field", 12, 3) != alone[3]
    assert dataclasses.replace(draw_case("lab", 11, 3), profile="field") != alone[3]
    for k in range(40):
        d = draw_case("field", 11, k)
        assert CaseDescription.from_dict(json.loads(json.dumps(d.as_dict()))) == d
        for name in ("wind_speed_m_s", "wind_azimuth_deg", "wind_vertical_m_s"):
            low, high = BOUNDS[name]
            assert d.wind_kind == "none" or low <= getattr(d, name) <= high
        if d.trajectory != "helix":
            assert BOUNDS["helix_radius_m"][0] <= d.helix_radius_m <= BOUNDS["helix_radius_m"][1]
        assert 0.8 <= d.mass_scale <= 1.2 and 0.7 <= d.inertia_scale <= 1.3
    short = [draw_case("lab", 11, k, duration_s=2.0).as_dict() for k in (1, 2)]
    one = fly(short[1], "pd", "robust")
    batch = fly_batch({"session": 0, "batch": "b", "runs": [(short[0], "pd", "robust"), (short[1], "pd", "robust")]})
    assert keyed(batch[1:]) == keyed([one])


def test_a_worker_with_other_sources_refuses_the_task_and_the_manifest_names_them():
    """GIVEN a task stamped with sources other than this process's WHEN a worker gets it THEN it refuses it with
    SourceMismatch (another flightstack version on that machine), flying nothing; the manifest records the hash."""
    case = draw_case("lab", 1, 0, duration_s=2.0).as_dict()
    with pytest.raises(SourceMismatch, match="install the same version on every worker"):
        fly_batch({"session": 0, "batch": "b", "sources": "0" * 16, "runs": [(case, "pd", "robust")]})
    assert make_spec("lab", 1, 1, ("pd",), ("robust",), 2.0).manifest()["sources"] == source_hash()


def test_summary_counts_divergence_and_takes_percentiles_over_the_runs_that_flew():
    """GIVEN 10 runs of one controller and gain set, errors 1..9 cm and one diverged run with a huge error, and
    2 runs of another set WHEN summarised THEN each set has its runs and diverged %, the percentiles and the max of
    the max error leave out the diverged run, and the order is the study's (controllers, then gains)."""
    def row(gains, err, diverged=False):
        return {"profile": "lab", "controller": "pd", "gains": gains, "diverged": diverged, "max_error_m": err,
                "rms_error_m": err / 2, "thrust_variation_n_per_s": 1.0, "torque_variation_n_m_per_s": 2.0,
                "saturation_s": 0.0}
    rows = [row("seed", 0.01 * i) for i in range(1, 10)] + [row("seed", 99.0, True)]
    rows += [row("robust", 0.001), row("robust", 0.003)]
    summary = report.summarise(rows, ("pd",), ("robust", "seed"))
    assert [(e["gains"], e["runs"], e["diverged"], e["diverged_pct"]) for e in summary] == [
        ("robust", 2, 0, 0.0), ("seed", 10, 1, 10.0)]
    seed = summary[1]
    assert seed["max_error_p50_m"] == pytest.approx(0.05) and seed["max_error_max_m"] == pytest.approx(0.09)
    assert seed["max_error_p95_m"] == pytest.approx(0.086) and seed["rms_error_p50_m"] == pytest.approx(0.025)
    assert "10.0" in report.format_summary(summary).splitlines()[-1]


def test_progress_line_has_rate_and_eta_and_is_silent_when_piped(tmp_path):
    """GIVEN 12 of 60 runs done in 4 s WHEN the progress text is drawn THEN it reads [12/60 runs, 3.0 runs/s, ETA
    0:16]; a Progress on a file (not a terminal) writes nothing."""
    assert progress_module.progress_text(12, 60, 4.0) == "[12/60 runs, 3.0 runs/s, ETA 0:16]"
    with open(tmp_path / "log", "w") as stream:
        bar = progress_module.Progress(60, stream=stream)
        bar.update(12)
        bar.close()
    assert (tmp_path / "log").read_text() == ""


def test_only_a_scheduler_off_loopback_is_warned_about():
    """GIVEN scheduler addresses on loopback and off it WHEN the study connects THEN only the latter get a warning,
    one line saying that a Dask scheduler runs whatever code it is sent."""
    for address in ("tcp://127.0.0.1:8786", "tcp://localhost:8786", "tcp://[::1]:8786", "tcp://127.0.0.2:1"):
        assert exposure_warning(address) is None
    for address in ("tcp://10.0.0.5:8786", "tcp://cluster.example.org:8786"):
        text = exposure_warning(address)
        assert text and "\n" not in text and "runs whatever code it is sent" in text and address in text


def test_kill_9_of_a_worker_mid_study_still_gives_every_row_once(scheduler, tmp_path):
    """GIVEN a study of 60 one-run tasks on the two workers WHEN the worker process that wrote the first finished
    row is killed with SIGKILL (its nanny starts a new one) THEN the study still completes and every
    (case, controller, gains) row is there exactly once."""
    out = tmp_path / "study"
    proc = subprocess.Popen([sys.executable, "-m", "flightstack", "study", *LONG_STUDY, "--scheduler", scheduler,
                             "--out", str(out)], cwd=ROOT, env=_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        first = _wait_for_rows(out, proc)
        worker_pid = int(pq.read_table(first[0]).column("worker")[0].as_py().rsplit(":", 1)[1])
        os.kill(worker_pid, signal.SIGKILL)
        stdout, stderr = proc.communicate(timeout=STUDY_TIMEOUT_S)
    finally:
        _stop(proc)
    assert proc.returncode == 0, stderr
    rows = read_rows(out)
    assert len(rows) == len(keyed(rows)) == 60
    assert "60 runs flown in this session" in stdout


def test_a_run_that_completes_metres_off_has_diverged_from_the_first_time_it_was_beyond_the_bound():
    """GIVEN runs whose error to the truth reaches 2 m (within the bound), crosses DIVERGED_ERROR_M at t = 3 s but
    completes, or is stopped by the loop at 4 s WHEN their divergence is judged THEN the first is not diverged, the
    second diverged by its error at 3 s (the first sample beyond the bound), the third by the loop's status at 4 s."""
    from types import SimpleNamespace

    from flightstack.study.cases import DIVERGED_ERROR_M, divergence_of

    t = [0.0, 1.0, 2.0, 3.0, 4.0]

    def result(errors_x):
        ref = [[e, 0.0, 1.0] for e in errors_x]
        return SimpleNamespace(time_s=t[:len(errors_x)], reference_m=ref, position_m=[[0.0, 0.0, 1.0]] * len(ref),
                               sim_seconds=t[len(errors_x) - 1])

    assert divergence_of(result([0.0, 1.0, 2.0, 1.0, 0.5]), "complete")[0] == ""
    assert divergence_of(result([0.0, 1.0, 2.0, DIVERGED_ERROR_M + 0.1, 0.5]), "complete") == ("error", 3.0)
    assert divergence_of(result([0.0, -1.0, 2.0, 1.0, 0.5]), "crashed") == ("crashed", 4.0)
    assert divergence_of(result([0.0, 1.0, float("nan"), 1.0, 0.5]), "nonfinite") == ("error", 2.0)


def test_rotor_lag_and_drag_are_drawn_from_the_table_and_flown():
    """GIVEN cases of lab, field and seed WHEN drawn THEN the rotor lag lies in the table's scale of the profile's
    time constant and the drag scale in its bounds (seed: instant rotors, nominal drag), and the plant and the rotors
    a case flies carry them (the controllers' nominal model keeps the nominal drag)."""
    from flightstack.profiles import profile

    for name in ("lab", "field"):
        tau = profile(name).airframe.time_constant_s
        lags, drags = set(), set()
        for k in range(20):
            d = draw_case(name, 3, k)
            low, high = BOUNDS["rotor_lag_scale"]
            assert low * tau <= d.rotor_lag_s <= high * tau
            assert BOUNDS["drag_scale"][0] <= d.drag_scale <= BOUNDS["drag_scale"][1]
            lags.add(d.rotor_lag_s)
            drags.add(d.drag_scale)
            case = d.sim_case()
            assert case.profile.airframe.time_constant_s == d.rotor_lag_s
            assert case.plant.drag_n_s_per_m == pytest.approx(case.nominal.drag_n_s_per_m * d.drag_scale)
        assert len(lags) == len(drags) == 20
    seed = draw_case("seed", 3, 0)
    assert (seed.rotor_lag_s, seed.drag_scale) == (0.0, 1.0)


def test_trajectories_helix_lemniscate_draws_both_shapes_with_their_parameters_and_flies_them():
    """GIVEN a study of both shapes WHEN its cases are drawn THEN both shapes appear, each case equals the
    helix-only study's case but for its trajectory (the shape is the last draw), a figure eight's reference is a
    Lemniscate of the drawn size and period starting at its crossing point, and it flies with the lab vehicle."""
    from flightstack.reference.lemniscate import Lemniscate

    both = [draw_case("lab", 7, k, duration_s=3.0, shapes=("helix", "lemniscate")) for k in range(20)]
    assert {d.trajectory.split("-")[0] for d in both} == {"helix", "lemniscate"}
    for k, d in enumerate(both):
        assert dataclasses.replace(d, trajectory=d.trajectory.replace("lemniscate", "helix")) == draw_case(
            "lab", 7, k, duration_s=3.0)
    eight = next(d for d in both if d.trajectory == "lemniscate-varied")
    ref = eight.reference()
    assert isinstance(ref, Lemniscate) and (ref.half_width_m, ref.period_s) == (eight.helix_radius_m,
                                                                               eight.helix_period_s)
    assert list(ref.start_m()) == [0.0, 0.0, eight.helix_z0_m]
    row = fly(eight.as_dict(), "pd", "robust")
    assert row["trajectory"] == "lemniscate-varied" and not row["diverged"] and row["max_error_m"] < 0.05
    assert make_spec("lab", 2, 7, ("pd",), ("robust",), 3.0, ("helix", "lemniscate")).manifest()[
        "trajectories"] == ["helix", "lemniscate"]


def test_rerun_worst_flies_the_worst_run_of_each_controller_and_gain_set_again_into_one_rrd(local_rows, tmp_path):
    """GIVEN the small study's rows (tuned diverges on the lab vehicle, robust flies) WHEN the worst runs are picked
    and flown again THEN there is one per controller x gain set, a diverged one where the set diverged (the
    earliest) and the largest max error otherwise, and the .rrd holds one recording each and verifies."""
    import rerun as rr

    from flightstack.study.rerun import rerun_worst, worst_runs

    rows = read_rows(local_rows[0])
    spec = make_spec("lab", 3, 5, tuple(CONTROLLERS.split(",")), ("robust", "tuned"), float(SHORT_S))
    picked = worst_runs(rows)
    assert sorted((r["controller"], r["gains"]) for r in picked) == sorted(
        (c, g) for c in CONTROLLERS.split(",") for g in ("robust", "tuned"))
    for r in picked:
        group = [o for o in rows if (o["controller"], o["gains"]) == (r["controller"], r["gains"])]
        if any(o["diverged"] for o in group):
            assert r["diverged"] and r["diverged_at_s"] == min(o["diverged_at_s"] for o in group if o["diverged"])
        else:
            assert r["max_error_m"] == max(o["max_error_m"] for o in group)
    by_cli = local_rows[0].parent / "worst.rrd"  # the study's --rerun-worst, and the function called here
    target, again = rerun_worst(rows, spec.gains_for, tmp_path / "worst.rrd")
    assert again == picked
    for path in (by_cli, target):
        assert len(rr.chunk.RrdReader(str(path)).recordings()) == len(picked)
        verify = subprocess.run([str(Path(sys.executable).parent / "rerun"), "rrd", "verify", str(path)],
                                capture_output=True, timeout=60)
        assert verify.returncode == 0
