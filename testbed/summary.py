"""A real-time run directory turned into ``summary.json``: indices, losses, delays, timing, and the verdict.

Every wall-clock run is judged against its *reference*: the twin on the same seed, fed the packet
fates the netem recorded (testbed/reference.py). With causal time (docs/realtime.md) the two apply
the same packets at the same ticks, so they differ only where the host made a packet miss its tick
(``host_late``: the sender ran late, the netem released late, or the receiver caught up before the
packet arrived). ``validity`` says whether the wall-clock region can be taken as the channel's:
the indices within ``TOLERANCES`` of the reference, the same region, host-late packets below
``HOST_LATE_MAX_SHARE``, the whole duration run. Where it cannot, the verdict is the reference's,
printed as "host-limited" (``verdict``); `teleop thresholds/validate --clock wall` use that verdict.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from common.histogram import sample_percentiles
from common.records import read_columns_csv
from common.roles import PERIODIC_ROLES, ROLES
from common.rt.periodic import SENDS
from common.traffic import DRAIN_S
from testbed.energy import audit, judged
from testbed.scenario import Scenario

#: Relative tolerance of each wall-clock index against the reference (issue 16's; MMO_F also passes
#: within ``MMO_F_ABS_N``). Above 1 kHz ISE_F gets ``ISE_F_FAST`` (a 0.2 ms period).
TOLERANCES = {"ise_x": 0.02, "iae_x": 0.02, "mmo_x": 0.05, "ise_F": 0.10, "iae_F": 0.05, "mmo_F": 0.20}
ISE_F_FAST = 0.15
MMO_F_ABS_N = 1.0
#: Above this share of host-late packets (either direction) a run is not valid, whatever its indices
#: say: measured on S3 at 1 kHz (docs/realtime.md), 1.6 / 2.7 % host-late moved ISE_F by +20 %, and a
#: share of 0.3 % (a few 10-30 ms stalls) kept every index within its tolerance.
HOST_LATE_MAX_SHARE = 0.005
STALL_S = 1e-3  # a tick (or a release) this late or later is part of a stall window
STALLS_LISTED = 20  # the longest windows kept in summary.json (all are counted)
#: A schedule this far behind the clock is said live (status line, dashboard): more than a stall,
#: less than anyone would miss (a host that cannot carry the rate falls seconds behind)
BEHIND_SAID_S = 0.1


def ran_late(wall_ran_s: float, duration_s: float) -> bool:
    """Whether a run's ticks took longer than its duration on the clock (by ``BEHIND_SAID_S`` or
    more): it fell behind, and either caught up in the grace or was stopped owing ticks."""
    return wall_ran_s - duration_s >= BEHIND_SAID_S


def behind_text(stats: dict[str, dict[str, Any]], duration_s: float | None = None) -> str | None:
    """What a live view says of the slower side's schedule (the roles' latest STAT lines, their
    ``host.behind_s``), or None while it keeps real time within ``BEHIND_SAID_S``. With the run's
    duration, also the pace so far and how much longer the run will take at that pace (with the
    conservative wait a run behind the clock completes late, within realtime.late_grace_s)."""
    lag = {r: ((stats.get(r) or {}).get("host") or {}).get("behind_s") or 0.0 for r in PERIODIC_ROLES}
    slowest = max(lag, key=lag.__getitem__)
    behind = lag[slowest]
    if behind < BEHIND_SAID_S:
        return None
    text = f"{behind:.1f} s behind the clock: this host cannot carry the rate in real time"
    t = (stats.get(slowest) or {}).get("t_s") or 0.0
    covered = t - behind
    if duration_s is None or covered <= 0 or covered >= duration_s:
        return text
    pace = covered / t  # of real time, since the start
    more = (duration_s - covered) / pace
    return f"{text}; at {pace:.2f}x, ~{more:.{0 if more >= 10 else 1}f} s more"


def _read(path: Path) -> dict[str, np.ndarray]:
    """A trace, or nothing where the process never wrote it (it died or was stopped in start-up):
    a summary is written whatever the run left."""
    try:
        return read_columns_csv(path)
    except (OSError, StopIteration, ValueError):
        return {}


def summarise_run(run_dir: Path, scn: Scenario) -> dict[str, Any]:
    from testbed.twin import indices_from_traces

    proc = {r: json.loads((run_dir / f"{r}.json").read_text()) for r in ROLES if (run_dir / f"{r}.json").exists()}
    segments = sorted(run_dir.glob("netem.*.json"))  # a netem restarted within the run
    if segments:
        proc["netem"] = _merge_netem([proc["netem"]] if "netem" in proc else [], segments)
    rate = scn.traffic.rate_hz
    ticks = {r: _read(run_dir / f"{r}_timing.csv") for r in PERIODIC_ROLES}
    n_ticks = {r: len(t.get("seq", [])) for r, t in ticks.items()}
    expected = int(round(scn.duration_s * rate))
    have = [t for t in ticks.values() if len(t.get("seq", []))]
    # ran_s: the stretch of the run's timeline both sides covered (their last intended ticks), what
    # the indices and the reference are computed over; wall_ran_s: how long they ran on the clock.
    ran_s = min(scn.duration_s, min(float(t["intended_s"].max()) for t in have) + 1 / rate) if have else 0.0
    wall_ran_s = max(float(t["actual_s"].max()) for t in have) + 1 / rate if have else 0.0
    records = sorted(proc) == sorted(ROLES)
    m = _read(run_dir / "master.csv")
    s = _read(run_dir / "slave.csv")
    # A silent station (traffic.directions) ticks but sends nothing, so its timing trace is empty:
    # its ticks are its core trace's rows (a run with one direction was "not complete", 3 s of 3 s)
    core_rows = {"master": len(m.get("t_s", ())), "slave": len(s.get("t_s", ()))}
    ticked = {r: n if scn.traffic.sends(SENDS[r]) else core_rows[r] for r, n in n_ticks.items()}
    ext = None if scn.realtime.external == "none" else scn.realtime.external
    if ext is not None and scn.traffic.sends(SENDS[ext]) and n_ticks[ext]:
        # An outside process's ticks are the seqs it covered, 0 to its newest: one it skipped or one
        # the netem refused is its fault, counted (``external.missing_seqs``, ``refused_at_netem``),
        # not ticks the run fell behind on (one such datagram made a run "not complete").
        ticked[ext] = int(ticks[ext]["seq"].max()) + 1
    silent = _peer_silent(scn, ext, ticks, ticked, expected)
    out: dict[str, Any] = {"scenario": scn.name, "seed": scn.seed, "duration_s": scn.duration_s,
                           "channel": scn.channel.model, "rate_hz": rate, "run_dir": str(run_dir),
                           "complete": records and min(ticked.values()) >= expected,
                           "records_complete": records, "ran_s": ran_s, "wall_ran_s": wall_ran_s,
                           "peer_silent": silent, "netem_segments": 1 + len(segments)}
    # The indices over ran_s, as the reference's: a side that stopped early (an outside process
    # gone silent) must not have its last values held against the other's remaining seconds.
    m, s = _upto(m, ran_s), _upto(s, ran_s)
    if len(m.get("t_s", ())) > 2 and len(s.get("t_s", ())) > 2:
        idx = indices_from_traces(scn, m, s)
        out["indices"] = idx.as_dict()
        th = scn.indices.thresholds
        en = audit(m, s, scn.traffic.period_s) if "fport_N" in m and "fport_N" in s else None  # testbed/energy.py
        out["region"], out["binding"] = judged(idx.region(th), idx.binding(th), en, th, scn.indices, ran_s)
        if en is not None:
            out["energy"] = en.as_dict()
        out["_traces"] = (m, s)  # for the delay-aligned indices, with the reference's shifts (add_verdict)
    releases = _read(run_dir / "netem_releases.csv")  # read once: the largest trace, used three times
    rx = {r: _read(run_dir / f"{r}_rx.csv") for r in PERIODIC_ROLES}  # and each receive trace, four times
    loss = {d: _direction_accounting(d, proc, ticks, segments, scn, rx, releases) for d in ("m2s", "s2m")}
    out["loss"] = {d: v["measured"] for d, v in loss.items()}
    out["packets"] = loss
    out["latency_us"] = _latency_us(rx)
    out["timing"] = _timing(proc, n_ticks, expected, wall_ran_s, scn)
    out["send"] = _send_policy(proc, scn)
    out["socket_drops"] = {r: proc.get(r, {}).get("socket_drops", 0) or 0 for r in ROLES}
    out["watchdog_trips"] = {r: proc.get(r, {}).get("watchdog_trips") for r in PERIODIC_ROLES}
    # conservative sync: how often and how long each side waited for packet fates (docs/realtime.md)
    out["waits"] = {r: proc.get(r, {}).get("waits") for r in PERIODIC_ROLES}
    out["host_late"] = _host_late(rx)
    out["stall_windows"] = _stall_windows(ticks, releases)
    out["logs"] = {r: f"{r}.log" for r in ROLES if (run_dir / f"{r}.log").exists()}
    return out


def _upto(trace: dict[str, np.ndarray], ran_s: float) -> dict[str, np.ndarray]:
    """A trace's rows whose tick is before ``ran_s`` (all of them in a run that covered its duration)."""
    t = trace.get("t_s")
    if t is None or not len(t) or t[-1] < ran_s - 1e-12:
        return trace
    keep = t < ran_s - 1e-12
    return {k: v[keep] for k, v in trace.items()}


def _peer_silent(scn: Scenario, ext: str | None, ticks: dict[str, dict[str, np.ndarray]],
                 ticked: dict[str, int], expected: int) -> dict[str, Any] | None:
    """An external role that stopped sending before the end while the testbed's own role ran the
    whole duration: which role, from when (its first tick with nothing from it), what it covered.
    None when there is no external role, it sent to the end, or the testbed fell behind as well
    (then the run is judged as one behind the clock). Nothing in the netem's record tells whether
    the process stopped, hung or lost its network: only that nothing more came from it."""
    if ext is None or not scn.traffic.sends(SENDS[ext]) or ticked[ext] >= expected:
        return None
    if any(ticked[r] < expected for r in PERIODIC_ROLES if r != ext):
        return None
    tr = scn.traffic
    t0 = tr.t0_s(SENDS[ext])
    seqs = ticks[ext].get("seq", np.zeros(0))
    n = ticked[ext] if len(seqs) else 0
    return {"role": ext, "external": True, "from_s": t0 + n * tr.period_s,
            "last_seq": int(seqs.max()) if len(seqs) else None, "ticks_covered": n, "ticks_expected": expected}


def silent_text(silent: dict[str, Any]) -> str:
    """A peer that went silent, in plain words (the summary's headline and validity reason)."""
    last = ("it sent nothing at all" if silent["last_seq"] is None
            else f"its last datagram was seq {silent['last_seq']}")
    return (f"the external {silent['role']} went silent at {silent['from_s']:.2f} s: {last}, and nothing more "
            f"came from it while the testbed's own roles ran to the end; the run is judged over the "
            f"{silent['from_s']:.2f} s both sides saw")


def _direction_accounting(d: str, proc: dict[str, Any], ticks: dict[str, Any], segments: list[Path],
                          scn: Scenario, rx: dict[str, dict[str, np.ndarray]],
                          releases: dict[str, np.ndarray]) -> dict[str, Any]:
    """Where every packet sent in direction ``d`` went: the channel, the netem's and the receiver's
    refusals, socket drops, a netem down or stopped; what is left is ``unexplained``."""
    net = proc.get("netem", {})
    counters = net.get("counters", {})
    sent = {"m2s": proc.get("master", {}).get("counters", {}).get("sent", 0),
            "s2m": proc.get("slave", {}).get("counters", {}).get("sent", 0)}
    received = {"m2s": proc.get("slave", {}).get("counters", {}).get("received", 0),
                "s2m": proc.get("master", {}).get("counters", {}).get("received", 0)}
    drops = {r: proc.get(r, {}).get("socket_drops", 0) or 0 for r in ROLES}
    ch = net.get("directions", {}).get(d, {})
    at_netem = counters.get(f"received_{d}", 0)
    far = "slave" if d == "m2s" else "master"
    lost_channel = sum(ch.get("lost", {}).values())
    # The netem refuses (and counts) what no sender sent or sent already, so every datagram it
    # takes is one of the sender's; what a receiver takes is one the netem released. Only
    # datagrams injected from a trusted address can make the balance negative: said so
    # (``arrived_beyond_sent``), never shown as a negative loss.
    balance = (sent[d] - at_netem) + (ch.get("delivered", 0) - received[d])
    lost_outside = max(0, balance)
    refused_netem = {k: v for k, v in counters.items() if k.startswith("bad_") and k.endswith(f"_{d}")}
    far_counters = proc.get(far, {}).get("counters", {})
    refused_far = {k: v for k, v in far_counters.items()
                   if (k.startswith("bad_") and "notice" not in k) or k == "stale"}
    # A sender still owing ticks when the netem's time is up (it fell behind the clock): what it
    # sent before the netem closed its sockets was left unread there (counted by the netem), what
    # it sent after went to a closed port. Both lost outside the channel, and explained.
    src = ticks["master" if d == "m2s" else "slave"]
    netem_closed = net.get("closed_s") or net.get("hot_end_s") or scn.duration_s + DRAIN_S
    late_out = int((src["actual_s"] > netem_closed).sum()) if len(src.get("seq", [])) else 0
    unread = counters.get(f"unread_at_stop_{d}", 0)
    # From an outside sender, the seqs up to its newest that the netem never took (skipped, refused
    # there, lost in the host on the way): lost outside the channel, and explained as its own.
    from_external = scn.realtime.external == ("master" if d == "m2s" else "slave")
    missing_ext = max(0, sent[d] - at_netem) if from_external else 0
    gap = _longest_gap_s(rx[far])
    far_end = proc.get(far, {}).get("hot_end_s")
    late_in = 0 if segments or far_end is None else _released_after_stop(releases, rx[far], d, far_end)
    return {
        "sent": sent[d], "received": received[d], "longest_gap_s": gap,
        # lost / sent, the channel's own expression: 1 - received / sent printed its 16.455 % as
        # "16.45" beside the channel's "16.46" (make run, S3)
        "modelled": ch.get("loss"), "measured": (sent[d] - received[d]) / sent[d] if sent[d] else None,
        "lost_in_channel": lost_channel, "lost_by_cause": ch.get("lost", {}),
        "lost_outside_channel": lost_outside, "arrived_beyond_sent": max(0, -balance),
        "missing_from_external": missing_ext,
        # refused as corrupt, absurd, replayed or out of the seq window (docs/realtime.md)
        "refused_at_netem": refused_netem, "refused_at_receiver": refused_far,
        "socket_drops": drops["netem"] + drops[far],
        # With a netem restart, packets sent while it was down (and those it held when it died,
        # whose fates died with it) are lost outside any surviving channel record.
        "lost_while_netem_down": lost_outside if segments else 0,
        "unread_at_netem_stop": unread,
        "sent_after_netem_stopped": late_out,
        "released_after_receiver_stopped": late_in,
        "unexplained": 0 if segments else max(0, lost_outside - drops["netem"] - drops[far] - unread - late_out
                                              - late_in - sum(refused_far.values()) - missing_ext),
        "channel_delay_us": ch.get("delay_us"),
    }


def _latency_us(rx_by_role: dict[str, dict[str, np.ndarray]]) -> dict[str, Any]:
    """One-way latency per direction, sender's send stamp to the receiver's kernel arrival stamp."""
    e2e = {}
    for d, role in (("m2s", "slave"), ("s2m", "master")):
        rx = rx_by_role[role]
        e2e[d] = sample_percentiles(rx["received_s"] - rx["sent_s"] if len(rx.get("seq", [])) else [], 1e6)
    return e2e


def achieved_rate_fraction(n: int, expected: int, wall_ran_s: float, duration_s: float, rate_hz: float) -> float:
    """The rate the ticks' packets went out at, against the intended one, over the time they took:
    a run stopped early is not "20.96 % of the rate"; one that fell behind the clock is below 100 %,
    whether the time was up before its last ticks (ticks still owed) or it finished them late in the
    grace (all sent, over longer than the duration: the rate of a host that cannot carry it)."""
    if not wall_ran_s:
        return 0.0
    if ran_late(wall_ran_s, duration_s):
        return min(n / (wall_ran_s * rate_hz), 1.0)
    return 1.0 if n >= expected else min(n / (min(wall_ran_s, duration_s + 1) * rate_hz), 1.0)


def _rate_text(role_timing: dict[str, Any]) -> str:
    frac = role_timing["achieved_rate_fraction"]
    return "- (silent)" if frac is None else f"{frac * 100:.2f} %"


def send_text(send: dict[str, Any] | None) -> str | None:
    """A ``send`` block in one line ("send: deadband  m2s 788 of 5000 ticks (84.2 % saved) ..."),
    None under every_tick (nothing saved: nothing to say)."""
    if not send or send.get("policy") == "every_tick":
        return None
    parts = [f"{d} {v['sent']} of {v['ticks']} ticks ({v['saved'] * 100:.1f} % saved)"
             for d, v in send.items() if d != "policy"]
    return f"send: {send['policy']}  " + "  ".join(parts)


def _send_policy(proc: dict[str, Any], scn: Scenario) -> dict[str, Any]:
    """What each direction put on the air against its ticks (the twin's ``send`` block,
    testbed/twin.py send_summary): a tick the send policy kept home went to the netem as a silent
    tick, counted by its sender."""
    out: dict[str, Any] = {"policy": scn.control.send}
    for role in PERIODIC_ROLES:
        if not scn.traffic.sends(SENDS[role]):
            continue
        c = proc.get(role, {}).get("counters", {})
        sent, ticks = c.get("sent", 0), c.get("sent", 0) + c.get("silent", 0)
        out[SENDS[role]] = {"ticks": ticks, "sent": sent, "saved": 1.0 - sent / ticks if ticks else 0.0}
    return out


def _timing(proc: dict[str, Any], n_ticks: dict[str, int], expected: int, wall_ran_s: float,
            scn: Scenario) -> dict[str, Any]:
    """Send rate, lateness and CPU per process."""
    rate = scn.traffic.rate_hz
    net = proc.get("netem", {})
    timing: dict[str, Any] = {}
    for role in PERIODIC_ROLES:
        p = proc.get(role, {})
        n = n_ticks[role]
        # None: a silent station (traffic.directions) has no send rate, not a rate of 0 %
        frac = (achieved_rate_fraction(n, expected, wall_ran_s, scn.duration_s, rate)
                if scn.traffic.sends(SENDS[role]) else None)
        timing[role] = {"sent": n, "achieved_rate_fraction": frac,
                        "send_error_us": p.get("send_error_us"), "late_ticks": p.get("late_ticks"),
                        "cpu_fraction": p.get("cpu_fraction")}
    timing["netem"] = {"release_error_us": net.get("release_error_us"), "residence_us": net.get("residence_us"),
                       "kernel_residence_us": net.get("kernel_residence_us"), "cpu_fraction": net.get("cpu_fraction")}
    cpu = [proc.get(r, {}).get("cpu_fraction") for r in ROLES]
    timing["cpu_total_cores"] = sum(c for c in cpu if c is not None)
    timing["scheduling"] = {r: proc.get(r, {}).get("scheduling") for r in ROLES}
    return timing


def add_verdict(out: dict[str, Any], scn: Scenario, run_dir: Path, interrupted: bool = False) -> dict[str, Any]:
    """Add ``reference``, ``validity`` and ``verdict`` to a summary (after the processes stopped)."""
    from testbed.reference import run_reference

    out["interrupted"] = interrupted
    if interrupted:
        out["complete"] = False
    try:
        if out["ran_s"] <= 0:  # stopped in start-up: nothing to compare
            raise RuntimeError("nothing ran")
        ref = run_reference(scn, run_dir, out["ran_s"] if not out["complete"] else None)
    except Exception as e:  # a reference that cannot be built must not lose the run's own summary
        ref = {"available": False, "why": f"{type(e).__name__}: {e}"}
    ref.pop("_traces", None)
    traces = out.pop("_traces", None)
    if traces is not None and ref.get("indices_aligned"):
        from testbed.twin import aligned_indices

        sh = ref["indices_aligned"]["shift_s"]  # the same fates, the same delays
        wm, ws = traces
        out["indices_aligned"] = {**aligned_indices(scn, wm, ws, sh["m2s"], sh["s2m"]).as_dict(), "shift_s": sh}
    out["reference"] = ref
    out["validity"] = validity(out, scn)
    out["verdict"] = verdict(out)
    return out


def validity(s: dict[str, Any], scn: Scenario) -> dict[str, Any]:
    """Whether the wall-clock region is the channel's, with the reasons in plain words."""
    reasons: list[str] = []
    ref = s.get("reference") or {}
    hl = s.get("host_late") or {}
    stalls = s.get("stall_windows") or {}
    late_share = {r: (s["timing"][r].get("late_ticks") or 0) / max(s["timing"][r].get("sent") or 1, 1)
                  for r in PERIODIC_ROLES}
    silent = None if s.get("interrupted") else s.get("peer_silent")  # a run stopped by hand: said so instead
    if silent:
        reasons.append(silent_text(silent))
    elif not s.get("complete"):
        if s.get("interrupted") or not s.get("records_complete", True):
            reasons.append(f"the run stopped after {s.get('ran_s', 0):.2f} s of {s['duration_s']:g} s")
        else:
            reasons.append(f"the processes fell behind the clock: when the time was up they had covered "
                           f"{s.get('ran_s', 0):.2f} s of {s['duration_s']:g} s")
    if not ref.get("available"):
        reasons.append(f"no reference verdict: {ref.get('why', 'not computed')}")
    elif "indices" not in s:
        reasons.append("the run left too few samples for indices")
    else:
        tol = dict(TOLERANCES)
        if scn.traffic.rate_hz > 1000:
            tol["ise_F"] = ISE_F_FAST
        for name, rel in tol.items():
            w, r = s["indices"][name], ref["indices"][name]
            if name == "mmo_F" and abs(w - r) <= MMO_F_ABS_N:
                continue
            if not abs(w - r) <= rel * abs(r):
                reasons.append(f"{name} {w:.4g} is {_pct(w, r)} from the reference's {r:.4g} "
                               f"(tolerance {rel * 100:g} %)")
        if s.get("region") != ref.get("region"):
            reasons.append(f"region {s.get('region')} where the reference says {ref.get('region')}")
    for d, h in hl.items():
        if h["share"] > HOST_LATE_MAX_SHARE:
            far = "slave" if d == "m2s" else "master"
            reasons.append(f"{h['share'] * 100:.2g} % of the {d} packets ({h['packets']}) reached the {far} after "
                           f"the tick that should have used them (threshold {HOST_LATE_MAX_SHARE * 100:g} %)")
    valid = not reasons
    # say why the host departed from the twin, the longest stalls: not when the silence of an
    # external peer is the only reason (the stalls would read as reasons for a verdict there is not)
    if len(reasons) > (1 if silent else 0):
        period = 1 / scn.traffic.rate_hz
        quiet_from = silent["from_s"] if silent else float("inf")
        ext = scn.realtime.external

        def who(role: str) -> str:  # an outside process's lateness is its own host's (the same one)
            return f"external {role}" if role == ext else role

        for w in [w for w in stalls.get("longest", []) if w["start_s"] < quiet_from][:3]:
            if w["duration_s"] < 5e-3:
                continue  # and a testbed role's wait for the silent peer is not a stall of the host
            ms, at = w["duration_s"] * 1e3, w["start_s"]
            if w["role"] == "netem":
                reasons.append(f"the netem released frames up to {ms:.0f} ms late from {at:.2f} s")
            elif _descheduled(w, period):
                reasons.append(f"the {who(w['role'])} was descheduled for {ms:.0f} ms at {at:.2f} s")
            else:  # the host could not carry the rate: the schedule slipped over many ticks
                reasons.append(f"the {who(w['role'])} fell up to {ms:.0f} ms behind its schedule over "
                               f"{w['entries'] * period:.2f} s from {at:.2f} s")
    return {"valid": valid, "reasons": reasons, "peer_silent": bool(silent),
            "host_late_packets": {d: h["packets"] for d, h in hl.items()},
            "host_late_share": {d: h["share"] for d, h in hl.items()},
            "late_ticks_share": late_share,
            "stall_windows": stalls.get("count", {}),
            "waits": {r: {k: w[k] for k in ("waits", "overruns", "total_s")} for r, w in (s.get("waits") or {}).items()
                      if w},
            "tolerances": {**TOLERANCES, **({"ise_F": ISE_F_FAST} if scn.traffic.rate_hz > 1000 else {}),
                           "mmo_F_abs_N": MMO_F_ABS_N, "host_late_max_share": HOST_LATE_MAX_SHARE}}


def verdict(s: dict[str, Any]) -> dict[str, Any]:
    """The run's verdict: the wall-clock region where valid, else the reference's ("host-limited")."""
    v = s.get("validity") or {}
    ref = s.get("reference") or {}
    if v.get("valid"):
        return {"source": "wall", "region": s.get("region"), "indices": s.get("indices")}
    if v.get("peer_silent"):  # not the host's doing, and no verdict on seconds one side never sent
        return {"source": "none", "host_limited": False, "peer_silent": s.get("peer_silent"), "region": None,
                "indices": None}
    if ref.get("available"):
        return {"source": "reference", "host_limited": True, "region": ref["region"], "indices": ref["indices"]}
    return {"source": "none", "host_limited": True, "region": None, "indices": None}


def host_limited(s: dict[str, Any]) -> bool:
    """Whether a summary is a wall-clock run's that is not valid (a twin's has no ``validity``)."""
    v = s.get("validity")
    return v is not None and not v.get("valid") and not v.get("peer_silent")


def verdict_text(s: dict[str, Any], short: bool = False) -> str:
    """A run's verdict in a few words, for a figure's title (``short``: a legend's): its region where
    it is valid (or where it is the twin's own), else "host-limited" and the reference's region --
    never the wall-clock region alone as if it were the channel's."""
    if (s.get("validity") or {}).get("peer_silent"):
        role = (s.get("peer_silent") or {}).get("role", "peer")
        return f"no verdict (the external {role} went silent)"
    if not host_limited(s):
        return str(s.get("region", "?")) if short else f"region {s.get('region', '?')}"
    twin = (s.get("verdict") or {}).get("region") or "not available"
    if short:
        return f"host-limited (twin: {twin})"
    return f"host-limited: the twin's verdict for these packet fates is {twin} (wall clock: {s.get('region', '?')})"


def _pct(w: float, r: float) -> str:
    if r == 0:
        return f"{w - r:+.3g}"
    return f"{(w - r) / abs(r) * 100:+.1f} %"


def _host_late(rx_by_role: dict[str, dict[str, np.ndarray]]) -> dict[str, Any]:
    """Per direction: packets applied at a later tick than the twin's because they were not there."""
    out = {}
    for d, role in (("m2s", "slave"), ("s2m", "master")):
        rx = rx_by_role[role]
        if "host_late" not in rx:
            continue
        applied = np.isfinite(rx["applied_s"])
        late = rx["host_late"][applied] > 0
        n = int(applied.sum())
        # how long after their intended arrival the late ones were applied (intended tick times)
        lag = (rx["applied_s"][applied][late] - rx["due_s"][applied][late]) * 1e3
        out[d] = {"packets": int(late.sum()), "applied": n, "share": float(late.sum()) / n if n else 0.0,
                  "lag_ms": {"p50": float(np.median(lag)), "max": float(lag.max())} if lag.size else None}
    return out


def _descheduled(w: dict[str, Any], period_s: float) -> bool:
    """Whether a stall window is one long pause (then a catch-up), not a schedule slipping tick by
    tick. Summaries written before ``gap_s`` existed: a window spanning few ticks for its lateness."""
    if "gap_s" in w:
        return w["gap_s"] >= 0.5 * w["duration_s"]
    return w["entries"] * period_s <= 1.5 * w["duration_s"]


def _windows(late: np.ndarray, start: np.ndarray, role: str) -> list[dict[str, Any]]:
    """Maximal runs of consecutive entries at least STALL_S late.

    ``gap_s`` is the longest time between two consecutive entries' actual instants in the window
    (from the one before it): a process that was descheduled shows one gap about as long as its
    worst lateness; one that could not carry the rate ran all along, with small gaps, and slipped.
    """
    m = late >= STALL_S
    if not m.any():
        return []
    actual = start + late
    edges = np.flatnonzero(np.diff(np.concatenate(([0], m.astype(np.int8), [0]))))
    out = []
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        span = actual[max(a - 1, 0):b]
        gap = float(np.diff(span).max()) if len(span) > 1 else float(late[a])
        out.append({"role": role, "start_s": float(start[a]), "duration_s": float(late[a:b].max()),
                    "entries": int(b - a), "gap_s": gap})
    return out


def _stall_windows(ticks: dict[str, dict[str, np.ndarray]], releases: dict[str, np.ndarray]) -> dict[str, Any]:
    """Stall windows from the timing traces: (role, start, duration); duration is the worst lateness
    in the window, i.e. about how long the process was kept from running."""
    wins: list[dict[str, Any]] = []
    for role, t in ticks.items():
        if len(t.get("seq", [])):
            wins += _windows(t["actual_s"] - t["intended_s"], t["intended_s"], role)
    r = releases
    if len(r.get("seq", [])) and "read_s" in r:
        earliest = np.maximum(r["emulated_s"], r["read_s"])  # a late sender's frame is not the relay's fault
        wins += _windows(r["actual_s"] - earliest, earliest, "netem")
    wins.sort(key=lambda w: -w["duration_s"])
    count = {r: sum(1 for w in wins if w["role"] == r) for r in ("master", "slave", "netem")}
    total = {r: sum(w["duration_s"] for w in wins if w["role"] == r) for r in ("master", "slave", "netem")}
    return {"threshold_s": STALL_S, "count": count, "total_s": total, "longest": wins[:STALLS_LISTED]}


def slower_text(s: dict[str, Any]) -> str | None:
    """A complete run that took longer than its duration (it fell behind the clock and caught up in
    the grace, realtime.late_grace_s): how much, in words; None for a run on time."""
    wall, dur = s.get("wall_ran_s") or 0.0, s["duration_s"]
    if not ran_late(wall, dur):
        return None
    return (f"completed {wall - dur:.2f} s late: its {dur:g} s took {wall:.2f} s of wall time "
            f"(this host ran it at {dur / wall:.2f}x real time)")


def placement_hint(s: dict[str, Any]) -> str | None:
    """For a run that fell behind the clock with all three processes on one vCPU while the host has
    more: the setting that runs such a run faster (measured at 5 kHz in lock step: 0.59-0.83x real
    time spread against 0.42-0.43x shared, at 1.2 cores instead of 1; docs/realtime.md, Placement).
    `auto` keeps to one vCPU there, as the 5 kHz CPU target asks; None otherwise."""
    cpus = s.get("cpus") or {}
    on = {tuple(c) for c in cpus.values()}
    one_vcpu = len(on) == 1 and len(next(iter(on))) == 1
    if not (ran_late(s.get("wall_ran_s") or 0.0, s["duration_s"]) and one_vcpu and len(s.get("host_cpus") or ()) >= 2):
        return None
    return ("behind the clock with the three on one vCPU: realtime.placement=spread gives the netem a vCPU of "
            "its own, which runs a run in lock step faster, at more CPU (docs/realtime.md, Placement)")


def print_summary(s: dict[str, Any], c: Any = None) -> None:
    """The summary as the human reads it, on ``c`` (a rich Console: the CLI's, which does not wrap
    off a terminal, teleop.cli.console); a plain rich Console by default."""
    if c is None:
        from rich.console import Console

        c = Console()
    c.print(f"[bold]{s['scenario']}[/bold] real time, {s['duration_s']:g} s at {s['rate_hz']:g} Hz, "
            f"channel {s['channel']}, seed {s['seed']} -> {s['run_dir']}")
    silent = s.get("peer_silent")
    if silent and not s.get("interrupted"):
        c.print(f"[bold]{silent_text(silent)}[/bold] (indices below are over that time)")
    elif not s.get("complete", True):
        what = ("stopped early" if s.get("interrupted") or not s.get("records_complete", True)
                else f"fell behind the clock (ran {s.get('wall_ran_s', 0):.2f} s)")
        c.print(f"[bold]{what}[/bold]: covered {s.get('ran_s', 0):.2f} s of {s['duration_s']:g} s "
                "(rates and indices below are over that time)")
    elif (late := slower_text(s)) is not None:
        c.print(late)
    reason = s.get("reason")
    if reason and reason != "the run ended normally":
        c.print(f"[bold]{reason}[/bold]")
    ref = s.get("reference") or {}
    if "indices" in s:
        ri = ref.get("indices") if ref.get("available") else None
        c.print(f"{'index':8s}{'wall':>12s}{'reference':>12s}{'diff':>10s}")
        for k, v in s["indices"].items():
            r = None if ri is None else ri[k]
            c.print(f"{k:8s}{v:12.4g}" + ("" if r is None else f"{r:12.4g}{_pct(v, r):>10s}"))
        c.print(f"region: wall {s['region']}   reference {ref.get('region', '-')}")
    v = s.get("validity")
    vd = s.get("verdict") or {}
    if v is not None:
        if v["valid"]:
            c.print(f"verdict: [bold]{vd.get('region')}[/bold] (valid: the wall-clock run agrees with the twin "
                    "for these packet fates)")
        elif v.get("peer_silent") and silent is not None:
            c.print(f"verdict: [bold]none[/bold]: the external {silent['role']} went silent, so the run's duration "
                    "was not run by both sides; not host-limited")
            for r in v["reasons"][1:]:
                c.print(f"  - {r}")
        else:
            twin = vd.get("region") or "not available"
            c.print(f"verdict: [bold]host-limited[/bold]: the twin's verdict for these packet fates is "
                    f"[bold]{twin}[/bold]; the wall-clock region is not the channel's because")
            for r in v["reasons"]:
                c.print(f"  - {r}")
    for d, p in s["packets"].items():
        mod = "-" if p["modelled"] is None else f"{p['modelled'] * 100:.2f} %"
        meas = "-" if p["measured"] is None else f"{p['measured'] * 100:.2f} %"
        lat = s["latency_us"][d]
        c.print(f"{d}: sent {p['sent']}  received {p['received']}  loss modelled {mod}  measured {meas}  "
                f"unexplained {p['unexplained']}  latency p50 {lat['p50'] or 0:.0f} us p99 {lat['p99'] or 0:.0f} us")
    sent = send_text(s.get("send"))
    if sent:
        c.print(sent)
    t = s["timing"]
    n = t["netem"]
    rel = n.get("release_error_us") or {}
    c.print(f"timing: master rate {_rate_text(t['master'])}  slave rate {_rate_text(t['slave'])}  "
            f"ticks a period late {_late_percent(s, 'master'):.1f} % / {_late_percent(s, 'slave'):.1f} %  "
            f"netem release error p50 {rel.get('p50') or 0:.0f} us p99 {rel.get('p99') or 0:.0f} us  "
            f"cpu {t['cpu_total_cores'] * 100:.0f} % of a core")
    cpus = s.get("cpus") or {}
    sched = t.get("scheduling") or {}
    c.print("placement: " + "  ".join(f"{r} vCPU {','.join(map(str, cpus.get(r, []))) or '-'} {sched.get(r) or '-'}"
                                      for r in ROLES))
    if (hint := placement_hint(s)) is not None:
        c.print(hint)
    hl = s.get("host_late") or {}
    st = (s.get("stall_windows") or {})
    if hl or st:
        cnt = st.get("count", {})
        c.print("host: late packets " + "  ".join(f"{d} {h['packets']}" for d, h in hl.items())
                + f"   stalls >= {st.get('threshold_s', STALL_S) * 1e3:g} ms: "
                + "  ".join(f"{r} {n}" for r, n in cnt.items())
                + (f"   longest {_window_text(st['longest'][0], 1 / s['rate_hz'])}" if st.get("longest") else ""))
    logs = s.get("logs") or {}
    if logs:
        c.print(f"logs: {', '.join(logs.values())} in {s['run_dir']}")


def _window_text(w: dict[str, Any], period_s: float) -> str:
    """A stall window in the host line: a pause, or a schedule that slipped tick by tick (a run
    behind the clock is one window as long as the run, which is not a 6 s freeze)."""
    text = f"{w['role']} {w['duration_s'] * 1e3:.1f} ms"
    return text if _descheduled(w, period_s) else f"{text} (behind its schedule, not descheduled)"


def _late_percent(s: dict[str, Any], role: str) -> float:
    """Share of a side's ticks that found themselves a whole period late (host stalls, or a vCPU
    that cannot carry the rate: docs/realtime.md)."""
    t = s["timing"][role]
    return 100.0 * (t.get("late_ticks") or 0) / max(t.get("sent") or 1, 1)


def _merge_netem(first: list[dict], segment_files: list[Path]) -> dict[str, Any]:
    """One netem record from its segments: counters and per-direction counts summed; timing from the
    last segment. A segment killed with SIGKILL wrote no record: its packets count as lost outside."""
    parts = first + [json.loads(p.read_text()) for p in segment_files]
    merged: dict[str, Any] = dict(parts[-1])
    counters: dict[str, int] = {}
    dirs: dict[str, dict[str, Any]] = {}
    for p in parts:
        for k, v in p.get("counters", {}).items():
            counters[k] = counters.get(k, 0) + v
        for d, x in p.get("directions", {}).items():
            acc = dirs.setdefault(d, {"offered": 0, "delivered": 0, "lost": {}, "delay_us": x.get("delay_us")})
            acc["offered"] += x["offered"]
            acc["delivered"] += x["delivered"]
            for cause, n in x["lost"].items():
                acc["lost"][cause] = acc["lost"].get(cause, 0) + n
    for acc in dirs.values():
        acc["loss"] = sum(acc["lost"].values()) / acc["offered"] if acc["offered"] else 0.0
    merged["counters"] = counters
    merged["directions"] = dirs
    merged["socket_drops"] = sum(p.get("socket_drops", 0) or 0 for p in parts)
    return merged


def _released_after_stop(releases: dict[str, np.ndarray], rx: dict[str, np.ndarray], d: str,
                         far_end_s: float) -> int:
    """Frames of direction ``d`` the netem released (``releases``: netem_releases.csv) after the
    receiver had stopped serving its socket and that it never took (``rx``: its receive trace): a
    receiver that ended its grace while its sender, behind the clock, still sent (they went to a
    closed port). Exact: released seqs minus received seqs."""
    r = releases
    if not rx or not len(r.get("seq", [])):  # no receive trace: the receiver never wrote one
        return 0
    mine = r["direction"] == (0 if d == "m2s" else 1)
    after = mine & (r["actual_s"] > far_end_s)
    if not after.any():
        return 0
    taken = rx.get("seq", np.zeros(0))
    return int((~np.isin(r["seq"][after], taken)).sum())


def _longest_gap_s(rx: dict[str, np.ndarray]) -> float | None:
    """The longest silence between two received packets (``rx``: the receive trace): an outage
    shows up here."""
    t = np.sort(rx.get("received_s", np.zeros(0)))
    return float(np.diff(t).max()) if t.size > 1 else None
