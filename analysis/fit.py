"""Fit the channel (Eq. 4: Pr(d0), n, sigma) to field measurements, with confidence intervals.

Two kinds of measurement file (CSV with a header; columns in any order, units in the names):

* **power**: ``d_m, rx_dBm`` -- one received-power reading per row. Eq. 4 is a linear model,
  rx = Pr(d0) - 10 n log10(d/d0) + X_sigma, so ordinary least squares gives Pr(d0) and n with
  Student-t intervals (N - 2 degrees of freedom), and sigma = sqrt(RSS / (N - 2)) with the
  chi-square interval sqrt(RSS / chi2_{(1+-c)/2, N-2}).
* **loss**: ``d_m`` with packet counts (``sent, received`` or ``sent, lost``, or ``loss, packets``).
  Eq. 5 says P(lost | d) = Phi(a + b log10(d/d0)) with a = (Pmin - Pr(d0)) / sigma and
  b = 10 n / sigma: a binomial model with a probit link, fitted by maximum likelihood (Fisher
  scoring), Wald intervals from the inverse information. Loss data identify only (a, b), i.e.
  two of the three parameters: Pmin must be known (the receiver's threshold) and one of Pr(d0),
  sigma or n fixed -- by default Pr(d0) from the base scenario's radio (Friis at d0, Eq. 3). The
  other two follow, with delta-method intervals.

`channel_yaml` turns a fit into a scenario ``channel`` block: n and sigma directly, Pr(d0) as the
system loss L (or, when Pr(d0) is above Friis with L = 1, as the carrier frequency that gives it).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from common.errors import InputFileError, TeleopError
from common.records import read_user_text

# --- reading measurements -------------------------------------------------------------------------

@dataclass
class Measurements:
    path: str
    kind: str  # "power" | "loss"
    d_m: np.ndarray
    rx_dBm: np.ndarray | None = None
    sent: np.ndarray | None = None
    lost: np.ndarray | None = None
    lines: list[int] = field(default_factory=list)


def _num(path: Path, line: int, col: str, text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise InputFileError(f"{path}: line {line}: {col} = {text!r}: not a number") from None
    if not math.isfinite(v):
        raise InputFileError(f"{path}: line {line}: {col} = {text!r}: not a finite number")
    return v


def read_measurements(path: Path, kind: str = "auto") -> Measurements:
    """Read and check a measurement CSV; every mistake is one line naming file, line and value."""
    path = Path(path)
    rows, phys = _data_rows(path)
    header = [h.strip() for h in rows[0]]
    cols = {h: i for i, h in enumerate(header)}
    kind = _file_kind(path, phys[0], header, cols, kind)
    d, rx, sent, lost, lines = [], [], [], [], []
    for cells, line in zip(rows[1:], phys[1:], strict=True):
        if len(cells) != len(header):
            raise InputFileError(f"{path}: line {line}: {len(cells)} fields, the header has {len(header)}")
        r = _Row(path, line, cells, cols)
        dm = r.get("d_m")
        if dm <= 0:
            raise r.error(f"d_m = {r.text('d_m')!r}: must be > 0")
        d.append(dm)
        lines.append(line)
        if kind == "power":
            rx.append(r.get("rx_dBm"))
        else:
            s, k = _packet_counts(r)
            sent.append(s)
            lost.append(k)
    if len(d) < 3:
        raise InputFileError(f"{path}: {len(d)} data rows: need at least 3 to fit")
    arr = np.asarray(d, dtype=float)
    if np.unique(arr).size < 2:
        raise InputFileError(f"{path}: every row is at d_m = {arr[0]:g}: need at least two distances")
    if kind == "power":
        return Measurements(str(path), "power", arr, rx_dBm=np.asarray(rx, dtype=float), lines=lines)
    return Measurements(str(path), "loss", arr, sent=np.asarray(sent, dtype=float),
                        lost=np.asarray(lost, dtype=float), lines=lines)


def _data_rows(path: Path) -> tuple[list[list[str]], list[int]]:
    """The file's CSV rows, comments and blank lines skipped, and the physical line number of each."""
    text = read_user_text(path)
    # split at newlines only: str.splitlines also breaks at form feeds and the like, and the line
    # numbers in the messages would not be the editor's
    kept = [(i + 1, line.removesuffix("\r")) for i, line in enumerate(text.split("\n"))
            if line.strip() and not line.lstrip().startswith("#")]
    rows = list(csv.reader(line for _, line in kept))
    if not rows:
        raise InputFileError(f"{path}: empty file (expected a header such as d_m,rx_dBm)")
    return rows, [i for i, _ in kept]


def _file_kind(path: Path, line: int, header: list[str], cols: dict[str, int], kind: str) -> str:
    """``power`` or ``loss``: the asked-for kind checked against the header, or the kind it shows."""
    has_power = "rx_dBm" in cols
    has_loss = "d_m" in cols and (("sent" in cols and ("received" in cols or "lost" in cols))
                                  or ("loss" in cols and "packets" in cols))
    names = ", ".join(header)
    if "d_m" not in cols:
        raise InputFileError(f"{path}: line {line}: no d_m column (header: {names})")
    if kind == "auto":
        kind = "power" if has_power else ("loss" if has_loss else "")
    if kind == "power" and not has_power:
        raise InputFileError(f"{path}: line {line}: a power file needs columns d_m,rx_dBm (header: {names})")
    if kind == "loss" and not has_loss:
        raise InputFileError(f"{path}: line {line}: a loss file needs d_m with sent,received or sent,lost or "
                             f"loss,packets (header: {names})")
    if kind not in ("power", "loss"):
        raise InputFileError(f"{path}: line {line}: cannot tell the kind of file from its header "
                             f"({names}); expected d_m,rx_dBm or d_m,sent,received")
    return kind


@dataclass(frozen=True)
class _Row:
    """One data row, for values and messages that name the file, the line and the text."""

    path: Path
    line: int
    cells: list[str]
    cols: dict[str, int]

    def text(self, col: str) -> str:
        return self.cells[self.cols[col]].strip()

    def get(self, col: str) -> float:
        return _num(self.path, self.line, col, self.text(col))

    def error(self, what: str) -> InputFileError:
        return InputFileError(f"{self.path}: line {self.line}: {what}")


def _packet_counts(r: _Row) -> tuple[float, float]:
    """(sent, lost) of a loss file's row, from sent,lost or sent,received or loss,packets."""
    if "sent" in r.cols:
        s = r.get("sent")
        k = r.get("lost") if "lost" in r.cols else s - r.get("received")
        other = "lost" if "lost" in r.cols else "received"
    else:
        s = r.get("packets")
        loss = r.get("loss")
        if not 0.0 <= loss <= 1.0:
            raise r.error(f"loss = {r.text('loss')!r}: must be in [0, 1]")
        k = round(loss * s)
        other = "loss"
    if s <= 0 or s != int(s):
        raise r.error(f"packets sent = {s:g}: must be a positive whole number")
    if k < 0 or k > s or k != int(k):
        raise r.error(f"{other} gives {k:g} lost of {s:g} sent: must be a whole number between 0 and sent")
    return s, k


# --- fits -----------------------------------------------------------------------------------------

def _interval(est: float, se: float, q: float) -> list[float]:
    return [est - q * se, est + q * se]


def fit_power(m: Measurements, d0_m: float = 1.0, confidence: float = 0.95) -> dict[str, Any]:
    """OLS of rx_dBm on -10 log10(d/d0): Pr(d0), n, sigma with their intervals."""
    assert m.rx_dBm is not None
    x = np.log10(m.d_m / d0_m)
    y = m.rx_dBm
    N = y.size
    X = np.column_stack([np.ones(N), -10.0 * x])
    beta, *_ = np.linalg.lstsq(X, y, rcond=None)
    resid = y - X @ beta
    dof = N - 2
    if dof < 1:
        raise InputFileError(f"{m.path}: {N} readings: need at least 3 for a fit with an interval")
    rss = float(resid @ resid)
    s2 = rss / dof
    cov = s2 * np.linalg.inv(X.T @ X)
    q = float(stats.t.ppf(0.5 + confidence / 2.0, dof))
    a = 1.0 - confidence
    sigma = math.sqrt(s2)
    sig_ci = [math.sqrt(rss / stats.chi2.ppf(1 - a / 2, dof)), math.sqrt(rss / stats.chi2.ppf(a / 2, dof))]
    p0, n = float(beta[0]), float(beta[1])
    se0, sen = math.sqrt(cov[0, 0]), math.sqrt(cov[1, 1])
    return {
        "kind": "power", "file": m.path, "points": N, "d0_m": d0_m, "confidence": confidence,
        "method": "ordinary least squares of Eq. 4 (t intervals, chi-square interval for sigma)",
        "pr0_dBm": {"estimate": p0, "se": se0, "ci": _interval(p0, se0, q)},
        "n": {"estimate": n, "se": sen, "ci": _interval(n, sen, q)},
        "sigma_dB": {"estimate": sigma, "ci": sig_ci},
        "residual_sd_dB": sigma,
        "ols": {"cov": cov.tolist(), "dof": dof, "t": q},
        "d_range_m": [float(m.d_m.min()), float(m.d_m.max())],
    }


def probit_mle(x: np.ndarray, k: np.ndarray, m: np.ndarray, path: str = "") -> tuple[np.ndarray, np.ndarray, float]:
    """Binomial probit MLE of P(lost) = Phi(a + b x): ((a, b), covariance, log-likelihood)."""
    if np.all(k == 0) or np.all(k == m):
        raise InputFileError(f"{path}: every row has {'no' if np.all(k == 0) else 'total'} loss: "
                             "the loss curve cannot be located (need partial losses)")
    X = np.column_stack([np.ones_like(x), x])
    y = np.clip((k + 0.5) / (m + 1.0), 1e-6, 1 - 1e-6)  # empirical probits for the start
    z0 = stats.norm.ppf(y)
    w0 = m
    beta = np.linalg.solve(X.T @ (X * w0[:, None]), X.T @ (w0 * z0))
    ll_old = -math.inf
    for _ in range(100):
        eta = X @ beta
        P = np.clip(stats.norm.cdf(eta), 1e-300, 1 - 1e-16)
        f = np.maximum(stats.norm.pdf(eta), 1e-300)
        w = m * f * f / (P * (1 - P))
        z = eta + (k / m - P) / f
        info = X.T @ (X * w[:, None])
        try:
            new = np.linalg.solve(info, X.T @ (w * z))
        except np.linalg.LinAlgError:
            raise InputFileError(f"{path}: the loss data do not determine the curve (singular information)") from None
        beta = new
        eta = X @ beta
        P = np.clip(stats.norm.cdf(eta), 1e-300, 1 - 1e-16)
        ll = float(np.sum(k * np.log(P) + (m - k) * np.log1p(-P)))
        if abs(ll - ll_old) < 1e-10 * (1 + abs(ll)):
            break
        ll_old = ll
    if not np.all(np.isfinite(beta)) or beta[1] <= 0:
        raise InputFileError(f"{path}: the fitted loss does not grow with distance (slope {beta[1]:.3g}): "
                             "not the shadowing model")
    eta = X @ beta
    P = np.clip(stats.norm.cdf(eta), 1e-300, 1 - 1e-16)
    f = stats.norm.pdf(eta)
    w = m * f * f / (P * (1 - P))
    cov = np.linalg.inv(X.T @ (X * w[:, None]))
    return beta, cov, ll


def fit_loss(m: Measurements, pmin_dBm: float, d0_m: float = 1.0, confidence: float = 0.95,
             pr0_dBm: float | None = None, sigma_dB: float | None = None, n: float | None = None) -> dict[str, Any]:
    """Probit MLE of the loss data; exactly one of pr0_dBm, sigma_dB, n is held fixed."""
    assert m.sent is not None and m.lost is not None
    fixed = [v is not None for v in (pr0_dBm, sigma_dB, n)]
    if sum(fixed) != 1:
        raise TeleopError("a loss fit needs exactly one of Pr(d0), sigma or n fixed "
                          "(--pr0-dbm, --fix-sigma, --fix-n; default: Pr(d0) from the scenario's radio)")
    x = np.log10(m.d_m / d0_m)
    (a, b), cov, ll = probit_mle(x, m.lost, m.sent, m.path)
    q = float(stats.norm.ppf(0.5 + confidence / 2.0))
    derived, held = _derived_parameters(a, b, pmin_dBm, pr0_dBm, sigma_dB, n, m.path)
    out: dict[str, Any] = {
        "kind": "loss", "file": m.path, "points": int(m.d_m.size), "packets": int(m.sent.sum()),
        "d0_m": d0_m, "pmin_dBm": pmin_dBm, "confidence": confidence, "held_fixed": held,
        "method": "binomial maximum likelihood, probit link (Eq. 5); Wald / delta-method intervals",
        "probit": {"a": float(a), "b": float(b), "cov": cov.tolist(), "loglik": ll},
        "d_range_m": [float(m.d_m.min()), float(m.d_m.max())],
    }
    for name, (est, grad) in derived.items():
        if grad is None:
            out[name] = {"estimate": float(est), "fixed": True}
        else:
            se = math.sqrt(float(grad @ cov @ grad))
            out[name] = {"estimate": float(est), "se": se, "ci": _interval(float(est), se, q)}
    # deviance goodness of fit: observed vs fitted counts
    P = stats.norm.cdf(a + b * x)
    out["fitted_loss"] = P.tolist()
    return out


def _derived_parameters(a: float, b: float, pmin_dBm: float, pr0_dBm: float | None, sigma_dB: float | None,
                        n: float | None, path: str) -> tuple[dict[str, tuple[float, np.ndarray | None]], str]:
    """Pr(d0), sigma and n from the probit's a, b and the one held fixed, and the name of that one.

    Each is (estimate, its gradient in (a, b) for the delta method); the held one has no gradient.
    """
    if pr0_dBm is not None:
        c = pmin_dBm - pr0_dBm
        if a >= 0:
            raise InputFileError(f"{path}: the fitted loss at d0 is {float(stats.norm.cdf(a)) * 100:.0f} %: "
                                 f"incompatible with Pr(d0) = {pr0_dBm:g} dBm above Pmin = {pmin_dBm:g} dBm")
        return {"sigma_dB": (c / a, np.array([-c / a**2, 0.0])),
                "n": (b * c / (10 * a), np.array([-b * c / (10 * a**2), c / (10 * a)])),
                "pr0_dBm": (pr0_dBm, None)}, "pr0_dBm"
    if sigma_dB is not None:
        return {"pr0_dBm": (pmin_dBm - a * sigma_dB, np.array([-sigma_dB, 0.0])),
                "n": (b * sigma_dB / 10, np.array([0.0, sigma_dB / 10])),
                "sigma_dB": (sigma_dB, None)}, "sigma_dB"
    assert n is not None
    return {"sigma_dB": (10 * n / b, np.array([0.0, -10 * n / b**2])),
            "pr0_dBm": (pmin_dBm - a * 10 * n / b, np.array([-10 * n / b, a * 10 * n / b**2])),
            "n": (n, None)}, "n"


def channel_yaml(fit: dict[str, Any], base_radio: Any) -> str:
    """A scenario ``channel`` block with the fitted n, sigma and Pr(d0) (as L, else as the carrier)."""
    from netem.propagation import mean_rx_dbm

    n = fit["n"]["estimate"]
    sigma = fit["sigma_dB"]["estimate"]
    p0 = fit["pr0_dBm"]["estimate"]
    r = base_radio
    friis = mean_rx_dbm(r.pt_mW, r.gt_dBi, r.gr_dBi, r.freq_Hz, 1.0, fit["d0_m"], n, fit["d0_m"])
    gap = friis - p0  # dB the measured Pr(d0) lies below Friis with L = 1
    if gap >= 0:
        how = {"L": 10 ** (gap / 10), "freq_Hz": r.freq_Hz}
        note = f"Pr(d0) = {p0:.2f} dBm is Friis ({friis:.2f} dBm at L = 1) minus {gap:.2f} dB -> L"
    else:
        how = {"L": 1.0, "freq_Hz": r.freq_Hz * 10 ** (gap / 20)}
        note = f"Pr(d0) = {p0:.2f} dBm is {-gap:.2f} dB above Friis at L = 1 -> an equivalent carrier frequency"

    def ci(name: str) -> str:
        v = fit[name]
        if v.get("fixed"):
            return "fixed"
        return f"{int(fit['confidence'] * 100)} % CI [{v['ci'][0]:.4g}, {v['ci'][1]:.4g}]"

    lines = [
        f"# teleop fit {fit['file']}: {fit['kind']} data, {fit['points']} rows; {fit['method']}",
        f"# n = {n:.4g} ({ci('n')}), sigma = {sigma:.4g} dB ({ci('sigma_dB')}), "
        f"Pr(d0) = {p0:.4g} dBm ({ci('pr0_dBm')})",
        f"# {note}; pt_mW, gains as in the base radio",
        "channel:",
        "  radio:",
        f"    n: {n:.6g}",
        f"    sigma_dB: {sigma:.6g}",
        f"    d0_m: {fit['d0_m']:g}",
        f"    pt_mW: {r.pt_mW:g}",
        f"    gt_dBi: {r.gt_dBi:g}",
        f"    gr_dBi: {r.gr_dBi:g}",
        f"    freq_Hz: {how['freq_Hz']:.6g}",
        f"    L: {how['L']:.6g}",
    ]
    if fit["kind"] == "loss":
        lines.append(f"    pmin_dBm: {fit['pmin_dBm']:g}")
        lines.append(f"    cs_dBm: {min(fit['pmin_dBm'], r.cs_dBm):g}")
    return "\n".join(lines) + "\n"


HELD = {"pr0_dBm": ("Pr(d0)", "dBm"), "sigma_dB": ("sigma", "dB"), "n": ("n", "")}


def plot_fit(path: Path, m: Measurements, fit: dict[str, Any], width: str | float = "column") -> list[Path]:
    """Write `fit_figure` to ``path``, in the format of its suffix (.png at 300 dpi, .pdf, .svg)."""
    from analysis import style

    return style.save(fit_figure(m, fit, width), path)


def fit_figure(m: Measurements, fit: dict[str, Any], width: str | float = "column"):
    """The data and the fitted Eq. 4 / Eq. 5 against log distance, with a confidence band for the
    fitted mean; the estimates (and the parameter held fixed, if any) in the title."""
    from analysis import style

    w = style.width_in(width)
    fig, ax = style.subplots(width=w, height_in=w * (0.95 if w < 5 else 0.58))
    dd = np.geomspace(m.d_m.min(), m.d_m.max(), 200)
    if fit["kind"] == "power":
        _power_panel(ax, m, fit, dd)
    else:
        _loss_panel(ax, m, fit, dd)
    ax.set_xscale("log")
    _distance_ticks(ax, float(m.d_m.min()), float(m.d_m.max()))
    ax.set_xlabel("distance d (m)")
    ax.grid(alpha=0.3, which="both")
    style.legend_above(ax)
    fig.suptitle(_fit_title(m, fit, w), x=0.01, ha="left")
    return fig


def _distance_ticks(ax: Any, lo: float, hi: float) -> None:
    """Plain-number ticks on the log distance axis, at 1-2-3-5 (or 1-2-5, or powers of ten on a wide
    span) times a power of ten: one set of labels in one font, never crowded."""
    from matplotlib.ticker import NullFormatter

    span = math.log10(hi / lo)
    mants = (1, 2, 3, 5) if span < 1.2 else (1, 2, 5) if span < 2.5 else (1,)
    ticks = [mt * 10.0 ** e for e in range(math.floor(math.log10(lo)) - 1, math.ceil(math.log10(hi)) + 1)
             for mt in mants if lo / 1.05 <= mt * 10.0 ** e <= hi * 1.05]
    ax.set_xticks(ticks, labels=[f"{t:g}" for t in ticks])
    ax.xaxis.set_minor_formatter(NullFormatter())


def mean_band(fit: dict[str, Any], d_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The fitted mean at ``d_m`` and its pointwise confidence interval (mean, low, high).

    power (dBm): mean = Pr(d0) - 10 n x, x = log10(d/d0), +- t sqrt(g' C g) with g = (1, -10 x) and C
    the OLS covariance of (Pr(d0), n). loss (fraction): Phi(eta), eta = a + b x, with the Wald
    interval of eta (g = (1, x), C the inverse information) mapped through Phi, so it stays in [0, 1].
    """
    x = np.log10(np.asarray(d_m, dtype=float) / fit["d0_m"])
    if fit["kind"] == "power":
        g = np.column_stack([np.ones_like(x), -10.0 * x])
        half = fit["ols"]["t"] * np.sqrt(np.einsum("ij,jk,ik->i", g, np.asarray(fit["ols"]["cov"]), g))
        mean = fit["pr0_dBm"]["estimate"] - 10 * fit["n"]["estimate"] * x
        return mean, mean - half, mean + half
    z = float(stats.norm.ppf(0.5 + fit["confidence"] / 2.0))
    g = np.column_stack([np.ones_like(x), x])
    se = np.sqrt(np.einsum("ij,jk,ik->i", g, np.asarray(fit["probit"]["cov"]), g))
    eta = fit["probit"]["a"] + fit["probit"]["b"] * x
    return stats.norm.cdf(eta), stats.norm.cdf(eta - z * se), stats.norm.cdf(eta + z * se)


def _power_panel(ax: Any, m: Measurements, fit: dict[str, Any], dd: np.ndarray) -> None:
    assert m.rx_dBm is not None
    conf = f"{fit['confidence'] * 100:g} %"
    sig = fit["sigma_dB"]["estimate"]
    mean, lo, hi = mean_band(fit, dd)
    ax.fill_between(dd, mean - sig, mean + sig, color="0.85", lw=0, label=f"± sigma = {sig:.2f} dB (spread)")
    ax.fill_between(dd, lo, hi, color="C3", alpha=0.35, lw=0, label=f"{conf} CI of the mean")
    ax.plot(dd, mean, "k-", label="fitted mean (Eq. 4)")
    ax.plot(m.d_m, m.rx_dBm, ".", color="C0", ms=3, alpha=0.7, label=f"{m.d_m.size} readings")
    ax.set_ylabel("received power (dBm)")


def _loss_panel(ax: Any, m: Measurements, fit: dict[str, Any], dd: np.ndarray) -> None:
    assert m.sent is not None and m.lost is not None
    conf = f"{fit['confidence'] * 100:g} %"
    z = float(stats.norm.ppf(0.5 + fit["confidence"] / 2.0))
    r = m.lost / m.sent
    err = z * np.sqrt(np.maximum(r * (1 - r), 0.25 / m.sent) / m.sent)  # never 0: 0 of 500 is not certainty
    mean, lo, hi = mean_band(fit, dd)
    ax.fill_between(dd, lo * 100, hi * 100, color="C3", alpha=0.35, lw=0, label=f"{conf} CI of the mean")
    ax.plot(dd, mean * 100, "k-", label="fitted mean (Eq. 5, probit)")
    ax.vlines(m.d_m, (r - err) * 100, (r + err) * 100, color="C0", lw=0.8, label=f"{conf} binomial CI")
    ax.plot(m.d_m, r * 100, "o", color="C0", ms=3, label=f"measured ({m.d_m.size} distances)")
    ax.set_ylabel("packet loss (%)")
    ax.set_ylim(-3, 103)


def _fit_title(m: Measurements, fit: dict[str, Any], w: float) -> str:
    """File, data and the estimates with their intervals; a held parameter is named as held."""
    import textwrap

    nb = "\u00a0"
    conf = f"{fit['confidence'] * 100:g}{nb}%"
    parts = []
    for key, (name, unit) in HELD.items():
        v = fit[key]
        u = f"{nb}{unit}" if unit else ""
        if v.get("fixed"):
            parts.append(f"{name}{nb}held{nb}at{nb}{v['estimate']:.4g}{u} (not{nb}fitted)")
        else:
            parts.append(f"{name}{nb}={nb}{v['estimate']:.4g}{u} [{v['ci'][0]:.4g},{nb}{v['ci'][1]:.4g}]")
    data = (f"{fit['points']}{nb}readings" if fit["kind"] == "power"
            else f"{fit['points']}{nb}distances, {fit['packets']}{nb}packets, Pmin{nb}={nb}{fit['pmin_dBm']:g}{nb}dBm")
    text = f"teleop fit {Path(m.path).name} ({fit['kind']}; {data}), {conf} CIs: {'; '.join(parts)}"
    return "\n".join(textwrap.wrap(text, int(w * 15)))


# --- synthetic data (tests, examples) -------------------------------------------------------------

def synthetic_power(rng: np.random.Generator, d_m: np.ndarray, pr0_dBm: float, n: float, sigma_dB: float,
                    d0_m: float = 1.0) -> np.ndarray:
    return pr0_dBm - 10 * n * np.log10(d_m / d0_m) + sigma_dB * rng.standard_normal(d_m.size)


def synthetic_loss(rng: np.random.Generator, d_m: np.ndarray, packets: int, pr0_dBm: float, n: float,
                   sigma_dB: float, pmin_dBm: float, d0_m: float = 1.0) -> np.ndarray:
    p = stats.norm.cdf((pmin_dBm - pr0_dBm + 10 * n * np.log10(d_m / d0_m)) / sigma_dB)
    return rng.binomial(packets, p)
