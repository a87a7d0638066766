"""``teleop channel`` (model ``dcf``) against NS2 2.35 on the same configuration, in the same run.

Each configuration is a netem.ns2 validation case (or the contention benchmark case
``bgsat10-ns2-2w-250-30m``: the two teleoperation flows at 250 Hz with ten saturated background
stations, which must also run at least as fast as real time) (a list of ``teleop channel`` options; 10 s of
traffic, seed 1). Three times per configuration, best of ``repeats``:

- NS2: the ``ns`` process on the generated script, start-up included (trace parsing not counted);
- the whole command: ``teleop channel <options> --json`` as a new process, start-up, imports and
  the kernel's load included -- what a user waits for;
- the model alone: the command's own ``run_s`` (the offers and the drain, the kernel loaded), run
  in this process through the command's function.

The command's ``load_s`` (model build + cache load) is reported beside it. Without ``ns`` the NS2
side is skipped with a message (``make validate-ns2`` installs it).
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

from bench.report import Row
from common.traffic import DRAIN_S

CASES = ("paper-2w-1k-25m", "paper-2w-5k-30m", "paper-1w-1k-50m", "bgsat10-ns2-2w-250-30m")
DURATION_S = 10.0


def _teleop() -> list[str]:
    """The ``teleop`` script a user types (beside this interpreter), else ``python -m teleop``
    (~30 ms slower: runpy)."""
    script = Path(sys.executable).with_name("teleop")
    return [str(script)] if script.exists() else [sys.executable, "-m", "teleop"]


def _whole_command(argv: list[str]) -> tuple[float, dict]:
    t0 = time.perf_counter()
    p = subprocess.run([*_teleop(), "channel", *argv, "--json"], capture_output=True, text=True, check=True)
    return time.perf_counter() - t0, json.loads(p.stdout)


def measure(repeats: int = 3, duration_s: float = DURATION_S) -> list[dict]:
    from netem.ns2 import compare
    from netem.ns2.runner import find_ns, run_ns2
    from teleop.cmd_ns2 import ChannelCommand

    cmd = ChannelCommand()
    compare.warm_up(cmd)
    have_ns = find_ns() is not None
    by_name = {c.name: c for c in (*compare.CASES, compare.BENCH_CONTENTION)}
    out = []
    for name in CASES:
        case = by_name[name]
        argv = case.argv(1, duration_s)
        setup = case.setup(cmd, 1, duration_s)
        ns_w, whole, load, model = [], [], [], []
        packets = 0
        kernel = None
        for _ in range(repeats):
            if have_ns:
                ns_w.append(run_ns2(setup).wall_s)
            w, s = _whole_command(argv)
            whole.append(w)
            load.append(s["load_s"])
            kernel = s.get("kernel")
            r = compare.run_command(case, cmd, 1, duration_s)
            model.append(r.run_s)
            packets = sum(d.sent for d in r.dirs.values())
        out.append({"case": name, "command": case.command, "packets": packets,
                    "ns2_s": min(ns_w) if ns_w else None, "command_s": min(whole), "load_s": min(load),
                    "model_s": min(model), "kernel": kernel})
    return out


def rows(repeats: int = 3) -> list[Row]:
    res = measure(repeats)
    out = []
    for r in res:
        base = r["ns2_s"] or 0.0
        bname = "NS2 2.35 `ns`, same run" if r["ns2_s"] else "NS2 not installed"
        out.append(Row(f"teleop channel {r['case']}, {DURATION_S:g} s: whole command (start-up incl.)",
                       r["command_s"], "s", bname, base, target=f"<= {2 * base:.3g}" if base else ""))
        out.append(Row(f"teleop channel {r['case']}, {DURATION_S:g} s: the model alone (run_s)", r["model_s"], "s",
                       bname, base, target=f"<= {base:.3g}" if base else ""))
        if r["case"].startswith("bgsat10"):  # issue 30: ten saturated background stations in real time
            out.append(Row(f"teleop channel {r['case']}: the model alone against real time", r["model_s"], "s",
                           "the simulated span", DURATION_S + DRAIN_S, target=f"<= {DURATION_S + DRAIN_S:g}"))
    return out


def main() -> int:
    from netem.ns2.runner import find_ns

    if find_ns() is None:
        print("ns (NS2 2.35) not found: NS2 side skipped (`make validate-ns2` installs it)", file=sys.stderr)
    res = measure()
    print(f"{'case (10 s of traffic, seed 1, best of 3)':28s} {'packets':>8s} {'ns s':>7s} {'command s':>10s} "
          f"{'cmd/ns':>7s} {'load_s':>7s} {'model s':>8s} {'model/ns':>9s}")
    for r in res:
        ns = r["ns2_s"]
        f = (lambda x: f"{x:7.2f}") if ns else (lambda x: f"{'-':>7s}")
        print(f"{r['case']:28s} {r['packets']:8d} {ns or float('nan'):7.3f} {r['command_s']:10.3f} "
              f"{f(r['command_s'] / ns if ns else 0)} {r['load_s']:7.3f} {r['model_s']:8.3f} "
              f"{f(r['model_s'] / ns if ns else 0):>9s}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
