"""``teleop advise --n N --distance M`` (or ``--pt-mw P``): the power or distance for each region."""

from __future__ import annotations

import argparse
import sys

from teleop.cli import add_json_arg, positive_float, print_json
from teleop.cmd_charts import add_f_args, add_radio_args, f_from_args, f_sources


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("advise", help="minimum power at a distance, or maximum distance at a power, per region")
    add_radio_args(p)
    p.add_argument("--n", type=positive_float, default=None,
                   help="path loss exponent of the environment (default: the scenario's channel.radio.n)")
    p.add_argument("--distance", type=positive_float, default=None, metavar="M", help="master-slave distance (m)")
    p.add_argument("--pt-mw", type=positive_float, default=None, metavar="P", help="transmit power (mW)")
    p.add_argument("--loss-model", choices=("eq5", "retry", "both"), default="both",
                   help="eq5 (per frame, no retries), retry (after 802.11 retries) or both (default)")
    add_f_args(p)
    add_json_arg(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from analysis.advise import advise, describe, sanity_warnings
    from analysis.charts import models_for, radio_dict
    from common.errors import TeleopError
    from testbed.scenario import load_radio

    if args.distance is None and args.pt_mw is None:
        raise TeleopError("give --distance M, --pt-mw P, or both")
    scn = load_radio(args.scenario, [*args.overrides, *([f"channel.radio.n={args.n!r}"] if args.n else [])])
    radio = scn.channel.radio  # what is reported is what is computed with, --n included
    sources = f_sources(args)
    if sources is not None:
        return _per_combination(args, scn, radio, sources)
    fm, fu, label = f_from_args(args)
    results = [advise(radio, radio.n, fm, fu, m, args.distance, args.pt_mw)
               for m in models_for(scn, args.loss_model)]
    warnings = sanity_warnings(args.distance, args.pt_mw)
    if args.json:
        print_json({"scenario": scn.name, "radio": radio_dict(radio), "F_source": label,
                    "warnings": warnings, "results": results})
        return 0
    for w in warnings:
        print(f"teleop advise: warning: {w}", file=sys.stderr)
    print(f"radio: scenario {scn.name}, n = {radio.n:g}; F_M/F_U: {label}")
    for r in results:
        print("\n".join(describe(r)))
    return 0


def _per_combination(args: argparse.Namespace, scn, radio, sources: list) -> int:
    """Every combination of a `teleop schemes` result at this n, d and/or Pt: with both, which
    are acceptable, marginal, unacceptable (per loss model); with one, each one's power or reach."""
    from analysis.advise import advise, describe, sanity_warnings
    from analysis.charts import loss_at, models_for, radio_dict

    models = models_for(scn, args.loss_model)
    rows = []
    for s in sources:
        row: dict = {"combination": s.label, "source": s.source, "F": s.f_values, "F_lower_bound": s.lower_bound}
        if s.why is None:  # a chartable F: the power / reach, as `teleop advise` gives them for one system
            row["results"] = [advise(radio, radio.n, s.fm, s.fu, m, args.distance, args.pt_mw) for m in models]
        else:
            row["no_chart"] = s.why
        rows.append(row)
    warnings = sanity_warnings(args.distance, args.pt_mw)
    regions = {}
    if args.distance is not None and args.pt_mw is not None:
        for m in models:
            loss = loss_at(radio, radio.n, args.pt_mw, args.distance, m)
            by: dict = {k: [] for k in ("acceptable", "marginal", "unacceptable", "undetermined")}
            for s in sources:
                by[s.region(loss)].append(s.label)
            regions[m.name] = {"loss": loss, **by}
    if args.json:
        print_json({"scenario": scn.name, "radio": radio_dict(radio), "warnings": warnings, "regions": regions,
                    "combinations": rows})
        return 0
    for w in warnings:
        print(f"teleop advise: warning: {w}", file=sys.stderr)
    print(f"radio: scenario {scn.name}, n = {radio.n:g}; F_M/F_U: per combination ({args.thresholds})")
    if regions:
        for m in models:
            reg = regions[m.name]
            print(f"\n{m.label}: at {args.distance:g} m with {args.pt_mw:g} mW, loss {reg['loss'] * 100:.2f} %")
            for k in ("acceptable", "marginal", "unacceptable", "undetermined"):
                if k != "undetermined" or reg[k]:
                    print(f"  {k} ({len(reg[k])}): {', '.join(reg[k]) if reg[k] else '-'}")
        if any(regions[m.name]["undetermined"] for m in models):
            print("\n(undetermined: a censored F is only known to be at least the end of the tested range)")
        return 0
    for r in rows:
        print(f"\n{r['combination']}" + (f": {r['no_chart']}" if "no_chart" in r else ""))
        for a in r.get("results", []):
            print("\n".join("  " + line for line in describe(a)))
    return 0
