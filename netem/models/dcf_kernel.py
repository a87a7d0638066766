"""Which build of the ``dcf`` kernel runs: the ahead-of-time one when it was built from this very
source, else numba's JIT.

Why two builds of one source: ``teleop channel`` is a command users time against ``ns``, and
``import numba`` plus loading its cache costs ~0.45 s before the first packet (NS2 starts in
0.06 s). numba's AOT compiler (``numba.pycc``) turns the same ``dcf_core`` functions into a plain
extension module that imports without numba. ``make`` builds it (``python -m
netem.models.dcf_build``); a wheel install, or a ``dcf_core.py`` edited since the build, falls back
to the JIT, which gives the same fates (tests/test_dcf_kernel.py) and only starts slower.

The check is a digest of ``dcf_core.py``'s bytes baked into the module at build time: a stale
build is never run. ``TELEOP_DCF_KERNEL=jit`` forces the JIT (the builder and that test use it).
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

SOURCE = Path(__file__).with_name("dcf_core.py")
MODULE = "_dcf_aot"  # the extension's name, beside this file
FORCE_JIT_ENV = "TELEOP_DCF_KERNEL"


def source_digest() -> int:
    """The first 60 bits of the kernel source's SHA-256 (an int64 the extension can return)."""
    return int(hashlib.sha256(SOURCE.read_bytes()).hexdigest()[:15], 16)


def _load_aot() -> ModuleType | None:
    if os.environ.get(FORCE_JIT_ENV) == "jit":
        return None
    try:
        from netem.models import _dcf_aot  # type: ignore[attr-defined]
    except ImportError:
        return None
    return _dcf_aot if _dcf_aot.source_digest() == source_digest() else None


AOT = _load_aot()
KIND = "aot" if AOT is not None else "jit"


def _as_written(*args: Any, **_options: Any) -> Any:
    """``@njit`` / ``@njit(...)`` that leaves the function as written (the AOT build runs instead)."""
    if len(args) == 1 and callable(args[0]):
        return args[0]
    return lambda fn: fn


def jit_decorator() -> Callable[..., Any]:
    """numba's ``njit`` when the JIT runs; when the AOT build runs, numba is never imported."""
    if AOT is not None:
        return _as_written
    from numba import njit

    return njit
