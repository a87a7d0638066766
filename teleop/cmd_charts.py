"""``teleop charts``: Table V (CSV + Markdown), Fig. 11 and Fig. 2 (PNG + SVG) for F_M and F_U.

F_M and F_U come from a ``teleop thresholds --json`` file (``--thresholds FILE``), or are given
(``--fm 0.2 --fu 0.4``), or are the paper's values (``--paper-f``, the default, labelled so).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from teleop.cli import add_json_arg, print_json


def add_radio_args(p: argparse.ArgumentParser, default: str = "table-vi") -> None:
    p.add_argument("scenario", nargs="?", default=default,
                   help=f"scenario whose radio (gains, carrier, L, d0, sigma, Pmin) the charts use (default {default})")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a setting, e.g. --set channel.radio.sigma_dB=6 (repeatable)")


def add_f_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("F_M and F_U (default: the paper's 20 % and 40 %)")
    g.add_argument("--thresholds", type=Path, default=None, metavar="FILE",
                   help="a `teleop thresholds --json` result (its headline method)")
    g.add_argument("--method", choices=("ramp", "stepped"), default=None,
                   help="with --thresholds: take this method's F_M/F_U instead of the headline one")
    g.add_argument("--fm", type=float, default=None, metavar="LOSS", help="F_M, a fraction (e.g. 0.2)")
    g.add_argument("--fu", type=float, default=None, metavar="LOSS", help="F_U, a fraction (e.g. 0.4)")
    g.add_argument("--paper-f", action="store_true", help="the paper's F_M = 0.20, F_U = 0.40 (Sec. IV-D)")


def f_from_args(args: argparse.Namespace) -> tuple[float, float, str]:
    """(F_M, F_U, label of where they came from)."""
    from analysis.charts import PAPER_F, check_f
    from analysis.thresholds import read_result
    from common.errors import ConfigError

    given = [args.thresholds is not None, args.fm is not None or args.fu is not None, args.paper_f]
    if sum(given) > 1:
        raise ConfigError("--thresholds/--fm/--paper-f", None, "give only one source of F_M and F_U")
    if args.thresholds is not None:
        fm, fu, label = read_result(args.thresholds, args.method)
    elif args.fm is not None or args.fu is not None:
        if args.fm is None or args.fu is None:
            raise ConfigError("--fm/--fu", args.fm if args.fu is None else args.fu, "give both --fm and --fu")
        fm, fu, label = args.fm, args.fu, "given (--fm/--fu)"
    else:
        fm, fu = PAPER_F
        label = "the paper's values (Sec. IV-D: F_M = 20 %, F_U = 40 %)"
    check_f(fm, fu)
    return fm, fu, label


def float_list(text: str, what: str) -> list[float]:
    from common.errors import ConfigError

    try:
        vals = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ConfigError(what, text, "expected comma-separated numbers") from None
    if not vals or any(not v > 0 for v in vals):
        raise ConfigError(what, text, "expected positive numbers")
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
    p.add_argument("--fig2-n", type=float, default=2.7, metavar="N", help="Fig. 2's path loss exponent (2.7)")
    p.add_argument("--out", type=Path, default=Path("charts"), metavar="DIR", help="output directory (./charts)")
    add_json_arg(p)
    p.set_defaults(func=run)


def make_charts(scn, fm: float, fu: float, f_label: str, ns: list[float], pts: list[float], which: str,
                fig2_n: float, out: Path) -> dict:
    """Write every table and figure into ``out``; return the JSON report."""
    from analysis.charts import (
        FIG2_PTS_MW,
        lookup_table,
        models_for,
        plot_fig2,
        plot_fig11,
        power_for,
        radio_dict,
        table_markdown,
        write_table_csv,
    )

    radio = scn.channel.radio
    models = models_for(scn, which)
    rows = lookup_table(radio, ns, pts, fm, fu, models)
    out.mkdir(parents=True, exist_ok=True)
    files = [out / "table-v.csv", out / "table-v.md"]
    write_table_csv(files[0], rows)
    head = (f"# Lookup table (Table V)\n\nRadio: scenario `{scn.name}` — {_radio_line(radio)}.\n"
            f"F_M = {fm * 100:.4g} %, F_U = {fu * 100:.4g} %: {f_label}.\n\n")
    hl = [(2.7, 90.0), (2.0, 63.0)]
    files[1].write_text(head + table_markdown(rows, models, fm, fu, hl))
    for m in models:
        marks = []
        if 2.0 in ns:
            marks.append((2.0, 300.0, 63.0, "paper: 300 m, 63 mW"))
            marks.append((2.0, 300.0, power_for(radio, 2.0, 300.0, fm, m), "ours"))
        files += plot_fig11(out / f"fig11-{m.name}", radio, ns, fm, fu, m, max(pts), marks)
    files += plot_fig2(out / "fig2", radio, fig2_n, FIG2_PTS_MW, models, fm, fu,
                       [(95.2, 0.40), (84.0, 0.20)] if fig2_n == 2.7 else [])
    return {"scenario": scn.name, "radio": radio_dict(radio),
            "F": {"F_M": fm, "F_U": fu, "source": f_label},
            "models": [{"name": m.name, "label": m.label, "R": m.R} for m in models],
            "table": rows, "files": [str(f) for f in files]}


def _radio_line(r) -> str:
    return (f"Gt = Gr = {r.gt_dBi:g}/{r.gr_dBi:g} dBi, f = {r.freq_Hz / 1e9:.4g} GHz, L = {r.L:g}, "
            f"d0 = {r.d0_m:g} m, sigma = {r.sigma_dB:g} dB, Pmin = {r.pmin_dBm:g} dBm")


def run(args: argparse.Namespace) -> int:
    from common.scenario import load_scenario

    scn = load_scenario(args.scenario, args.overrides)
    fm, fu, label = f_from_args(args)
    rep = make_charts(scn, fm, fu, label, float_list(args.ns, "--n"), float_list(args.pts, "--pt-mw"),
                      args.loss_model, args.fig2_n, args.out)
    if args.json:
        print_json(rep)
        return 0
    print(f"F_M = {fm * 100:.4g} %, F_U = {fu * 100:.4g} %: {label}")
    print(f"radio: {scn.name}: {_radio_line(scn.channel.radio)}\n")
    print((args.out / "table-v.md").read_text())
    for f in rep["files"]:
        print(f"wrote {f}")
    return 0
