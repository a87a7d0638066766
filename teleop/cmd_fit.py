"""``teleop fit FILE.csv``: estimate n, sigma and Pr(d0) from field measurements (analysis/fit.py)."""

from __future__ import annotations

import argparse
from pathlib import Path

from teleop.cli import add_json_arg, output_file, positive_float, print_json


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fit", help="fit the shadowing channel (n, sigma, Pr(d0)) to measurements")
    p.add_argument("file", type=Path, help="CSV: d_m,rx_dBm (power) or d_m,sent,received (loss)")
    p.add_argument("--kind", choices=("auto", "power", "loss"), default="auto", help="file kind (from the header)")
    p.add_argument("--base", default="table-vi", metavar="SCENARIO",
                   help="scenario whose radio supplies Pt, gains, carrier, d0, Pmin (default table-vi)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a radio or MAC setting of the base (channel.radio.*, channel.mac.*; repeatable)")
    p.add_argument("--d0", type=positive_float, default=None, metavar="M", help="reference distance (base's d0_m)")
    p.add_argument("--pmin-dbm", type=float, default=None, metavar="DBM",
                   help="loss fit: the receive threshold (default: the base's pmin_dBm)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--pr0-dbm", type=float, default=None, metavar="DBM",
                   help="loss fit: hold Pr(d0) at this value (default: Friis at d0 from the base radio)")
    g.add_argument("--fix-sigma", type=positive_float, default=None, metavar="DB", help="loss fit: hold sigma")
    g.add_argument("--fix-n", type=positive_float, default=None, metavar="N", help="loss fit: hold n")
    p.add_argument("--confidence", type=float, default=0.95, metavar="C", help="confidence level (0.95)")
    p.add_argument("--yaml", type=output_file, default=None, metavar="FILE", help="write the channel block to FILE")
    p.add_argument("--plot", type=output_file, default=None, metavar="FILE",
                   help="plot the data and the fit: .png (300 dpi), .pdf or .svg, by the suffix")
    p.add_argument("--width", choices=("column", "page"), default="column",
                   help="--plot's print width: column (3.5 in, default) or page (7 in)")
    add_json_arg(p)
    p.set_defaults(func=run)


def fit_measurements(m, r, confidence: float = 0.95, pmin_dBm: float | None = None, pr0_dBm: float | None = None,
                     fix_sigma: float | None = None, fix_n: float | None = None) -> dict:
    """The fit of measurements ``m`` (analysis.fit.Measurements) on the base radio ``r``: powers by
    least squares; losses by the probit MLE with Pr(d0) from ``r`` held fixed unless one of
    ``pr0_dBm``, ``fix_sigma``, ``fix_n`` is given (`teleop fit`, and the survey's summary)."""
    from analysis.fit import fit_loss, fit_power
    from netem.propagation import mean_rx_dbm

    d0 = r.d0_m
    if m.kind == "power":
        return fit_power(m, d0, confidence)
    pmin = r.pmin_dBm if pmin_dBm is None else pmin_dBm
    if pr0_dBm is None and fix_sigma is None and fix_n is None:
        pr0_dBm = mean_rx_dbm(r.pt_mW, r.gt_dBi, r.gr_dBi, r.freq_Hz, r.L, d0, r.n, d0)
    return fit_loss(m, pmin, d0, confidence, pr0_dBm, fix_sigma, fix_n)


def run(args: argparse.Namespace) -> int:
    from analysis.fit import channel_yaml, plot_fit, read_measurements
    from common.errors import ConfigError
    from testbed.scenario import load_radio

    if not 0.5 <= args.confidence < 1.0:
        raise ConfigError("--confidence", args.confidence, "expected a level in [0.5, 1)")
    if args.plot is not None:
        from teleop.cmd_plot import check_figure_path

        check_figure_path(args.plot, "--plot")  # before the fit: a wrong suffix is a one-line error
    # --d0 is the base radio's d0_m: it gets that setting's bounds (Friis at d0 needs a real one)
    d0_set = [] if args.d0 is None else [f"channel.radio.d0_m={args.d0!r}"]
    try:
        base = load_radio(args.base, [*args.overrides, *d0_set])
    except ConfigError as e:
        if d0_set and e.path == "channel.radio.d0_m":
            raise ConfigError("--d0", args.d0, e.why) from None
        raise
    r = base.channel.radio
    m = read_measurements(args.file, args.kind)
    fit = fit_measurements(m, r, args.confidence, args.pmin_dbm, args.pr0_dbm, args.fix_sigma, args.fix_n)
    yaml_text = channel_yaml(fit, r)
    fit["channel_yaml"] = yaml_text
    if args.yaml is not None:
        args.yaml.write_text(yaml_text)
    if args.plot is not None:
        plot_fit(args.plot, m, fit, args.width)
    if args.json:
        print_json(fit)
        return 0
    conf = int(round(args.confidence * 100))
    print(f"{m.path}: {fit['kind']} data, {fit['points']} rows; {fit['method']}")
    for name, unit in (("pr0_dBm", "dBm"), ("n", ""), ("sigma_dB", "dB")):
        v = fit[name]
        extra = "(held fixed)" if v.get("fixed") else f"{conf} % CI [{v['ci'][0]:.4g}, {v['ci'][1]:.4g}]"
        print(f"  {name:9s} = {v['estimate']:.4g} {unit:3s} {extra}")
    print("\n" + yaml_text, end="")
    for f in (args.yaml, args.plot):
        if f is not None:
            print(f"wrote {f}")
    return 0
