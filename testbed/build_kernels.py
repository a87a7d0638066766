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
import os
import sys
import time

# Before any kernel module is imported: the build compiles numba's njit functions, not the
# as-written ones an existing build would leave (common.aot.Kernels.njit).
os.environ["TELEOP_KERNELS"] = "jit"

from common.aot import build, missing_tool  # noqa: E402

# each defines KERNELS; a module after the ones it calls (common/aot.py ``depends``)
KERNEL_MODULES = ("netem.models.dcf_core", "common.rt.kernels", "slave.plant", "common.schemes.fill",
                  "common.schemes.pf", "common.schemes.pp", "common.schemes.wave", "common.schemes.tdpa",
                  "common.schemes.fourch", "common.schemes.codec", "common.schemes.laws", "slave.core",
                  "slave.serve", "master.core", "master.serve", "master.strokes", "testbed.twin_loop")


def main() -> int:
    missing = missing_tool()
    if missing:
        print(f"kernels: no ahead-of-time build ({missing}); the JIT will run", file=sys.stderr)
        return 0
    for name in KERNEL_MODULES:
        t0 = time.perf_counter()
        mod = importlib.import_module(name)
        k = mod.KERNELS
        build(k, {f: getattr(mod, f) for f in k.exports})
        print(f"kernels: {k.extension} built ahead of time in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
