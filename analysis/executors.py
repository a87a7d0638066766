"""Where independent trials run: in this process, on local worker processes, or on a Dask cluster.

Every executor has two methods: ``map(fn, items, progress) -> list``, results in the order of
``items``, ``progress(done, total)`` called as results arrive; and ``imap(fn, items)``, which
yields ``(index, result)`` as each finishes (in any order), so a caller can use the first results
while the rest run and keep them when interrupted (`teleop schemes`: closing the generator
cancels what has not started). ``fn`` must be a module-level function and ``items`` picklable,
because the work may cross a process (or machine) boundary. Where a result lands depends only on
its index, never on the order they finish in: the same seeds give the same numbers on any executor.

* `SerialExecutor`: one after the other, here. What a single trial, ``--jobs 1`` or the wall
  clock use (the real-time testbed owns fixed UDP ports, so its trials cannot overlap).
* `LocalExecutor`: a ``ProcessPoolExecutor`` with one worker per core by default.
* `DaskExecutor`: ``dask.distributed.Client(address)``; the same functions run on the cluster's
  workers, which must be able to import this project (same code, same virtualenv). Dask is an
  optional dependency, imported only here and only when a scheduler address is given.

`run_spec_wall` is the wall-clock counterpart of `analysis.sweep.run_spec`: one trial through the
real-time testbed (``testbed.realtime.run_realtime``), imported lazily. Its ``indices`` and
``region`` are the run's *verdict* (testbed/summary.py): the wall-clock ones where the run is valid,
the reference twin's for the same packet fates where the host limited it (``verdict.source``
says which; the wall-clock values stay as ``wall_indices`` and ``wall_region``), so `teleop
thresholds --clock wall` and `teleop validate --clock wall` judge what `teleop run` prints.
`wall_traces` is the same rule for the studies that need a run's traces, not its indices (the ramp
and Fig. 8 methods).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any, Protocol

from common.errors import ConfigError, InputFileError, TeleopError

Progress = Callable[[int, int], None]


class WorkerError(TeleopError):
    """A user mistake met inside a worker, re-raised as a plain (picklable) one-line error."""


class _Guarded:
    """``fn`` with its TeleopErrors turned into WorkerError.

    ConfigError's constructor takes (path, value, why), so it does not survive the pickling a
    process pool or Dask does on the way back (the pool breaks instead); its message does.
    """

    def __init__(self, fn: Callable[[Any], Any]) -> None:
        self.fn = fn

    def __call__(self, item: Any) -> Any:
        try:
            return self.fn(item)
        except TeleopError as e:
            raise WorkerError(str(e)) from None


class Executor(Protocol):
    name: str

    def map(self, fn: Callable[[Any], Any], items: Sequence[Any], progress: Progress | None = None) -> list: ...

    def imap(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[tuple[int, Any]]: ...


def _map_by_imap(ex: Executor, fn: Callable[[Any], Any], items: Sequence[Any], progress: Progress | None) -> list:
    out: list[Any] = [None] * len(items)
    for done, (i, r) in enumerate(ex.imap(fn, items)):
        out[i] = r
        if progress:
            progress(done + 1, len(items))
    return out


class SerialExecutor:
    name = "serial"

    def map(self, fn: Callable[[Any], Any], items: Sequence[Any], progress: Progress | None = None) -> list:
        return _map_by_imap(self, fn, items, progress)

    def imap(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        for i, item in enumerate(items):
            yield i, fn(item)


def _ignore_sigint() -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


class LocalExecutor:
    """Worker processes on this machine (``jobs`` of them; None or 0: one per core)."""

    def __init__(self, jobs: int | None = None) -> None:
        if jobs is not None and jobs < 0:
            raise ConfigError("--jobs", jobs, "must be a number of processes >= 1, or 0 for one per core")
        self.jobs = jobs or os.cpu_count() or 1
        self.name = f"local ({self.jobs} processes)"

    def map(self, fn: Callable[[Any], Any], items: Sequence[Any], progress: Progress | None = None) -> list:
        return _map_by_imap(self, fn, items, progress)

    def imap(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        if self.jobs == 1 or len(items) <= 1:
            yield from SerialExecutor().imap(fn, items)
            return
        # Ctrl-C is the parent's to handle (keep what finished, cancel the rest); a worker that took
        # it too would die mid-trial and break the pool
        pool = ProcessPoolExecutor(max_workers=min(self.jobs, len(items)), initializer=_ignore_sigint)
        try:
            g = _Guarded(fn)
            # at most two queued per worker: an interrupted run cancels the rest without having
            # pickled them all, and the items run in their order (the caller's first ones first)
            todo = iter(enumerate(items))
            pending: dict[Any, int] = {}

            def top_up() -> None:
                while len(pending) < 2 * self.jobs:
                    nxt = next(todo, None)
                    if nxt is None:
                        return
                    pending[pool.submit(g, nxt[1])] = nxt[0]

            top_up()
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for f in sorted(done, key=pending.__getitem__):
                    i = pending.pop(f)
                    yield i, f.result()
                top_up()
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


class DaskExecutor:
    """A Dask distributed scheduler at ``address`` (``tcp://host:port``)."""

    def __init__(self, address: str) -> None:
        if "://" not in address:
            raise ConfigError("--scheduler", address, "expected a scheduler address like tcp://127.0.0.1:8786")
        self.address = address
        self.name = f"dask ({address})"

    def map(self, fn: Callable[[Any], Any], items: Sequence[Any], progress: Progress | None = None) -> list:
        return _map_by_imap(self, fn, items, progress)

    def imap(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        try:
            from dask.distributed import Client, as_completed
        except ImportError:
            raise TeleopError("--scheduler needs Dask: pip install 'dask[distributed]' "
                              "(or the project's 'dask' extra)") from None
        try:
            client = Client(self.address, timeout="10s")
        except (OSError, TimeoutError) as e:
            raise TeleopError(f"--scheduler {self.address}: cannot connect ({e})") from None
        futures: list[Any] = []
        try:
            futures = client.map(_Guarded(fn), list(items), pure=False)
            index = {f.key: i for i, f in enumerate(futures)}
            for f in as_completed(futures):
                yield index[f.key], f.result()
        finally:
            client.cancel(futures)  # an interrupted caller: nothing left running on the cluster
            client.close()


def make_executor(scheduler: str | None = None, jobs: int | None = None) -> Executor:
    """Dask when a scheduler address is given, else local processes (``jobs``, default all cores)."""
    if scheduler:
        return DaskExecutor(scheduler)
    return LocalExecutor(jobs)


def realtime_runner() -> Callable[..., dict]:
    """``testbed.realtime.run_realtime``, or a one-line error when the testbed is not installed."""
    try:
        from testbed.realtime import run_realtime
    except ImportError:
        raise TeleopError("--clock wall: the real-time testbed (testbed.realtime.run_realtime) "
                          "is not available") from None
    return run_realtime


def run_spec_wall(spec: Any) -> dict:
    """One `analysis.sweep.TrialSpec` through the real-time testbed; its summary dict."""
    run = realtime_runner()
    with tempfile.TemporaryDirectory(prefix="teleop-wall-") as tmp:
        s = run(spec.scenario, list(spec.overrides), spec.seed, None, Path(tmp), quiet=True)
    v = s.get("verdict") or {}
    if v.get("region") is None:
        raise TeleopError(f"--clock wall: no verdict for {spec.scenario} seed {spec.seed}: "
                          + "; ".join((s.get("validity") or {}).get("reasons", [])))
    return {**s, "wall_indices": s.get("indices"), "wall_region": s.get("region"),
            "indices": v["indices"], "region": v["region"]}


#: ``wall_traces``'s third value: where a trial's traces came from
SOURCE_WALL, SOURCE_REFERENCE = "wall", "reference (host-limited)"


def wall_traces(spec: Any, scn: Any, prefix: str) -> tuple[dict, dict, str]:
    """One `analysis.sweep.TrialSpec` (loaded as ``scn``) through the real-time testbed: its master
    and slave traces and where they came from. The run's own where the run is valid
    (summary.json ``validity``); where the host limited it, the reference twin's for the same packet
    fates, over the time the run covered -- the rule of every other --clock wall verdict."""
    from common.records import read_columns_csv
    from testbed.reference import run_reference

    run = realtime_runner()
    with tempfile.TemporaryDirectory(prefix=prefix) as tmp:
        d = Path(tmp)
        summary = run(spec.scenario, list(spec.overrides), spec.seed, None, d, quiet=True)
        if (summary.get("validity") or {}).get("valid"):
            try:
                return read_columns_csv(d / "master.csv"), read_columns_csv(d / "slave.csv"), SOURCE_WALL
            except (OSError, StopIteration, ValueError) as e:
                raise InputFileError(f"--clock wall: the testbed wrote no readable master.csv/slave.csv "
                                     f"({e})") from None
        ref = run_reference(scn, d, None if summary.get("complete") else summary.get("ran_s"))
        if not ref.get("available"):
            raise InputFileError(f"--clock wall: {spec.scenario} seed {spec.seed} was host-limited and has no "
                                 f"reference ({ref.get('why')})")
        m, s = ref["_traces"]
        return m, s, SOURCE_REFERENCE
