"""``teleop charts``: Table V (CSV + Markdown), Fig. 11 and Fig. 2 (PNG + SVG) for F_M and F_U.

F_M and F_U come from a ``teleop thresholds --json`` file (``--thresholds FILE``), or are given
(``--fm 0.2 --fu 0.4``), or are the paper's values (``--paper-f``, the default, labelled so).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from teleop.cli import add_json_arg, add_out_dir, positive_float, positive_int, print_json


def add_radio_args(p: argparse.ArgumentParser, default: str = "table-vi") -> None:
    p.add_argument("scenario", nargs="?", default=default,
                   help=f"scenario whose radio (gains, carrier, L, d0, sigma, Pmin) the charts use (default {default})")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a radio or MAC setting (channel.radio.*, channel.mac.*: all that is read), "
                        "e.g. --set channel.radio.sigma_dB=6 (repeatable)")


def add_f_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("F_M and F_U (default: the paper's 20 % and 40 %)")
    g.add_argument("--thresholds", type=Path, default=None, metavar="FILE",
                   help="a `teleop thresholds --json` result (its headline method), or a `teleop schemes --json` "
                        "one (every combination's, or --combination's)")
    g.add_argument("--method", choices=("ramp", "stepped", "paper"), default=None,
                   help="with --thresholds: take this method's F_M/F_U instead of the headline one")
    g.add_argument("--combination", default=None, metavar="SCHEME/LOSS/SEND",
                   help="with a `teleop schemes` result: only this combination (default: every one)")
    g.add_argument("--fm", type=float, default=None, metavar="LOSS", help="F_M, a fraction (e.g. 0.2)")
    g.add_argument("--fu", type=float, default=None, metavar="LOSS", help="F_U, a fraction (e.g. 0.4)")
    g.add_argument("--paper-f", action="store_true", help="the paper's F_M = 0.20, F_U = 0.40 (Sec. IV-D)")


def f_sources(args: argparse.Namespace) -> list | None:
    """With a `teleop schemes` result as --thresholds: one `analysis.compare.ChartSource` per
    combination (or --combination's); None for every other source of F (`f_from_args`)."""
    from analysis.compare import chart_sources, read_comparison
    from common.errors import TeleopError

    data = read_comparison(args.thresholds) if args.thresholds is not None else None
    if data is None:
        if args.combination is not None:
            raise TeleopError("--combination needs --thresholds with a `teleop schemes --json` result")
        return None
    if args.fm is not None or args.fu is not None or args.paper_f:
        raise TeleopError("give only one of --thresholds FILE, --fm/--fu and --paper-f")
    return chart_sources(data, str(args.thresholds), args.combination, args.method)


def f_from_args(args: argparse.Namespace) -> tuple[float, float, str]:
    """(F_M, F_U, label of where they came from)."""
    from analysis.charts import PAPER_F, check_f
    from analysis.thresholds import read_result
    from common.errors import TeleopError

    given = [args.thresholds is not None, args.fm is not None or args.fu is not None, args.paper_f]
    if sum(given) > 1:
        raise TeleopError("give only one of --thresholds FILE, --fm/--fu and --paper-f")
    if args.thresholds is not None:
        fm, fu, label = read_result(args.thresholds, args.method)
    elif args.fm is not None or args.fu is not None:
        if args.fm is None or args.fu is None:
            raise TeleopError("give both --fm and --fu")
        fm, fu, label = args.fm, args.fu, "given (--fm/--fu)"
    else:
        fm, fu = PAPER_F
        label = "the paper's values (Sec. IV-D: F_M = 20 %, F_U = 40 %)"
    check_f(fm, fu)
    return fm, fu, label


# What the charts can draw: beyond these the powers and distances leave a float's range (or the
# log axes' finite limits), and no radio environment or transmitter is there anyway.
N_MAX = 10.0  # path loss exponents: ~1.6 (corridors) to ~6 (obstructed buildings)
PT_RANGE_MW = (1e-6, 1e9)  # -60 dBm to 90 dBm


def float_list(text: str, what: str, lo: float = 0.0, hi: float = math.inf) -> list[float]:
    """Comma-separated positive numbers in [lo, hi] (lo = 0: any positive)."""
    from common.errors import ConfigError

    try:
        vals = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ConfigError(what, text, "expected comma-separated numbers") from None
    if not vals or any(not v > 0 for v in vals):
        raise ConfigError(what, text, "expected positive numbers")
    if any(not lo <= v <= hi for v in vals):
        raise ConfigError(what, text, f"expected numbers in [{lo:g}, {hi:g}]")
    return vals


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("charts", help="lookup table (Table V), performance charts (Fig. 11) and Fig. 2")
    add_radio_args(p)
    add_f_args(p)
    p.add_argument("--n", dest="ns", default="2,2.3,2.7,3,3.3", metavar="N1,N2,..", help="path loss exponents")
    p.add_argument("--pt-mw", dest="pts", default="10,20,30,40,50,60,63,70,80,90,100", metavar="P1,P2,..",
                   help="transmit powers (mW) of the table's rows")
    p.add_argument("--loss-model", choices=("eq5", "retry", "both"), default="both",
                   help="eq5 (per frame, no retries), retry (p^R after 802.11 retries) or both (default)")
    p.add_argument("--fig2-n", type=positive_float, default=2.7, metavar="N", help="Fig. 2's path loss exponent (2.7)")
    g = p.add_argument_group("the region at a site (closed-loop trials: minutes; analysis/site_charts.py)")
    g.add_argument("--site", action="store_true",
                   help="also site.png: the region against d and Pt with 0, 5, 10 background stations and "
                        "a site moving at 1 m/s, beside the paper's chart")
    g.add_argument("--site-trials", type=positive_int, default=3, metavar="N", help="trials per cell (3)")
    g.add_argument("--site-trial-s", type=positive_float, default=10.0, metavar="S", help="trial length (10 s)")
    g.add_argument("--jobs", type=positive_int, default=None, help="trial processes (default: one per core)")
    add_out_dir(p, "output directory, new or empty (./charts)", default=Path("charts"))
    add_json_arg(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from analysis.chart_figures import radio_line, write_charts
    from testbed.scenario import load_radio

    scn = load_radio(args.scenario, args.overrides)
    sources = f_sources(args)
    if sources is not None:
        return _run_per_combination(args, scn, sources)
    fm, fu, label = f_from_args(args)
    rep = write_charts(scn, fm, fu, label, float_list(args.ns, "--n", hi=N_MAX),
                       float_list(args.pts, "--pt-mw", *PT_RANGE_MW),
                      args.loss_model, args.fig2_n, args.out)
    if args.site:
        from analysis.site_charts import write_site_charts

        site = write_site_charts(args.scenario, scn, fm, fu, args.out, args.site_trial_s, trials=args.site_trials,
                                 jobs=args.jobs, extra=tuple(args.overrides))
        rep["site"] = site
        rep["files"] += site["files"]
    if args.json:
        print_json(rep)
        return 0
    print(f"F_M = {fm * 100:.4g} %, F_U = {fu * 100:.4g} %: {label}")
    print(f"radio: {scn.name}: {radio_line(scn.channel.radio)}\n")
    print((args.out / "table-v.md").read_text())
    for f in rep["files"]:
        print(f"wrote {f}")
    return 0


def _run_per_combination(args: argparse.Namespace, scn, sources: list) -> int:
    """Table V and Fig. 11 for each combination of a `teleop schemes` result, in DIR/<combination>/."""
    from analysis.chart_figures import write_charts
    from analysis.compare import safe_name

    reports = []
    for s in sources:
        if s.why is not None:
            reports.append({"combination": s.label, "skipped": s.why})
            continue
        (args.out / safe_name(s.label)).mkdir(exist_ok=True)
        rep = write_charts(scn, s.fm, s.fu, s.source, float_list(args.ns, "--n", hi=N_MAX),
                           float_list(args.pts, "--pt-mw", *PT_RANGE_MW), args.loss_model, args.fig2_n,
                           args.out / safe_name(s.label))
        reports.append({"combination": s.label, **rep})
    if args.json:
        print_json({"scenario": scn.name, "combinations": reports})
        return 0
    for r in reports:
        if "skipped" in r:
            print(f"{r['combination']}: {r['skipped']}")
        else:
            f = r["F"]
            print(f"{r['combination']}: F_M = {f['F_M'] * 100:.4g} %, F_U = {f['F_U'] * 100:.4g} % -> "
                  f"{args.out / safe_name(r['combination'])}/ ({len(r['files'])} files)")
    return 0
