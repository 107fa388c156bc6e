"""Point numba's on-disk cache at a folder keyed by the source code of the compiled packages.

numba invalidates a cached function only when its own file changes, not when a constant or helper it uses
from another module changes (a stale layout offset would silently be compiled in). Keying the cache folder
by a hash of every source file of `sitl` and `flightstack` makes any edit start from a clean cache. Must run
before numba is imported; a NUMBA_CACHE_DIR set by the user wins.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path


def configure() -> None:
    """Set NUMBA_CACHE_DIR (unless already set) to ~/.cache/flightstack/numba-<source hash>."""
    if "NUMBA_CACHE_DIR" in os.environ:
        return
    root = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256()
    for package in ("sitl", "flightstack"):
        for path in sorted((root / package).rglob("*.py")):
            digest.update(path.relative_to(root).as_posix().encode())
            digest.update(path.read_bytes())
    base = os.environ.get("FLIGHTSTACK_CACHE") or os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    os.environ["NUMBA_CACHE_DIR"] = str(Path(base) / "flightstack" / f"numba-{digest.hexdigest()[:16]}")
