"""``teleop run SCENARIO``: the real-time testbed -- master, netem and slave as three processes.

Starts the three (``teleop <role> ... --orchestrated``), waits until each says READY (sockets
bound, numba warm), hands them one common epoch a little in the future, shows a live dashboard
from their STAT lines, and when they are DONE (or on SIGINT/SIGTERM, forwarded to them) writes
``summary.json`` into the run directory from the traces they flushed as they went.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from common.errors import ConfigError, TeleopError
from teleop.cli import add_json_arg, add_scenario_args, positive_float, print_json

ROLES = ("netem", "slave", "master")  # start order: the receivers first
READY_TIMEOUT_S = 60.0
STOP_GRACE_S = 2.0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run the real-time testbed: three UDP processes in wall-clock time")
    add_scenario_args(p, scenario_default="S3")
    add_json_arg(p)
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="run directory (default runs/<scenario>-<time>)")
    p.add_argument("--quiet", action="store_true", help="no dashboard or log, only the result")
    add_replay_args(p)
    p.set_defaults(func=run)


def add_replay_args(p: argparse.ArgumentParser) -> None:
    """``--replay FILE`` and its options (teleop run and teleop sim; docs/replay.md)."""
    g = p.add_argument_group("replay a recorded operator trajectory (docs/replay.md)")
    g.add_argument("--replay", type=Path, default=None, metavar="FILE",
                   help="operator.csv (or a run directory, or any CSV with t_s and xm_m) to replay")
    g.add_argument("--replay-mode", choices=("stimulus", "operator"), default="stimulus",
                   help="stimulus: x_m is the recording (rigid hand); operator: the recording is the "
                        "intention of the Eq. 2 hand, so the force fed back changes the motion (default stimulus)")
    g.add_argument("--replay-rate", type=positive_float, default=1.0, metavar="R",
                   help="recorded seconds per run second (default 1)")
    g.add_argument("--replay-start", type=float, default=0.0, metavar="S",
                   help="start this many seconds into the recording (default 0)")
    g.add_argument("--replay-loop", action="store_true", help="loop the recording instead of holding its end")


def replay_args_overrides(args: argparse.Namespace) -> list[str]:
    if getattr(args, "replay", None) is None:
        return []
    from master.recording import replay_overrides

    if args.replay_start < 0:
        raise ConfigError("--replay-start", args.replay_start, "must be >= 0")
    return replay_overrides(args.replay, args.replay_mode, args.replay_rate, args.replay_loop, args.replay_start)


def wakeups_per_s(rate_hz: float, on_arrival: bool) -> float:
    """How often the three processes wake: the master and the slave once per tick each, the netem
    once per datagram (each way), and once more per release when the channel holds frames."""
    return 2 * rate_hz + 2 * rate_hz * (1 if on_arrival else 2)


def placement_cpus(rt, rate_hz: float, on_arrival: bool = True) -> dict[str, set[int]] | None:
    """Which vCPUs each process runs on.

    On these VMs a wake-up is what costs (~30 us of CPU, ~40 us more when it crosses vCPUs), so the
    three share one vCPU while it can carry them: every hand-off is then a context switch instead
    of a cross-vCPU wake-up, and with the netem's hot thread above the others (SCHED_FIFO, or nice
    without the right to it) a datagram is relayed the moment it is sent. Measured at 5 kHz each
    way through a zero-delay channel (20 000 wake-ups/s): 0.91 core, latency p50 29 us, residence
    p99 44 us, against 1.05 cores, 59 us and 56 us spread over two. A channel that holds frames
    makes the netem wake twice per packet (30 000/s at 5 kHz), which one vCPU cannot carry: then
    the master and the slave (which wake only on their own timers) share one and the netem gets the
    other. ``realtime.placement`` overrides; a user's taskset is respected."""
    if not hasattr(os, "sched_getaffinity"):
        return None
    cpus = sorted(os.sched_getaffinity(0))
    fits = wakeups_per_s(rate_hz, on_arrival) <= rt.shared_max_wakeups
    shared = rt.placement == "shared" or (rt.placement == "auto" and fits)
    if shared or len(cpus) < 2:
        return {r: {cpus[-1]} for r in ROLES}
    return {"master": {cpus[0]}, "slave": {cpus[0]}, "netem": {cpus[1]}}


def placement_warning(rt, rate_hz: float, on_arrival: bool) -> str | None:
    """A forced ``shared`` placement beyond the wake-up budget: the one vCPU will not keep up."""
    wakeups = wakeups_per_s(rate_hz, on_arrival)
    if rt.placement == "shared" and wakeups > rt.shared_max_wakeups:
        return (f"realtime.placement=shared: {wakeups:.0f} wake-ups/s on one vCPU, more than "
                f"realtime.shared_max_wakeups={rt.shared_max_wakeups:.0f}; expect ticks to fall behind")
    return None


class _Child:
    def __init__(self, role: str, argv: list[str], lines: queue.Queue, cpus: set[int] | None = None) -> None:
        self.role = role
        pin = (lambda: os.sched_setaffinity(0, cpus)) if cpus else None
        self.proc = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True, bufsize=1, preexec_fn=pin)
        self.stderr: list[str] = []
        self.ready = self.done = False
        self.ports: list[int] = []
        threading.Thread(target=self._read, args=(lines,), daemon=True).start()
        threading.Thread(target=self._read_err, daemon=True).start()

    def _read(self, lines: queue.Queue) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            lines.put((self.role, line.rstrip("\n")))
        lines.put((self.role, None))

    def _read_err(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self.stderr.append(line.rstrip("\n"))

    def send(self, text: str) -> None:
        assert self.proc.stdin is not None
        try:
            self.proc.stdin.write(text + "\n")
            self.proc.stdin.flush()
        except (BrokenPipeError, OSError):
            pass

    def last_error(self) -> str:
        tail = [ln for ln in self.stderr if ln.strip()]
        return tail[-1] if tail else f"exited with code {self.proc.poll()}"


def run_realtime(scenario: str, overrides: list[str] | tuple[str, ...] = (), seed: int | None = None,
                 duration_s: float | None = None, out_dir: Path | None = None, quiet: bool = True,
                 show=None) -> dict[str, Any]:
    """Run the testbed once and return its summary (also written to ``<run dir>/summary.json``)."""
    from common.rtloop import check_priority, quiet_tick_epoch_ns, rcvbuf_errors
    from common.scenario import load_scenario
    from common.schema import to_plain
    from netem.channel_sim import releases_on_arrival, saturation_warning

    overrides = list(overrides)
    if duration_s is not None:
        overrides.append(f"duration_s={duration_s}")
    scn = load_scenario(scenario, overrides, seed)  # validate here: one-line errors, no children
    from master.recording import check_drive

    check_drive(scn)
    check_priority(scn.realtime.priority)
    run_dir = out_dir or Path("runs") / f"{scn.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "scenario.json").write_text(json.dumps(to_plain(scn), indent=2) + "\n")
    on_arrival = releases_on_arrival(scn.channel)  # how often the netem wakes: decides placement
    warning = (saturation_warning(scn.channel, scn.traffic.rate_hz)
               or placement_warning(scn.realtime, scn.traffic.rate_hz, on_arrival))
    log = (lambda msg: None) if quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
    if warning:
        log(f"warning: {warning}")

    base = [sys.executable, "-m", "teleop"]
    common = [scenario, *sum((["--set", o] for o in overrides), []), "--seed", str(scn.seed),
              "--run-dir", str(run_dir), "--orchestrated"]
    lines: queue.Queue = queue.Queue()
    t_launch = time.monotonic()
    cpus = placement_cpus(scn.realtime, scn.traffic.rate_hz, on_arrival)
    children = {r: _Child(r, [*base, r, *common], lines, cpus[r] if cpus else None) for r in ROLES}
    stats: dict[str, dict] = {}
    retired: list[_Child] = []  # netem processes that died and were replaced
    memory: dict[str, list[tuple[float, int]]] = {}  # role -> (run time, RSS kB) from STAT lines
    restarts: list[float] = []
    interrupted = {"flag": False}

    def on_signal(signum, frame):  # forward, then let the children finish their files
        interrupted["flag"] = True
        for c in children.values():
            if c.proc.poll() is None:
                c.proc.send_signal(signal.SIGTERM)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    rcv0 = rcvbuf_errors()
    try:
        _wait_ready(children, lines)
        ready_s = time.monotonic() - t_launch
        log(f"ready after {ready_s:.2f} s: {', '.join(f'{r} {c.ports}' for r, c in children.items())}")
        t0_ns = quiet_tick_epoch_ns(time.monotonic_ns() + int(scn.realtime.start_delay_s * 1e9),
                                    scn.traffic.period_s, scn.traffic.slave_phase)
        for c in children.values():
            c.send(f"START {t0_ns}")
        restarts = _follow(children, lines, stats, scn.duration_s, show, log, interrupted,
                           restart=lambda k: _Child("netem", [*base, "netem", *common, "--segment", str(k)], lines,
                                                    cpus["netem"] if cpus else None),
                           t0_ns=t0_ns, retired=retired, memory=memory)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        _reap({**children, **{f"retired{i}": c for i, c in enumerate(retired)}})
    rcv1 = rcvbuf_errors()
    from teleop.run_summary import summarise_run

    summary = summarise_run(run_dir, scn)
    summary["ready_s"] = ready_s
    summary["cpus"] = {r: sorted(c) for r, c in cpus.items()} if cpus else None
    summary["interrupted"] = interrupted["flag"]
    summary["netem_restarts_at_s"] = restarts
    summary["memory"] = _memory_growth(memory, scn.duration_s)
    summary["host_rcvbuf_errors"] = None if rcv0 is None or rcv1 is None else rcv1 - rcv0
    summary["warning"] = warning
    master_json = run_dir / "master.json"
    if scn.operator.source == "device" and master_json.exists():
        summary["bridge"] = json.loads(master_json.read_text()).get("bridge")
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    return summary


def _wait_ready(children: dict[str, _Child], lines: queue.Queue) -> None:
    deadline = time.monotonic() + READY_TIMEOUT_S
    while not all(c.ready for c in children.values()):
        try:
            role, line = lines.get(timeout=max(0.0, deadline - time.monotonic()))
        except queue.Empty:
            raise TeleopError(f"processes not ready after {READY_TIMEOUT_S:g} s") from None
        c = children[role]
        if line is None:
            c.proc.wait()
            raise TeleopError(f"{role} failed to start: {c.last_error()}")
        word, _, rest = line.partition(" ")
        if word == "READY":
            c.ready = True
            c.ports = json.loads(rest).get("ports", [])


def _follow(children, lines, stats, duration_s, show, log, interrupted, restart, t0_ns, retired,
            memory) -> list[float]:
    """Relay STAT lines until every child is DONE. A netem that dies mid-run (a crash, a SIGKILL) is
    started again with the run's epoch: master and slave keep running through the gap, which
    their receive records show. Returns the run times at which the netem was restarted."""
    last_log = 0.0
    deadline = time.monotonic() + duration_s + 30.0
    restarted: list[float] = []
    while not all(c.done for c in children.values()):
        try:
            role, line = lines.get(timeout=0.5)
        except queue.Empty:
            if time.monotonic() > deadline:
                raise TeleopError("processes did not finish in time") from None
            continue
        c = children[role]
        if line is None:
            if not c.done:
                c.proc.wait()
                t_run = (time.monotonic_ns() - t0_ns) * 1e-9
                if role == "netem" and not interrupted["flag"] and t_run < duration_s:
                    log(f"netem stopped at t = {t_run:.2f} s ({c.last_error()}); starting it again")
                    retired.append(c)
                    children["netem"] = restart(len(restarted) + 1)
                    restarted.append(t_run)
                    continue
                if not interrupted["flag"]:
                    raise TeleopError(f"{role} stopped unexpectedly: {c.last_error()}")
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
    return restarted


def _plain_status(stats: dict[str, dict], duration_s: float) -> str:
    m, s, n = stats["master"], stats["slave"], stats["netem"]
    t = m.get("t_s", 0.0)
    return (f"t {t:6.2f}/{duration_s:g} s  m2s {n['m2s']['delivered']}/{n['m2s']['offered']}  "
            f"s2m {n['s2m']['delivered']}/{n['s2m']['offered']}  x_m {m['x_m'] * 1e3:7.2f} mm  "
            f"x_s {s['x_s'] * 1e3:7.2f} mm  F_m {m['f_m']:5.2f} N")


def _reap(children: dict[str, _Child]) -> None:
    end = time.monotonic() + STOP_GRACE_S
    for c in children.values():
        try:
            c.proc.wait(timeout=max(0.05, end - time.monotonic()))
        except subprocess.TimeoutExpired:
            c.proc.kill()
            c.proc.wait()
    for c in children.values():
        for fh in (c.proc.stdin, c.proc.stdout, c.proc.stderr):
            if fh is not None:
                with contextlib.suppress(OSError):
                    fh.close()


def run(args: argparse.Namespace) -> int:
    show = None
    dash = None
    args.overrides = [*args.overrides, *replay_args_overrides(args)]
    if not args.quiet and not args.json and sys.stdout.isatty():
        from common.scenario import load_scenario
        from teleop.dashboard import Dashboard

        scn = load_scenario(args.scenario, args.overrides, args.seed)
        dash = Dashboard(args.duration or scn.duration_s, scn.indices.thresholds)
        show = dash.update
    try:
        if dash is not None:
            dash.start()
        summary = run_realtime(args.scenario, args.overrides, args.seed, args.duration, args.out,
                               quiet=args.quiet or args.json, show=show)
    finally:
        if dash is not None:
            dash.stop()
    if args.json:
        print_json(summary)
    else:
        from teleop.run_summary import print_summary

        print_summary(summary)
        _print_bridge(summary.get("bridge"))
    return 130 if summary.get("interrupted") else 0


def _print_bridge(b: dict[str, Any] | None) -> None:
    if not b:
        return
    c = b.get("counters", {})
    refused = ", ".join(f"{k} {v}" for k, v in b.get("refused", {}).items()) or "none"
    print(f"bridge: device {b.get('peer') or 'never seen'}  states accepted {c.get('accepted', 0)}  "
          f"force commands {c.get('replies', 0)}  out of order {c.get('out_of_order', 0)}  stale {c.get('stale', 0)}  "
          f"watchdog trips {b.get('watchdog_trips', 0)}  refused: {refused}")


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
