"""``teleop run SCENARIO``: the real-time testbed (testbed/realtime.py) with a live dashboard and,
with ``--foxglove``, a live view in Foxglove (teleop/live.py, docs/live.md)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from common.errors import ConfigError, RunFailedError
from teleop.cli import (
    add_json_arg,
    add_out_dir,
    add_scenario_args,
    console,
    positive_float,
    print_json,
    scenario_from_args,
)

# teleop/live.py's DEFAULT_HOST and DEFAULT_PORT, spelt here: the CLI imports a command's modules only
# when it runs (teleop/live.py loads testbed.summary, ~0.2 s)
FOXGLOVE_DEFAULT = "127.0.0.1:8765"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run the real-time testbed: three UDP processes in wall-clock time")
    add_scenario_args(p, scenario_default="S3")
    add_json_arg(p)
    add_out_dir(p, "run directory, new or empty (default: a new runs/<scenario>-<time>)")
    p.add_argument("--quiet", action="store_true", help="no dashboard or log, only the result")
    p.add_argument("--external", choices=("master", "slave"), default=None, metavar="ROLE",
                   help="master or slave: do not start that role; wait for an outside process that speaks "
                        "the wire protocol (docs/wire.md) to say HELLO on tcp realtime.external_port")
    g = p.add_argument_group("live view in Foxglove (docs/live.md; pip install 'teleop-emulator[live]')")
    g.add_argument("--foxglove", nargs="?", const=FOXGLOVE_DEFAULT, default=None,
                   metavar="HOST:PORT",
                   help=f"serve the run on a Foxglove WebSocket (default {FOXGLOVE_DEFAULT}; "
                        "open ws://HOST:PORT in Foxglove, layout tools/foxglove-live-layout.json)")
    g.add_argument("--foxglove-remote", action="store_true",
                   help="allow a HOST that is not loopback: anyone who reaches it sees the run (no authentication)")
    add_replay_args(p)
    p.set_defaults(func=run)


def add_replay_args(p: argparse.ArgumentParser) -> None:
    """``--replay FILE`` and its options (teleop run and teleop sim; docs/replay.md)."""
    g = p.add_argument_group("replay a recorded operator trajectory (docs/replay.md)")
    g.add_argument("--replay", type=Path, default=None, metavar="FILE",
                   help="operator.csv (or a run directory, or any CSV with t_s and xm_m) to replay")
    g.add_argument("--replay-mode", choices=("stimulus", "operator"), default="stimulus",
                   help="stimulus: x_m is the recording (rigid hand); operator: the recording is the "
                        "intention of the Eq. 2 hand, so the force fed back changes the motion (default stimulus)")
    g.add_argument("--replay-rate", type=positive_float, default=1.0, metavar="R",
                   help="recorded seconds per run second (default 1)")
    g.add_argument("--replay-start", type=float, default=0.0, metavar="S",
                   help="start this many seconds into the recording (default 0)")
    g.add_argument("--replay-loop", action="store_true", help="loop the recording instead of holding its end")


def replay_args_overrides(args: argparse.Namespace) -> list[str]:
    if getattr(args, "replay", None) is None:
        return []
    from master.recording import replay_overrides

    if args.replay_start < 0:
        raise ConfigError("--replay-start", args.replay_start, "must be >= 0")
    return replay_overrides(args.replay, args.replay_mode, args.replay_rate, args.replay_loop, args.replay_start)


def run(args: argparse.Namespace) -> int:
    from teleop.live import combine
    from testbed.realtime import run_testbed

    args.overrides = [*args.overrides, *replay_args_overrides(args)]
    if args.external is not None:
        args.overrides.append(f"realtime.external={args.external}")
    scn = scenario_from_args(args)
    fox = _foxglove(args, scn)  # before the dashboard: a refused address is one line, nothing started
    dash = None
    if not args.quiet and not args.json and sys.stdout.isatty():
        from teleop.dashboard import Dashboard

        dash = Dashboard(scn.duration_s, scn.indices.thresholds, scn.control.H)
    failed: RunFailedError | None = None
    summary: dict[str, Any] | None = None
    try:
        if dash is not None:
            dash.start()
        plain = _plain_log(scn.duration_s) if fox is not None and dash is None and not (args.quiet or args.json) \
            else None  # the orchestrator logs its plain status lines only when nothing else is shown
        show = combine(dash.update if dash else None, fox.update if fox else None, plain)
        try:
            summary = run_testbed(scn, args.out, quiet=args.quiet or args.json, show=show)
        except RunFailedError as e:  # a failed run wrote its summary too: what it recorded is shown below
            failed, summary = e, e.summary
        if fox is not None and summary is not None and failed is None:
            fox.final(summary)
    finally:
        if dash is not None:
            dash.stop()
        if fox is not None:
            fox.stop()
    if summary is not None:  # after the dashboard has gone: the table stays on the screen
        show_summary(summary, args.json)
    if failed is not None:
        raise failed  # the one line, exit 1, under the table
    return int(summary.get("exit_code") or 0) if summary is not None else 0  # 128 + the signal's number


def show_summary(summary: dict[str, Any], as_json: bool) -> None:
    """The run's summary on stdout, as JSON or as the human's table (not wrapped off a terminal)."""
    if as_json:
        print_json(summary)
        return
    from testbed.summary import print_summary

    print_summary(summary, console())
    _print_bridge(summary.get("bridge"))
    _print_external(summary.get("external"))


def _foxglove(args: argparse.Namespace, scn):
    if args.foxglove is None:
        return None
    from teleop.live import FoxglovePublisher, is_loopback, parse_endpoint

    host, port = parse_endpoint(args.foxglove)
    if not is_loopback(host) and not args.foxglove_remote:
        raise ConfigError("--foxglove", args.foxglove,
                          "not a loopback address: add --foxglove-remote to serve the run beyond this machine")
    fox = FoxglovePublisher(host, port, scn.duration_s, scn.control.H, scn.indices.thresholds,
                            name=f"teleop run {scn.name}")
    if not (args.quiet or args.json):
        print(f"foxglove: ws://{host}:{fox.port} (Foxglove: Open connection -> Foxglove WebSocket)",
              file=sys.stderr, flush=True)
    return fox


def _plain_log(duration_s: float):
    """The orchestrator's one-line status on stderr, once a second (off a terminal, with --foxglove)."""
    import time

    from testbed.realtime import _plain_status

    last = [0.0]

    def show(stats: dict[str, dict[str, Any]]) -> None:
        if len(stats) == 3 and time.monotonic() - last[0] > 1.0:
            last[0] = time.monotonic()
            print(_plain_status(stats, duration_s), file=sys.stderr, flush=True)

    return show


def _print_bridge(b: dict[str, Any] | None) -> None:
    if not b:
        return
    c = b.get("counters", {})
    refused = ", ".join(f"{k} {v}" for k, v in b.get("refused", {}).items()) or "none"
    print(f"bridge: device {b.get('peer') or 'never seen'}  states accepted {c.get('accepted', 0)}  "
          f"force commands {c.get('replies', 0)}  out of order {c.get('out_of_order', 0)}  stale {c.get('stale', 0)}  "
          f"watchdog trips {b.get('watchdog_trips', 0)}  refused: {refused}")


def _print_external(e: dict[str, Any] | None) -> None:
    if not e:
        return
    missing = e.get("missing_seqs")
    print(f"external {e['role']}: {e.get('hello', 'never said HELLO')} from {e.get('peer', '-')}  "
          f"datagrams seen by the netem {e.get('datagrams', 0)}"
          + (f"  seqs missing {missing}" if missing else "")
          + f"  (its records: netem_in_{'s2m' if e['role'] == 'slave' else 'm2s'}.csv)")
