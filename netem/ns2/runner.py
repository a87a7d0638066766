"""Run NS2 2.35 (``ns``) on a generated script and time it."""

from __future__ import annotations

import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from common.errors import TeleopError
from netem.ns2.script import Ns2Setup, tcl_script
from netem.ns2.trace import FlowTrace, parse_trace


class Ns2NotFoundError(TeleopError):
    """``ns`` is not on PATH (``make validate-ns2`` installs the Debian package ``ns2``)."""


class Ns2FailedError(TeleopError):
    """``ns`` exited with an error."""


def find_ns() -> str | None:
    return shutil.which("ns")


@dataclass
class Ns2Run:
    setup: Ns2Setup
    wall_s: float  # wall time of the ``ns`` process alone (trace parsing not included)
    flows: dict[str, FlowTrace]


def run_ns2(setup: Ns2Setup, workdir: str | Path | None = None, keep: bool = False) -> Ns2Run:
    ns = find_ns()
    if ns is None:
        raise Ns2NotFoundError("ns (NS2 2.35) not found on PATH; `make validate-ns2` installs it (apt-get install ns2)")
    tmp = None
    if workdir is None:
        tmp = tempfile.TemporaryDirectory(prefix="ns2-")
        workdir = tmp.name
    wd = Path(workdir)
    wd.mkdir(parents=True, exist_ok=True)
    trace = wd / "out.tr"
    script = wd / "run.tcl"
    script.write_text(tcl_script(setup, str(trace)))
    try:
        t0 = time.perf_counter()
        proc = subprocess.run([ns, str(script)], cwd=wd, capture_output=True, text=True, check=False)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
            raise Ns2FailedError(f"ns exited with {proc.returncode}: {' | '.join(tail)}")
        flows = parse_trace(str(trace))
    finally:
        if tmp is not None and not keep:
            tmp.cleanup()
    return Ns2Run(setup, wall, flows)
