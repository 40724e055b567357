"""Keep numba's on-disk cache of the kernels keyed by the source of all of them.

numba invalidates a cached function only when its own file changes, not when a
function it calls (in another file) does: an edited firmware.py would silently run
the old code inside a cached kernel.py. A cache folder per source hash avoids that.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numba

KERNEL_SOURCES = ("params.py", "axis_state.py", "physics.py", "profile.py", "firmware.py", "kernel.py")


def use_source_keyed_cache() -> None:
    if os.environ.get("NUMBA_CACHE_DIR"):
        return  # the user chose a folder: respect it
    here = Path(__file__).parent
    digest = hashlib.sha256()
    for path in sorted(here / name for name in KERNEL_SOURCES):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    root = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "stagerig-numba"
    folder = root / digest.hexdigest()[:16]
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return  # read-only home: numba falls back to __pycache__
    numba.config.CACHE_DIR = str(folder)
