"""A study on Dask: every case x controller x gain set flown in batches of runs, one Parquet file per finished batch.

The study folder (`--out`) holds `study.json` (the manifest: the study's arguments and the gain values, whose hash
is the study's id) and `rows-s<session>-b<batch>.parquet`, one per finished batch, each written to a temporary
file and renamed, so a crash or Ctrl-C leaves only whole files and loses at most the batches in flight. Every
Parquet file carries the study id in its schema metadata; `--resume` reads the finished rows and flies only the
(case, controller, gains) runs that have none. A task is `fly_batch`, a pure function of the cases it carries.
"""

from __future__ import annotations

import dataclasses
import hashlib
import ipaddress
import json
import logging
import math
import os
import socket
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlsplit

from flightstack.study.cases import CASE_FORMAT, DEFAULT_SHAPES, CaseDescription, Gains, draw_case, fly
from flightstack.warmup import COLD_ESTIMATE_S

#: The manifest's file name in the study folder.
MANIFEST = "study.json"
#: A finished batch's rows: rows-s<session>-b<batch>.parquet.
ROWS_PREFIX = "rows-"
ROWS_SUFFIX = ".parquet"
#: A file being written has this suffix until it is renamed.
TMP_SUFFIX = ".tmp"
#: Schema metadata key holding the study id in every rows file.
STUDY_KEY = b"flightstack.study"
#: A task should carry about this many simulated seconds (~2.4 s of CPU at 416x real time) so that the engine's
#: per-task cost (a few ms) stays well under 5 % of it.
TARGET_TASK_SIM_S = 500.0
#: ... but the study is cut into at least this many batches per worker, so the workers finish together.
BATCHES_PER_WORKER = 8
#: How long to wait for a scheduler to answer and for its first worker, s.
CONNECT_TIMEOUT_S = 30.0
#: Where the local cluster listens.
LOOPBACK = "127.0.0.1"
#: Schemes of a Dask scheduler address: plain and TLS.
TCP_SCHEME = "tcp"
TLS_SCHEME = "tls"


class StudyError(ValueError):
    """A study that cannot run as asked (bad arguments, a foreign or corrupt --out, no scheduler): one line."""


@dataclass(frozen=True)
class StudySpec:
    """What a study flies: profile, N cases from study seed S, controllers x gain sets, flight duration (s), and
    every gain set's values per controller (names of the built-in sets need none: the code holds them)."""

    profile: str
    cases: int
    seed: int
    controllers: tuple[str, ...]
    gains: tuple[str, ...]
    duration_s: float
    #: {gain label: {controller: {gain: value}}} for gains files; a built-in set's label maps to {}.
    gain_values: dict[str, dict[str, dict[str, float]]] = dataclasses.field(default_factory=dict)
    #: The trajectory shapes the cases pick among (flightstack.study.cases.SHAPES).
    trajectories: tuple[str, ...] = DEFAULT_SHAPES

    def manifest(self) -> dict:
        """The JSON manifest of the study (its id included)."""
        body = {"format": CASE_FORMAT, "sources": source_hash(), "profile": self.profile, "cases": self.cases,
                "seed": self.seed, "controllers": list(self.controllers), "gains": list(self.gains),
                "duration_s": self.duration_s, "gain_values": self.gain_values,
                "trajectories": list(self.trajectories)}
        digest = hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()[:16]
        return {"study_id": digest, **body}

    @property
    def study_id(self) -> str:
        """Hash of the manifest (16 hex digits)."""
        return self.manifest()["study_id"]

    def gains_for(self, controller: str, label: str) -> Gains | None:
        """What a task carries for this controller and gain label; None when a gains file is another controller's."""
        values = self.gain_values.get(label)
        if not values:
            return label
        own = values.get(controller)
        return (label, own) if own is not None else None


def make_spec(profile: str, cases: int, seed: int, controllers: tuple[str, ...], gains: tuple[str, ...],
              duration_s: float, trajectories: tuple[str, ...] = DEFAULT_SHAPES) -> StudySpec:
    """A checked StudySpec (gains files read now, their values kept); StudyError with one line otherwise."""
    from flightstack.control import controller_modules
    from flightstack.control.gains_file import GainsFileError, check_gain_list
    from flightstack.profiles import PROFILES
    from flightstack.study.cases import check_duration, check_shapes

    if profile not in PROFILES:
        raise StudyError(f"unknown profile {profile!r} (choose from {', '.join(PROFILES)})")
    if isinstance(cases, bool) or not isinstance(cases, int) or cases <= 0:
        raise StudyError(f"--cases must be a positive number of cases, got {cases!r}")
    if not 0 <= seed < 2**63:
        raise StudyError("--seed must be an integer in 0 .. 2^63 - 1")
    known = controller_modules()
    if not controllers:
        raise StudyError(f"--controllers needs at least one of {','.join(known)}")
    for name in controllers:
        if name not in known:
            raise StudyError(f"unknown controller {name!r} (choose from {', '.join(known)})")
    if len(set(controllers)) != len(controllers):
        raise StudyError("--controllers must not repeat a name")
    try:
        files = check_gain_list(tuple(gains), tuple(controllers))
    except GainsFileError as exc:
        raise StudyError(str(exc)) from None
    values: dict[str, dict[str, dict[str, float]]] = {
        spec: ({files[spec][0]: files[spec][1]} if spec in files else {}) for spec in gains}
    try:
        duration = check_duration(duration_s)
    except ValueError as exc:
        raise StudyError(f"--duration: {exc}") from None
    try:
        shapes = check_shapes(tuple(trajectories))
    except ValueError as exc:
        raise StudyError(str(exc)) from None
    return StudySpec(profile, cases, int(seed), tuple(controllers), tuple(gains), duration, values, shapes)


RunKey = tuple[int, str, str]


def plan(spec: StudySpec) -> list[RunKey]:
    """Every (case, controller, gain label) run of the study, case-major."""
    return [(k, c, g) for k in range(spec.cases) for c in spec.controllers for g in spec.gains
            if spec.gains_for(c, g) is not None]


# ---------------------------------------------------------------- the task (runs on a worker)

#: The packages whose sources a row depends on.
SOURCE_PACKAGES = ("sitl", "flightstack")
_SOURCE_HASH: list[str] = []


def source_hash() -> str:
    """Hash of this process's sitl and flightstack sources (16 hex digits): rows of other sources are another
    study's, and a worker with other sources refuses a task."""
    if not _SOURCE_HASH:
        root = Path(__file__).resolve().parents[2]
        digest = hashlib.sha256()
        for package in SOURCE_PACKAGES:
            for path in sorted((root / package).rglob("*.py")):
                digest.update(path.relative_to(root).as_posix().encode())
                digest.update(path.read_bytes())
        _SOURCE_HASH.append(digest.hexdigest()[:16])
    return _SOURCE_HASH[0]


class SourceMismatch(RuntimeError):
    """A worker whose flightstack sources differ from the study's (another version installed there)."""

#: Kernels this process has loaded: (controller, profile).
_LOADED: set[tuple[str, str]] = set()


def _load_kernels(controllers, profile: str) -> None:
    """Compile or load (numba's cache) the loops of these controllers on this process once, outside the timing."""
    from flightstack.simulate import load_kernel, load_profile_kernel

    for name in controllers:
        if (name, profile) not in _LOADED:
            load_kernel(name)
            load_profile_kernel(name, profile)
            _LOADED.add((name, profile))


def fly_batch(batch: dict) -> list[dict]:
    """A Dask task: fly every run of a batch ({"session", "batch", "sources", "runs": [(case description dict,
    controller, gains)]}) and return their rows, each stamped with the session, the batch and the process that flew
    it; SourceMismatch on a worker whose sources are not the study's (source_hash)."""
    if batch.get("sources") is not None and batch["sources"] != source_hash():
        raise SourceMismatch(f"worker {socket.gethostname()}:{os.getpid()} runs flightstack sources {source_hash()}, "
                             f"the study {batch['sources']}: install the same version on every worker")
    runs = batch["runs"]
    _load_kernels({controller for _case, controller, _gains in runs}, runs[0][0]["profile"] if runs else "seed")
    worker = f"{socket.gethostname()}:{os.getpid()}"
    rows = []
    for case, controller, gains in runs:
        row = fly(case, controller, gains)
        row.update(session=batch["session"], batch=batch["batch"], worker=worker)
        rows.append(row)
    return rows


# ---------------------------------------------------------------- rows on disk

_ARROW_TYPES = {"int": "int64", "str": "string", "float": "float64", "bool": "bool_"}
#: The run's columns after the case's (name, type), in the order of a row (flightstack.study.cases.fly).
RESULT_COLUMNS: tuple[tuple[str, str], ...] = (
    ("controller", "str"), ("gains", "str"), ("status", "str"), ("diverged", "bool"), ("divergence", "str"),
    ("diverged_at_s", "float"),
    ("max_error_m", "float"), ("max_error_x_m", "float"), ("max_error_y_m", "float"), ("max_error_z_m", "float"),
    ("rms_error_m", "float"), ("max_yaw_error_rad", "float"), ("settle_from_s", "float"),
    ("settled_max_error_m", "float"), ("thrust_variation_n_per_s", "float"),
    ("torque_variation_n_m_per_s", "float"), ("saturation_s", "float"), ("sim_seconds", "float"),
    ("estimator_rms_error_m", "float"), ("estimator_max_attitude_error_deg", "float"), ("wall_seconds", "float"),
    ("cpu_seconds", "float"), ("session", "int"), ("batch", "str"), ("worker", "str"))


def row_schema(study_id: str):
    """The pyarrow schema of a rows file of this study (the study id in its metadata)."""
    import pyarrow as pa

    fields = [(f.name, f.type) for f in dataclasses.fields(CaseDescription)] + list(RESULT_COLUMNS)
    return pa.schema([(name, getattr(pa, _ARROW_TYPES[kind])()) for name, kind in fields],
                     metadata={STUDY_KEY: study_id.encode()})


def _fsync_write(path: Path, write: Callable[[Path], None]) -> None:
    """Write a file through a temporary sibling and an atomic rename."""
    tmp = path.with_name(path.name + TMP_SUFFIX)
    write(tmp)
    with open(tmp, "rb") as handle:
        os.fsync(handle.fileno())
    os.replace(tmp, path)


def write_rows(out: Path, study_id: str, name: str, rows: list[dict]) -> Path:
    """Write one batch's rows to out/name atomically; the file's path."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = out / name
    if path.exists():
        raise StudyError(f"{path} exists already; not overwriting it")
    table = pa.Table.from_pylist(rows, schema=row_schema(study_id))
    _fsync_write(path, lambda tmp: pq.write_table(table, tmp))
    return path


def rows_files(out: Path) -> list[Path]:
    """The finished rows files of a study folder, by name."""
    return sorted(p for p in out.iterdir() if p.name.startswith(ROWS_PREFIX) and p.name.endswith(ROWS_SUFFIX))


def read_rows(out: Path, spec: StudySpec) -> list[dict]:
    """Every finished row of the study in `out`; StudyError for a file that is corrupt, of another study, or a
    run that is not in the study or is there twice."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    expected = row_schema(spec.study_id)
    strangers = sorted(p.name for p in out.glob(f"*{ROWS_SUFFIX}") if not p.name.startswith(ROWS_PREFIX))
    if strangers:
        raise StudyError(f"{out / strangers[0]}: a Parquet file that is not a study's rows file (foreign)")
    known = set(plan(spec))
    seen: set[RunKey] = set()
    rows: list[dict] = []
    for path in rows_files(out):
        try:
            table = pq.read_table(path)
        except (OSError, pa.ArrowException) as exc:
            raise StudyError(f"{path}: not a readable Parquet file ({str(exc).splitlines()[0]})") from None
        meta = table.schema.metadata or {}
        if meta.get(STUDY_KEY) != spec.study_id.encode() or not table.schema.remove_metadata().equals(
                expected.remove_metadata()):
            raise StudyError(f"{path}: not a rows file of study {spec.study_id} (another study or a foreign file)")
        for row in table.to_pylist():
            key = (row["case"], row["controller"], row["gains"])
            if key not in known:
                raise StudyError(f"{path}: run {key} is not part of this study")
            if key in seen:
                raise StudyError(f"{path}: run {key} is there twice")
            seen.add(key)
            rows.append(row)
    return rows


def prepare_out(out: Path, spec: StudySpec, resume: bool) -> list[dict]:
    """Check or create the study folder; the rows already finished ([] for a new study). StudyError (nothing
    written) for a folder that holds another study, files that are not a study's, or an unfinished study without
    --resume."""
    manifest = spec.manifest()
    path = out / MANIFEST
    if out.exists() and not out.is_dir():
        raise StudyError(f"--out {out} is not a folder")
    if path.exists():
        try:
            stored = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise StudyError(f"{path}: not a study manifest ({exc})") from None
        if stored != manifest:
            differ = sorted(k for k in set(stored) | set(manifest) if stored.get(k) != manifest.get(k))
            raise StudyError(f"--out {out} holds another study (its {', '.join(differ)} differ); choose another "
                             "--out or the same arguments")
        if not resume:
            raise StudyError(f"--out {out} holds this study already; add --resume to finish it")
        for stale in out.glob(f"{ROWS_PREFIX}*{ROWS_SUFFIX}{TMP_SUFFIX}"):
            stale.unlink()  # a batch being written when the study was stopped; its runs are flown again
        return read_rows(out, spec)
    if out.exists() and any(out.iterdir()):
        raise StudyError(f"--out {out} is not empty and holds no study ({MANIFEST} missing); choose an empty folder")
    out.mkdir(parents=True, exist_ok=True)
    _fsync_write(path, lambda tmp: tmp.write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n"))
    return []


# ---------------------------------------------------------------- the engine

def is_loopback(address: str) -> bool:
    """True when a scheduler address (tcp://HOST:PORT) names this machine's loopback."""
    host = urlsplit(address).hostname or ""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def exposure_warning(address: str) -> str | None:
    """The warning line for a plain tcp:// scheduler that is not on loopback; None for loopback or tls://."""
    if is_loopback(address) or urlsplit(address).scheme == TLS_SCHEME:
        return None
    return (f"warning: {address} is not loopback: a Dask scheduler runs whatever code it is sent, so anyone who can "
            "reach it (or its workers) can run code there; use it on a trusted network only")


@dataclass(frozen=True)
class TlsFiles:
    """The certificate files of a tls:// scheduler (PEM): the CA that signed the cluster's certificates, this
    client's certificate and its private key."""

    ca: str
    cert: str
    key: str

    def security(self):
        """distributed's Security for them, encryption required."""
        from distributed.security import Security

        return Security(tls_ca_file=self.ca, tls_client_cert=self.cert, tls_client_key=self.key,
                        require_encryption=True)


def check_scheduler(address: str, tls: TlsFiles | None = None) -> str:
    """`local`, a tcp://HOST:PORT address, or tls://HOST:PORT with its certificate files; StudyError otherwise."""
    if address == "local":
        if tls is not None:
            raise StudyError("--tls-ca/--tls-cert/--tls-key need a tls://HOST:PORT --scheduler")
        return address
    parts = urlsplit(address)
    try:
        port = parts.port
    except ValueError:
        port = None
    if parts.scheme not in (TCP_SCHEME, TLS_SCHEME) or not parts.hostname or port is None:
        raise StudyError(f"--scheduler must be local, tcp://HOST:PORT or tls://HOST:PORT, got {address!r}")
    if parts.scheme == TLS_SCHEME:
        if tls is None:
            raise StudyError("a tls:// scheduler needs --tls-ca, --tls-cert and --tls-key")
        for option, path in (("--tls-ca", tls.ca), ("--tls-cert", tls.cert), ("--tls-key", tls.key)):
            if not Path(path).is_file():
                raise StudyError(f"{option} {path}: no such file")
    elif tls is not None:
        raise StudyError("--tls-ca/--tls-cert/--tls-key need a tls://HOST:PORT --scheduler, not tcp://")
    return address


def batch_size(spec: StudySpec, runs: int, workers: int) -> int:
    """Runs per task: about TARGET_TASK_SIM_S simulated seconds, at least BATCHES_PER_WORKER batches per worker."""
    from flightstack.profiles import profile

    sim_s = spec.duration_s + profile(spec.profile).preflight_s
    by_cost = max(1, math.ceil(TARGET_TASK_SIM_S / sim_s))
    by_spread = max(1, math.ceil(runs / (BATCHES_PER_WORKER * max(1, workers))))
    return min(by_cost, by_spread)


@dataclass
class StudyOutcome:
    """What a study session did: the rows of the whole study, how many runs this session flew, the wall times (s)."""

    rows: list[dict]
    flown: int
    already: int
    wall_s: float
    runs_wall_s: float
    engine_start_s: float
    batch_runs: int
    batches: int
    #: CPU time of this session's runs (the worker thread's), s.
    runs_cpu_s: float = 0.0
    #: Loading the compiled loops on every worker before the first task (numba's cache), s.
    kernel_load_s: float = 0.0
    #: From the first task submitted to the last result written, s.
    tasks_wall_s: float = 0.0
    #: Workers when the tasks were submitted.
    workers: int = 0


def _dashboard_line(client) -> str:
    try:
        import bokeh  # noqa: F401  (the dashboard needs it)
    except ImportError:
        return "Dask dashboard: off (it needs bokeh>=3.1: pip install 'bokeh>=3.1')"
    return f"Dask dashboard: {client.dashboard_link}"


def open_client(scheduler: str, workers: int, say: Callable[[str], None], warn: Callable[[str], None],
                tls: TlsFiles | None = None):
    """(Client, cluster or None) for `local` (a LocalCluster of `workers` processes on 127.0.0.1) or an address
    (tls:// with the certificate files)."""
    from dask.distributed import Client, LocalCluster

    if scheduler == "local":
        # every listening socket on loopback: the scheduler, the workers and their HTTP servers (the dashboard)
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host=LOOPBACK,
                               dashboard_address=f"{LOOPBACK}:0", silence_logs=logging.ERROR)
        client = Client(cluster)
        plural = "es" if workers != 1 else ""
        say(f"local Dask cluster: {workers} worker process{plural} on {cluster.scheduler_address}")
        say(_dashboard_line(client))
        return client, cluster
    warning = exposure_warning(scheduler)
    if warning:
        warn(warning)
    try:
        client = Client(scheduler, timeout=CONNECT_TIMEOUT_S, security=tls.security() if tls else None)
        client.wait_for_workers(1, timeout=CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError, ValueError) as exc:
        raise StudyError(f"cannot use the Dask scheduler at {scheduler}: {exc}") from None
    say(f"Dask scheduler {scheduler}: {len(client.scheduler_info()['workers'])} workers")
    say(_dashboard_line(client))
    return client, None


def run_study(spec: StudySpec, out: Path, scheduler: str = "local", workers: int = 1, resume: bool = False,
              batch_runs: int | None = None, progress_factory: Callable | None = None,
              say: Callable[[str], None] = print, warn: Callable[[str], None] = print,
              tls: TlsFiles | None = None) -> StudyOutcome:
    """Fly every run of the study that has no row in `out` yet on Dask (a tls:// scheduler with `tls`), writing
    each finished batch's rows."""
    from dask.distributed import as_completed
    from distributed import KilledWorker

    from flightstack.study.progress import Progress

    start = time.perf_counter()
    scheduler = check_scheduler(scheduler, tls)
    if workers < 1:
        raise StudyError("--workers must be at least 1")
    if batch_runs is not None and batch_runs < 1:
        raise StudyError("--batch-runs must be at least 1")
    done = prepare_out(out, spec, resume)
    finished = {(r["case"], r["controller"], r["gains"]) for r in done}
    missing = [key for key in plan(spec) if key not in finished]
    session = 1 + max((r["session"] for r in done), default=-1)
    if resume:
        say(f"resuming study {spec.study_id}: {len(finished)} runs done, {len(missing)} to fly")
    outcome = StudyOutcome(rows=list(done), flown=0, already=len(finished), wall_s=0.0, runs_wall_s=0.0,
                           engine_start_s=0.0, batch_runs=0, batches=0)
    if missing:
        engine_start = time.perf_counter()
        client, cluster = open_client(scheduler, workers, say, warn, tls)
        try:
            outcome.engine_start_s = time.perf_counter() - engine_start
            addresses = list(client.scheduler_info()["workers"])
            n_workers = outcome.workers = max(1, len(addresses))
            load_start = time.perf_counter()
            say(f"loading the compiled kernels on {n_workers} worker(s) (a first run after an install or edit "
                f"compiles them: ~{COLD_ESTIMATE_S} s or more)")
            loads = [client.submit(_load_kernels, spec.controllers, spec.profile, workers=[address],
                                   allow_other_workers=True, pure=False) for address in addresses]
            client.gather(loads)
            outcome.kernel_load_s = time.perf_counter() - load_start
            size = batch_runs or batch_size(spec, len(missing), n_workers)
            cases: dict[int, dict] = {}
            batches = []
            for i in range(0, len(missing), size):
                runs = []
                for k, controller, label in missing[i:i + size]:
                    if k not in cases:
                        cases[k] = draw_case(spec.profile, spec.seed, k, spec.duration_s,
                                             spec.trajectories).as_dict()
                    runs.append((cases[k], controller, spec.gains_for(controller, label)))
                batches.append({"session": session, "batch": f"s{session:03d}-b{len(batches):05d}", "runs": runs,
                                "sources": source_hash()})
            outcome.batch_runs, outcome.batches = size, len(batches)
            say(f"{len(missing)} runs in {len(batches)} tasks of up to {size} runs")
            progress = (progress_factory or Progress)(len(missing))
            tasks_start = time.perf_counter()
            token = uuid.uuid4().hex[:8]  # keys unique to this session: a scheduler may still hold a killed one's
            futures = client.map(fly_batch, batches,
                                 key=[f"study-{spec.study_id}-{b['batch']}-{token}" for b in batches])
            try:
                for _future, rows in as_completed(futures, with_results=True):
                    write_rows(out, spec.study_id, f"{ROWS_PREFIX}{rows[0]['batch']}{ROWS_SUFFIX}", rows)
                    outcome.rows.extend(rows)
                    outcome.flown += len(rows)
                    outcome.runs_wall_s += sum(r["wall_seconds"] for r in rows)
                    outcome.runs_cpu_s += sum(r["cpu_seconds"] for r in rows)
                    progress.update(len(rows))
            except SourceMismatch as exc:
                raise StudyError(str(exc)) from None
            except KilledWorker as exc:
                raise StudyError(f"a task kept killing its workers ({exc}); the finished rows are kept: fix the "
                                 "workers and run again with --resume") from None
            finally:
                outcome.tasks_wall_s = time.perf_counter() - tasks_start
                progress.close()
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    outcome.wall_s = time.perf_counter() - start
    return outcome


__all__ = ["MANIFEST", "StudyError", "StudyOutcome", "StudySpec", "TlsFiles", "batch_size", "fly_batch", "make_spec",
           "plan", "prepare_out", "read_rows", "row_schema", "run_study", "write_rows"]
