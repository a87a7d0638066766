"""The real-time testbed: master, netem and slave as three processes, supervised.

Starts the three (``python -m <role> <run dir>/scenario.json --orchestrated``), waits until each
says READY (sockets bound, numba warm), hands them one common epoch a little in the future, relays
their STAT lines to a ``show`` callback (the dashboard), restarts a netem that dies (at most
MAX_NETEM_RESTARTS times, on the two sockets bound here once for the whole run and inherited by
every netem incarnation, so that nobody can take its ports meanwhile), and
when they are DONE (or on SIGINT/SIGTERM, forwarded to them) writes ``summary.json`` into the run
directory from the traces they flushed as they went, with the reference verdict (the twin on the
run's seed and recorded packet fates: testbed/summary.py). Each child's stderr is kept in the run
directory as <role>.log (a restarted netem's as netem.<segment>.log). Placement and priority are
decided here.
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from common.errors import ConfigError, RunFailedError, TeleopError
from common.records import BLOCK_SUFFIX, settle_blocks
from common.roles import START_ORDER
from common.rt.loop import check_priority, open_udp, quiet_tick_epoch_ns, rcvbuf_errors
from common.schema import to_plain
from netem.channel_sim import releases_on_arrival, saturation_warning
from slave.core import substeps
from testbed.external import write_external_records
from testbed.external_session import _external_stats, _open_external, _started_roles
from testbed.indices import check_trial_length
from testbed.nodes import check_packet_size, check_send_policy
from testbed.placement import placement_cpus, placement_warning
from testbed.running import RunningIndices
from testbed.scenario import Scenario, check_drive, load_scenario
from testbed.summary import add_verdict, behind_text, summarise_run

READY_TIMEOUT_S = 60.0


STOP_GRACE_S = 2.0


MAX_NETEM_RESTARTS = 3  # a netem that dies more often is not a glitch: the run fails, with its record


def bind_netem_sockets(rt) -> list[socket.socket]:
    """The netem's two sockets (master side, slave side), bound here once for the whole run and
    inherited by every netem incarnation: while one restarts its ports stay bound, so no other
    process can take them and receive the master's datagrams or feed the slave commands."""
    socks: list[socket.socket] = []
    try:
        for name in ("netem_master_port", "netem_slave_port"):
            port = getattr(rt, name)
            try:
                socks.append(open_udp(rt.host, port, rt.rcvbuf_B))
            except OSError as e:
                raise ConfigError(f"realtime.{name}", port, f"cannot bind it ({e.strerror}); "
                                                            "choose a free port") from None
    except BaseException:
        for sk in socks:
            sk.close()
        raise
    return socks


class _Child:
    def __init__(self, role: str, argv: list[str], lines: queue.Queue, cpus: set[int] | None = None,
                 log: Path | None = None, pass_fds: tuple[int, ...] = ()) -> None:
        self.role = role
        self.log_path = log
        # the bridge's refusals and watchdog notices, warnings, a traceback: kept, line-buffered
        self.log = open(log, "w", buffering=1) if log is not None else None  # noqa: SIM115
        pin = (lambda: os.sched_setaffinity(0, cpus)) if cpus else None
        self.proc = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True, bufsize=1, preexec_fn=pin, pass_fds=pass_fds)
        self.stderr: list[str] = []
        self.ready = self.done = False
        self.ports: list[int] = []
        threading.Thread(target=self._read, args=(lines,), daemon=True).start()
        self.err_thread = threading.Thread(target=self._read_err, daemon=True)
        self.err_thread.start()

    def _read(self, lines: queue.Queue) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            lines.put((self.role, line.rstrip("\n")))
        lines.put((self.role, None))

    def _read_err(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self.stderr.append(line.rstrip("\n"))
            if self.log is not None:
                with contextlib.suppress(OSError, ValueError):
                    self.log.write(line)
        if self.log is not None:
            with contextlib.suppress(OSError):
                self.log.close()

    def send(self, text: str) -> None:
        assert self.proc.stdin is not None
        try:
            self.proc.stdin.write(text + "\n")
            self.proc.stdin.flush()
        except (BrokenPipeError, OSError, ValueError):  # ValueError: stdin already closed
            pass

    def tell_stop(self) -> None:
        """Stop this process in any phase: before START it reads ``STOP`` (and then the end of its
        stdin), after START it takes SIGTERM as the end of the run and writes its files."""
        if self.proc.poll() is not None:
            return
        self.send("STOP")
        with contextlib.suppress(OSError, ValueError):
            if self.proc.stdin is not None:
                self.proc.stdin.close()
        with contextlib.suppress(ProcessLookupError):
            self.proc.send_signal(signal.SIGTERM)

    def last_error(self) -> str:
        tail = [ln for ln in self.stderr if ln.strip()]
        return tail[-1] if tail else exit_words(self.proc)


def exit_words(proc: subprocess.Popen) -> str:
    """How a child ended, in plain words: "SIGKILL", "exit code 3"."""
    rc = proc.poll()
    if rc is None:
        return "still running"
    if rc < 0:
        try:
            return signal.Signals(-rc).name
        except ValueError:
            return f"signal {-rc}"
    return f"exit code {rc}"


class RunFailureError(Exception):
    """A runtime failure inside the orchestrator: the reason in plain words and the log that tells
    more. run_testbed stops everything, writes summary.json with the reason, then raises
    RunFailedError (exit 1)."""

    def __init__(self, reason: str, log: Path | None = None) -> None:
        super().__init__(reason)
        self.reason = reason
        self.log = log


class _Stop:
    """Why the run is ending early: a signal to the orchestrator, or a failure."""

    def __init__(self) -> None:
        self.signal: str | None = None
        self.failure: RunFailureError | None = None
        self.phase = "start-up"
        self.events: list[str] = []  # what happened on the way, in plain words (summary.json)

    @property
    def stopping(self) -> bool:
        return self.signal is not None or self.failure is not None

    def exit_code(self) -> int:
        """What ``teleop run`` exits with: 1 for a failure, else 128 + the signal's number when one
        stopped the run (the shell's convention: 130 after SIGINT, 143 after SIGTERM), else 0."""
        if self.failure is not None:
            return 1
        return 0 if self.signal is None else 128 + signal.Signals[self.signal].value


def run_realtime(scenario: str | Scenario, overrides: list[str] | tuple[str, ...] = (), seed: int | None = None,
                 duration_s: float | None = None, out_dir: Path | None = None, quiet: bool = True,
                 show=None) -> dict[str, Any]:
    """Run the testbed once and return its summary (also written to ``<run dir>/summary.json``).

    ``scenario`` is a loaded Scenario, or a name or file loaded here with ``overrides``, ``seed`` and
    ``duration_s`` (a number, straight into the scenario)."""
    # Loaded (and so validated) here: a mistake is one line before any child starts.
    scn = scenario if isinstance(scenario, Scenario) else load_scenario(scenario, overrides, seed, duration_s)
    return run_testbed(scn, out_dir, quiet, show)


def run_testbed(scn: Scenario, out_dir: Path | None = None, quiet: bool = True, show=None) -> dict[str, Any]:
    """The three processes on one resolved scenario. Each child reads that very scenario from the run
    directory's scenario.json: it is loaded once, here, and never re-parsed from options."""
    check_drive(scn)
    check_packet_size(scn)  # before any child starts: one line, not three children failing alike
    check_send_policy(scn)
    check_priority(scn.realtime.priority)
    scn.realtime.check_testbed_ports()
    check_trial_length(scn.traffic, scn.duration_s)  # as teleop sim: a run too short to judge is a mistake
    # the slave's RK4 step must divide the period: its process would refuse it at its start (exit 1)
    # teleop channel (no plant) takes any rate, so this is the testbed's check, not the scenario's
    substeps(scn.traffic.period_s, scn.plant.substep_s)
    run_dir, on_arrival, warning = _prepare(scn, out_dir)
    log = (lambda msg: None) if quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
    if warning:
        log(f"warning: {warning}")
    netem_socks = bind_netem_sockets(scn.realtime)  # before any child: a taken port is one line, exit 2
    lines: queue.Queue = queue.Queue()
    t_launch = time.monotonic()
    cpus = placement_cpus(scn.realtime, scn.traffic.rate_hz, on_arrival)
    spawn = _Spawner(run_dir, tuple(sk.fileno() for sk in netem_socks), lines, cpus)
    external = _open_external(scn, log)  # listening before any child starts: a busy port is one line
    children: dict[str, _Child] = {}  # filled once the signal handlers are in place
    stats: dict[str, dict] = _external_stats(scn)
    retired: list[_Child] = []  # netem processes that died and were replaced
    memory: dict[str, list[tuple[float, int]]] = {}  # role -> (run time, RSS kB) from STAT lines
    restarts: list[float] = []
    stop = _Stop()
    ready_s: float | None = None
    t0_ns: int | None = None
    epoch_unix_ns: int | None = None

    def on_signal(signum, frame):  # forward (a plain kill: safe in a handler), the loops see the rest
        stop.signal = signal.Signals(signum).name
        for c in list(children.values()):
            if c.proc.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    c.proc.send_signal(signal.SIGTERM)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:  # the handlers stay until the summary is written: a second signal cannot lose it
        rcv0 = rcvbuf_errors()
        try:
            for r in _started_roles(scn):  # after the handlers: a signal from here on reaches every child
                children[r] = spawn(r)
            try:
                if _wait_ready(children, lines, stop):
                    if external is not None:
                        external.wait_ready(children, stop)
                    ready_s = time.monotonic() - t_launch
                    log(f"ready after {ready_s:.2f} s: {', '.join(f'{r} {c.ports}' for r, c in children.items())}")
                    t0_ns = quiet_tick_epoch_ns(time.monotonic_ns() + int(scn.realtime.start_delay_s * 1e9),
                                                scn.traffic.period_s, scn.traffic.slave_phase)
                    epoch_unix_ns = write_epoch(run_dir, t0_ns)  # before START: a watcher can place it at once
                    for c in children.values():
                        c.send(f"START {t0_ns}")
                    if external is not None:
                        external.start(t0_ns)
                    stop.phase = "run"
                    grace_s = scn.realtime.grace_s(scn.duration_s)
                    running = RunningIndices(run_dir / "master.csv", scn.control.H, scn.indices)
                    _follow(children, lines, stats, scn.duration_s, grace_s, show, log, stop,
                            restart=lambda k: spawn("netem", k),
                            t0_ns=t0_ns, retired=retired, memory=memory, restarted=restarts, running=running)
            except RunFailureError as e:
                stop.failure = e
            except TeleopError as e:  # the external role never came: a runtime failure with a record
                if stop.signal is None:
                    stop.failure = RunFailureError(str(e))
            if stop.stopping:  # children waiting for START see STOP; running ones SIGTERM
                for c in children.values():
                    c.tell_stop()
        finally:
            if external is not None:
                external.close(stop.stopping)
            killed = _reap({**children, **{f"retired{i}": c for i, c in enumerate(retired)}})
            for sk in netem_socks:
                sk.close()
        summary = _write_summary(run_dir, scn, stop, ready_s=ready_s, cpus=cpus, t0_ns=t0_ns,
                                 epoch_unix_ns=epoch_unix_ns, t_launch=t_launch,
                                 killed=killed, restarts=restarts, memory=memory, rcv0=rcv0, warning=warning,
                                 started=tuple(children), external=external)
        if stop.failure is not None:
            more = f", {stop.failure.log}" if stop.failure.log is not None else ""
            raise RunFailedError(f"{stop.failure.reason} (see {run_dir / 'summary.json'}{more})", summary)
        return summary
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def _prepare(scn: Scenario, out_dir: Path | None) -> tuple[Path, bool, str | None]:
    """The run directory with the resolved scenario every child reads, whether the netem releases
    on arrival (it decides the placement), and the warning the run starts with, if any."""
    if out_dir is None:
        run_dir = _new_run_dir(Path("runs") / f"{scn.name}-{time.strftime('%Y%m%d-%H%M%S')}")
    else:
        run_dir = out_dir
        run_dir.mkdir(exist_ok=True)  # a given --out: its parent was checked, its contents too (--force)
        _forget_previous_run(run_dir)
    (run_dir / "scenario.json").write_text(json.dumps(to_plain(scn), indent=2) + "\n")
    on_arrival = releases_on_arrival(scn.channel)  # how often the netem wakes
    warning = (saturation_warning(scn.channel, scn.traffic.rate_hz)
               or placement_warning(scn.realtime, scn.traffic.rate_hz, on_arrival))
    return run_dir, on_arrival, warning


def _new_run_dir(base: Path) -> Path:
    """``base``, made now, or ``base-2``, ``base-3``, ... when a run started in the same second has
    it: a default run directory is always a new one."""
    d, k = base, 1
    while True:
        try:
            d.mkdir(parents=True)
            return d
        except FileExistsError:
            k += 1
            d = base.with_name(f"{base.name}-{k}")


# The records a run writes, by name. A run written over another (teleop run --force) removes the
# previous run's first: a reader would take a netem restart's segments, the traces' blocks or a
# trace a role of this run did not get to write as this run's.
_RUN_RECORDS = (*(f"{r}*{ext}" for r in START_ORDER for ext in (".csv", ".json", ".log", f".csv{BLOCK_SUFFIX}")),
                "fates*.npz", "operator.csv", "summary.json")


def _forget_previous_run(run_dir: Path) -> None:
    for pattern in _RUN_RECORDS:
        for p in run_dir.glob(pattern):
            if p.is_file():
                p.unlink()


class _Spawner:
    """Starts a role's process (``python -m <role> <run dir>/scenario.json --orchestrated``) on its
    placement, with its stderr in <role>.log; a netem incarnation inherits the netem's sockets."""

    def __init__(self, run_dir: Path, netem_fds: tuple[int, ...], lines: queue.Queue,
                 cpus: dict[str, set[int]] | None) -> None:
        self.run_dir, self.netem_fds, self.lines, self.cpus = run_dir, netem_fds, lines, cpus

    def __call__(self, role: str, segment: int = 0) -> _Child:
        fds = self.netem_fds if role == "netem" else ()
        argv = [sys.executable, "-m", role, str(self.run_dir / "scenario.json"), "--run-dir", str(self.run_dir),
                "--orchestrated", "--segment", str(segment), *(["--fds", ",".join(map(str, fds))] if fds else [])]
        log = self.run_dir / (f"{role}.log" if segment == 0 else f"{role}.{segment}.log")
        return _Child(role, argv, self.lines, self.cpus[role] if self.cpus else None, log, fds)


EPOCH_FILE = "epoch.json"


def write_epoch(run_dir: Path, t0_ns: int) -> int:
    """The run's epoch, written into the run directory when it is set (just before START), for a tool
    that watches a run as it goes (docs/realtime.md, "The run's epoch"): ``t0_monotonic_ns`` is the
    CLOCK_MONOTONIC instant of run time 0 (START's number), ``t0_unix_ns`` the same instant on the
    wall clock (CLOCK_REALTIME, read once here). Returns the latter (summary.json ``epoch_unix_ns``)."""
    unix_ns = time.time_ns() - (time.monotonic_ns() - t0_ns)
    doc = {"t0_monotonic_ns": t0_ns, "t0_unix_ns": unix_ns, "clock": "CLOCK_MONOTONIC",
           "run_time": "t_s = (CLOCK_MONOTONIC ns - t0_monotonic_ns) * 1e-9"}
    tmp = run_dir / (EPOCH_FILE + ".tmp")
    tmp.write_text(json.dumps(doc, indent=2) + "\n")
    os.replace(tmp, run_dir / EPOCH_FILE)  # whole or absent, for a reader polling for it
    return unix_ns


def _write_summary(run_dir: Path, scn: Scenario, stop: _Stop, *, ready_s, cpus, t0_ns, t_launch, killed,
                   restarts, memory, rcv0, warning, started=START_ORDER, external=None,
                   epoch_unix_ns: int | None = None) -> dict[str, Any]:
    """summary.json from whatever the run left, with how it ended (``reason``, ``exit_code``)."""
    rcv1 = rcvbuf_errors()
    settle_blocks(run_dir)  # the traces of a process that died before making them CSV
    external_records = write_external_records(run_dir, scn)  # before the summary, which reads them
    summary = summarise_run(run_dir, scn)
    add_verdict(summary, scn, run_dir, stop.stopping)
    summary["ready_s"] = ready_s
    if t0_ns is not None:  # the run's epoch on the wall clock, as epoch.json has it since START: MCAP times
        summary["epoch_unix_ns"] = (epoch_unix_ns if epoch_unix_ns is not None
                                    else time.time_ns() - (time.monotonic_ns() - t0_ns))
    summary["cpus"] = {r: sorted(c) for r, c in cpus.items() if r in started} if cpus else None
    summary["host_cpus"] = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
    if external is not None:
        summary["external"] = {**external.info, **(external_records or {})}
    summary["interrupted"] = stop.signal is not None
    summary["reason"] = _end_reason(stop, t0_ns, t_launch)
    summary["exit_code"] = stop.exit_code()
    summary["events"] = stop.events
    summary["killed_after_grace"] = killed
    summary["netem_restarts_at_s"] = restarts
    summary["memory"] = _memory_growth(memory, scn.duration_s)
    summary["host_rcvbuf_errors"] = None if rcv0 is None or rcv1 is None else rcv1 - rcv0
    summary["warning"] = warning
    master_json = run_dir / "master.json"
    if scn.operator.source == "device" and master_json.exists():
        summary["bridge"] = json.loads(master_json.read_text()).get("bridge")
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    return summary


def _end_reason(stop: _Stop, t0_ns: int | None, t_launch: float) -> str:
    """How the run ended, in plain words (summary.json ``reason``)."""
    if stop.failure is not None:
        return stop.failure.reason
    if stop.signal is None:
        return "the run ended normally"
    if t0_ns is None:
        return f"interrupted ({stop.signal}) during start-up, {time.monotonic() - t_launch:.2f} s after launch"
    return f"interrupted ({stop.signal}) at t = {(time.monotonic_ns() - t0_ns) * 1e-9:.2f} s"


def _wait_ready(children: dict[str, _Child], lines: queue.Queue, stop: _Stop) -> bool:
    """Until every child said READY (True), or a signal came (False: the caller stops them)."""
    deadline = time.monotonic() + READY_TIMEOUT_S
    while not all(c.ready for c in children.values()):
        if stop.signal is not None:
            return False
        try:
            role, line = lines.get(timeout=0.1)  # short: a signal is seen within 0.1 s
        except queue.Empty:
            if time.monotonic() > deadline:
                late = [r for r, c in children.items() if not c.ready]
                raise RunFailureError(f"the {', '.join(late)} not ready after {READY_TIMEOUT_S:g} s",
                                      children[late[0]].log_path) from None
            continue
        c = children[role]
        if line is None:
            if stop.signal is not None:
                return False
            c.proc.wait()
            raise RunFailureError(f"the {role} failed to start ({exit_words(c.proc)}): {c.last_error()}",
                                  c.log_path)
        word, _, rest = line.partition(" ")
        if word == "READY":
            c.ready = True
            c.ports = json.loads(rest).get("ports", [])
    return True


def _follow(children, lines, stats, duration_s, grace_s, show, log, stop, restart, t0_ns, retired,
            memory, restarted: list[float], running: RunningIndices | None = None) -> None:
    """Relay STAT lines until every child is DONE. A netem that dies mid-run (a crash, a SIGKILL) is
    started again with the run's epoch: master and slave keep running through the gap, which
    their receive records show; the run times of the restarts go into ``restarted``. ``grace_s``:
    how much longer a run behind the clock may take (realtime.late_grace_s); ``running``: the
    dashboard's running indices, read from the master's trace at each of its status lines."""
    last_log = 0.0
    deadline = time.monotonic() + duration_s + grace_s + 30.0
    while not all(c.done for c in children.values()):
        try:
            role, line = lines.get(timeout=0.5)
        except queue.Empty:
            if time.monotonic() > deadline:
                late = [r for r, c in children.items() if not c.done]
                raise RunFailureError(f"the {', '.join(late)} did not finish in time",
                                      children[late[0]].log_path) from None
            continue
        c = children[role]
        if line is None:
            if not c.done:
                c.proc.wait()
                t_run = (time.monotonic_ns() - t0_ns) * 1e-9
                # In the drain too (after the traffic stopped): a new netem releases nothing, but it
                # writes the segment's record, so the run ends with a complete account.
                if role == "netem" and not stop.stopping:
                    if len(restarted) < MAX_NETEM_RESTARTS:
                        when = "" if t_run < duration_s else ", after the traffic stopped"
                        stop.events.append(f"the netem died ({exit_words(c.proc)}) at t = {t_run:.2f} s{when}; "
                                           f"restarted (segment {len(restarted) + 1})")
                        log(f"netem stopped at t = {t_run:.2f} s ({c.last_error()}); starting it again")
                        retired.append(c)
                        children["netem"] = restart(len(restarted) + 1)
                        restarted.append(t_run)
                        continue
                    _role_died(c, t_run, children, stop, f" after {MAX_NETEM_RESTARTS} restarts; the run cannot go on")
                if not stop.stopping:
                    _role_died(c, t_run, children, stop)
                c.done = True
            continue
        word, _, rest = line.partition(" ")
        if word == "READY" and role == "netem" and restarted:
            c.ready = True
            c.send(f"START {t0_ns}")
            log(f"netem running again (segment {len(restarted)})")
            continue
        if word == "STAT":
            stats[role] = json.loads(rest)
            if role == "master" and running is not None and show is not None:
                got = running.update()
                if got is not None:
                    stats[role]["running"] = got
            rss = stats[role].get("rss_kB")
            if rss is not None:
                memory.setdefault(role, []).append((stats[role].get("t_s", 0.0), rss))
            if show is not None:
                show(stats)
            elif time.monotonic() - last_log > 1.0 and len(stats) == 3:
                last_log = time.monotonic()
                log(_plain_status(stats, duration_s))
        elif word == "DONE":
            c.done = True


def _role_died(c: _Child, t_run: float, children: dict[str, _Child], stop: _Stop, more: str = "") -> None:
    """A role that cannot be replaced died: record why, and tell the survivors to stop, so that
    they write their records (master.json, netem.json, fates.npz ...) instead of running on alone
    until the end and being killed."""
    stop.failure = RunFailureError(f"the {c.role} died ({exit_words(c.proc)}) at t = {t_run:.2f} s{more}",
                                   c.log_path)
    for other in children.values():
        if other is not c:
            other.tell_stop()


def _plain_status(stats: dict[str, dict], duration_s: float) -> str:
    m, s, n = stats["master"], stats["slave"], stats["netem"]
    # an external role sends no line (its stand-in holds NaN): its values as its peer received them
    if s.get("external"):
        s = {**s, "xs_m": m.get("xs_rx_m") if m.get("xs_rx_m") is not None else float("nan")}
    if m.get("external"):
        m = {**m, "t_s": s.get("t_s", 0.0), "xm_m": s.get("xm_rx_m") if s.get("xm_rx_m") is not None else float("nan")}
    t = m.get("t_s", 0.0)
    def fixed(v: float) -> float:  # what prints as 0.00 prints without a sign ("-0.00" reads as a value)
        return round(v, 2) + 0.0

    line = (f"t {t:6.2f}/{duration_s:g} s  m2s {n['m2s']['delivered']}/{n['m2s']['offered']}  "
            f"s2m {n['s2m']['delivered']}/{n['s2m']['offered']}  x_m {fixed(m['xm_m'] * 1e3):7.2f} mm  "
            f"x_s {fixed(s['xs_m'] * 1e3):7.2f} mm  F_m {fixed(m['fm_N']):5.2f} N")
    behind = behind_text(stats, duration_s)
    return line if behind is None else f"{line}  ({behind})"


def _reap(children: dict[str, _Child]) -> list[str]:
    """Wait for every child (at most STOP_GRACE_S in all), SIGKILL what is left; returns the roles
    that had to be killed (summary.json ``killed_after_grace``: none, when stopping works)."""
    end = time.monotonic() + STOP_GRACE_S
    killed = []
    for c in children.values():
        try:
            c.proc.wait(timeout=max(0.05, end - time.monotonic()))
        except subprocess.TimeoutExpired:
            c.proc.kill()
            c.proc.wait()
            killed.append(c.role)
    for c in children.values():
        c.err_thread.join(timeout=1.0)  # the child has exited: its log is read to the end
        for fh in (c.proc.stdin, c.proc.stdout, c.proc.stderr):
            if fh is not None:
                with contextlib.suppress(OSError, ValueError):
                    fh.close()
    return killed


def _memory_growth(memory: dict[str, list[tuple[float, int]]], duration_s: float) -> dict[str, Any]:
    """Resident memory per process: after warm-up (the first quarter of the run, at least 2 s) and at
    the end, and the growth between them in percent."""
    out: dict[str, Any] = {}
    warm = min(max(2.0, 0.25 * duration_s), 0.5 * duration_s)
    for role, series in memory.items():
        after = [kb for t, kb in series if t >= warm]
        if len(after) < 2:
            continue
        out[role] = {"after_warmup_kB": after[0], "end_kB": after[-1], "max_kB": max(after),
                     "growth_percent": 100.0 * (after[-1] - after[0]) / after[0]}
    return out



# --- external roles (realtime.external; docs/wire.md, "Start handshake") -------------------------------
