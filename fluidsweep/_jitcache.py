"""Where numba keeps the compiled kernels.

numba's `cache=True` keys each cached function on its own source file only: a kernel in an
unchanged file that calls a law from an edited file keeps running the old law. fluidsweep therefore
points numba at a cache folder named after a hash of all its compiled sources (the modules that
use njit), so any edit to one of them, or an upgrade, starts a clean cache. A NUMBA_CACHE_DIR set
by the user is left alone.
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path


def source_hash() -> str:
    """Hash of the package's compiled sources: every module that mentions njit."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        text = path.read_bytes()
        if b"njit" in text and path.name != "_jitcache.py":
            h.update(path.relative_to(root).as_posix().encode())
            h.update(text)
    return h.hexdigest()[:16]


def configure() -> None:
    if "NUMBA_CACHE_DIR" in os.environ:
        return
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    os.environ["NUMBA_CACHE_DIR"] = str(base / "fluidsweep" / f"numba-{source_hash()}")
    if "numba" in sys.modules:  # imported before fluidsweep: make it read the variable again
        from numba.core import config

        config.reload_config()
