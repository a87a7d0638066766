"""``teleop schemes SCENARIO``: which scheme for which site -- every combination of scheme x loss
handling x send policy, its F_M and F_U by the ramp, stepped and paper methods on Bernoulli loss,
and its d_M / d_U on the full ``dcf`` channel swept in distance, in one table and one figure.

analysis/compare.py has the theory, docs/schemes.md ("Which scheme for which site") the reading.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from teleop.cli import add_json_arg, add_out_dir, output_file, positive_float, print_json
from teleop.cmd_thresholds import add_executor_args, add_system_args, executor_from_args, threshold_overrides

#: the comparison's defaults: every combination on both channels in under 10 minutes on 2 cores
TRIALS = 5
LEVELS = "0:0.9:0.1"
DCF_TRIALS = 3


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("schemes", help="every scheme x loss handling x send policy: F_M, F_U on Bernoulli and dcf")
    add_system_args(p, "the site and task", "; not control.scheme/loss_handling/send")
    p.add_argument("--combinations", default=None, metavar="S/L[/SEND],..",
                   help="the combinations, e.g. pf/hold,wave/passive/deadband (default: every one the control "
                        "block accepts)")
    p.add_argument("--channels", default="bernoulli,dcf", metavar="C,..",
                   help="bernoulli (the paper's assumption), dcf (802.11 swept in distance), or both (default)")
    p.add_argument("--method", choices=("ramp", "stepped", "paper", "all"), default="all",
                   help="Bernoulli: the thresholds methods to run (default all three)")
    p.add_argument("--trials", type=int, default=TRIALS, metavar="N", help=f"Bernoulli: trials per method / level "
                   f"({TRIALS})")
    p.add_argument("--seed", type=int, default=1, help="first seed (trials use seed, seed+1, ...)")
    p.add_argument("--levels", default=LEVELS, metavar="A:B:STEP|A,B,..",
                   help=f"stepped method: constant loss levels ({LEVELS})")
    p.add_argument("--trial-s", type=positive_float, default=10.0, metavar="S",
                   help="stepped, paper and dcf trials' length (10)")
    p.add_argument("--ramp-max", type=float, default=None, metavar="LOSS",
                   help="ramp and paper methods' final loss (ramp 1.0, paper 0.5)")
    p.add_argument("--ramp-s", type=positive_float, default=200.0, metavar="S", help="ramp method's length (200)")
    p.add_argument("--window", type=positive_float, default=10.0, metavar="S", help="ramp method: window (10)")
    p.add_argument("--step", type=positive_float, default=0.5, metavar="S", help="ramp method: window step (0.5)")
    p.add_argument("--distances", default=None, metavar="D1,D2,..",
                   help="dcf: distances (m; default 8 from 2 %% to 95 %% Eq. 5 frame loss at the scenario's radio)")
    p.add_argument("--dcf-trials", type=int, default=DCF_TRIALS, metavar="N", help=f"dcf: trials per distance "
                   f"({DCF_TRIALS})")
    p.add_argument("--confidence", type=float, default=0.95, metavar="C", help="confidence level of the intervals")
    add_executor_args(p, clock=False)
    add_json_arg(p)
    p.add_argument("--markdown", action="store_true", help="print the table as Markdown")
    p.add_argument("--csv", type=output_file, default=None, metavar="FILE", help="write the table as CSV (numbers)")
    add_out_dir(p, "write comparison.json, comparison.csv, comparison.md and the figure schemes-thresholds."
                "png/.pdf/.svg into DIR (new or empty)")
    p.add_argument("--width", choices=("column", "page"), default="page", help="the figure's print width (page)")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.set_defaults(func=run)


def settings_from_args(args: argparse.Namespace):
    from analysis.compare import Settings
    from analysis.thresholds import stepped_levels
    from common.errors import ConfigError
    from teleop.cmd_charts import float_list

    if not 0.5 <= args.confidence < 1.0:
        raise ConfigError("--confidence", args.confidence, "expected a level in [0.5, 1)")
    for name, v in (("--trials", args.trials), ("--dcf-trials", args.dcf_trials)):
        if v < 1:
            raise ConfigError(name, v, "must be >= 1")
    if args.ramp_max is not None and not 0 < args.ramp_max <= 1:
        raise ConfigError("--ramp-max", args.ramp_max, "expected a loss in (0, 1]")
    methods = ("ramp", "stepped", "paper") if args.method == "all" else (args.method,)
    return Settings(channels=tuple(c.strip() for c in args.channels.split(",") if c.strip()), methods=methods,
                    trials=args.trials, first_seed=args.seed, levels=tuple(stepped_levels(args.levels)),
                    trial_s=args.trial_s, ramp_s=args.ramp_s, ramp_max=args.ramp_max or 1.0,
                    paper_max=args.ramp_max or 0.5, window_s=args.window, step_s=args.step,
                    distances_m=tuple(sorted(float_list(args.distances, "--distances"))) if args.distances else None,
                    dcf_trials=args.dcf_trials, confidence=args.confidence)


def build_units(args: argparse.Namespace):
    """(units, the base scenario, settings): every check done here, before any worker starts."""
    from analysis.compare import all_combinations, parse_combinations, plan_units
    from common.errors import ConfigError
    from testbed.scenario import load_scenario

    for o in args.overrides:
        key = o.split("=", 1)[0].strip()
        if key in ("control.scheme", "control.loss_handling", "control.send"):
            raise ConfigError("--set", o, "the combinations set this; choose them with --combinations")
    st = settings_from_args(args)
    base = [*args.overrides, *threshold_overrides(args.index_thresholds)]
    control = load_scenario(args.scenario, base).control
    combos = parse_combinations(args.combinations, control) if args.combinations else all_combinations(control)
    units, scn, distances = plan_units(args.scenario, base, combos, st)
    settings = {**st.as_dict(), "distances_m": list(distances), "combinations": [c.label for c in combos]}
    return units, scn, settings


def stderr_progress(quiet: bool):
    """progress(done, total, seconds left, what): one line per finished combination and channel."""
    def line(done: int, total: int, eta: float | None, what: str) -> None:
        left = "" if eta is None else f", about {_duration(eta)} left"
        print(f"teleop schemes: {done}/{total} done ({what}){left}", file=sys.stderr, flush=True)

    return None if quiet else line


def _duration(s: float) -> str:
    return f"{s:.0f} s" if s < 90 else f"{s / 60:.1f} min"


def run(args: argparse.Namespace) -> int:
    from analysis.compare import run_comparison

    units, scn, settings = build_units(args)
    ex = executor_from_args(args)
    if not args.quiet:
        print(f"teleop schemes: {len(settings['combinations'])} combinations x {len(settings['channels'])} channels "
              f"= {len(units)} on {ex.name}", file=sys.stderr, flush=True)
    result = run_comparison(units, ex, scn.indices.thresholds, stderr_progress(args.quiet))
    result = {"scenario": args.scenario, "overrides": list(args.overrides), "executor": ex.name,
              "settings": settings, "radio": _radio(scn), **result}
    write_outputs(result, args)
    if result["interrupted"]:
        print(f"teleop schemes: interrupted: kept the {result['complete']} of {result['units']} combination/channel "
              f"results that finished; not run: {', '.join(result['missing'])}", file=sys.stderr)
    if args.json:
        print_json(result)
    elif args.markdown:
        from analysis.compare import markdown

        print(markdown(result))
    else:
        print_human(result)
    for f in result.get("files", []):
        print(f"wrote {f}", file=sys.stderr if args.json else sys.stdout)
    return 130 if result["interrupted"] else 0


def _radio(scn) -> dict:
    from analysis.charts import radio_dict

    return {**radio_dict(scn.channel.radio), "retry_limit": scn.channel.mac.retry_limit(),
            "rate_hz": scn.traffic.rate_hz}


def write_outputs(result: dict, args: argparse.Namespace) -> None:
    import csv
    import json

    from analysis.compare import CSV_FIELDS, csv_rows, markdown
    from common.records import json_default

    files: list[Path] = []

    def write_csv(path: Path) -> None:
        with path.open("w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=CSV_FIELDS)
            w.writeheader()
            w.writerows(csv_rows(result))
        files.append(path)

    if args.csv is not None:
        write_csv(args.csv)
    if args.out is not None:
        from analysis.compare_plot import draw

        write_csv(args.out / "comparison.csv")
        (args.out / "comparison.md").write_text(markdown(result) + "\n")
        files.append(args.out / "comparison.md")
        if result["complete"]:
            files += draw(result, args.out / "schemes-thresholds", args.width)
        files.append(args.out / "comparison.json")
        result["files"] = [str(f) for f in files]
        (args.out / "comparison.json").write_text(json.dumps(result, indent=1, default=json_default) + "\n")
    else:
        result["files"] = [str(f) for f in files]


def print_human(result: dict) -> None:
    from analysis.compare import fmt_cell, rows

    print(f"site: {result['scenario']} ({result['radio']['rate_hz']:g} Hz each way); executor: {result['executor']}; "
          f"{result['complete']}/{result['units']} combination/channel results in {result['wall_s']:.0f} s")
    last = None
    for r in rows(result):
        if r["combination"] != last:
            print(f"\n{r['combination']}")
            last = r["combination"]
        unit = "m" if r["method"] == "dcf" else "%"
        tag = r["channel"] if r["method"] == "dcf" else f"{r['channel']}/{r['method']}"
        print(f"  {tag:<18} F_M {fmt_cell(r['F_M'], unit):<34} ({r['F_M']['binding'] or '-'})   "
              f"F_U {fmt_cell(r['F_U'], unit):<34} ({r['F_U']['binding'] or '-'})")
        if r["method"] == "dcf":
            la = {k: r["loss_at"][k]["mean"] for k in ("F_M", "F_U")}
            print("  " + " " * 18 + "   ".join(f"loss measured at {k}: " + ("-" if v is None else f"{v * 100:.1f} %")
                                              for k, v in la.items()))
