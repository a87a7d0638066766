"""``teleop thresholds SCENARIO``: the maximum allowable mean packet losses F_M and F_U.

Methods: (a) ``ramp``, one long trial per seed, loss rising linearly, indices over a sliding
window against the window's mean loss; (b) ``stepped``, a sweep of constant losses (these two by
default); (c) ``paper``, the paper's own Fig. 8 procedure: 10 s trials of a 0 -> 50 % ramp, the
indices evaluated during the trial, F at the first crossing, "no crossing up to 50 %" reported as
such. docs/charts.md describes the methods and every JSON key.
"""

from __future__ import annotations

import argparse

from teleop.cli import add_json_arg, add_out_dir, positive_float, print_json

METHODS = {"ramp": ("ramp",), "stepped": ("stepped",), "paper": ("paper",), "both": ("ramp", "stepped"),
           "all": ("ramp", "stepped", "paper")}
PAPER_RAMP_MAX = 0.5  # Fig. 8: "from 0 ... to about 50 %" in every 10 s


def add_executor_args(p: argparse.ArgumentParser, *, clock: bool = True) -> None:
    """--jobs, --scheduler (Dask) and --clock, shared by every command that runs many trials."""
    p.add_argument("--jobs", type=int, default=None, metavar="J",
                   help="local worker processes (default: one per core)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="run the trials on this Dask distributed scheduler instead (needs dask[distributed])")
    if clock:
        p.add_argument("--clock", choices=("virtual", "wall"), default="virtual",
                       help="virtual time (default, fast) or the real-time testbed, one trial at a time")


def executor_from_args(args: argparse.Namespace):
    from analysis.executors import SerialExecutor, make_executor

    if getattr(args, "clock", "virtual") == "wall":
        return SerialExecutor()
    return make_executor(args.scheduler, args.jobs)


def add_threshold_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--threshold", dest="index_thresholds", action="append", default=[], metavar="INDEX=LO,HI",
                   help="override one index's (lower, upper) thresholds, e.g. mmo_F=10,100 (Table III by default)")


def threshold_overrides(items: list[str]) -> list[str]:
    """``mmo_F=10,100`` -> ``indices.thresholds.mmo_F_N=[10.0, 100.0]`` (checked by the scenario)."""
    from common.errors import ConfigError
    from testbed.indices import _THRESHOLD_FIELD

    out = []
    for item in items:
        name, sep, rest = item.partition("=")
        name = name.strip()
        if not sep or name not in _THRESHOLD_FIELD:
            raise ConfigError("--threshold", item,
                              f"expected INDEX=LO,HI with INDEX one of {', '.join(_THRESHOLD_FIELD)}")
        try:
            lo, hi = (float(v) for v in rest.split(","))
        except ValueError:
            raise ConfigError("--threshold", item, "expected two numbers LO,HI") from None
        out.append(f"indices.thresholds.{_THRESHOLD_FIELD[name]}=[{lo!r}, {hi!r}]")
    return out


def progress_bar(enabled: bool):
    """A context manager yielding progress(label, done, total): a rich bar on stderr if enabled and
    stderr is a terminal. Never on stdout, so ``--json`` and ``--markdown`` output stays clean
    whatever the bar does; never in a log file, where a redrawn bar is only noise."""
    import contextlib
    import sys

    @contextlib.contextmanager
    def bar():
        if not enabled or not sys.stderr.isatty():
            yield lambda label, i, n: None
            return
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TaskID,
            TextColumn,
            TimeRemainingColumn,
        )

        tasks: dict[str, TaskID] = {}
        cols = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn())
        with Progress(*cols, console=Console(stderr=True), transient=True) as prog:
            def update(label: str, i: int, n: int) -> None:
                if label not in tasks:
                    tasks[label] = prog.add_task(f"{label} trials", total=n)
                prog.update(tasks[label], completed=i)
            yield update

    return bar()


def add_system_args(p: argparse.ArgumentParser, what: str = "the system", set_note: str = "") -> None:
    """SCENARIO (default S3), --set and --threshold: the system a study identifies F_M, F_U for."""
    p.add_argument("scenario", nargs="?", default="S3", help=f"{what}: a scenario name or YAML file (default S3)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help=f"override a setting of the system (repeatable{set_note})")
    add_threshold_arg(p)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("thresholds", help="find F_M and F_U (max mean loss for acceptable / marginal tracking)")
    add_system_args(p)
    p.add_argument("--method", choices=tuple(METHODS), default="both",
                   help="ramp, stepped, both (default: ramp and stepped), paper (Fig. 8's procedure) or all")
    p.add_argument("--trials", type=int, default=10, metavar="N", help="trials (seeds) per method / level (10)")
    p.add_argument("--seed", type=int, default=1, help="first seed (trials use seed, seed+1, ...)")
    p.add_argument("--loss-model", choices=("bernoulli", "burst", "phy"), default="bernoulli",
                   help="how the loss is applied, both directions (default bernoulli: independent per packet)")
    p.add_argument("--burst-len", type=positive_float, default=4.0, metavar="PKTS",
                   help="mean burst length for --loss-model burst (4)")
    p.add_argument("--levels", default=None, metavar="A:B:STEP|A,B,..",
                   help="stepped method: constant loss levels (default 0:0.95:0.05, up to the loss model's maximum)")
    p.add_argument("--trial-s", type=positive_float, default=10.0, metavar="S",
                   help="stepped and paper methods: trial length, = the indices' 10 s window (10)")
    p.add_argument("--ramp-max", type=float, default=None, metavar="LOSS",
                   help="ramp and paper methods: final loss (default: ramp 1.0, phy 0.999, burst its maximum; "
                        "paper 0.5)")
    p.add_argument("--ramp-s", type=positive_float, default=200.0, metavar="S",
                   help="ramp method: ramp (= trial) length (200 s: 0.5 %%/s, 5 %% of loss per 10 s window)")
    p.add_argument("--window", type=positive_float, default=10.0, metavar="S", help="ramp method: sliding window (10)")
    p.add_argument("--step", type=positive_float, default=0.5, metavar="S", help="ramp method: window step (0.5)")
    p.add_argument("--confidence", type=float, default=0.95, metavar="C", help="confidence level of the intervals")
    add_executor_args(p)
    add_json_arg(p)
    add_out_dir(p, "write thresholds.json and the index-vs-loss plots indices-METHOD.png/.pdf/.svg into DIR "
                "(new or empty)")
    p.add_argument("--width", choices=("column", "page"), default="page",
                   help="the plots' print width: column (3.5 in) or page (7 in, default)")
    p.set_defaults(func=run)


def plan_from_args(args: argparse.Namespace):
    from analysis.loss_application import LossApplication, replaced_settings
    from analysis.thresholds import Plan, stepped_levels
    from common.errors import ConfigError
    from testbed.scenario import load_scenario

    if not 0.5 <= args.confidence < 1.0:
        raise ConfigError("--confidence", args.confidence, "expected a level in [0.5, 1)")
    overrides = [*args.overrides, *threshold_overrides(args.index_thresholds)]
    # one-line errors here, before any worker starts; a radio override counts where the loss model
    # reads the radio (phy), whatever the scenario's own model
    scn = load_scenario(args.scenario, overrides, radio_reader=args.loss_model)
    from testbed.scenario import check_drive

    check_drive(scn)
    on_trace = scn.channel.model == "trace"  # a recorded link: the loss is added on top of it
    if on_trace and args.loss_model != "bernoulli":
        raise ConfigError("--loss-model", args.loss_model, "on a recorded link (channel.model trace) the loss is "
                          "added on top of the trace's, independent per packet: bernoulli only")
    loss = LossApplication(args.loss_model, args.burst_len, scn.channel.radio,
                           replaced_settings(scn.channel, "trace" if on_trace else args.loss_model, overrides),
                           on_trace=on_trace)
    top = loss.max_level()
    if args.levels is None:
        levels = [lv for lv in stepped_levels("0:0.95:0.05") if lv <= top]
    else:
        levels = stepped_levels(args.levels)
    if args.ramp_max is not None and args.ramp_max <= 0:
        raise ConfigError("--ramp-max", args.ramp_max, "must be > 0: the loss has to rise during the trial")
    ramp_max = top if args.ramp_max is None else args.ramp_max
    paper_max = min(PAPER_RAMP_MAX, top) if args.ramp_max is None else args.ramp_max
    plan = Plan(args.scenario, overrides=tuple(overrides), methods=METHODS[args.method], trials=args.trials,
                first_seed=args.seed, loss=loss, levels=tuple(levels), trial_s=args.trial_s, ramp_max=ramp_max,
                paper_max=paper_max, ramp_s=args.ramp_s, window_s=args.window, step_s=args.step,
                confidence=args.confidence, clock=args.clock, system=scn)
    for m in plan.methods:  # a trace too short for the trials' blocks: refused now, in one line
        plan.repetitions(plan.ramp_s if m == "ramp" else plan.trial_s)
    for lv in plan.levels:
        loss.level_overrides(lv)  # range check of every level for this loss model
    loss.ramp_overrides(ramp_max, args.ramp_s)
    loss.ramp_overrides(paper_max, args.trial_s)
    return plan, scn


def run(args: argparse.Namespace) -> int:
    import json

    from analysis.thresholds import find_thresholds, plot_curves

    plan, scn = plan_from_args(args)
    ex = executor_from_args(args)
    with progress_bar(not args.json) as prog:
        result = find_thresholds(plan, scn.indices.thresholds, ex, prog)
    result["executor"] = ex.name
    if args.out is not None:
        args.out.mkdir(exist_ok=True)
        files = []
        for m, r in result["methods"].items():
            r = {**r, "thresholds": result["thresholds"], "scenario": result["scenario"]}
            files += [str(p) for p in plot_curves(r, args.out / f"indices-{m}", width=args.width)]
        result["files"] = files + [str(args.out / "thresholds.json")]
        (args.out / "thresholds.json").write_text(json.dumps(result, indent=1) + "\n")
    if args.json:
        print_json(result)
        return 0
    print_human(result)
    return 0


def _fmt(f: dict) -> str:
    if f["mean"] is None:
        return "not reached"
    ci = f["ci"]
    s = f"{f['mean'] * 100:5.1f} %"
    if ci[0] is not None:
        s += f"  [{ci[0] * 100:.1f}, {ci[1] * 100:.1f}]"
    if f["censored"]:
        s += f"  (>=; {f['censored']} trial(s) never crossed)"
    return s


def print_human(result: dict) -> None:
    from analysis.executors import SOURCE_REFERENCE

    print(f"system: {result['scenario']}   loss: {result['loss_model']['description']}   "
          f"clock: {result['clock']}   executor: {result.get('executor', '')}")
    for m, r in result["methods"].items():
        st = r["settings"]
        if m == "paper":
            _print_paper(r)
        else:
            _print_method(m, r, st)
        if r.get("repetitions", {}).get("kind") == "blocks":
            print(f"  trials: {r['repetitions']['text']}")
        limited = (r.get("trial_sources") or {}).get(SOURCE_REFERENCE, 0)
        if limited:  # --clock wall: said, so a reader knows which clock the numbers are from
            print(f"  host-limited: {limited} of {r['trials']} trials judged on the reference twin's traces "
                  f"for their packet fates (summary.json validity)")
    for p in result.get("files", []):
        print(f"wrote {p}")


def _print_method(m: str, r: dict, st: dict) -> None:
    """The ramp or stepped method's F_M and F_U, one line each."""
    from analysis.thresholds import binds_text

    how = (f"ramp 0 -> {st['ramp_max'] * 100:g} % over {st['ramp_s']:g} s, {st['window_s']:g} s window "
           f"every {st['step_s']:g} s" if m == "ramp" else
           f"{len(st['levels'])} levels {st['levels'][0] * 100:g}-{st['levels'][-1] * 100:g} %, "
           f"{st['trial_s']:g} s trials")
    print(f"\n{m} method ({r['trials']} trials; {how})")
    for key in ("F_M", "F_U"):
        f = r[key]
        conf = int(round(f["confidence"] * 100))
        over = "blocks of the trace" if r.get("repetitions", {}).get("kind") == "blocks" else "trials"
        print(f"  {key} = {_fmt(f)}  ({conf} % CI over {over})   binds: {binds_text(f)}   mean-curve crossing: "
              f"{'n/a' if f['mean_curve']['F'] is None else format(f['mean_curve']['F'] * 100, '.1f') + ' %'}")


def _print_paper(r: dict) -> None:
    from analysis.fig8 import describe
    from analysis.thresholds import binds_text

    st = r["settings"]
    print(f"\npaper method (Fig. 8; {r['trials']} trials of {st['trial_s']:g} s, loss 0 -> {st['ramp_max'] * 100:g} % "
          "in each, indices cumulative from the trial's start)")
    for key in ("F_M", "F_U"):
        f = r[key]
        when = [f"{t:.2f} s" for t in f["per_trial_t_s"] if t is not None]
        print(f"  {key} = {describe(f)}")
        print(f"        binds: {binds_text(f)}" + (f"   crossed at: {', '.join(when)}" if when else ""))
