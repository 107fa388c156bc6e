"""Vehicle state that survives a restart (`flightstack run --state-dir DIR`): the parameters and the accepted
mission, fence and rally plans, each a JSON document replaced atomically.

Layout of DIR (created when missing):

- ``parameters.json``: the gain set (``seed`` / ``tuned``, which sets the gain parameters' defaults) and every
  parameter whose value differs from its default, as PX4 stores only changed parameters.
- ``plans.json``: the mission, fence and rally plans as the mission protocol stores them (MISSION_ITEM_INT
  form) with their plan ids, so MISSION_COUNT.opaque_id and MISSION_CURRENT.mission_id are the same after a
  restart; the ids are recomputed on load and must match.
- ``.lock``: held (flock) by the process using DIR; a second process on the same DIR is refused.
- ``.NAME.tmp-*``: a save in progress. Only a crash leaves one behind; the next start removes it.

Every document is ``{"format": "flightstack-state", "version": 1, "name": NAME, "data": ...}`` in strict JSON
(a NaN mission parameter is ``null``). A save writes a temporary file in DIR, flushes and fsyncs it, renames it
over the old file and fsyncs DIR, so a kill at any moment leaves the complete old or the complete new file.
A file that is unreadable, not that JSON, of another version or holding an invalid value is a StateError
naming the file; nothing is then overwritten.

When saves happen (:class:`VehicleState`): a plan before the vehicle acknowledges it (an accepted upload, a
count-0 upload or MISSION_CLEAR_ALL; if the save fails the old plan stays and the upload fails with
MAV_MISSION_ERROR), the parameters at most once per I/O tick after any change (:meth:`VehicleState.flush`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import fcntl
import json
import math
import os
import re
import secrets
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from flightstack.mavlink import signing
from flightstack.mission import items as mi
from flightstack.params import ParamStore, ParamType, gain_param_name

FORMAT = "flightstack-state"
FORMAT_VERSION = 1
PARAMS_FILE = "parameters.json"
PLANS_FILE = "plans.json"
#: The MAVLink signing key taken by SETUP_SIGNING (64 hex digits, 0600; all zeros: signing switched off).
SIGNING_KEY_FILE = "signing.key"
LOCK_FILE = ".lock"
#: A temporary file of a save in progress is ``.NAME`` + TMP_MARK + a random suffix.
TMP_MARK = ".tmp-"
#: Documents larger than this (bytes) are refused unread (2000 mission items take about 250 kB).
MAX_FILE_BYTES = 16 * 1024 * 1024
#: Mode of a file written by save_bytes (a key: owner only).
SECRET_MODE = 0o600
_NAME_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")
#: Plans by document key, and the MissionItem fields stored per item (mission_type is the plan's).
PLAN_KEYS = {"mission": mi.TYPE_MISSION, "fence": mi.TYPE_FENCE, "rally": mi.TYPE_RALLY}
ITEM_FIELDS = tuple(f.name for f in dataclasses.fields(mi.MissionItem) if f.name != "mission_type")
_FLOAT_FIELDS = {"param1", "param2", "param3", "param4", "z"}
_INT_LIMITS = {"seq": (0, 65535), "frame": (0, 255), "command": (0, 65535), "current": (0, 255),
               "autocontinue": (0, 255), "x": (-(2**31), 2**31 - 1), "y": (-(2**31), 2**31 - 1)}
_UINT32_MAX = 2**32 - 1


class StateError(Exception):
    """A state directory or file that cannot be used; the message is one line naming it."""


def _reject_constant(token: str) -> None:
    raise ValueError(f"{token} is not allowed (strict JSON)")


class StateDir:
    """A directory of named documents (JSON, or raw bytes), each saved atomically and fsynced.

    Opening it creates the directory if needed, takes its lock (one process per directory) and removes the
    temporary files a crash left. StateError if it cannot be created, is not a directory, is not writable or
    is in use.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.root = Path(path)
        try:
            created = not self.root.exists()
            self.root.mkdir(parents=True, exist_ok=True)
            if created:
                _fsync_directory(self.root.parent)  # the new directory's own entry is durable too
        except FileExistsError:
            raise StateError(f"state directory {self.root}: exists and is not a directory") from None
        except OSError as exc:
            raise StateError(f"state directory {self.root}: cannot create it: {exc.strerror or exc}") from None
        if not self.root.is_dir():
            raise StateError(f"state directory {self.root}: not a directory")
        if not os.access(self.root, os.W_OK | os.X_OK):
            raise StateError(f"state directory {self.root}: not writable")
        try:
            self._lock_fd = os.open(self.root / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise StateError(f"state directory {self.root}: not writable: {exc.strerror or exc}") from None
        try:
            fcntl.flock(self._lock_fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(self._lock_fd)
            self._lock_fd = -1
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise StateError(f"state directory {self.root}: in use by another flightstack process") from None
            raise StateError(f"state directory {self.root}: cannot lock it: {exc.strerror or exc}") from None
        self.removed_temporaries = self._remove_temporaries()

    # ----- housekeeping
    def _remove_temporaries(self) -> list[str]:
        """Delete the temporary files of saves a crash interrupted; their names."""
        removed = []
        for entry in self.root.iterdir():
            if entry.name.startswith(".") and TMP_MARK in entry.name and entry.is_file():
                with contextlib.suppress(FileNotFoundError):
                    entry.unlink()
                    removed.append(entry.name)
        return removed

    def close(self) -> None:
        """Release the lock (also released by the kernel when the process dies, kill -9 included)."""
        if self._lock_fd >= 0:
            os.close(self._lock_fd)
            self._lock_fd = -1

    def path(self, name: str) -> Path:
        """The file of document name (a plain file name, not starting with a dot)."""
        if not isinstance(name, str) or not _NAME_RE.match(name):
            raise ValueError(f"bad state document name {name!r}")
        return self.root / name

    # ----- bytes
    def load_bytes(self, name: str) -> bytes | None:
        """The content of document name, None if it does not exist; StateError if it cannot be read."""
        path = self.path(name)
        try:
            with open(path, "rb") as f:
                data = f.read(MAX_FILE_BYTES + 1)
        except FileNotFoundError:
            return None
        except OSError as exc:
            raise StateError(f"state file {path}: cannot read it: {exc.strerror or exc}") from None
        if len(data) > MAX_FILE_BYTES:
            raise StateError(f"state file {path}: larger than {MAX_FILE_BYTES} bytes")
        return data

    def save_bytes(self, name: str, data: bytes, mode: int = SECRET_MODE) -> None:
        """Replace document name with data atomically, the file getting permissions mode (default 0600);
        OSError if it cannot be written (the old file then stays)."""
        self._write_atomic(self.path(name), bytes(data), mode)

    # ----- JSON
    def load_json(self, name: str) -> Any:
        """The data of JSON document name, None if it does not exist; StateError if it is not a document of
        this format and version."""
        raw = self.load_bytes(name)
        if raw is None:
            return None
        path = self.path(name)
        try:
            doc = json.loads(raw.decode("utf-8"), parse_constant=_reject_constant)
        except (UnicodeDecodeError, ValueError, RecursionError) as exc:
            raise StateError(f"state file {path}: corrupt (not valid JSON: {_one_line(exc)})") from None
        if not isinstance(doc, dict) or doc.get("format") != FORMAT:
            raise StateError(f"state file {path}: not a {FORMAT} document")
        version = doc.get("version")
        if version != FORMAT_VERSION:
            raise StateError(f"state file {path}: format version {version!r}, this flightstack reads version "
                             f"{FORMAT_VERSION}")
        if doc.get("name") != name or set(doc) != {"format", "version", "name", "data"}:
            raise StateError(f"state file {path}: not the {name} document (fields {sorted(doc)})")
        return doc["data"]

    def save_json(self, name: str, data: Any) -> None:
        """Replace JSON document name with data atomically (strict JSON: ValueError for NaN or infinity);
        OSError if it cannot be written (the old file then stays)."""
        doc = {"format": FORMAT, "version": FORMAT_VERSION, "name": name, "data": data}
        payload = json.dumps(doc, allow_nan=False, separators=(",", ":")).encode("utf-8") + b"\n"
        self._write_atomic(self.path(name), payload, None)

    def _write_atomic(self, path: Path, payload: bytes, mode: int | None) -> None:
        tmp = path.with_name(f".{path.name}{TMP_MARK}{os.getpid()}-{secrets.token_hex(4)}")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666 if mode is None else mode)
        try:
            with os.fdopen(fd, "wb") as f:
                if mode is not None:
                    os.fchmod(f.fileno(), mode)  # exactly mode, whatever the umask
                f.write(payload)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise
        _fsync_directory(self.root)  # the rename itself is durable


def _fsync_directory(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


# ------------------------------------------------------------------------------------------------ parameters


def gain_parameter_names() -> frozenset[str]:
    """The names of every controller-gain parameter (their defaults depend on the gain set)."""
    from flightstack.control import controller_modules

    return frozenset(gain_param_name(m.NAME, g.name) for m in controller_modules().values() for g in m.GAINS.gains)


def params_document(store: ParamStore) -> dict:
    """The parameters document: the gain set and every value that differs from its default."""
    changed = {name: value for name, value in store.values().items() if value != store.definition(name).default}
    return {"gain_set": store.gain_set, "values": changed}


def _check_params_document(data: Any, where: str) -> tuple[str, dict[str, int | float]]:
    """(gain set, values) of a parameters document; StateError if it is malformed or a value is refused."""
    from flightstack.control import GAIN_SETS

    if not isinstance(data, dict) or set(data) != {"gain_set", "values"}:
        raise StateError(f"state file {where}: expected the fields gain_set and values")
    gain_set, values = data["gain_set"], data["values"]
    if gain_set not in GAIN_SETS:
        raise StateError(f"state file {where}: unknown gain set {gain_set!r}")
    if not isinstance(values, dict):
        raise StateError(f"state file {where}: values is not an object")
    scratch = ParamStore(gain_set)
    for name, value in values.items():
        if name not in scratch:
            raise StateError(f"state file {where}: unknown parameter {name!r}")
        ptype = scratch.definition(name).type
        if isinstance(value, bool) or not isinstance(value, int | float) or (
                ptype is ParamType.INT32 and not isinstance(value, int)):
            raise StateError(f"state file {where}: {name} is {ptype.name}, not {value!r}")
        result = scratch.set(name, value)
        if not result.accepted:
            raise StateError(f"state file {where}: {result.reason}")
    return gain_set, values


# ------------------------------------------------------------------------------------------------ plans


def plans_document(plans: Mapping[int, list[mi.MissionItem]]) -> dict:
    """The plans document: per plan its id and items (field order ITEM_FIELDS, a NaN as null)."""
    out: dict[str, Any] = {"fields": list(ITEM_FIELDS)}
    for key, mission_type in PLAN_KEYS.items():
        items = plans.get(mission_type, [])
        out[key] = {"id": mi.mission_id(items),
                    "items": [[None if isinstance(v, float) and math.isnan(v) else v
                               for v in (getattr(it, f) for f in ITEM_FIELDS)] for it in items]}
    return out


def _result_name(code: int) -> str:
    from flightstack.mavlink import dialect

    entry = dialect.load().enums["MAV_MISSION_RESULT"].get(code)
    return entry.name if entry is not None else str(code)


def _parse_item(row: Any, index: int, mission_type: int, where: str, key: str) -> mi.MissionItem:
    where = f"{where}: {key}"
    if not isinstance(row, list) or len(row) != len(ITEM_FIELDS):
        raise StateError(f"state file {where} item {index} is not a list of {len(ITEM_FIELDS)} fields")
    values: dict[str, int | float] = {}
    for name, v in zip(ITEM_FIELDS, row, strict=True):
        if name in _FLOAT_FIELDS:
            if v is None and name != "z":
                v = math.nan
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise StateError(f"state file {where} item {index} {name} {v!r} is not a number")
            values[name] = float(v)
        else:
            lo, hi = _INT_LIMITS[name]
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                raise StateError(f"state file {where} item {index} {name} {v!r} is not an integer in [{lo}, {hi}]")
            values[name] = v
    if values["seq"] != index:
        raise StateError(f"state file {where} item {index} has seq {values['seq']}")
    item = mi.MissionItem(**values, mission_type=mission_type)
    result = mi.validate(item, mission_type)
    if result != mi.ACCEPTED:
        raise StateError(f"state file {where} item {index} is invalid ({_result_name(result)})")
    return item


def _check_plans_document(data: Any, where: str) -> dict[int, list[mi.MissionItem]]:
    """The plans of a plans document; StateError if it is malformed, an item invalid or an id wrong."""
    if not isinstance(data, dict) or set(data) != {"fields", *PLAN_KEYS}:
        raise StateError(f"state file {where}: expected the fields {', '.join(['fields', *PLAN_KEYS])}")
    if data["fields"] != list(ITEM_FIELDS):
        raise StateError(f"state file {where}: item fields {data['fields']!r}, expected {list(ITEM_FIELDS)}")
    plans = {}
    for key, mission_type in PLAN_KEYS.items():
        plan = data[key]
        if not isinstance(plan, dict) or set(plan) != {"id", "items"} or not isinstance(plan["items"], list):
            raise StateError(f"state file {where}: {key} needs an id and a list of items")
        rows = plan["items"]
        if len(rows) > mi.CAPACITY[mission_type]:
            raise StateError(f"state file {where}: {key} has {len(rows)} items, at most "
                             f"{mi.CAPACITY[mission_type]} are stored")
        items = [_parse_item(row, k, mission_type, where, key) for k, row in enumerate(rows)]
        plan_id = plan["id"]
        if isinstance(plan_id, bool) or not isinstance(plan_id, int) or not 0 <= plan_id <= _UINT32_MAX:
            raise StateError(f"state file {where}: {key} id {plan_id!r} is not a uint32")
        if plan_id != mi.mission_id(items):
            raise StateError(f"state file {where}: {key} id {plan_id} does not match its items (edited or corrupt)")
        plans[mission_type] = items
    return plans


# ------------------------------------------------------------------------------------------------ the vehicle's


def _stderr(text: str) -> None:
    print(f"flightstack: {text}", file=sys.stderr, flush=True)


class VehicleState:
    """The parameters and plans of one vehicle kept in a StateDir.

    Opening it reads and validates both documents (StateError naming the file). :meth:`load_params` builds
    the parameter store from them and the options given on the command line; :meth:`attach_missions` puts the
    stored plans into the mission protocol and saves every plan it accepts from then on; :meth:`flush` (once
    per I/O tick) saves the parameters if any changed. A failed save is reported once per distinct error
    through `report` (stderr and, once wired, STATUSTEXT) and retried at the next flush.
    """

    def __init__(self, path: str | os.PathLike, report: Callable[[str], None] = _stderr) -> None:
        self.dir = StateDir(path)
        self.report = report
        try:
            self._stored_params = self._read(PARAMS_FILE, _check_params_document)
            self._stored_plans = self._read(PLANS_FILE, _check_plans_document)
        except BaseException:
            self.dir.close()
            raise
        self._params: ParamStore | None = None
        self._missions = None
        self._params_dirty = False
        self._last_error = ""
        self.saves = {"params": 0, "plans": 0, "failed": 0}

    def _read(self, name: str, check):
        data = self.dir.load_json(name)
        return None if data is None else check(data, str(self.dir.path(name)))

    def close(self) -> None:
        """Release the directory."""
        self.dir.close()

    # ----- parameters
    def load_params(self, gain_set: str, gain_set_given: bool, given: Mapping[str, int | float]) -> ParamStore:
        """The parameter store: the stored gain set (unless gain_set_given: then gain_set; without a stored
        one also gain_set) and the stored values, then `given` (values of options given on the command line,
        by parameter name) over them. A stored gain parameter is dropped when the gain set changes."""
        stored_set, values = self._stored_params or (gain_set, {})
        chosen = gain_set if gain_set_given or self._stored_params is None else stored_set
        if chosen != stored_set:
            gains = gain_parameter_names()
            values = {k: v for k, v in values.items() if k not in gains}
        store = ParamStore(chosen)
        for source in (values, given):
            results = store.update(source)
            refused = [r.reason for r in results.values() if not r.accepted]
            if refused:
                raise StateError(f"state file {self.dir.path(PARAMS_FILE)}: {refused[0]}")
        self._params = store
        self._params_dirty = self._stored_params != (chosen, params_document(store)["values"])
        store.subscribe(self._on_params_changed)
        return store

    def _on_params_changed(self, _store: ParamStore, _names: frozenset[str]) -> None:
        self._params_dirty = True

    @property
    def unsaved(self) -> bool:
        """True while a parameter change waits for the next save (flush)."""
        return self._params_dirty and self._params is not None

    def flush(self) -> None:
        """Save the parameters if any changed since the last save (call at most once per I/O tick)."""
        if not self._params_dirty or self._params is None:
            return
        try:
            self.dir.save_json(PARAMS_FILE, params_document(self._params))
        except OSError as exc:
            self._failed(f"parameters not saved: {exc.strerror or exc}")
            return
        self._params_dirty = False
        self.saves["params"] += 1
        self._last_error = ""

    # ----- plans
    def stored_plans(self) -> dict[int, list[mi.MissionItem]] | None:
        """The plans read at start (None without a plans file)."""
        return self._stored_plans

    def attach_missions(self, missions) -> None:
        """Give the mission protocol the stored plans and save every plan it accepts from now on."""
        self._missions = missions
        if self._stored_plans is not None:
            missions.restore(self._stored_plans)
        missions.persist = self._persist_plans

    def _persist_plans(self, changes: Mapping[int, list[mi.MissionItem]]) -> str:
        """Save the plans as they will be after `changes`; "" on success, else why (the change is refused)."""
        plans = {**self._missions.plans, **changes}
        try:
            self.dir.save_json(PLANS_FILE, plans_document(plans))
        except OSError as exc:
            why = f"plans not saved: {exc.strerror or exc}"
            self._failed(why)
            return why
        self.saves["plans"] += 1
        self._last_error = ""
        return ""

    # ----- signing key
    def load_signing_key(self) -> bytes | None:
        """The key stored by a SETUP_SIGNING (None: none stored, or signing switched off); StateError if bad."""
        raw = self.dir.load_bytes(SIGNING_KEY_FILE)
        if raw is None:
            return None
        try:
            key = signing.parse_key(raw, f"state file {self.dir.path(SIGNING_KEY_FILE)}")
        except signing.SigningKeyError as exc:
            raise StateError(str(exc)) from None
        return key if any(key) else None

    def save_signing_key(self, key: bytes | None) -> None:
        """Keep the key a SETUP_SIGNING set (None: signing off), owner-readable only; a failure is reported."""
        try:
            self.dir.save_bytes(SIGNING_KEY_FILE, ((key or bytes(signing.KEY_BYTES)).hex() + "\n").encode())
        except OSError as exc:
            self._failed(f"signing key not saved: {exc.strerror or exc}")
            return
        self.saves["signing_key"] = self.saves.get("signing_key", 0) + 1

    def _failed(self, why: str) -> None:
        self.saves["failed"] += 1
        if why != self._last_error:
            self._last_error = why
            self.report(why)
