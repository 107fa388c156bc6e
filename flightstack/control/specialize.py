"""Compiled loops specialised to one controller law, cached on disk by numba.

numba cannot cache a function that receives another compiled function as an argument or a closure
variable. So a loop is written once as a template module (a real, linted file whose `law` import line
carries the marker below); for each controller the template is copied with that line pointing at the
controller's module, into the numba cache folder (keyed by the source hash, see sitl/_numba_cache.py), and
imported from there. numba then caches each copy like any other file. Adding a controller still needs only
its own module.
"""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path
from types import ModuleType

MARKER = "# LAW-IMPORT"


def specialized(template: ModuleType, controller: ModuleType, function: str = "law") -> ModuleType:
    """The template module with its law import replaced by controller's `function` imported as `law` (cached
    copy; `attitude_law` for the attitude path)."""
    key = f"_fs_{template.__name__.rsplit('.', 1)[-1]}_{controller.NAME}"
    if key in sys.modules:
        return sys.modules[key]
    source = Path(template.__file__).read_text()
    lines = source.splitlines(keepends=True)
    hits = [i for i, line in enumerate(lines) if MARKER in line]
    if len(hits) != 1:
        raise RuntimeError(f"{template.__name__} must have exactly one line marked {MARKER}")
    alias = "law" if function == "law" else f"{function} as law"
    lines[hits[0]] = f"from {controller.__name__} import {alias}  {MARKER}\n"
    text = "".join(lines)
    folder = Path(os.environ.get("NUMBA_CACHE_DIR") or Path.home() / ".cache" / "flightstack") / "specialized"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{key}.py"
    if not path.exists() or path.read_text() != text:
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(text)
        os.replace(tmp, path)  # atomic, and the file's time stamp only changes when its text does
    spec = importlib.util.spec_from_file_location(key, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[key] = module
    spec.loader.exec_module(module)
    return module
