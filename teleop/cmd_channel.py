"""``teleop channel SCENARIO``: the scenario's channel alone, with its traffic, in virtual time.

Prints per sending direction: packets offered, delivered, lost by cause, still in flight at the
stop, mean loss, delay percentiles and, where the model has a radio, Eq. 5's analytic per-frame
loss for comparison. The offers are the twin's (``traffic.directions``, ``traffic.slave_phase``);
the channel runs ``--drain`` seconds past the traffic and stops (netem/channel_sim.py).
``--trace`` writes every packet's fate (.npz, netem/trace.py), ``--pcap`` the emulated link (every
attempt and drop, in the wire format behind a pseudo-header; tools/teleop.lua dissects it). A
saturation warning goes to stderr before the run. JSON keys: docs/channel.md.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from teleop.cli import (
    add_json_arg,
    add_scenario_args,
    output_file,
    positive_float,
    print_json,
    scenario_from_args,
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "channel", help="run only the channel with the scenario's traffic (virtual time)"
    )
    add_scenario_args(p)
    p.add_argument(
        "--rate-hz",
        type=positive_float,
        default=None,
        metavar="R",
        help="packets/s each way (default: the scenario's traffic.rate_hz)",
    )
    p.add_argument(
        "--drain",
        type=non_negative_float,
        default=None,
        metavar="S",
        help="virtual seconds the channel runs after the traffic ends; what is queued then is "
        "reported in flight (default 0.25, the real-time netem's; 0 with --ns2-stop)",
    )
    p.add_argument(
        "--ns2-stop",
        action="store_true",
        help="NS2's semantics: stop at the end time (plus --drain if given) and count what is "
        "still queued or on the air as lost",
    )
    add_json_arg(p)
    p.add_argument(
        "--trace",
        type=output_file,
        default=None,
        metavar="FILE",
        help="write every packet's fate to FILE (.npz; read with netem.trace.read_trace)",
    )
    p.add_argument(
        "--pcap",
        type=output_file,
        default=None,
        metavar="FILE",
        help="write the emulated link to FILE: every transmission attempt and drop, in the wire format "
        "behind a pseudo-header (attempt, received power, fate); Wireshark: tools/teleop.lua",
    )
    p.set_defaults(func=run)


def non_negative_float(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not x >= 0 or x == float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r} must be a number >= 0")
    return x


def run(args: argparse.Namespace) -> int:
    summary, _res = channel_summary(args)
    if args.json:
        print_json(summary)
    else:
        print_human(summary)
    return 0


def channel_summary(args: argparse.Namespace, quiet: bool = False) -> tuple[dict, Any]:
    """What ``teleop channel`` computes for parsed ``args`` (``parse`` builds them from a list):
    the JSON summary and the run (netem.channel_sim.ChannelRun). ``make validate-ns2`` calls this
    for each case, so the validation runs the command users run."""
    from common.errors import ConfigError
    from common.schema import to_plain
    from netem.channel_sim import run_channel, saturation_warning, summarise

    scn = scenario(args)
    rate = scn.traffic.rate_hz
    warning = saturation_warning(scn.channel, rate, len(scn.traffic.sending))
    if warning and not quiet:
        print(f"teleop channel: warning: {warning}", file=sys.stderr)
    res = run_channel(scn.channel, scn.traffic, scn.seed, scn.duration_s, name=scn.name,
                      drain_s=args.drain, ns2_stop=args.ns2_stop)
    fates = res.fates
    if (args.trace or args.pcap) and fates is None:
        raise ConfigError(
            "channel.model", scn.channel.model, "this model keeps no fate log (no --trace/--pcap)"
        )
    summary = summarise(res, warning)
    if args.trace is not None and fates is not None:
        from netem.trace import write_trace

        write_trace(
            args.trace,
            fates,
            {
                "scenario": scn.name,
                "model": scn.channel.model,
                "seed": res.seed,
                "duration_s": res.duration_s,
                "rate_hz": rate,
                "payload_B": res.payload_B,
                "channel": to_plain(scn.channel),
            },
        )
        summary["trace"] = str(args.trace)
    if args.pcap is not None and fates is not None:
        from netem.trace import write_pcap

        summary["pcap_frames"] = write_pcap(args.pcap, fates, res.payload_B)
        summary["pcap"] = str(args.pcap)
    return summary, res


# The part of a scenario the channel alone reads: any other --set would be read by nothing.
CHANNEL_READS = ("channel.", "traffic.", "name", "seed", "duration_s")


def scenario(args: argparse.Namespace):  # -> testbed.scenario.Scenario
    """The resolved scenario the command runs (``--rate-hz`` is ``--set traffic.rate_hz``)."""
    from testbed.scenario import check_overrides_read

    check_overrides_read(args.overrides, CHANNEL_READS)
    over = list(args.overrides)
    if args.rate_hz is not None:
        over.append(f"traffic.rate_hz={args.rate_hz!r}")
    return scenario_from_args(argparse.Namespace(**{**vars(args), "overrides": over}))


def parse(argv: list[str]) -> argparse.Namespace:
    """``teleop channel`` options (without the word ``channel``) as the command parses them."""
    from teleop.cli import OneLineParser

    parser = OneLineParser(prog="teleop")
    sub = parser.add_subparsers(dest="command", parser_class=OneLineParser)
    register(sub)
    return parser.parse_args(["channel", *argv])


def _ms(x: float | None) -> str:
    return "-" if x is None else f"{x:.3f}"


def _background_table(groups: list[dict]):
    """One row per background station group (``channel.stations``): what the kernel counted."""
    from rich.table import Table

    tab = Table(title="background stations (same collision domain; no hidden terminals)")
    for col in ("group", "stations", "traffic", "to", "offered", "delivered", "lost: queue", "lost: retries",
                "throughput (Mbit/s)", "delay p50 (ms)", "delay mean (ms)"):
        tab.add_column(col, justify="right")
    for i, g in enumerate(groups):
        tab.add_row(str(i), str(g["stations"]), g["traffic"], g["to"], str(g["offered"]), str(g["delivered"]),
                    str(g["lost"]["queue"]), str(g["lost"]["retries"]), f"{g['throughput_bps'] / 1e6:.3f}",
                    _ms(g["median_delay_s"] * 1e3), _ms(g["mean_delay_s"] * 1e3))
    return tab


def print_human(s: dict) -> None:
    from rich.table import Table

    from teleop.cli import console

    c = console()
    way = {"both": "each way", "m2s": "master -> slave only", "s2m": "slave -> master only"}
    tab = Table(
        title=f"{s['scenario']}: channel {s['model']}, {s['duration_s']:g} s at {s['rate_hz']:g} "
        f"packets/s {way[s['traffic']['directions']]}, seed {s['seed']}"
    )
    tab.add_column("")
    dirs = s["directions"]
    for name in dirs:
        tab.add_column(name, justify="right")
    causes = sorted({k for d in dirs.values() for k in d["lost"]})
    rows: list[tuple[str, list[str]]] = [
        ("offered", [str(d["offered"]) for d in dirs.values()]),
        ("delivered", [str(d["delivered"]) for d in dirs.values()]),
        *((f"lost: {k}", [str(d["lost"].get(k, 0)) for d in dirs.values()]) for k in causes),
        (f"in flight at {s['stop']['t_stop_s']:g} s", [str(d["in_flight"]) for d in dirs.values()]),
        ("mean loss", [f"{d['loss'] * 100:.3f} %" for d in dirs.values()]),
        *(
            (f"delay {q} (ms)", [_ms(d["delay_ms"][q]) for d in dirs.values()])
            for q in ("p50", "p90", "p99")
        ),
    ]
    if any("queue_peak" in d for d in dirs.values()):
        rows.append(("queue peak (frames)", [str(d.get("queue_peak", "-")) for d in dirs.values()]))
    if any(d.get("attempts_mean") is not None for d in dirs.values()):
        rows.append(
            (
                "attempts / packet",
                [
                    f"{d['attempts_mean']:.3f}" if d.get("attempts_mean") is not None else "-"
                    for d in dirs.values()
                ],
            )
        )
    labels = {
        "eq5_frame_loss": "Eq. 5 per-frame loss",
        "eq5_after_retries": "Eq. 5 ^ retry limit",
        "ge_stationary_loss": "GE stationary loss",
        "ge_mean_burst": "GE mean burst (pkts)",
        "configured_loss": "configured loss (mean)",
    }
    keys = [k for k in labels if any(k in d["analytic"] for d in dirs.values())]
    for k in keys:
        fmt = (lambda v: f"{v:.3f}") if k == "ge_mean_burst" else (lambda v: f"{v * 100:.3f} %")
        rows.append(
            (
                labels[k],
                [fmt(d["analytic"][k]) if k in d["analytic"] else "-" for d in dirs.values()],
            )
        )
    for label, vals in rows:
        tab.add_row(label, *vals)
    c.print(tab)
    if s.get("background"):
        c.print(_background_table(s["background"]))
    pps = s.get("packets_per_wall_s")
    load = s["load"]
    c.print(
        f"medium: one exchange {load['service_us']:.0f} us, "
        f"{load['per_station'] * 100:.0f} % per direction, "
        f"{load['shared'] * 100:.0f} % shared   ({s['load_s']:.2f} s load + {s['run_s']:.2f} s run"
        + (f", {pps:,.0f} packets/s)" if pps else ")")
    )
    for key in ("trace", "pcap"):
        if key in s:
            c.print(f"wrote {s[key]}")
