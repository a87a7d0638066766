"""``teleop sim SCENARIO``: one trial in virtual time; the six indices, the region, the losses."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from teleop.cli import add_json_arg, add_out_dir, add_scenario_args, print_json, scenario_from_args


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sim", help="run one trial in virtual time (faster than real time)")
    add_scenario_args(p, scenario_default="S3")
    add_json_arg(p)
    add_out_dir(p, "also write trace.csv, operator.csv, scenario.json, summary.json and plot.png into DIR "
                "(new or empty)")
    p.add_argument("--trials", type=int, default=1, metavar="N",
                   help="N trials, each index's mean and 95 %% t-interval across them: seeds SEED, SEED+1, ... or, "
                        "on a recorded link (channel.model trace), N consecutive blocks of the trace, one trial "
                        "long each (docs/survey.md)")
    from teleop.cmd_run import add_replay_args

    add_replay_args(p)
    p.set_defaults(func=run)


def trial_trace(res) -> dict:
    """The combined per-tick trace (master time base) written as trace.csv."""
    import numpy as np

    m, s = res.master, res.slave
    t = m["t_s"]
    return {
        "t_s": t,
        "xm_m": m["xm_m"],
        "xs_m": np.interp(t, s["t_s"], s["xs_m"]),
        "fm_N": m["fm_N"],
        "fs_N": np.interp(t, s["t_s"], s["fs_N"]),
        "u_V": np.interp(t, s["t_s"], s["u_V"]),
        "m2s_rx": np.interp(t, s["t_s"], s["m2s_rx"]),
        "s2m_rx": m["s2m_rx"],
    }


def write_outputs(res, out: Path) -> None:
    """trace.csv, operator.csv, scenario.json (the resolved scenario, as ``teleop run`` writes it),
    summary.json and plot.png (analysis.plots.plot_run, the figure ``teleop plot`` draws)."""
    import time

    from analysis.plots import plot_run
    from analysis.runs import load_run
    from common.records import write_columns_csv
    from common.schema import to_plain
    from master.recording import OPERATOR_FILE, write_operator_csv
    from teleop.cli import package_version
    from testbed.twin import operator_columns

    out.mkdir(exist_ok=True)
    tr = trial_trace(res)
    write_columns_csv(out / "trace.csv", tr)
    write_operator_csv(out / OPERATOR_FILE, operator_columns(res))
    (out / "scenario.json").write_text(json.dumps(to_plain(res.scenario), indent=2) + "\n")
    summary = res.summary()
    # Where t = 0 lies on the wall clock (the trial just ran for wall_s): MCAP exports and plots
    # put the run on a real date instead of 1970.
    summary["epoch_unix_ns"] = time.time_ns() - int(res.wall_s * 1e9)
    summary["version"] = package_version()
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    import matplotlib.pyplot as plt

    plt.close(plot_run(load_run(out), out / "plot.png"))


def run(args: argparse.Namespace) -> int:
    from teleop.cmd_run import replay_args_overrides
    from testbed.scenario import check_drive
    from testbed.twin import run_trial

    args.overrides = [*args.overrides, *replay_args_overrides(args)]
    scn = scenario_from_args(args)
    check_drive(scn)
    if args.trials != 1:
        return run_repeated(args, scn)
    res = run_trial(scn, keep_traces=args.out is not None)  # no --out: memory bounded, any length
    if args.out is not None:
        write_outputs(res, args.out)
    if args.json:
        print_json(res.summary())
        return 0
    print_human(res, args.out)
    return 0


def print_human(res, out: Path | None) -> None:
    from rich.table import Table

    from testbed.indices import INDEX_NAMES, INDEX_UNITS
    from testbed.summary import send_text

    th = res.scenario.indices.thresholds
    from teleop.cli import console

    c = console()
    tab = Table(title=f"{res.scenario.name} — {res.duration_s:g} s, seed {res.seed}, "
                      f"channel {res.scenario.channel.model}")
    for col in ("index", "value", "lower", "upper", ""):
        tab.add_column(col, justify="right" if col not in ("index", "") else "left")
    vals = res.indices.as_dict()
    for name in INDEX_NAMES:
        lo, hi = th.for_index(name)
        v = vals[name]
        mark = "over upper" if v > hi else ("over lower" if v > lo else "ok")
        tab.add_row(f"{name} ({INDEX_UNITS[name]})", f"{v:.4g}", f"{lo:g}", f"{hi:g}", mark)
    summary = res.summary()
    if th.produced_J is not None and res.energy is not None:  # judged beside Table III's (docs/schemes.md)
        lo, hi = th.produced_J
        b = summary["binding"]
        mark = "over upper" if "produced_J" in b["upper"] else ("over lower" if "produced_J" in b["lower"] else "ok")
        tab.add_row("produced (J, whole trial)", f"{res.energy.produced_J:.4g}", f"{lo:g}", f"{hi:g}", mark)
    c.print(tab)
    loss = res.loss()
    c.print(f"region: [bold]{res.region}[/bold]   loss m2s {loss['m2s'] * 100:.2f} %   "
            f"s2m {loss['s2m'] * 100:.2f} %   ({res.duration_s / res.wall_s:.0f}x real time)")
    sent = send_text(summary["send"])
    if sent:
        c.print(sent)
    warning = summary["warning"]
    if warning:
        c.print(f"[yellow]warning: {warning}[/yellow]")
    if out is not None:
        c.print(f"wrote {out}/trace.csv, operator.csv, scenario.json, summary.json, plot.png")


def run_repeated(args: argparse.Namespace, scn) -> int:
    """``--trials N``: N trials of the system (`testbed.repetitions`: seeds, or blocks of a trace),
    each index's and each direction's loss mean with its t-interval across them."""
    from analysis.sweep import stats
    from common.errors import ConfigError
    from testbed.indices import INDEX_NAMES
    from testbed.repetitions import repetitions
    from testbed.scenario import load_scenario
    from testbed.twin import run_trial

    if args.trials < 2:
        raise ConfigError("--trials", args.trials, "must be >= 1")
    if args.out is not None:
        raise ConfigError("--out", str(args.out), "writes one trial's files; leave out --trials (or give 1)")
    reps = repetitions(scn, scn.seed, args.trials, scn.duration_s)
    runs = [run_trial(load_scenario(args.scenario, [*args.overrides, *rp.overrides], rp.seed, scn.duration_s),
                      keep_traces=False).summary() for rp in reps.trials]
    regions = {r: sum(s["region"] == r for s in runs) for r in ("acceptable", "marginal", "unacceptable")}
    out = {"scenario": scn.name, "duration_s": scn.duration_s, "channel": scn.channel.model,
           "scheme": runs[0]["scheme"], "repetitions": reps.describe(), "confidence": 0.95,
           "indices": {n: stats([s["indices"][n] for s in runs], 0.95) for n in INDEX_NAMES},
           "loss": {d: stats([s["loss"][d] for s in runs], 0.95) for d in ("m2s", "s2m")},
           "regions": regions, "trials": runs}
    if args.json:
        print_json(out)
        return 0
    print_repeated(out)
    return 0


def print_repeated(out: dict) -> None:
    from rich.table import Table

    from teleop.cli import console
    from testbed.indices import INDEX_UNITS

    def cell(st: dict, scale: float = 1.0) -> str:
        lo, hi = st["ci"]
        s = f"{st['mean'] * scale:.4g}"
        return s if lo is None else f"{s} [{lo * scale:.4g}, {hi * scale:.4g}]"

    c = console()
    tab = Table(title=f"{out['scenario']} — {out['repetitions']['trials']} trials of {out['duration_s']:g} s, "
                      f"channel {out['channel']}: mean [95 % t-interval]")
    tab.add_column("index")
    tab.add_column("mean [CI]", justify="right")
    tab.add_column("per trial", justify="right")
    for name, st in out["indices"].items():
        tab.add_row(f"{name} ({INDEX_UNITS[name]})", cell(st),
                    " ".join(f"{s['indices'][name]:.3g}" for s in out["trials"]))
    for d, st in out["loss"].items():
        tab.add_row(f"loss {d} (%)", cell(st, 100.0), " ".join(f"{s['loss'][d] * 100:.3g}" for s in out["trials"]))
    c.print(tab)
    c.print(f"trials: {out['repetitions']['text']}")
    c.print("regions: " + ", ".join(f"{r} {k}" for r, k in out["regions"].items()))
