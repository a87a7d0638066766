"""``teleop sweep SCENARIO --param KEY --values A,B [--param KEY2 --values C,D] --trials N``: indices
over a grid of settings, N seeded trials per grid point (virtual time, or ``--clock wall``).

Output: a Markdown table or ``--json`` on stdout; ``--out DIR`` writes sweep.json, sweep.csv and
the plot (sweep.png, .pdf, .svg). Each cell is the mean and the half-width of a Student-t
confidence interval of the mean over the trials (``--confidence``, 95 %). Trials use seeds
``--first-seed`` (1) to ``--first-seed + --trials - 1``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from teleop.cli import add_out_dir, positive_float, print_json

EXAMPLES = """examples:
  teleop sweep S3 --set channel.model=bernoulli --param channel.loss --values 0,0.2,0.4 --trials 10 --markdown
  teleop sweep S3 --set channel.model=bernoulli --param channel.loss --values 0,0.3 \\
      --param channel.delay_s --values 0,0.01 --trials 5 --first-seed 100 --out sweep-out
  teleop sweep S3 --param channel.radio.d_m --values 80,120,160 --scheduler tcp://127.0.0.1:8786
"""


def register(sub: argparse._SubParsersAction) -> None:
    from teleop.cmd_thresholds import add_executor_args

    p = sub.add_parser("sweep", help="a grid of settings, N seeded trials per point: indices with CIs",
                       epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", help="scenario name (see `teleop scenarios`) or a YAML file")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a setting for every trial (repeatable)")
    p.add_argument("--duration", type=positive_float, default=None, metavar="S", help="trial length in seconds")
    p.add_argument("--param", dest="params", action="append", required=True, metavar="KEY",
                   help="a setting to step, e.g. channel.loss (repeatable: a grid, each with its own --values)")
    p.add_argument("--values", dest="values", action="append", required=True, metavar="A,B,...",
                   help="comma-separated values of the --param before it (parsed as YAML: numbers stay numbers)")
    p.add_argument("--trials", type=int, default=None, metavar="N", help="trials per grid point (10)")
    p.add_argument("--first-seed", type=int, default=1, metavar="S",
                   help="seed of the first trial; the others use S+1, S+2, ... (1)")
    p.add_argument("--seeds", dest="seeds_alias", type=int, default=None, help=argparse.SUPPRESS)
    p.add_argument("--seed", dest="seed_refused", default=None, help=argparse.SUPPRESS)
    p.add_argument("--confidence", type=float, default=0.95, metavar="C", help="confidence level of the CIs (0.95)")
    add_executor_args(p)
    add_out_dir(p, "write sweep.json, sweep.csv and the plot (sweep.png/.pdf/.svg) into DIR (new or empty)")
    fmt = p.add_mutually_exclusive_group()
    fmt.add_argument("--json", action="store_true", help="print the results as JSON")
    fmt.add_argument("--markdown", action="store_true", help="print a Markdown table (the default on a pipe)")
    p.set_defaults(func=run)


def check_options(args: argparse.Namespace) -> int:
    """The checks that need no scenario, in the order they are reported; returns the trial count:
    --trials N (10), or the deprecated --seeds N. --seed is refused: next to --first-seed it read
    as a seed but meant a trial count."""
    from common.errors import ConfigError

    if args.seed_refused is not None:
        raise ConfigError("--seed", args.seed_refused,
                          "sweep has --trials N and --first-seed S (trials use seeds S, S+1, ...)")
    trials = args.trials
    if args.seeds_alias is not None:
        if trials is not None:
            raise ConfigError("--seeds", args.seeds_alias, "give --trials only (--seeds is its old name)")
        print("teleop sweep: warning: --seeds N is deprecated, use --trials N", file=sys.stderr)
        trials = args.seeds_alias
    trials = 10 if trials is None else trials
    if trials < 1:
        raise ConfigError("--trials", trials, "must be >= 1")
    if len(args.values) != len(args.params):
        raise ConfigError("--values", ", ".join(args.values), f"give one --values per --param ({len(args.params)})")
    if not 0.5 <= args.confidence < 1.0:
        raise ConfigError("--confidence", args.confidence, "expected a level in [0.5, 1)")
    return trials


def grid_params(args: argparse.Namespace) -> list[tuple[str, list]]:
    """The grid's axes: (key, values) per --param, in the order given."""
    from analysis.sweep import parse_values
    from common.errors import ConfigError

    params: list[tuple[str, list]] = []
    for key, text in zip(args.params, args.values, strict=True):
        vals = parse_values(text)
        if not vals:
            raise ConfigError("--values", text, f"expected at least one value for {key}")
        if key in (k for k, _ in params):
            raise ConfigError("--param", key, "given twice")
        params.append((key, vals))
    return params


def write_out(out: Path, report: dict, rows: list, keys: list[str], thresholds: dict[str, tuple],
              seeds: list[int]) -> None:
    """sweep.json, sweep.csv and the plot (png, pdf, svg) into ``out``; ``report["files"]`` names them."""
    import json
    import textwrap

    from analysis.style import pyplot
    from analysis.sweep import plot_sweep, write_csv

    out.mkdir(parents=True, exist_ok=True)
    base = report["overrides"]
    fixed = f"; {', '.join(base)}" if base else ""
    title = (f"teleop sweep {report['scenario']}{fixed}: {report['trials']} trials per point (seeds "
             f"{seeds[0]}-{seeds[-1]}), mean and {report['confidence'] * 100:g} % t-interval")
    fig = plot_sweep(rows, keys, thresholds, "\n".join(textwrap.wrap(title, 105)), out / "sweep")
    pyplot().close(fig)
    write_csv(out / "sweep.csv", keys, rows)
    report["files"] = [str(out / f) for f in ("sweep.json", "sweep.csv", "sweep.png", "sweep.pdf", "sweep.svg")]
    (out / "sweep.json").write_text(json.dumps(report, indent=1) + "\n")


def run(args: argparse.Namespace) -> int:
    from analysis.executors import run_spec_wall
    from analysis.sweep import aggregate_grid, grid_points, grid_specs, markdown_table, run_specs
    from teleop.cmd_thresholds import executor_from_args, progress_bar
    from testbed.scenario import check_drive, load_scenario

    trials = check_options(args)
    params = grid_params(args)
    base = list(args.overrides)
    if args.duration is not None:
        base.append(f"duration_s={args.duration!r}")
    seeds = list(range(args.first_seed, args.first_seed + trials))
    for sp in grid_specs(args.scenario, base, params, seeds[:1]):  # fail fast, here, on a bad key or value
        check_drive(load_scenario(sp.scenario, sp.overrides))
    scn = load_scenario(args.scenario, base)
    specs = grid_specs(args.scenario, base, params, seeds)
    ex = executor_from_args(args)
    fn = run_spec_wall if args.clock == "wall" else None
    with progress_bar(True) as prog:
        results = run_specs(specs, executor=ex, fn=fn, progress=lambda i, n: prog("sweep", i, n))
    rows = aggregate_grid(params, results, seeds, args.confidence)
    keys = [k for k, _ in params]
    report = {"scenario": args.scenario, "overrides": base, "params": [{"key": k, "values": v} for k, v in params],
              "points": len(grid_points(params)), "trials": trials, "first_seed": args.first_seed,
              "confidence": args.confidence, "clock": args.clock, "executor": ex.name, "rows": rows}
    if args.out is not None:
        from testbed.indices import _THRESHOLD_FIELD

        th = scn.indices.thresholds
        write_out(args.out, report, rows, keys, {n: tuple(getattr(th, f)) for n, f in _THRESHOLD_FIELD.items()}, seeds)
    if args.json:
        print_json(report)
        return 0
    print(markdown_table(keys, rows))
    if not args.markdown:
        print(f"\n{trials} trials per point (seeds {seeds[0]}..{seeds[-1]}); cells: mean ± half-width of the "
              f"{args.confidence * 100:g} % t-interval of the mean; executor {ex.name}")
        for f in report.get("files", []):
            print(f"wrote {f}")
    return 0
