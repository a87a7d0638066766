"""``teleop``: one entry point, subcommands registered from their own modules.

Shell completion (argcomplete): ``eval "$(register-python-argcomplete teleop)"`` in ~/.bashrc
(zsh: the same after ``autoload -U bashcompinit && bashcompinit``; fish:
``register-python-argcomplete --shell fish teleop | source``).

Every subcommand that takes a scenario takes ``--set key.path=value`` (repeatable) and ``--seed N``;
every one that reports numbers takes ``--json``. User mistakes (``TeleopError``) become one line on
stderr and exit code 2 -- never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

from common.errors import TeleopError

# Each module defines register(subparsers) -> None, adding a parser with set_defaults(func=...).
# Keyed by the command it registers, so that `teleop NAME ...` imports only NAME's module: the
# others' imports are start-up a user waits for (issue 12: `teleop channel` against `ns`).
COMMANDS = {
    "sim": "teleop.cmd_sim",
    "scenarios": "teleop.cmd_scenarios",
    "sweep": "teleop.cmd_sweep",
    "master": "teleop.cmd_nodes",
    "netem": "teleop.cmd_nodes",
    "slave": "teleop.cmd_nodes",
    "run": "teleop.cmd_run",
    "channel": "teleop.cmd_channel",
    "ns2": "teleop.cmd_ns2",
    "thresholds": "teleop.cmd_thresholds",
    "schemes": "teleop.cmd_schemes",
    "charts": "teleop.cmd_charts",
    "advise": "teleop.cmd_advise",
    "validate": "teleop.cmd_validate",
    "fit": "teleop.cmd_fit",
    "paper": "teleop.cmd_paper",
    "bridge-sim": "teleop.cmd_bridge_sim",
    "export": "teleop.cmd_export",
    "plot": "teleop.cmd_plot",
    "compare": "teleop.cmd_compare",
    "config": "teleop.cmd_config",
    "survey": "teleop.cmd_survey",
}
COMMAND_MODULES = tuple(dict.fromkeys(COMMANDS.values()))

#: an example for every subcommand's --help (those that define their own epilog keep it)
EXAMPLES = {
    "sim": ["teleop sim S3", "teleop sim S5 --seed 7 --duration 10 --out sim-s5 --json",
            "teleop sim S3 --set channel.model=bernoulli --set channel.loss=0.3"],
    "scenarios": ["teleop scenarios"],
    "survey": ["teleop survey --listen   # on the slave's laptop",
               "teleop survey 192.168.1.20 S3 --duration 120 --distance-m 30 --out site-a   # on the master's"],
    "ns2": ["teleop ns2 validate   # every case against NS2 2.35 (make validate-ns2)",
            "teleop ns2 cases      # the cases, as teleop channel options"],
    "master": ["teleop master S3 --run-dir runs/manual   # one process; netem and slave in other shells"],
    "netem": ["teleop netem S3 --run-dir runs/manual"],
    "slave": ["teleop slave S3 --run-dir runs/manual"],
    "run": ["teleop run S3", "teleop run walk-away --out runs/walk && teleop plot runs/walk",
            "teleop run S3 --replay runs/walk/operator.csv --quiet --json",
            "teleop run S3 --external slave   # then: python tools/external_slave.py (docs/wire.md)",
            "teleop run S3 --foxglove 127.0.0.1:8765   # live in Foxglove (docs/live.md)"],
    "channel": ["teleop channel S3 --duration 5", "teleop channel S3 --set channel.model=dcf --trace f.npz "
                "--pcap f.pcap   # wireshark -X lua_script:tools/teleop.lua f.pcap"],
    "thresholds": ["teleop thresholds S3 --method stepped --trials 5 --out th",
                   "teleop thresholds S3 --scheduler tcp://127.0.0.1:8786 --json > th.json"],
    "schemes": ["teleop schemes S3 --out cmp   # every combination, Bernoulli and dcf (4-8 min on 2 cores)",
                "teleop schemes S3 --combinations pf/hold,wave/passive --channels bernoulli --markdown"],
    "charts": ["teleop charts --out charts", "teleop charts --thresholds th.json --loss-model eq5 --out charts"],
    "advise": ["teleop advise --n 2.3 --distance 120", "teleop advise --n 3 --pt-mw 60"],
    "validate": ["teleop validate --trials 3", "teleop validate --json > table-vi.json"],
    "fit": ["teleop fit survey.csv", "teleop fit survey.csv --plot fit.png --json"],
    "paper": ["teleop paper --out paper-report --quick"],
    "bridge-sim": ["teleop bridge-sim --master 127.0.0.1:47200"],
    "export": ["teleop export runs/S3-20250101-120000 --mcap s3.mcap   # open in Foxglove with "
               "tools/foxglove-layout.json"],
}



def add_scenario_args(p: argparse.ArgumentParser, *, scenario_default: str | None = None) -> None:
    if scenario_default is None:
        p.add_argument("scenario", help="scenario name (see `teleop scenarios`) or a YAML file")
    else:
        p.add_argument("scenario", nargs="?", default=scenario_default,
                       help=f"scenario name or YAML file (default {scenario_default})")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a setting, e.g. --set plant.ks_N_per_m=30000 (repeatable)")
    p.add_argument("--seed", type=int, default=None, help="random seed (default: the scenario's)")
    p.add_argument("--duration", type=positive_float, default=None, metavar="S",
                   help="trial length in seconds (default: the scenario's)")


def add_json_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print the results as JSON")


def positive_float(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(x) or x <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be a positive number")
    return x


def positive_int(text: str) -> int:
    try:
        x = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if x <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be a positive whole number")
    return x


def scenario_from_args(args: argparse.Namespace):  # -> Scenario (import kept lazy: CLI start-up)
    from testbed.scenario import load_scenario

    return load_scenario(args.scenario, args.overrides, args.seed, getattr(args, "duration", None))


def output_dir(text: str) -> Path:
    """``--out DIR``: made now (with its parents, like ``mkdir -p``) when it does not exist, so a
    path that cannot be made fails when the options are parsed, before any trial runs."""
    p = Path(text)
    if p.exists() and not p.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: exists and is not a directory")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise argparse.ArgumentTypeError(f"{text}: cannot make this directory ({e.strerror})") from None
    if not os.access(p, os.W_OK):
        raise argparse.ArgumentTypeError(f"{text}: directory is not writable")
    return p


def add_out_dir(p: argparse.ArgumentParser, help: str, default: Path | None = None) -> None:
    """``--out DIR`` and its ``--force``: every command that writes a directory takes both, and
    `main` refuses a DIR that holds anything before the command starts (common/outdir.py)."""
    p.add_argument("--out", type=output_dir, default=default, metavar="DIR", help=help)
    p.add_argument("--force", action="store_true",
                   help="write into --out DIR even if it is not empty, replacing its files of the same names "
                        "(without it, a DIR that holds anything is refused: a previous result is never lost)")
    p.set_defaults(out_dir_option=True)


def check_out(args: argparse.Namespace) -> None:
    """The check `add_out_dir` promises, for the command ``args`` were parsed for."""
    if getattr(args, "out_dir_option", False) and args.out is not None:
        from common.outdir import check_out_dir

        check_out_dir(Path(args.out), args.force)


def output_file(text: str) -> Path:
    """An output FILE: its directory must exist (we never create directories for a file)."""
    p = Path(text)
    if p.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: is a directory, expected a file name")
    _check_parent(p, text)
    return p


def _check_parent(p: Path, text: str) -> None:
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: no such directory {str(parent)!r}")
    if not os.access(parent, os.W_OK):
        raise argparse.ArgumentTypeError(f"{text}: directory {str(parent)!r} is not writable")


def print_json(data: Any) -> None:
    from common.records import json_default  # numpy: imported on use, not for --help

    json.dump(data, sys.stdout, indent=2, default=json_default)
    sys.stdout.write("\n")


def console(stderr: bool = False):
    """A rich Console for human output. On a terminal, rich as usual; anywhere else (a CI log,
    ``| tee``, a file) no wrapping at 80 columns -- a value broken mid-number is a wrong value --
    and no colour codes."""
    from rich.console import Console

    stream = sys.stderr if stderr else sys.stdout
    if stream.isatty():
        return Console(stderr=stderr)
    return Console(stderr=stderr, width=NOT_A_TERMINAL_WIDTH, soft_wrap=True, no_color=True, highlight=False,
                   color_system=None)


NOT_A_TERMINAL_WIDTH = 1000  # wide enough for any table the CLI prints; tables size to their content


def package_version() -> str:
    """The installed distribution's version (a checkout without an install says so)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("teleop-emulator")
    except PackageNotFoundError:
        return "unknown (not installed)"


class _VersionAction(argparse.Action):
    """``--version``, looked up only when asked for: importlib.metadata costs ~20-70 ms of every
    start-up otherwise (``teleop --help`` must stay under 0.3 s)."""

    def __init__(self, option_strings: Sequence[str], dest: str = argparse.SUPPRESS, **kw: Any) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS,
                         help="show the version and exit")

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:
        sys.stdout.write(f"teleop {package_version()}\n")  # stdout, as argparse's own version action
        parser.exit(0)


class OneLineParser(argparse.ArgumentParser):
    """argparse, but a usage mistake is one line (``teleop sim: error: ...``), exit code 2:
    the same shape as every other user error; ``--help`` still shows the full usage."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The whole parser, or (``command`` given) the one with only that command's module imported."""
    parser = OneLineParser(prog="teleop", description="Wireless bilateral teleoperation emulator")
    parser.add_argument("--version", action=_VersionAction)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=OneLineParser)
    sub.required = True
    for name in (COMMANDS[command],) if command in COMMANDS else COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    for name, p in sub.choices.items():
        if not p.epilog and name in EXAMPLES:
            p.epilog = "examples:\n" + "\n".join(f"  {line}" for line in EXAMPLES[name])
            if p.formatter_class is argparse.HelpFormatter:
                p.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = ("examples:\n  teleop sim S3\n  teleop run S3 --out runs/s3 && teleop plot runs/s3\n"
                     "  teleop COMMAND --help\n"
                     "shell completion: eval \"$(register-python-argcomplete teleop)\"")
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    return parser


def _command_named(argv: Sequence[str]) -> str | None:
    """The command a command line names (its first word), when it is one; else None."""
    return argv[0] if argv and argv[0] in COMMANDS else None


def main(argv: Sequence[str] | None = None) -> int:
    completing = argv is None and "_ARGCOMPLETE" in os.environ
    words = sys.argv[1:] if argv is None else argv
    parser = build_parser(None if completing else _command_named(words))
    if argv is None:
        _complete(parser)
    args = parser.parse_args(argv)
    func: Callable[[argparse.Namespace], int] = args.func
    try:
        check_out(args)
        return int(func(args) or 0)
    except TeleopError as e:
        print(f"teleop {args.command}: error: {e}", file=sys.stderr)
        return e.exit_code
    except OSError as e:
        if e.filename is None:
            raise  # not a path the user gave: a bug or the host, and the traceback says which
        # An output path that cannot be written, an input that cannot be read: the user's to fix.
        print(f"teleop {args.command}: error: {e.filename}: {e.strerror}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"teleop {args.command}: interrupted", file=sys.stderr)
        return 130


def _complete(parser: argparse.ArgumentParser) -> None:
    """Answer a shell's completion request (argcomplete sets _ARGCOMPLETE) and exit; else nothing."""
    import os

    if "_ARGCOMPLETE" not in os.environ:
        return
    try:
        import argcomplete
    except ImportError:
        return
    argcomplete.autocomplete(parser)


if __name__ == "__main__":
    sys.exit(main())
