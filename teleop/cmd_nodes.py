"""``teleop master|netem|slave SCENARIO``: one real-time process on its own (also ``python -m master``).

Each takes the scenario's ``realtime`` addresses and ports, overridable like any setting
(``--set realtime.slave_port=47204``), and writes its traces into ``--run-dir``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from teleop.cli import add_scenario_args, scenario_from_args

ROLES = ("master", "netem", "slave")


def add_node_args(p: argparse.ArgumentParser) -> None:
    add_scenario_args(p)
    p.add_argument("--run-dir", type=Path, default=None, metavar="DIR",
                   help="where to write traces (default runs/<role>-<time>)")
    p.add_argument("--orchestrated", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--segment", type=int, default=0, help=argparse.SUPPRESS)  # restarted within a run


def register(sub: argparse._SubParsersAction) -> None:
    for role in ROLES:
        p = sub.add_parser(role, help=f"run the {role} process alone (real time, UDP)")
        add_node_args(p)
        p.set_defaults(func=lambda args, role=role: run_node(role, args))


def make_node(role: str, scn, seed: int, run_dir: Path, orchestrated: bool, duration_s: float | None,
              segment: int = 0):
    # Imported on demand: each process loads only its own role (the slave's numba kernels, ...).
    if role == "master":
        from master.node import MasterNode

        return MasterNode(scn, seed, run_dir, orchestrated=orchestrated, duration_s=duration_s, segment=segment)
    if role == "slave":
        from slave.node import SlaveNode

        return SlaveNode(scn, seed, run_dir, orchestrated=orchestrated, duration_s=duration_s, segment=segment)
    from netem.node import NetemNode

    return NetemNode(scn, seed, run_dir, orchestrated=orchestrated, duration_s=duration_s, segment=segment)


def run_node(role: str, args: argparse.Namespace) -> int:
    scn = scenario_from_args(args)
    run_dir = args.run_dir or Path("runs") / f"{role}-{time.strftime('%Y%m%d-%H%M%S')}"
    run_dir.mkdir(parents=True, exist_ok=True)
    node = make_node(role, scn, scn.seed, run_dir, args.orchestrated, None, args.segment)
    return node.run()


def node_main(role: str, argv: list[str] | None = None) -> int:
    """``python -m <role>``: the same as ``teleop <role>``."""
    from teleop.cli import main

    return main([role, *(sys.argv[1:] if argv is None else argv)])
