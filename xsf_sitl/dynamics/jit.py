"""The one place that says how the dynamics kernels are compiled.

numba, ``cache=True`` (a new process starts in well under a second once compiled), and the fast-math flags that
allow vectorised reductions (reassociation, contraction to FMA, reciprocal approximation, no signed zeros) but not
``nnan``/``ninf``, so that the divergence checks on non-finite values stay valid.  Results are deterministic for a
given machine and build; they differ from strict IEEE evaluation at the rounding level only.

numba invalidates a cached function only when its own source file changes, not when a kernel it calls in
another file does, so a stale compiled model could survive an edit.  The cache therefore lives in a directory
named after a hash of the kernel sources (every module with an ``@kernel``, plus ``structure.py`` whose table
indices they use, and this file) and the numba version: editing any of them starts a fresh cache.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numba
from numba import njit

FASTMATH = {"reassoc", "contract", "arcp", "nsz"}


def _cache_dir() -> str:
    digest = hashlib.sha256(numba.__version__.encode())
    for source in sorted(Path(__file__).resolve().parent.glob("*.py")):
        text = source.read_bytes()
        if b"@kernel" in text or source.name in ("structure.py", "jit.py"):
            digest.update(source.name.encode())
            digest.update(text)
    root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "xsf-sitl"
    return str(root / f"numba-{digest.hexdigest()[:16]}")


def _marker(model: str) -> Path:
    """The file ``precompile`` writes into the cache directory once every kernel of ``model`` is in it.  numba files
    a kernel's cache entry under its source file's path, so two copies of the same sources (a checkout and an
    install, two checkouts) share the directory but not the entries: the marker names the copy."""
    copy = hashlib.sha256(str(Path(__file__).resolve().parent).encode()).hexdigest()[:12]
    return Path(numba.config.CACHE_DIR) / f"complete-{model}-{copy}"


def kernels_cached(model: str) -> bool:
    """True when numba's cache directory holds every compiled kernel of ``model`` ("flexible", "rigid":
    ``precompile.compile_kernels`` ran with it); False on a fresh install, where they compile (a few minutes)."""
    return _marker(model).is_file()


def mark_complete(model: str) -> None:
    """Mark numba's cache directory as holding every kernel of ``model`` (after ``precompile.compile_kernels``)."""
    _marker(model).parent.mkdir(parents=True, exist_ok=True)
    _marker(model).touch()


if "NUMBA_CACHE_DIR" not in os.environ:
    numba.config.CACHE_DIR = _cache_dir()

kernel = njit(cache=True, fastmath=FASTMATH)
# a kernel inlined into its caller at numba's IR level: one that takes compiled functions as arguments
# (``integrator.newmark_steps``), so that they are resolved at compile time and no pointer to a Python object is left
# in the compiled code (such a pointer would make the caller uncacheable); and every layer of a model's step
# (assembly, Newmark configuration, block solve, ground contact) down to the small vector helpers, which stay plain
# kernels.  A function that calls others takes a reference to each of its array arguments on entry and drops it on
# return (numba prunes those references only in a function that calls no other), and numba does not let LLVM inline
# across kernels: as separate calls the default flexible vehicle's step is about 1.45 x slower (21.1 against 14.6
# us, 2026-12-17), but its first compile takes about 3 minutes instead of 1.
generic_kernel = njit(cache=True, fastmath=FASTMATH, inline="always")
