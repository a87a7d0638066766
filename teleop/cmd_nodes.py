"""``teleop master|netem|slave SCENARIO``: one real-time process on its own (also ``python -m master``).

Each takes the scenario's ``realtime`` addresses and ports, overridable like any setting
(``--set realtime.slave_port=47204``), and writes its traces into ``--run-dir``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from common.roles import ROLES
from teleop.cli import add_scenario_args, scenario_from_args


def register(sub: argparse._SubParsersAction) -> None:
    for role in ROLES:
        p = sub.add_parser(role, help=f"run the {role} process alone (real time, UDP)")
        add_scenario_args(p)
        p.add_argument("--run-dir", type=Path, default=None, metavar="DIR",
                       help="where to write traces (default runs/<role>-<time>)")
        if role == "netem":
            from netem.hosts import add_netem_host_args

            add_netem_host_args(p)
        p.set_defaults(orchestrated=False, segment=0)  # only the orchestrator's children (testbed/nodes.py)
        p.set_defaults(func=lambda args, role=role: run(role, args))


def run(role: str, args: argparse.Namespace) -> int:
    from testbed.nodes import netem_hosts, run_node

    scn = scenario_from_args(args)
    hosts = netem_hosts(args, scn) if role == "netem" else None
    return run_node(role, scn, args.run_dir, args.orchestrated, args.segment, hosts=hosts)
