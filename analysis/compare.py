"""Which scheme for which site: every combination's F_M and F_U on two channels (`teleop schemes`).

Theory of operation (docs/schemes.md, "Which scheme for which site", has the whole text):

* **Combinations.** scheme x loss handling x send policy (common/schemes/); by default every one
  that `ControlParams.check` accepts for the scenario's control block. Each runs with the UDP
  payload its fields need (32-byte head + 8 bytes a field: tdpa and 4ch carry three), never less
  than the scenario's.
* **Bernoulli channel** (the paper's assumption: independent loss, the same mean both ways): the
  combination's `analysis.thresholds.Plan` -- the same plan `teleop thresholds SCENARIO --set
  control.scheme=...` builds -- by the ramp, stepped and paper methods. The numbers are those of
  `teleop thresholds` for that combination alone (tests/test_compare.py checks it).
* **dcf channel** (the full 802.11 DCF at the scenario's rate, both directions on one medium):
  the stepped method in distance, one trial per distance and seed; each index's crossing is a
  distance d_M / d_U (with its interval over the seeds), and the mean loss the trials measured at
  that distance is the loss the combination could stand *on this channel*. Set against the
  Bernoulli F it says where "only the mean loss matters" misleads (queue drops come in bursts).
  The charts' own prediction of that distance (Table V's ``retry`` model, p^R, at the scenario's
  radio) is given beside it.
* **One executor.** Every trial of every combination and channel is one item of one
  ``imap`` (analysis/executors.py), combination by combination; a combination's result is made
  when its last trial is in. Interrupted, the result keeps the combinations that finished and
  says which did not (``interrupted``, ``missing``). Results land by index: the same numbers on
  any executor.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import KW_ONLY, dataclass
from typing import Any

import numpy as np

from analysis.executors import Executor
from analysis.sweep import TrialSpec, run_spec
from analysis.thresholds import (
    BOUNDS,
    F_NAME,
    MethodRun,
    Plan,
    analyse,
    mean_ci,
    method_runs,
    result_head,
    stepped_energy,
    with_headline,
)
from common.control import ControlParams
from common.errors import ConfigError, TeleopError
from common.schemes import LOSS_HANDLINGS, REGISTRY, SEND_POLICIES
from testbed.indices import INDEX_NAMES, Thresholds

CHANNELS = ("bernoulli", "dcf")
METHODS = ("ramp", "stepped", "paper")
WIRE_HEAD_B, FIELD_B = 32, 8  # common/wire.py: a state datagram is the head and 8 bytes a field
#: what a trial of each channel costs relative to a Bernoulli one of the same length (measured:
#: the twin runs ~250x real time on Bernoulli loss, ~40x on dcf at 1 kHz); only for the time left
DCF_COST = 6.0


@dataclass(frozen=True)
class Combination:
    scheme: str
    loss_handling: str
    send: str = "every_tick"

    @property
    def label(self) -> str:
        return f"{self.scheme}/{self.loss_handling}/{self.send}"

    def overrides(self, payload_B: int) -> tuple[str, ...]:
        return (f"control.scheme={self.scheme}", f"control.loss_handling={self.loss_handling}",
                f"control.send={self.send}", f"traffic.payload_B={payload_B}")


def payload_for(combo: Combination, control: ControlParams, base_B: int) -> int:
    """The UDP payload the combination's datagrams need, at least the scenario's (``base_B``)."""
    kw: dict[str, Any] = {"scheme": combo.scheme}
    c = dataclasses.replace(control, **kw)
    s = REGISTRY[combo.scheme]
    fields = max(len(s.m2s(c)), len(s.s2m(c)))
    return max(base_B, WIRE_HEAD_B + FIELD_B * fields)


def _valid(control: ControlParams, combo: Combination) -> str | None:
    """None if ``control`` with the combination is accepted, else why not (ControlParams.check)."""
    try:
        # plain strings (checked against the registry by the caller): the Literals are check()'s to enforce
        kw: dict[str, Any] = {"scheme": combo.scheme, "loss_handling": combo.loss_handling, "send": combo.send}
        dataclasses.replace(control, **kw).check("control")
    except ConfigError as e:
        return str(e)
    return None


def all_combinations(control: ControlParams) -> list[Combination]:
    """Every scheme x loss handling x send policy that ``control``'s check accepts (registry order)."""
    out = []
    for scheme, lh, send in itertools.product(REGISTRY, LOSS_HANDLINGS, SEND_POLICIES):
        c = Combination(scheme, lh, send)
        if _valid(control, c) is None:
            out.append(c)
    return out


def parse_combinations(text: str, control: ControlParams) -> list[Combination]:
    """``pf/hold,wave/passive/deadband`` (send defaults to every_tick); each checked, one line if not."""
    out: list[Combination] = []
    for item in (t.strip() for t in text.split(",")):
        if not item:
            continue
        parts = item.split("/")
        if len(parts) not in (2, 3):
            raise ConfigError("--combinations", item,
                              "expected SCHEME/LOSS_HANDLING[/SEND], e.g. wave/passive/deadband")
        c = Combination(*parts)
        for what, v, names in (("scheme", c.scheme, tuple(REGISTRY)),
                               ("loss handling", c.loss_handling, LOSS_HANDLINGS),
                               ("send policy", c.send, SEND_POLICIES)):
            if v not in names:
                raise ConfigError("--combinations", item, f"no {what} {v!r} (one of: {', '.join(names)})")
        why = _valid(control, c)
        if why is not None:
            raise ConfigError("--combinations", item, f"not a valid combination: {why}")
        if c not in out:
            out.append(c)
    if not out:
        raise ConfigError("--combinations", text, "no combination given")
    return out


# --- The dcf channel, swept in distance ---------------------------------------------------------

@dataclass(frozen=True)
class DcfPlan:
    """The stepped method in distance on the ``dcf`` channel. ``resets``: the scenario's channel
    settings dcf does not read, put back to their defaults (`analysis.loss_application.replaced_settings`)."""

    scenario: str
    _: KW_ONLY
    overrides: tuple[str, ...] = ()
    distances_m: tuple[float, ...] = ()
    trials: int = 3
    first_seed: int = 1
    trial_s: float = 10.0
    confidence: float = 0.95
    resets: tuple[str, ...] = ()

    def seeds(self) -> list[int]:
        return list(range(self.first_seed, self.first_seed + self.trials))

    def distance_overrides(self, d_m: float) -> list[str]:
        return ["channel.schedule={}", *self.resets, "channel.model=dcf", f"channel.radio.d_m={d_m!r}",
                "channel.radio.pt_dBm=null", f"duration_s={self.trial_s!r}"]


def default_distances(radio: Any, points: int = 8) -> tuple[float, ...]:
    """10 m (next to the router: what the shared medium alone does), then ``points - 1`` distances
    evenly spaced from where Eq. 5 drops 2 % of the frames to where it drops 95 % at the scenario's
    radio: the range in which retries and the queue decide the loss."""
    from netem.propagation import distance_for_loss

    def d(p: float) -> float:
        v = distance_for_loss(p, radio.pt_mW, radio.gt_dBi, radio.gr_dBi, radio.freq_Hz, radio.L, radio.d0_m,
                              radio.n, radio.pmin_dBm, radio.sigma_dB)
        return radio.d0_m if math.isnan(v) else v

    near = max(10.0, radio.d0_m)
    lo, hi = max(d(0.02), near + 1.0), d(0.95)
    return (near, *(round(float(x), 1) for x in np.linspace(lo, hi, points - 1)))


def dcf_run(plan: DcfPlan, thresholds: Thresholds) -> MethodRun:
    if plan.trials < 1:
        raise ConfigError("--dcf-trials", plan.trials, "must be >= 1")
    ds, seeds = list(plan.distances_m), plan.seeds()
    if len(ds) < 2 or any(b <= a for a, b in zip(ds, ds[1:], strict=False)):
        raise ConfigError("--distances", ",".join(f"{d:g}" for d in ds), "need at least two increasing distances")
    specs = [TrialSpec(plan.scenario, (*plan.overrides, *plan.distance_overrides(d)), s) for d in ds for s in seeds]

    def finish(res: list[Any]) -> dict[str, Any]:
        n = len(seeds)
        curves = [{name: [res[i * n + k]["indices"][name] for i in range(len(ds))] for name in INDEX_NAMES}
                  for k in range(n)]
        measured = [[float(np.mean(list(res[i * n + k]["loss"].values()))) for i in range(len(ds))]
                    for k in range(n)]
        r = analyse("dcf", ds, curves, thresholds, plan.confidence, measured, x_range=(0.0, math.inf))
        r["distance_m"] = r.pop("loss")
        for key in ("F_M", "F_U"):  # the loss each trial measured at its own crossing distance
            f = r[key]
            at = [float(np.interp(d, ds, m)) for d, m in zip(f["per_trial"], measured, strict=True) if d is not None]
            f["measured_loss_at"] = {**mean_ci(at, plan.confidence), "censored": f["censored"]}
        r["energy"] = stepped_energy(res, len(ds), n)
        r["settings"] = {"distances_m": ds, "trial_s": plan.trial_s, "trials": n}
        return r

    return MethodRun("dcf", run_spec, specs, finish)


# --- Running it ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class Unit:
    """One combination on one channel: what runs (``runs``) and what frames its result (``head``)."""

    combo: Combination
    channel: str
    runs: tuple[MethodRun, ...]
    head: dict[str, Any]

    def cost(self) -> float:
        """Relative wall time of the unit's trials (for the time left only)."""
        k = DCF_COST if self.channel == "dcf" else 1.0
        return k * sum(_spec_s(s) for r in self.runs for s in r.specs)


def _spec_s(spec: Any) -> float:
    trial = getattr(spec, "trial", spec)
    for o in reversed(trial.overrides):
        if o.startswith("duration_s="):
            return float(o.split("=", 1)[1])
    return 10.0


def bernoulli_unit(combo: Combination, plan: Plan, thresholds: Thresholds) -> Unit:
    return Unit(combo, "bernoulli", tuple(method_runs(plan, thresholds)), result_head(plan, thresholds))


def dcf_unit(combo: Combination, plan: DcfPlan, thresholds: Thresholds) -> Unit:
    head = {"scenario": plan.scenario, "overrides": list(plan.overrides), "seeds": plan.seeds(),
            "channel": "dcf: 802.11 DCF, both directions on one medium, at the scenario's rate; stepped in distance",
            "methods": {}}
    return Unit(combo, "dcf", (dcf_run(plan, thresholds),), head)


@dataclass(frozen=True)
class Settings:
    """What the comparison runs for each combination (the defaults: `teleop schemes`' and the bench's).

    Bernoulli: ``methods`` with ``trials`` seeds each; ``levels`` for the stepped method, a ramp
    0 -> 100 % over ``ramp_s`` in ``window_s`` windows every ``step_s``, the paper's 0 -> 50 % in
    ``trial_s``. dcf: ``distances_m`` (None: `default_distances`) x ``dcf_trials`` of ``trial_s``.
    """

    channels: tuple[str, ...] = CHANNELS
    methods: tuple[str, ...] = METHODS
    trials: int = 5
    first_seed: int = 1
    levels: tuple[float, ...] = tuple(round(0.1 * i, 1) for i in range(10))  # 0 .. 0.9
    trial_s: float = 10.0
    ramp_s: float = 200.0
    ramp_max: float = 1.0
    paper_max: float = 0.5
    window_s: float = 10.0
    step_s: float = 0.5
    distances_m: tuple[float, ...] | None = None
    dcf_trials: int = 3
    confidence: float = 0.95

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def plan_units(scenario: str, overrides: Sequence[str], combos: Sequence[Combination], st: Settings,
               ) -> tuple[list[Unit], Any, tuple[float, ...]]:
    """(every combination's units, the base scenario, the dcf distances). The Bernoulli plan of a
    combination is what `teleop thresholds SCENARIO --set <its overrides> --method all` builds
    (tests/test_compare.py holds them equal); every scenario is loaded here, so a mistake is one
    line before any worker starts."""
    from analysis.loss_application import LossApplication, replaced_settings
    from testbed.scenario import check_drive, load_scenario

    scn = load_scenario(scenario, list(overrides))
    check_drive(scn)
    for ch in st.channels:
        if ch not in CHANNELS:
            raise ConfigError("--channels", ch, f"expected one of {', '.join(CHANNELS)}")
    distances = st.distances_m or default_distances(scn.channel.radio)
    th = scn.indices.thresholds
    units: list[Unit] = []
    for c in combos:
        ov = (*overrides, *c.overrides(payload_for(c, scn.control, scn.traffic.payload_B)))
        if "bernoulli" in st.channels:
            cs = load_scenario(scenario, list(ov), radio_reader="bernoulli")
            loss = LossApplication("bernoulli", 4.0, cs.channel.radio, replaced_settings(cs.channel, "bernoulli", ov))
            plan = Plan(scenario, overrides=ov, methods=st.methods, trials=st.trials, first_seed=st.first_seed,
                        loss=loss, levels=st.levels, trial_s=st.trial_s, ramp_max=st.ramp_max,
                        paper_max=st.paper_max, ramp_s=st.ramp_s, window_s=st.window_s, step_s=st.step_s,
                        confidence=st.confidence, system=cs)
            for lv in plan.levels:
                loss.level_overrides(lv)  # range checks, as `teleop thresholds` makes them
            units.append(bernoulli_unit(c, plan, th))
        if "dcf" in st.channels:
            dp = DcfPlan(scenario, overrides=ov, distances_m=distances, trials=st.dcf_trials,
                         first_seed=st.first_seed, trial_s=st.trial_s, confidence=st.confidence,
                         resets=replaced_settings(scn.channel, "dcf", tuple(overrides)))
            load_scenario(scenario, [*dp.overrides, *dp.distance_overrides(distances[0])])
            units.append(dcf_unit(c, dp, th))
    return units, scn, distances


def _call(job: tuple[Callable[[Any], Any], Any]) -> Any:
    fn, spec = job
    return fn(spec)


#: progress(units done, units in all, seconds left or None, what finished last)
CompareProgress = Callable[[int, int, float | None, str], None]


def run_comparison(units: Sequence[Unit], executor: Executor, thresholds: Thresholds,
                   progress: CompareProgress | None = None) -> dict[str, Any]:
    """Every unit's trials on ``executor`` as one stream; each unit finished as its last trial is in.

    Ctrl-C (KeyboardInterrupt) stops it: the result holds the units that finished, ``interrupted``
    is true and ``missing`` names the others.
    """
    jobs: list[tuple[Callable[[Any], Any], Any]] = []
    owner: list[tuple[int, int, int]] = []
    for u_i, u in enumerate(units):
        for r_i, run in enumerate(u.runs):
            for s_i, spec in enumerate(run.specs):
                jobs.append((run.fn, spec))
                owner.append((u_i, r_i, s_i))
    store = [[[None] * len(run.specs) for run in u.runs] for u in units]
    left = [sum(len(run.specs) for run in u.runs) for u in units]
    costs = [u.cost() for u in units]
    total_cost = sum(costs) or 1.0
    done: dict[int, dict[str, Any]] = {}
    t0 = time.monotonic()
    cost_done = 0.0
    interrupted = False
    stream = executor.imap(_call, jobs)
    try:
        for i, res in stream:
            u_i, r_i, s_i = owner[i]
            store[u_i][r_i][s_i] = res
            left[u_i] -= 1
            cost_done += costs[u_i] / max(1, sum(len(run.specs) for run in units[u_i].runs))
            if left[u_i] == 0:
                u = units[u_i]
                out: dict[str, Any] = dict(u.head, methods={})
                for run, results in zip(u.runs, store[u_i], strict=True):
                    out["methods"][run.method] = compact(run.finish(results))
                done[u_i] = with_headline(out) if u.channel == "bernoulli" else out
                store[u_i] = []  # the trials' summaries are in the result now
                if progress:
                    el = time.monotonic() - t0
                    eta = el * (total_cost - cost_done) / cost_done if cost_done > 0 else None
                    progress(len(done), len(units), eta, f"{u.combo.label} ({u.channel})")
    except KeyboardInterrupt:
        interrupted = True
    finally:
        close = getattr(stream, "close", None)
        if close is not None:
            close()  # cancels what has not started
    return assemble(units, done, thresholds, interrupted, time.monotonic() - t0)


def compact(r: dict[str, Any]) -> dict[str, Any]:
    """A method's result with its curves reduced to their means (38 combinations' per-trial curves
    would make the JSON tens of MB); the per-trial F, intervals and bindings all stay."""
    out = dict(r)
    if "curves" in out:
        out["curves"] = {n: {"mean": c["mean"]} for n, c in out["curves"].items()}
    return out


def assemble(units: Sequence[Unit], done: dict[int, dict[str, Any]], thresholds: Thresholds,
             interrupted: bool, wall_s: float) -> dict[str, Any]:
    by_combo: dict[Combination, dict[str, Any]] = {}
    for u_i, u in enumerate(units):
        entry = by_combo.setdefault(u.combo, {"label": u.combo.label, "scheme": u.combo.scheme,
                                              "loss_handling": u.combo.loss_handling, "send": u.combo.send,
                                              "channels": {}})
        if u_i in done:
            entry["channels"][u.channel] = done[u_i]
    missing = [f"{u.combo.label} ({u.channel})" for u_i, u in enumerate(units) if u_i not in done]
    return {"thresholds": {n: list(thresholds.for_index(n)) for n in INDEX_NAMES},
            "channels": sorted({u.channel for u in units}, key=CHANNELS.index),
            "combinations": list(by_combo.values()), "complete": len(done), "units": len(units),
            "interrupted": interrupted, "missing": missing, "wall_s": wall_s}


# --- Reading a result ------------------------------------------------------------------------------

def cell(f: dict[str, Any] | None, x_max: float | None = None) -> dict[str, Any]:
    """One F as the table shows it. ``status``: crossed (every trial crossed: the mean and its
    interval); partly_censored (some did not: for ramp, stepped and dcf the censored trials enter at
    the range's end, so the mean is a lower bound; the paper method's mean is over the trials that
    crossed); censored (none did: no number, only ``up_to``, the end of the range); at_start (every
    trial over at the range's first point: F is at most that point, ``value``)."""
    if f is None:
        return {"status": "not run", "value": None, "lo": None, "hi": None, "binding": None, "censored": None,
                "trials": None, "up_to": None}
    n = len(f.get("per_trial") or [])
    k = int(f.get("censored", 0))
    status = "censored" if k == n or f.get("mean") is None else "partly_censored" if k else "crossed"
    if status == "crossed" and n and f.get("at_start") == n:
        status = "at_start"  # over at the first point already: F is at most there
    ci = f.get("ci") or [None, None]
    num = status != "censored"
    return {"status": status, "value": f["mean"] if num else None, "lo": ci[0] if num else None,
            "hi": ci[1] if num else None, "binding": f.get("binding"), "censored": k, "trials": n,
            "up_to": f.get("no_crossing_up_to", x_max), "lower_bound": "no_crossing_up_to" not in f and k > 0}


def rows(result: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per combination, channel and method: F_M, F_U (cells), and the energy audit."""
    out = []
    for c in result["combinations"]:
        for ch in result["channels"]:
            r = c["channels"].get(ch)
            for m in (METHODS if ch == "bernoulli" else ("dcf",)):
                if r is None or m not in r["methods"]:
                    if r is None and m == (METHODS[0] if ch == "bernoulli" else "dcf"):
                        out.append({"combination": c["label"], "channel": ch, "method": "-", "F_M": cell(None),
                                    "F_U": cell(None), "energy": None})
                    continue
                mr = r["methods"][m]
                x = mr.get("distance_m") or mr.get("loss")
                xmax = x[-1] if x else None
                row = {"combination": c["label"], "channel": ch, "method": m,
                       "F_M": cell(mr["F_M"], xmax), "F_U": cell(mr["F_U"], xmax), "energy": mr.get("energy")}
                if m == "dcf":
                    row["loss_at"] = {k: mr[k]["measured_loss_at"] for k in ("F_M", "F_U")}
                out.append(row)
    return out


def _pct(v: float | None) -> str:
    return "" if v is None else f"{v * 100:.1f}"


def fmt_cell(c: dict[str, Any], unit: str = "%") -> str:
    """``23.4 % [21.0, 25.8]``, ``>= 45.0 % (2/5 censored)`` or ``censored (none up to 90 %)``."""
    def f(v: float) -> str:
        return f"{v * 100:.1f}" if unit == "%" else f"{v:.1f}"

    if c["status"] == "not run":
        return "not run"
    if c["status"] == "censored":
        up = c.get("up_to")
        return "censored" + ("" if up is None else f" (none up to {f(up)} {unit})")
    s = f"{f(c['value'])} {unit}"
    if c["status"] == "at_start":
        return f"<= {s} (over at the first point)"
    if c["status"] == "partly_censored":
        return f"{'>= ' if c['lower_bound'] else ''}{s} ({c['censored']}/{c['trials']} censored)"
    if c["lo"] is not None:
        s += f" [{f(c['lo'])}, {f(c['hi'])}]"
    return s


def energy_text(e: dict[str, Any] | None) -> str:
    if not e:
        return ""
    passive = sum(e["passive"])
    total = e["trials"] * len(e["passive"])
    return f"{e['produced_J'][0]:.3g} -> {max(e['produced_J']):.3g} J; passive {passive}/{total}"


def markdown(result: dict[str, Any]) -> str:
    head = ("| combination | channel | method | F_M | binds | F_U | binds | produced energy (0 -> max; J per "
            "trial) |")
    lines = [head, "|---|---|---|---|---|---|---|---|"]
    for r in rows(result):
        unit = "m" if r["method"] == "dcf" else "%"
        fm, fu = fmt_cell(r["F_M"], unit), fmt_cell(r["F_U"], unit)
        if r["method"] == "dcf":
            for key, name in (("F_M", "fm"), ("F_U", "fu")):
                la = r["loss_at"][key]
                if la["mean"] is not None:
                    extra = f" (loss {la['mean'] * 100:.1f} %)"
                    if name == "fm":
                        fm += extra
                    else:
                        fu += extra
        lines.append(f"| {r['combination']} | {r['channel']} | {r['method']} | {fm} | {r['F_M']['binding'] or ''} "
                     f"| {fu} | {r['F_U']['binding'] or ''} | {energy_text(r['energy'])} |")
    return "\n".join(lines)


CSV_FIELDS = ("combination", "scheme", "loss_handling", "send", "channel", "method", "unit",
              *(f"{k}_{f}" for k in ("F_M", "F_U") for f in ("status", "value", "ci_lo", "ci_hi", "censored",
                                                              "trials", "binding", "measured_loss")),
              "produced_J_first", "produced_J_max", "passive_trials", "energy_trials")


def csv_rows(result: dict[str, Any]) -> list[dict[str, Any]]:
    """Numbers as numbers (a censored F has an empty value and the status says so)."""
    by_label = {c["label"]: c for c in result["combinations"]}
    out = []
    for r in rows(result):
        c = by_label[r["combination"]]
        row: dict[str, Any] = {"combination": r["combination"], "scheme": c["scheme"],
                               "loss_handling": c["loss_handling"], "send": c["send"], "channel": r["channel"],
                               "method": r["method"], "unit": "m" if r["method"] == "dcf" else "loss"}
        for k in ("F_M", "F_U"):
            x = r[k]
            row.update({f"{k}_status": x["status"], f"{k}_value": x["value"], f"{k}_ci_lo": x["lo"],
                        f"{k}_ci_hi": x["hi"], f"{k}_censored": x["censored"], f"{k}_trials": x["trials"],
                        f"{k}_binding": x["binding"],
                        f"{k}_measured_loss": (r.get("loss_at") or {}).get(k, {}).get("mean")})
        e = r["energy"] or {}
        row.update({"produced_J_first": e["produced_J"][0] if e else None,
                    "produced_J_max": max(e["produced_J"]) if e else None,
                    "passive_trials": sum(e["passive"]) if e else None,
                    "energy_trials": e["trials"] * len(e["passive"]) if e else None})
        out.append(row)
    return out


@dataclass(frozen=True)
class ChartSource:
    """One combination's F_M / F_U for the charts (`teleop charts`, `teleop advise`); ``why`` says
    why there is none (censored, or over at the first level) and then fm, fu are None."""

    label: str
    fm: float | None
    fu: float | None
    source: str
    why: str | None = None
    #: for regions (`teleop advise`): each F as a number even where no chart can be drawn -- 0 when
    #: over at the first level (loss 0), the range's end when censored (then a lower bound: True)
    f_values: tuple[float, float] | None = None
    lower_bound: tuple[bool, bool] = (False, False)

    def region(self, loss: float) -> str:
        """acceptable / marginal / unacceptable at ``loss``, or "undetermined" where a censored F
        (known only to be at least the range's end) leaves it open."""
        if self.f_values is None:
            return "undetermined"
        (fm, fu), (lm, lu) = self.f_values, self.lower_bound
        if loss <= fm:
            return "acceptable"
        if lm:
            return "undetermined"
        if loss <= fu:
            return "marginal"
        return "undetermined" if lu else "unacceptable"


def is_comparison(data: Any) -> bool:
    return isinstance(data, dict) and "combinations" in data and "channels" in data


def chart_sources(data: dict[str, Any], path: str, label: str | None = None,
                  method: str | None = None) -> list[ChartSource]:
    """Every combination's (or the one ``label``'s) Bernoulli F_M / F_U from a `teleop schemes
    --json` result, by ``method`` (default the headline, stepped)."""
    combos = [c for c in data["combinations"] if label is None or c["label"] == label]
    if label is not None and not combos:
        raise TeleopError(f"--combination {label}: not in {path} (it has: "
                          f"{', '.join(c['label'] for c in data['combinations'])})")
    out = []
    for c in combos:
        r = c["channels"].get("bernoulli")
        if r is None:
            out.append(ChartSource(c["label"], None, None, "", "not run on Bernoulli loss"))
            continue
        m = method or r.get("headline_method") or "stepped"
        if m not in r["methods"]:
            raise TeleopError(f"{path}: {c['label']}: no {m!r} method (has: {', '.join(r['methods'])})")
        mr = r["methods"][m]
        x = mr.get("loss")
        cells = [cell(mr[k], x[-1] if x else None) for k in ("F_M", "F_U")]
        src = f"measured ({data.get('scenario')}, {c['label']}, {m} method, {mr['trials']} trials)"
        vals = tuple(ce["up_to"] if ce["status"] == "censored" else ce["value"] for ce in cells)
        bounds = tuple(ce["status"] == "censored" for ce in cells)
        why = None
        for k, ce in zip(("F_M", "F_U"), cells, strict=True):
            if why is None and ce["status"] == "censored":
                why = f"{k} censored (no crossing up to {ce['up_to'] * 100:g} %): no chart"
            elif why is None and not 0.0 < (ce["value"] or 0.0) < 1.0:
                why = f"{k} = {(ce['value'] or 0.0) * 100:g} %: over at the first level, no chart"
        if why is None and cells[0]["value"] > cells[1]["value"]:
            why = "F_M above F_U: no chart"
        out.append(ChartSource(c["label"], None if why else cells[0]["value"], None if why else cells[1]["value"],
                               src, why, None if None in vals else (float(vals[0]), float(vals[1])),
                               (bounds[0], bounds[1])))
    return out


def read_comparison(path: Any) -> dict[str, Any] | None:
    """The `teleop schemes --json` result in ``path``, or None if the file is another JSON."""
    from pathlib import Path

    from common.errors import InputFileError
    from common.records import read_user_text

    try:
        data = json.loads(read_user_text(Path(path)))
    except ValueError as e:
        raise InputFileError(f"{path}: not JSON ({e})") from None
    return data if is_comparison(data) else None


def safe_name(label: str) -> str:
    """A combination's label as a directory name: ``pf/hold/every_tick`` -> ``pf-hold-every_tick``."""
    return label.replace("/", "-")


__all__ = ["BOUNDS", "CHANNELS", "F_NAME", "ChartSource", "Combination", "DcfPlan", "Settings", "Unit",
           "all_combinations", "bernoulli_unit", "cell", "csv_rows", "dcf_unit", "default_distances", "markdown",
           "parse_combinations", "payload_for", "plan_units", "rows", "run_comparison"]
