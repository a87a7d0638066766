"""One real-time process of the testbed, built from a scenario: ``python -m master|netem|slave``.

The roles' node shells take only their own settings (master/node.py, slave/node.py, netem/node.py);
this is where a scenario is split into them. The orchestrator (testbed/realtime.py) starts each
child as ``python -m <role> <run dir>/scenario.json --run-dir DIR --orchestrated``; a user runs one
on its own with ``teleop <role> SCENARIO`` (teleop/cmd_nodes.py) or ``python -m <role> SCENARIO``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from common.errors import ConfigError, TeleopError
from common.rt.node import Node, NodeRun
from common.schemes.setup import fields, report
from common.wire import MAX_UDP_PAYLOAD_B, WireLimits, state_B
from testbed.scenario import Scenario, check_drive, load_scenario

#: The fastest a human hand moves a device (m/s, device frame): a master velocity from a real
#: operator can exceed the valve's speed in the slave frame by the device's scale.
HAND_PEAK_M_PER_S = 5.0


def wire_limits(scn: Scenario) -> WireLimits:
    """What the run's wire may carry, from its plant and device (docs/realtime.md, "What a receiver
    accepts"): the stroke; the larger of the valve's no-load piston speed (the orifice equation at
    the full supply pressure and the rated input, over the piston area) and a hand's peak speed
    through the device's scale; the larger of the hydraulic force (supply minus tank pressure over
    the piston area) and the environment spring compressed over the whole stroke."""
    p = scn.plant
    dp = p.ps_Pa - p.pr_Pa
    valve_m_per_s = (p.cd * p.w_m2_per_m * p.kv_m_per_V * scn.control.u_max_V
                     * math.sqrt(2.0 * dp / p.rho_kg_per_m3) / p.area_m2)
    force_N = max(dp * p.area_m2, p.ks_N_per_m * max(0.0, p.stroke_m - p.contact_m))
    return WireLimits.from_maxima(p.stroke_m, max(valve_m_per_s, HAND_PEAK_M_PER_S * scn.master.scale), force_N,
                                  fields(scn.control, "m2s"), fields(scn.control, "s2m"),
                                  scn.control.wave.b_Ns_per_m, scn.duration_s,
                                  external_report(scn, "master"), external_report(scn, "slave"))


def external_report(scn: Scenario, role: str) -> tuple[tuple[str, str], ...]:
    """The report fields an outside ``role`` writes after its scheme's (none when ``role`` is the
    testbed's own)."""
    return report(scn.control, role) if scn.realtime.external == role else ()  # type: ignore[arg-type]


def check_packet_size(scn: Scenario) -> None:
    """The real-time testbed sends datagrams of exactly ``traffic.payload_B`` bytes: the 32-byte head,
    the scheme's fields (8 B each) and zero padding (common/wire.py): a smaller size cannot hold the
    state, a larger one is more than UDP carries. The twin and `teleop channel` only model the
    size, and take any."""
    size = scn.traffic.payload_B
    n = max(len(fields(scn.control, "m2s")), len(fields(scn.control, "s2m")))
    need = state_B(n)
    if size < need:
        raise ConfigError("traffic.payload_B", size, f"the real-time testbed's datagram carries {need} B of state "
                          f"(scheme {scn.control.scheme}: {n} fields after the 32-byte head), so it needs at least "
                          f"{need} (the twin and teleop channel model any size)")
    for role, d in (("master", "m2s"), ("slave", "s2m")):
        rep = external_report(scn, role)
        need = state_B(len(fields(scn.control, d)) + len(rep))  # type: ignore[arg-type]
        if rep and size < need:
            raise ConfigError("traffic.payload_B", size, f"the external {role} writes its report "
                              f"({', '.join(n for n, _k in rep)}) after scheme {scn.control.scheme}'s fields "
                              f"(docs/wire.md, \"Report fields\"), so its datagrams need at least {need}")
    if size > MAX_UDP_PAYLOAD_B:
        raise ConfigError("traffic.payload_B", size, f"more than one UDP datagram carries ({MAX_UDP_PAYLOAD_B} B)")


def check_send_policy(scn: Scenario) -> None:
    """The deadband codec's silent ticks (common/wire.py SILENT_TICK) are the testbed's own roles':
    an outside process sends every tick (docs/wire.md)."""
    if scn.control.send != "every_tick" and scn.realtime.external != "none":
        raise ConfigError("control.send", scn.control.send, f"an external {scn.realtime.external} sends every "
                          "tick; the deadband runs with the testbed's own master and slave")


def node_run(scn: Scenario, run_dir: Path, orchestrated: bool = False, segment: int = 0,
             sockets: tuple[int, ...] = ()) -> NodeRun:
    from netem.channel_sim import causal

    check_packet_size(scn)  # every process of the testbed, orchestrated or started on its own
    check_send_policy(scn)
    wait = scn.realtime.wait_budget_ms * 1e-3 if causal(scn.channel) else 0.0
    return NodeRun(scn.name, scn.seed, scn.duration_s, scn.traffic, scn.realtime, run_dir, orchestrated, segment,
                   wait, wire_limits(scn), silent_ticks=scn.control.send == "deadband", sockets=sockets)


def build_node(role: str, scn: Scenario, run_dir: Path, orchestrated: bool = False, segment: int = 0,
               sockets: tuple[int, ...] = (), hosts: Any = None) -> Node:
    run = node_run(scn, run_dir, orchestrated, segment, sockets)
    # Imported on demand: each process loads only its own role (the slave's numba kernels, ...).
    if role == "master":
        from master.node import MasterNode

        check_drive(scn)
        return MasterNode(run, scn.control, scn.master, scn.operator, scn.spring)
    if role == "slave":
        from slave.node import SlaveNode

        return SlaveNode(run, scn.control, scn.plant)
    if role == "netem":
        from netem.node import NetemNode

        return NetemNode(run, scn.channel, hosts)
    raise ValueError(f"no role {role!r}")


def run_node(role: str, scn: Scenario, run_dir: Path | None = None, orchestrated: bool = False,
             segment: int = 0, sockets: tuple[int, ...] = (), hosts: Any = None) -> int:
    run_dir = run_dir or Path("runs") / f"{role}-{time.strftime('%Y%m%d-%H%M%S')}"
    node = build_node(role, scn, run_dir, orchestrated, segment, sockets, hosts)  # refuses a mistake first
    run_dir.mkdir(parents=True, exist_ok=True)  # only then: a refused process leaves no empty run directory
    return node.run()


def add_node_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--run-dir", type=Path, default=None, metavar="DIR",
                   help="where to write traces (default runs/<role>-<time>)")
    p.add_argument("--orchestrated", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--segment", type=int, default=0, help=argparse.SUPPRESS)  # restarted within a run
    # the netem's two sockets, bound by the orchestrator and inherited (fd numbers, comma-separated)
    p.add_argument("--fds", type=_fds, default=(), help=argparse.SUPPRESS)


def netem_hosts(args: argparse.Namespace, scn: Scenario) -> Any:
    """The netem's addresses from ``--bind/--master-host/--slave-host`` (None: none given)."""
    given = (args.bind, args.master_host, args.slave_host)
    if all(v is None for v in given):
        return None
    from netem.hosts import NetemHosts

    return NetemHosts.parse(*given, default=scn.realtime.host)


def _fds(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(x) for x in text.split(",") if x)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected fd numbers, comma-separated") from None


def main(role: str, argv: Sequence[str] | None = None) -> int:
    """``python -m <role> SCENARIO [--set K=V] [--seed N] [--duration S] [--run-dir DIR]``."""
    p = argparse.ArgumentParser(prog=f"python -m {role}", description=f"the {role} process of the testbed")
    p.add_argument("scenario", help="scenario name, YAML file, or a run's scenario.json")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--duration", type=float, default=None, metavar="S")
    add_node_args(p)
    if role == "netem":
        from netem.hosts import add_netem_host_args

        add_netem_host_args(p)
    args = p.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        scn = load_scenario(args.scenario, args.overrides, args.seed, args.duration)
        hosts = netem_hosts(args, scn) if role == "netem" else None
        return run_node(role, scn, args.run_dir, args.orchestrated, args.segment, args.fds, hosts)
    except TeleopError as e:
        print(f"{role}: error: {e}", file=sys.stderr)
        return e.exit_code
