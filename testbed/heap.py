"""Keep the memory a trial frees for the next trial, instead of handing it back to the kernel.

A 10 s trial at 1 kHz writes ~1 MB of trace rows and folds them through index and energy
temporaries of 80 kB each, then frees them. glibc's malloc returns such blocks to the kernel
(``munmap`` above its mmap threshold, ``brk`` trimming at the top of the heap), so the next trial
gets fresh pages, and every fresh page is a fault: ~800 per trial, ~2 ms of a ~19 ms trial on a
2-vCPU VM (perf stat; bench/bench_twin.py). A study runs thousands of trials in one process, so
the twin asks malloc once to keep what it frees (``mallopt``, the knobs behind glibc's
``MALLOC_TRIM_THRESHOLD_`` / ``MALLOC_MMAP_THRESHOLD_``). The cost is that a process keeps its
peak heap (a trial's few MB) until it exits; the arithmetic is untouched.

Elsewhere (macOS, musl) there is nothing to ask: the faults cost time, never results.
"""

from __future__ import annotations

import ctypes
import ctypes.util

# glibc's malloc.h
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3

#: free memory at the top of the heap is returned to the kernel only beyond this
TRIM_THRESHOLD_B = 256 << 20
#: blocks below this come from the heap, not from their own mmap (glibc's largest allowed value
#: on 64-bit: a trial's arrays are far below it)
MMAP_THRESHOLD_B = 32 << 20

_agreed: bool | None = None  # asked yet, and what malloc answered


def keep_freed_memory() -> bool:
    """Ask malloc, once per process, to keep freed memory; whether it agreed."""
    global _agreed
    if _agreed is None:
        _agreed = _ask()
    return _agreed


def _ask() -> bool:
    try:
        mallopt = ctypes.CDLL(ctypes.util.find_library("c")).mallopt
    except (OSError, AttributeError, TypeError):
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    ok_trim = mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD_B) == 1
    ok_mmap = mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_B) == 1
    return ok_trim and ok_mmap
