"""One error tree for the whole project, converted to one line at the CLI boundary.

Borrowed from h11's split: a *local* error is the user's (a scenario key, a CLI value, a file they
handed us); a *remote* error is a peer that misbehaved (a datagram that does not decode). Neither is
a bug, so neither may surface as a traceback. Anything else that escapes is a bug and should.
"""

from __future__ import annotations


class TeleopError(Exception):
    """Base class: every error the CLI turns into a one-line message. Exit code 2: the user's
    mistake (a setting, an option, a file), unless a subclass says otherwise."""

    exit_code = 2


class RunFailedError(TeleopError):
    """The run itself failed (a process died, never became ready, ...): not the user's mistake.
    Exit code 1; the message names the log that tells more. ``summary``: what the run wrote to
    its summary.json all the same (None where it wrote none), for the CLI to show."""

    exit_code = 1

    def __init__(self, message: str, summary: dict | None = None) -> None:
        super().__init__(message)
        self.summary = summary


class ConfigError(TeleopError):
    """A scenario file, a `--set` override or a CLI option has a bad key or value.

    The message always names the key path and the offending value, e.g.
    ``plant.ks_N_per_m = 'abc': expected a number``.
    """

    def __init__(self, path: str, value: object, why: str) -> None:
        self.path = path
        self.value = value
        self.why = why
        super().__init__(f"{path} = {value!r}: {why}" if path else f"{value!r}: {why}")

    def __reduce__(self):  # survive a process pool: the default would call __init__(message)
        return (type(self), (self.path, self.value, self.why))


class InputFileError(TeleopError):
    """A file the user gave us (trajectory, measurements, trace) cannot be read as asked."""


class RemoteProtocolError(TeleopError):
    """A peer sent something that does not decode; counted and dropped, never fatal."""
