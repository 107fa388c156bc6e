"""Gain sets by name (`seed`, `tuned`) or from a gains file, wherever `--gains` is accepted.

A gains file is JSON, the named values of one controller:

    {"controller": "pd", "gains": {"kp_x": 49.0, "kd_x": 14.0, ...}}

Names left out keep the `tuned` value; an unknown name, a value out of the gain's range or a controller that is
not the one the file names is an error (GainsFileError, one line for the user).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from flightstack.control.base import GAIN_SETS

#: A gains file larger than this (bytes) is not a gains file.
MAX_GAINS_FILE_BYTES = 1_000_000


class GainsFileError(ValueError):
    """A gains file that cannot be used (unreadable, not JSON, wrong controller, unknown or bad gains)."""


def is_gains_file(spec: str) -> bool:
    """True when a --gains value names a file rather than a gain set (it ends in .json)."""
    return spec.lower().endswith(".json")


def load_gains_file(path: str | Path) -> tuple[str, dict[str, float]]:
    """(controller name, every gain's value) from a gains file; GainsFileError with the reason otherwise."""
    from flightstack.control import controller_module

    path = Path(path)
    try:
        if path.stat().st_size > MAX_GAINS_FILE_BYTES:
            raise GainsFileError(f"{path}: larger than {MAX_GAINS_FILE_BYTES} bytes, not a gains file")
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise GainsFileError(f"cannot read gains file {path}: {exc.strerror or exc}") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise GainsFileError(f"{path}: not a JSON gains file ({exc})") from None
    if not isinstance(data, dict) or not isinstance(data.get("controller"), str) or not isinstance(
            data.get("gains"), dict):
        raise GainsFileError(f'{path}: expected {{"controller": "pd|smc|bsc", "gains": {{name: value}}}}')
    name = data["controller"]
    try:
        table = controller_module(name).GAINS
    except (KeyError, ValueError):
        raise GainsFileError(f"{path}: unknown controller {name!r}") from None
    values = table.values("tuned")
    unknown = sorted(set(data["gains"]) - set(values))
    if unknown:
        raise GainsFileError(f"{path}: {name} has no gain {', '.join(map(repr, unknown))}")
    for key, value in data["gains"].items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise GainsFileError(f"{path}: gain {key!r} must be a finite number, got {value!r}")
        values[key] = float(value)
    try:
        table.pack(values)
    except ValueError as exc:
        raise GainsFileError(f"{path}: {exc}") from None
    return name, values


def resolve_gains(controller: str, spec: str) -> dict[str, float] | None:
    """The named gains of `controller` for a --gains value (a set name or a gains file); None when the file is for
    another controller. GainsFileError / ValueError for an unknown set or a bad file."""
    from flightstack.control import controller_module

    if is_gains_file(spec):
        name, values = load_gains_file(spec)
        return values if name == controller else None
    if spec not in GAIN_SETS:
        raise ValueError(f"unknown gain set {spec!r} (choose from {', '.join(GAIN_SETS)} or a FILE.json)")
    return controller_module(controller).GAINS.values(spec)


def check_gain_list(specs: tuple[str, ...], controllers: tuple[str, ...]) -> dict[str, tuple[str, dict[str, float]]]:
    """Check a --gains list (gain-set names or FILE.json, each once, every file's controller among `controllers`);
    {file spec: (controller, its gains)} for the files. GainsFileError with one line otherwise."""
    if not specs:
        raise GainsFileError(f"--gains needs at least one of {', '.join(GAIN_SETS)} or a FILE.json")
    if len(set(specs)) != len(specs):
        raise GainsFileError("--gains must not repeat a name")
    files: dict[str, tuple[str, dict[str, float]]] = {}
    for spec in specs:
        if is_gains_file(spec):
            owner, values = load_gains_file(spec)
            if owner not in controllers:
                raise GainsFileError(f"{spec} holds gains of {owner}, which --controllers does not fly")
            files[spec] = (owner, values)
        elif spec not in GAIN_SETS:
            raise GainsFileError(f"unknown gain set {spec!r} (choose from {', '.join(GAIN_SETS)} or a FILE.json)")
    return files
