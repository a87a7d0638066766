"""Build the ``dcf`` kernel ahead of time: ``python -m netem.models.dcf_build [--out DIR]``.

``make`` runs this once after installing (netem/models/dcf_kernel.py says why). It exports
``dcf_core.run`` with the argument types `DcfState.run` passes, and the source digest that
`dcf_kernel` checks before using the build. Without numba's AOT compiler or a C compiler it says so
in one line and exits 0: the JIT then runs, slower to start and otherwise the same. Any other
failure is a bug and exits non-zero, so that ``make`` stops on it.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

# Before dcf_kernel is imported: the build compiles the njit functions, so they must be numba's,
# not the as-written ones an existing build would leave (dcf_kernel.jit_decorator).
os.environ["TELEOP_DCF_KERNEL"] = "jit"

from netem.models import dcf_kernel  # noqa: E402

# F, I, in_t, in_i as DcfState allocates them (C-contiguous); the status code back
RUN_SIGNATURE = "i8(f8, f8, i8, f8[::1], i8[::1], f8[::1], i8[:, ::1])"


def build(out_dir: Path) -> Path:
    if dcf_kernel.AOT is not None:
        raise RuntimeError("dcf_core was imported with the ahead-of-time build in use; run this module alone")
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # numba.pycc announces its own future deprecation
        from numba.pycc import CC
    from netem.models import dcf_core

    digest = dcf_kernel.source_digest()
    cc = CC(dcf_kernel.MODULE)
    tmp = Path(tempfile.mkdtemp(prefix=".dcf-build-", dir=out_dir))
    cc.output_dir = str(tmp)
    cc.target_cpu = "host"  # what the JIT compiles for, so both builds do the same arithmetic
    cc.export("run", RUN_SIGNATURE)(dcf_core.run.py_func)

    def source_digest() -> int:
        return digest  # a closure constant: numba freezes it into the module

    cc.export("source_digest", "i8()")(source_digest)
    try:
        cc.compile()
        for built in tmp.iterdir():  # renamed into place: a process using the old build keeps its file
            os.replace(built, out_dir / built.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out_dir


def _missing_tool() -> str | None:
    """What the build needs and this machine lacks (None: nothing)."""
    import warnings

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import numba.pycc  # noqa: F401
    except ImportError:
        return "this numba has no numba.pycc"
    if not any(shutil.which(c) for c in (os.environ.get("CC", "cc"), "cc", "gcc")):
        return "no C compiler (cc, gcc)"
    return None


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m netem.models.dcf_build", description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=dcf_kernel.SOURCE.parent, help="where the extension goes")
    args = p.parse_args(argv)
    t0 = time.perf_counter()
    missing = _missing_tool()
    if missing:  # the JIT still works: slower to start, the same fates
        print(f"dcf kernel: no ahead-of-time build ({missing}); the JIT will run", file=sys.stderr)
        return 0
    build(args.out)  # anything else is a bug, and make stops on it
    print(f"dcf kernel: built ahead of time in {time.perf_counter() - t0:.1f} s ({args.out})", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
