"""``teleop survey``: measure a real link with the scenario's own traffic (testbed/survey.py, docs/survey.md)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from teleop.cli import add_json_arg, print_json


def _hostport(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit() or not host:
        raise argparse.ArgumentTypeError(f"{text!r}: expected HOST:PORT")
    return host, int(port)


def _schedule(text: str) -> list[tuple[float, float]]:
    """``30`` (one distance) or ``0:10,60:40`` (t_s:d_m points, linear in between)."""
    try:
        if ":" not in text:
            d = float(text)
            pts = [(0.0, d)]
        else:
            pts = [(float(a), float(b)) for a, b in (p.split(":") for p in text.split(","))]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected a distance in m, or t_s:d_m points (0:10,60:40)") from None
    if any(d <= 0 for _, d in pts) or any(b[0] < a[0] for a, b in zip(pts, pts[1:], strict=False)):
        raise argparse.ArgumentTypeError(f"{text!r}: distances must be > 0 and times ascending")
    return pts


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("survey", help="measure a real link with the run's traffic: every packet's fate, both ways")
    p.add_argument("host", nargs="?", default=None, help="the listening host (omit with --listen)")
    p.add_argument("scenario", nargs="?", default="defaults", help="whose traffic to send (default: defaults)")
    p.add_argument("--listen", action="store_true", help="be the listening side (the slave's laptop)")
    p.add_argument("--port", type=int, default=None, metavar="P", help="the listener's TCP/UDP port (47100)")
    p.add_argument("--bind", default="0.0.0.0", metavar="ADDR", help="--listen: the address to listen on")
    p.add_argument("--data-port", type=int, default=0, metavar="Q", help="this side's own UDP port (default: any)")
    p.add_argument("--data-to", type=_hostport, default=None, metavar="HOST:PORT",
                   help="send the traffic there instead of to the peer (a relay in between, e.g. a netem)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="a scenario setting (traffic.* is what the survey reads)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="traffic length (scenario's)")
    p.add_argument("--distance-m", type=_schedule, default=None, metavar="D|T:D,...",
                   help="the master-slave distance, or a schedule of it (t_s:d_m points)")
    p.add_argument("--out", type=Path, default=None, metavar="DIR", help="survey directory (new or empty)")
    add_json_arg(p)
    p.set_defaults(func=run)


def survey_fit(path: Path, radio) -> dict:
    """`teleop fit`'s n and sigma (Pr(d0) from the scenario's radio held fixed) of a survey's
    measurements.csv, for its summary; what stops a fit (one distance, no loss anywhere) is said."""
    from analysis.fit import read_measurements
    from common.errors import TeleopError
    from teleop.cmd_fit import fit_measurements

    try:
        fit = fit_measurements(read_measurements(path, "loss"), radio)
    except TeleopError as e:
        return {"error": str(e)}
    keep = ("n", "sigma_dB", "pr0_dBm")
    return {"method": fit["method"], "held_fixed": fit["held_fixed"], "points": fit["points"],
            "packets": fit["packets"], **{k: fit[k] for k in keep if k in fit},
            "how": "teleop fit measurements.csv with the survey scenario's radio (Pr(d0) fixed)"}


def run(args: argparse.Namespace) -> int:
    from common.errors import ConfigError
    from common.outdir import check_out_dir
    from testbed.scenario import load_scenario
    from testbed.survey import PORT, listen, survey, write_survey

    port = PORT if args.port is None else args.port
    if args.listen:
        if args.host is not None:
            raise ConfigError("HOST", args.host, "--listen takes no host: it waits for the other side")
        rec = listen(port, args.bind, args.data_to, log=print)
        return 1 if "vanished" in rec else 0
    if args.host is None:
        raise ConfigError("HOST", None, "give the listening host, or --listen on this one")
    out = args.out or Path(f"survey-{args.host}")
    check_out_dir(out, False)  # a survey is never written over another
    scn = load_scenario(args.scenario, args.overrides, duration_s=args.duration)
    rec = survey(args.host, scn.traffic, scn.duration_s, port, args.data_port, args.data_to, args.distance_m,
                 log=lambda *a, **k: print(*a, file=sys.stderr))
    summary = write_survey(out, rec)
    if (out / "measurements.csv").exists():
        summary["fit"] = survey_fit(out / "measurements.csv", scn.channel.radio)
        (out / "summary.json").write_text(json.dumps(summary, indent=1, sort_keys=True))
    if args.json:
        print_json(summary)
    else:
        for d, s in summary["directions"].items():
            dl = s["delay_ms"] or {}
            print(f"{d}: {s['sent']} sent, loss {100 * s['loss']:.2f} %, mean burst {s['mean_burst']}, "
                  f"delay p50 {dl.get('p50', float('nan')):.3f} ms p99 {dl.get('p99', float('nan')):.3f} ms, "
                  f"{s['duplicated']} duplicated, {s['reordered']} reordered")
        c = summary["clock"]
        print(f"clock offset {c['offset_before_us']:.1f} us (+-{c['uncertainty_before_us']:.1f}), "
              f"drift {c.get('drift_ppm', float('nan')):.3f} ppm; written to {out}")
        fit = summary.get("fit")
        if fit is not None and "error" not in fit:
            print(f"teleop fit (measurements.csv, Pr(d0) of the scenario's radio): n {fit['n']['estimate']:.3f}, "
                  f"sigma {fit['sigma_dB']['estimate']:.2f} dB")
        elif fit is not None:
            print(f"no fit of n and sigma: {fit['error']}")
    if not summary["complete"]:
        print(f"survey: incomplete, the peer vanished ({summary['vanished']}); {out} keeps what was recorded",
              file=sys.stderr)
        return 1
    return 0
