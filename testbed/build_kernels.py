"""Build every numba kernel ahead of time: ``python -m testbed.build_kernels``.

``make`` runs this after installing and whenever a kernel's source changes (common/aot.py says
why): the ``dcf`` channel's event loop (netem/models/dcf_core.py), the real-time shells' hot paths
(common/rt/kernels.py: the netem's relay of planned fates, the master's and the slave's receive
and send), the hydraulic plant (slave/plant.py), the cores (slave/core.py, master/core.py) and their
real-time ticks (slave/serve.py, master/serve.py). Without numba's AOT compiler or a C compiler
it says so in one line and exits 0: the JIT then runs, slower to start and otherwise the same. Any
other failure is a bug and exits non-zero, so that ``make`` stops on it.
"""

from __future__ import annotations

import importlib
import multiprocessing
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed

from common.aot import FORCE_JIT_ENV, build, missing_tool

# each defines KERNELS. A build compiles from source everything its module calls (common/aot.py
# ``depends``), so the builds are independent of one another and run side by side.
KERNEL_MODULES = ("netem.models.dcf_core", "common.rt.kernels", "slave.plant", "common.schemes.fill",
                  "common.schemes.pf", "common.schemes.pp", "common.schemes.wave", "common.schemes.tdpa",
                  "common.schemes.fourch", "common.schemes.codec", "common.schemes.laws", "slave.core",
                  "slave.serve", "master.core", "master.serve", "master.strokes", "testbed.twin_loop")
# the longest builds first (seconds on a 2-vCPU VM: plant ~50, dcf ~35, rt ~20, the others 4-10),
# so that the short ones fill in beside them
LONGEST_FIRST = ("slave.plant", "netem.models.dcf_core", "common.rt.kernels")
#: at most this many builds at once: each is one numba compiler (one core, a few hundred MB)
MAX_WORKERS = 4


def build_one(name: str) -> tuple[str, float]:
    """Import kernel module ``name`` with the JIT and build its extension: (extension, seconds)."""
    t0 = time.perf_counter()
    # before the kernel module is imported (in this worker): the build compiles numba's njit
    # functions, not the as-written ones an existing build would leave (common.aot.Kernels.njit)
    os.environ[FORCE_JIT_ENV] = "jit"
    mod = importlib.import_module(name)
    k = mod.KERNELS
    build(k, {f: getattr(mod, f) for f in k.exports})
    return k.extension, time.perf_counter() - t0


def _workers() -> int:
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(MAX_WORKERS, cores))


def main() -> int:
    missing = missing_tool()
    if missing:
        print(f"kernels: no ahead-of-time build ({missing}); the JIT will run", file=sys.stderr)
        return 0
    order = [*LONGEST_FIRST, *(m for m in KERNEL_MODULES if m not in LONGEST_FIRST)]
    t0 = time.perf_counter()
    # spawned, not forked: each worker imports numba and the kernel modules itself; a failed build
    # raises here and exits non-zero, so that make stops on it
    with ProcessPoolExecutor(_workers(), mp_context=multiprocessing.get_context("spawn")) as pool:
        for fut in as_completed([pool.submit(build_one, name) for name in order]):
            ext, took_s = fut.result()
            print(f"kernels: {ext} built ahead of time in {took_s:.1f} s", file=sys.stderr)
    print(f"kernels: {len(order)} built in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
