"""Keep numba's on-disk cache of the kernels keyed by the source of all of them.

numba invalidates a cached function only when its own file changes, not when a
function it calls (in another file) does: an edited firmware/control.py would silently
run the old code inside a cached kernel.py. So the cache goes in a folder per hash of
every source the kernels are built from: each file of this package (found by walking
it) and the protocol's vocabulary, whose enums and tick they bake in.

Whoever runs the kernels calls use_source_keyed_cache() first (Stage and load_kernels do).
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import os
import pkgutil
from pathlib import Path

import numba
from numba.core.dispatcher import Dispatcher

from drivers.protocol import vocabulary

MODEL = Path(__file__).parent


def kernel_sources() -> list[Path]:
    return sorted(MODEL.rglob("*.py")) + [Path(vocabulary.__file__)]


def kernels() -> list[Dispatcher]:
    """Every numba function defined in this package."""
    found = []
    for info in pkgutil.walk_packages([str(MODEL)], prefix=f"{__package__}."):
        module = importlib.import_module(info.name)
        found += [v for v in vars(module).values() if isinstance(v, Dispatcher) and v.__module__ == info.name]
    return found


@functools.cache  # once per process, before the first kernel is loaded
def use_source_keyed_cache() -> Path | None:
    """Point numba's cache of every kernel at the folder of these sources; the folder,
    or None where numba keeps its own choice (NUMBA_CACHE_DIR set, or a read-only home)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return None  # the user chose a folder: respect it
    digest = hashlib.sha256()
    for path in kernel_sources():
        digest.update(str(path.relative_to(MODEL.parent.parent)).encode())
        digest.update(path.read_bytes())
    root = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "stagerig-numba"
    folder = root / digest.hexdigest()[:16]
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None  # numba falls back to __pycache__
    # numba.config fills its names in from the environment at run time, out of mypy's sight
    numba.config.CACHE_DIR = str(folder)  # type: ignore[attr-defined]
    for kernel in kernels():
        kernel.enable_caching()  # its cache locator reads CACHE_DIR now
    return folder
