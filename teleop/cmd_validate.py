"""``teleop validate``: S1-S8 through the emulator, a Table VI-like table (Section V)."""

from __future__ import annotations

import argparse

from teleop.cli import add_json_arg, positive_float, print_json
from teleop.cmd_charts import add_f_args, f_from_args
from teleop.cmd_thresholds import add_executor_args, executor_from_args


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("validate", help="run S1-S8, compare the charts' predicted region with the observed one")
    p.add_argument("--scenarios", default=",".join(f"S{i}" for i in range(1, 9)), metavar="S1,S2,..",
                   help="scenarios to run (default S1-S8)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a setting of every scenario (repeatable)")
    p.add_argument("--trials", type=int, default=5, metavar="N", help="trials (seeds) per scenario (5)")
    p.add_argument("--seed", type=int, default=1, help="first seed")
    p.add_argument("--duration", type=positive_float, default=10.0, metavar="S",
                   help="trial length (10 s: the indices' window)")
    add_f_args(p)
    add_executor_args(p)
    add_json_arg(p)
    p.add_argument("--markdown", action="store_true", help="print the table as Markdown")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from analysis.validate import markdown, validate
    from common.errors import ConfigError
    from teleop.cmd_thresholds import progress_bar

    names = [s.strip() for s in args.scenarios.split(",") if s.strip()]
    if not names:
        raise ConfigError("--scenarios", args.scenarios, "expected at least one scenario")
    if args.trials < 1:
        raise ConfigError("--trials", args.trials, "must be >= 1")
    fm, fu, label = f_from_args(args)
    seeds = list(range(args.seed, args.seed + args.trials))
    fn = None
    if args.clock == "wall":
        from analysis.executors import run_spec_wall

        fn = run_spec_wall
    with progress_bar(not (args.json or args.markdown)) as prog:
        res = validate(names, seeds, fm, fu, args.overrides, args.duration, executor_from_args(args), fn,
                       lambda i, n: prog("validation", i, n))
    res["F_source"] = label
    res["clock"] = args.clock
    if args.json:
        print_json(res)
        return 0
    if not args.markdown:
        print(f"F_M = {fm * 100:.4g} %, F_U = {fu * 100:.4g} % ({label}); {args.trials} trials of "
              f"{args.duration:g} s each, {args.clock} clock; observed = region of the mean indices\n")
    print(markdown(res))
    if not args.markdown:
        print(f"\nagreement (predicted = observed): {res['agreement']}/{res['scenarios']}")
        limited = sum(r["host_limited"] for r in res["rows"])
        if limited:  # said, so that a reader knows which clock the observed regions are from
            print(f"host-limited: {limited} of {sum(r['trials'] for r in res['rows'])} trials judged on the "
                  "reference twin for their packet fates (summary.json validity)")
    return 0
