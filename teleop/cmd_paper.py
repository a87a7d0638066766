"""``teleop paper --out DIR``: the report that puts every number the paper quotes next to ours.

What ``make paper`` runs (analysis/paper.py; also ``python -m analysis.paper --out DIR``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from teleop.cli import add_json_arg, add_out_dir, print_json
from teleop.cmd_thresholds import add_executor_args, executor_from_args, progress_bar


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("paper", help="reproduce the paper's numbers: DIR/paper-report.md with figures")
    add_out_dir(p, "output directory, new or empty (./paper; `make paper` writes docs/ with --force)",
                default=Path("paper"))
    p.add_argument("--trials", type=int, default=None, metavar="N",
                   help="trials per thresholds method and per setting of the paper-procedure study (10)")
    p.add_argument("--quick", action="store_true", help="a few short trials: rough numbers, for a smoke test")
    add_executor_args(p, clock=False)
    add_json_arg(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from analysis.paper import ReportSettings, build_report
    from common.errors import ConfigError

    st = ReportSettings.quick() if args.quick else ReportSettings()
    if args.trials is not None:
        if args.trials < 1:
            raise ConfigError("--trials", args.trials, "must be >= 1")
        st = st.with_trials(args.trials)
    with progress_bar(not args.json) as prog:
        nums = build_report(args.out, st, executor_from_args(args), prog)
    if args.json:
        print_json(nums)
        return 0
    print(f"wrote {args.out / 'paper-report.md'} and {args.out / 'paper-figures'}/")
    return 0
