"""The paper, reproduced: every number it quotes next to the tool's, with the reasons they differ.

``python -m analysis.paper --out DIR`` (or ``teleop paper --out DIR``; ``make paper``) writes
``DIR/paper-report.md`` and its figures in ``DIR/paper-figures/``.

The quoted numbers: d_40% = 95.2 m and d_20% = 84.0 m (n = 2.7, sigma = 4 dB, Pt = 90 mW;
Sec. II-C, Table V), 63 mW for acceptable tracking at 300 m with n = 2 (Sec. IV-D), F_M = 20 %
and F_U = 40 % (Sec. IV-D), and the regions of S1-S8 (Table VI). F_M and F_U come by the
project's methods and by the paper's own procedure at 1 kHz and at Table IV's 5 kHz, with a
sensitivity study around the latter (analysis/paper_study.py). This module gathers the numbers;
analysis/paper_text.py writes the report.

**The unspecified link constant.** With d0 = 1 m every quoted point obeys
Pt_dBm + K - 10 n log10 d = -sigma Phi^-1(p_F), where K = Gt + Gr - 20 log10(4 pi d0 f / c)
- 10 log10 L - Pmin (dB) lumps together what the paper leaves open or states twice (carrier
frequency; antenna gains "2" or "2 dBi"; Pmin -70 or -83 dBm). Each quoted point therefore gives
its own K_i (`point_constant`). The ``paper`` preset (scenarios/paper.yaml) uses the K that
minimises the squared *relative* errors of the quoted quantities (distances and power):
d and Pt depend on K through ln d = ln10 (K - K_i) / (10 n) and ln Pt = -ln10 (K - K_i) / 10, so
the least-squares K is the mean of the K_i weighted by (ln10 / 10n)^2 (distances) and
(ln10 / 10)^2 (power) (`fit_constant`). K is then expressed as a carrier frequency with 2 dBi
gains, L = 1 and Pmin = -70 dBm (`freq_for_constant`).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from analysis.chart_figures import write_charts
from analysis.charts import PAPER_F, LossModel, channel_mean_loss, distance_for, loss_at, power_for, region_of
from analysis.compare import Settings as CompareSettings
from analysis.compare import all_combinations, plan_units, run_comparison
from analysis.executors import Executor, LocalExecutor
from analysis.loss_application import LossApplication
from analysis.paper_study import StudySettings, run_study
from analysis.paper_text import Report, markdown
from analysis.sweep import run_specs
from analysis.thresholds import Plan, find_thresholds, plot_curves
from analysis.validate import validation_rows, validation_specs
from netem.config import RadioParams
from netem.propagation import C_M_PER_S, margin_for_loss, mean_rx_dbm
from testbed.scenario import load_scenario

LN10 = math.log(10.0)


@dataclass(frozen=True)
class Quoted:
    key: str
    what: str
    n: float
    pt_mW: float
    d_m: float
    loss: float
    solve: str  # "d": the quoted number is the distance; "pt": it is the power
    where: str

    @property
    def value(self) -> float:
        return self.d_m if self.solve == "d" else self.pt_mW

    @property
    def unit(self) -> str:
        return "m" if self.solve == "d" else "mW"


QUOTED = (
    Quoted("d40", "d_40% (n = 2.7, sigma = 4, Pt = 90 mW)", 2.7, 90.0, 95.2, 0.40, "d", "Sec. II-C (Fig. 2), Table V"),
    Quoted("d20", "d_20% (n = 2.7, sigma = 4, Pt = 90 mW)", 2.7, 90.0, 84.0, 0.20, "d", "Table V"),
    Quoted("p63", "min Pt for acceptable at 300 m, n = 2", 2.0, 63.0, 300.0, 0.20, "pt", "Sec. IV-D, Table V, Fig. 11"),
)
PAPER_SIGMA = 4.0


def point_constant(q: Quoted, sigma_dB: float, model: LossModel, d0_m: float = 1.0) -> float:
    """K (dB) that makes the quoted point exact: margin(F) - Pt_dBm + 10 n log10(d/d0)."""
    return (margin_for_loss(model.frame_target(q.loss), sigma_dB) - 10 * math.log10(q.pt_mW)
            + 10 * q.n * math.log10(q.d_m / d0_m))


def radio_constant(radio: RadioParams) -> float:
    """K of a radio: the mean received power at d0 for 1 mW, minus Pmin (dB)."""
    return mean_rx_dbm(1.0, radio.gt_dBi, radio.gr_dBi, radio.freq_Hz, radio.L, radio.d0_m, 2.0, radio.d0_m) \
        - radio.pmin_dBm


def freq_for_constant(K: float, radio: RadioParams) -> float:
    """The carrier (Hz) that gives the radio the link constant K (gains, L, Pmin, d0 kept)."""
    fspl_db = radio.gt_dBi + radio.gr_dBi - 10 * math.log10(radio.L) - radio.pmin_dBm - K
    return C_M_PER_S / (4 * math.pi * radio.d0_m) * 10 ** (fspl_db / 20)


def _weight(q: Quoted) -> float:
    return (LN10 / (10 * q.n)) ** 2 if q.solve == "d" else (LN10 / 10) ** 2


def fit_constant(points: Sequence[Quoted], sigma_dB: float, model: LossModel, d0_m: float = 1.0) -> dict[str, Any]:
    """Least squares of the relative errors of the quoted quantities over K."""
    ks = [point_constant(q, sigma_dB, model, d0_m) for q in points]
    ws = [_weight(q) for q in points]
    K = sum(k * w for k, w in zip(ks, ws, strict=True)) / sum(ws)
    per = []
    for q, k, w in zip(points, ks, ws, strict=True):
        rel = math.exp(math.sqrt(w) * (K - k) * (1 if q.solve == "d" else -1)) - 1
        per.append({"key": q.key, "K_i_dB": k, "weight": w, "predicted": q.value * (1 + rel),
                    "quoted": q.value, "unit": q.unit, "rel_error": rel, "dK_dB": K - k})
    rms = math.sqrt(sum(w * (K - k) ** 2 for k, w in zip(ks, ws, strict=True)) / len(points))
    return {"K_dB": K, "sigma_dB": sigma_dB, "model": model.name, "points": per, "rms_log_error": rms}


def predict(q: Quoted, radio: RadioParams, model: LossModel) -> float:
    """The tool's value of a quoted number for a radio (distance in m, or power in mW)."""
    r = replace(radio, sigma_dB=PAPER_SIGMA)
    if q.solve == "d":
        return distance_for(r, q.n, q.pt_mW, q.loss, model)
    return power_for(r, q.n, q.d_m, q.loss, model)


def pair_implied(q_hi: Quoted, q_lo: Quoted, model: LossModel, sigma_dB: float = PAPER_SIGMA) -> dict[str, float]:
    """What two distances at one (n, Pt) imply, whatever K is.

    10 n log10(d_hi / d_lo) = sigma (Phi^-1(p_hi) - Phi^-1(p_lo)): the sigma implied at the quoted
    n, and the n implied at the quoted sigma.
    """
    spread_db = 10 * q_hi.n * math.log10(q_hi.d_m / q_lo.d_m)
    z = (margin_for_loss(model.frame_target(q_lo.loss), 1.0) - margin_for_loss(model.frame_target(q_hi.loss), 1.0))
    return {"spread_dB": spread_db, "z_gap": z, "sigma_implied_dB": spread_db / z,
            "n_implied": sigma_dB * z / (10 * math.log10(q_hi.d_m / q_lo.d_m))}


def variants(base: RadioParams) -> list[tuple[str, RadioParams]]:
    """The readings of the paper's unstated / doubly stated radio constants."""
    lin2 = 10 * math.log10(2.0)
    out = []
    for f_lab, f in (("2.4 GHz", 2.4e9), ("914 MHz (NS2 default)", 914e6)):
        for g_lab, g in (("2 dBi", 2.0), ('"2" linear (3.01 dBi)', lin2)):
            for pmin in (-70.0, -83.0):
                lab = f"{f_lab}, G = {g_lab}, Pmin = {pmin:g} dBm"
                out.append((lab, replace(base, freq_Hz=f, gt_dBi=g, gr_dBi=g, pmin_dBm=pmin, cs_dBm=pmin,
                                         sigma_dB=PAPER_SIGMA, L=1.0)))
    return out


# --- the report -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class ReportSettings:
    trials: int = 10
    validate_trials: int = 5
    trial_s: float = 10.0
    levels: tuple[float, ...] = tuple(round(0.05 * i, 2) for i in range(20))
    ramp_s: float = 200.0
    system: str = "S3"
    study: StudySettings = StudySettings()  # the paper's procedure at 1 and 5 kHz, the sensitivity study
    #: section 9, every combination on both channels (the stepped method only on Bernoulli: the
    #: other methods' numbers are `teleop schemes`' own, and double the time)
    schemes: CompareSettings = CompareSettings(methods=("stepped",))
    schemes_combinations: str | None = None  # None: every one; else `--combinations` text

    @classmethod
    def quick(cls) -> ReportSettings:
        """For tests: a handful of short trials (the numbers are then rough)."""
        return cls(trials=2, validate_trials=1, trial_s=2.0, levels=(0.0, 0.4, 0.6, 0.8, 0.95), ramp_s=30.0,
                   study=StudySettings.quick(),
                   schemes=CompareSettings(methods=("stepped",), trials=1, levels=(0.0, 0.5, 0.9), trial_s=1.0,
                                           distances_m=(20.0, 160.0), dcf_trials=1),
                   schemes_combinations="pf/hold,wave/passive")

    def with_trials(self, n: int) -> ReportSettings:
        """``--trials N``: N trials per thresholds method and per setting of the paper-procedure study."""
        return replace(self, trials=n, study=replace(self.study, trials=n))


def build_report(out: Path, settings: ReportSettings | None = None, executor: Executor | None = None,
                 progress: Callable[[str, int, int], None] | None = None) -> dict[str, Any]:
    """Run everything the report needs, write it, return its numbers."""
    st = settings or ReportSettings()
    ex = executor or LocalExecutor()
    figs = out / "paper-figures"
    figs.mkdir(parents=True, exist_ok=True)
    base, preset = load_scenario("table-vi"), load_scenario("paper")
    R = base.channel.mac.retry_limit()
    eq5, retry = LossModel("eq5", R), LossModel("retry", R)
    nums, var_rows = _channel_numbers(base, preset, eq5, retry)
    th = _measure_thresholds(st, ex, progress, figs)
    nums["thresholds"] = {m: {k: {kk: r[k][kk] for kk in ("mean", "ci", "sd", "n", "censored", "binding",
                                                            "binding_counts")} | {"mean_curve": r[k]["mean_curve"]}
                              for k in ("F_M", "F_U")} for m, r in th["methods"].items()}
    fm, fu = th["F_M"], th["F_U"]
    measured = (fm, fu) if fm is not None and fu is not None and 0 < fm <= fu < 1 else None
    charts = _write_all_charts(base, preset, measured, figs)
    loaded, rows_paper, rows_measured = _validate_s1_s8(st, ex, progress, measured)
    nums["regions"] = [_predicted_regions(s, preset.channel.radio.freq_Hz, retry) for s in loaded]
    nums["validation_paper_F"], nums["validation_measured_F"] = rows_paper, rows_measured
    nums["paper_procedure"] = run_study(st.study, ex, progress)
    nums["schemes"] = _compare_schemes(st, ex, figs)
    rep = Report(st, QUOTED, base, preset, nums, var_rows, th, charts, figs.relative_to(out), ex.name,
                 nums["paper_procedure"], nums["schemes"])
    (out / "paper-report.md").write_text(markdown(rep))
    nums["files"] = [str(out / "paper-report.md"), str(figs)]
    return nums


def _compare_schemes(st: ReportSettings, ex: Executor, figs: Path) -> dict[str, Any]:
    """9. Every combination of scheme, loss handling and send policy on Bernoulli and dcf
    (analysis/compare.py), its figure, and the one command that gives the same numbers."""
    from analysis.compare import parse_combinations
    from analysis.compare_plot import draw

    c = st.schemes
    control = load_scenario(st.system).control
    combos = (parse_combinations(st.schemes_combinations, control) if st.schemes_combinations
              else all_combinations(control))
    units, scn, distances = plan_units(st.system, (), combos, c)
    r = run_comparison(units, ex, scn.indices.thresholds)
    r["settings"] = {**c.as_dict(), "distances_m": list(distances)}
    r["radio"] = {"rate_hz": scn.traffic.rate_hz}
    r["command"] = schemes_command(st, distances)
    if r["complete"]:
        draw(r, figs / "schemes-thresholds", "page", ("png",))
    return r


def schemes_command(st: ReportSettings, distances: Sequence[float]) -> str:
    """The one `teleop schemes` command that gives section 9's numbers."""
    c = st.schemes
    return " ".join(["teleop schemes", st.system, "--method stepped", f"--trials {c.trials}",
                     f"--levels {','.join(f'{v:g}' for v in c.levels)}", f"--trial-s {c.trial_s:g}",
                     f"--dcf-trials {c.dcf_trials}", f"--distances {','.join(f'{d:g}' for d in distances)}",
                     *([f"--combinations {st.schemes_combinations}"] if st.schemes_combinations else []),
                     "--out DIR"])


def _channel_numbers(base: Any, preset: Any, eq5: LossModel, retry: LossModel) -> tuple[dict[str, Any], list]:
    """1. The quoted channel numbers under our default radio, the preset and with retries; the fits of K."""
    r0 = replace(base.channel.radio, sigma_dB=PAPER_SIGMA)
    rp = replace(preset.channel.radio, sigma_dB=PAPER_SIGMA)
    quoted = {q.key: {"paper": q.value, "unit": q.unit, "default_eq5": predict(q, r0, eq5),
                      "default_retry": predict(q, r0, retry), "preset_eq5": predict(q, rp, eq5)} for q in QUOTED}
    fit = fit_constant(QUOTED, PAPER_SIGMA, eq5)
    preset_fit = {**fit, "freq_Hz": freq_for_constant(fit["K_dB"], base.channel.radio),
                  "preset_freq_Hz": preset.channel.radio.freq_Hz, "default_K_dB": radio_constant(r0),
                  "retry_fit": fit_constant(QUOTED, PAPER_SIGMA, retry),
                  "pair": pair_implied(QUOTED[0], QUOTED[1], eq5),
                  "pair_retry": pair_implied(QUOTED[0], QUOTED[1], retry),
                  "leave_one_out": {}}
    for leave in QUOTED:  # K fitted to two quoted points, and what it predicts for the third
        rest = [q for q in QUOTED if q is not leave]
        K = fit_constant(rest, PAPER_SIGMA, eq5)["K_dB"]
        ks = [point_constant(q, PAPER_SIGMA, eq5) for q in rest]
        preset_fit["leave_one_out"][leave.key] = {
            "K_dB": K, "spread_dB": max(ks) - min(ks),
            "predicted_left_out": predict(leave, replace(r0, freq_Hz=freq_for_constant(K, r0)), eq5)}
    var_rows = [(lab, {q.key: predict(q, r, eq5) for q in QUOTED}, radio_constant(r)) for lab, r in variants(r0)]
    return {"quoted": quoted, "preset_fit": preset_fit}, var_rows


def _measure_thresholds(st: ReportSettings, ex: Executor, progress: Callable[[str, int, int], None] | None,
                        figs: Path) -> dict[str, Any]:
    """2. F_M and F_U of the system's scenario, both methods, and their index-vs-loss figures."""
    plan = Plan(st.system, methods=("ramp", "stepped"), trials=st.trials, loss=LossApplication("bernoulli"),
                levels=st.levels, trial_s=st.trial_s, ramp_max=1.0, ramp_s=st.ramp_s,
                window_s=min(10.0, st.ramp_s / 3), step_s=0.5)
    th = find_thresholds(plan, load_scenario(st.system).indices.thresholds, ex, progress)
    for m, r in th["methods"].items():
        plot_curves({**r, "thresholds": th["thresholds"]}, figs / f"indices-{m}", ("png",))
    return th


def _write_all_charts(base: Any, preset: Any, measured: tuple[float, float] | None, figs: Path) -> dict[str, Any]:
    """3. Charts: the paper's F with our radio, with the preset, and with our measured F (if any)."""
    ns, pts, png = (2.0, 2.3, 2.7, 3.0, 3.3), (10, 20, 30, 40, 50, 60, 63, 70, 80, 90, 100), ("png",)
    paper_f = (*PAPER_F, "the paper's values")  # F_M, F_U and where they come from
    charts = {"default": write_charts(base, *paper_f, ns, pts, "both", 2.7, figs / "default", png),
              "preset": write_charts(preset, *paper_f, ns, pts, "eq5", 2.7, figs / "preset", png),
              "measured": None}
    if measured is not None:
        charts["measured"] = write_charts(base, *measured, "measured (S3's system, stepped)", (2.0, 2.3, 2.7, 3.0),
                                          (10, 30, 60, 90), "both", 2.7, figs / "measured", png)
    return charts


def _validate_s1_s8(st: ReportSettings, ex: Executor, progress: Callable[[str, int, int], None] | None,
                    measured: tuple[float, float] | None) -> tuple[list[Any], list[dict], list[dict] | None]:
    """4. S1-S8 through the emulator: (the scenarios, rows against the paper's F, rows against ours)."""
    names = [f"S{i}" for i in range(1, 9)]
    loaded = [load_scenario(s, [f"duration_s={st.trial_s!r}"]) for s in names]
    seeds = list(range(1, st.validate_trials + 1))
    summaries = run_specs(validation_specs(names, seeds, (), st.trial_s), executor=ex,
                          progress=None if progress is None else (lambda i, n: progress("validation", i, n)))
    rows_paper = validation_rows(loaded, summaries, len(seeds), *PAPER_F)
    return loaded, rows_paper, None if measured is None else validation_rows(loaded, summaries, len(seeds), *measured)


def _predicted_regions(s: Any, preset_freq_Hz: float, retry: LossModel) -> dict[str, Any]:
    """A scenario's mean loss and region by the charts: default radio, preset carrier, after retries."""
    lp, _ = channel_mean_loss(s)
    lpp, _ = channel_mean_loss(load_scenario(s.name, [f"channel.radio.freq_Hz={preset_freq_Hz!r}"]))
    r = s.channel.radio
    lr = loss_at(r, r.n, r.pt_mW, r.d_m, retry)
    return {"scenario": s.name, "table_vi": s.expected_region, "loss_default": lp,
            "region_default": region_of(lp or 0, *PAPER_F), "loss_preset": lpp,
            "region_preset": region_of(lpp or 0, *PAPER_F), "loss_retry": lr,
            "region_retry": region_of(lr, *PAPER_F)}


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m analysis.paper --out DIR``."""
    import json

    from analysis.executors import make_executor
    from common.outdir import check_out_dir

    ap = argparse.ArgumentParser(prog="python -m analysis.paper", description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=Path("paper"), help="output directory, new or empty")
    ap.add_argument("--force", action="store_true", help="write into a --out directory that is not empty")
    ap.add_argument("--quick", action="store_true", help="few short trials (rough numbers; for tests)")
    ap.add_argument("--trials", type=int, default=None, help="trials per thresholds method (10)")
    ap.add_argument("--jobs", type=int, default=None)
    ap.add_argument("--scheduler", default=None)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    check_out_dir(args.out, args.force)  # the teleop CLI's rule: a previous report is never lost
    st = ReportSettings.quick() if args.quick else ReportSettings()
    if args.trials:
        st = st.with_trials(args.trials)
    nums = build_report(args.out, st, make_executor(args.scheduler, args.jobs))
    if args.json:
        print(json.dumps(nums, indent=1, default=str))
    else:
        print(f"wrote {args.out / 'paper-report.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
