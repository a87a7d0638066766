"""An output directory never loses a result: ``--out DIR`` must be new or empty, or ``--force``.

Every command that writes a directory (teleop run, sim, sweep, thresholds, charts, paper; also
``python -m analysis.paper``) calls `check_out_dir` before it writes anything: a run directory
holds a run's only record (traces, timing, summary.json), and writing another run into it replaced
some files and left others, a directory that is neither run."""

from __future__ import annotations

from pathlib import Path

from common.errors import ConfigError

LISTED = 3  # entries a refusal names: enough to recognise what is there


def check_out_dir(path: Path, force: bool, option: str = "--out") -> None:
    """Refuse ``path`` when it holds anything, unless ``force`` (then its files of the names the
    command writes are replaced). A path that does not exist yet, or an empty directory, is fine."""
    if force or not path.is_dir():
        return
    names = sorted(p.name for p in path.iterdir())
    if not names:
        return
    shown = ", ".join(names[:LISTED]) + (f" and {len(names) - LISTED} more" if len(names) > LISTED else "")
    raise ConfigError(option, str(path), f"not empty ({shown}): a previous result would be overwritten; "
                      "give a new directory, or --force to write into this one")
