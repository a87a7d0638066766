"""Figures of one run (like the paper's Figs. 9, 13 and 14) and of several runs side by side.

`plot_run`: positions x_m, x_s and their error; forces F_m/H, F_s and their error (F_m/H lies on
F_s when tracking is good, so the error gets a panel of its own); the loss per direction in 100 ms
windows; the channel's state where it varies (received power per window against Eq. 4's mean and
Pmin; the distance when it is scheduled); the indices and the verdict in the title. `plot_compare`
overlays the errors and losses of several runs. Style, sizes and file formats: analysis/style.py.
"""

from __future__ import annotations

import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from analysis import style
from analysis.runs import INDEX_LABELS, RunTrace
from testbed.summary import host_limited, verdict_text

NB = "\u00a0"  # a no-break space: the title wraps between settings, never inside "60 mW"
DIRECTION_LABELS = {"m2s": "master→slave", "s2m": "slave→master"}


def _pyplot():
    """matplotlib.pyplot with the project's figure style (kept for the modules that import it)."""
    return style.pyplot()


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)


def channel_line(rt: RunTrace) -> str:
    """``phy: n = 2.3, Pt = 60 mW, d = 120 m`` (a scheduled distance as ``40→120 m``)."""
    ch = (rt.scenario or {}).get("channel") or {}
    model = ch.get("model") or rt.summary.get("channel", "?")
    radio = rt.radio()
    if radio is None:
        extra = ""
        if model == "bernoulli":
            extra = f", loss {ch.get('loss', 0):g}"
        elif ch.get("delay_s"):
            extra = f", delay {ch['delay_s'] * 1e3:g} ms"
        return f"{model}{extra}"
    d = f"{radio['d_m']:g}{NB}m"
    if rt.distance_m is not None:
        d = f"{rt.distance_m[0]:.3g}→{rt.distance_m[-1]:.3g}{NB}m"
    return f"{model}: n{NB}={NB}{radio['n']:g}, Pt{NB}={NB}{radio['pt_mW']:.3g}{NB}mW, d{NB}={NB}{d}"


def title_lines(rt: RunTrace, width_in: float) -> str:
    s = rt.summary
    verdict = verdict_text(s)
    limited = host_limited(s)
    binds = [*((s.get("binding") or {}).get("upper") or []), *((s.get("binding") or {}).get("lower") or [])]
    if binds and not limited:  # a host-limited run's bindings are the wall clock's, not the verdict's
        verdict += f" (binds: {', '.join(dict.fromkeys(binds))})"
    head = (f"{rt.name}, {'teleop run' if rt.kind == 'run' else 'teleop sim'}, seed {s.get('seed', '?')}, "
            f"{s.get('duration_s', 0):g} s; {channel_line(rt)}; {verdict}")
    idx = s.get("indices") or {}
    line2 = ("wall clock: " if limited else "") + "   ".join(f"{INDEX_LABELS[k]}{NB}{_fmt(idx.get(k))}"
                                                          for k in INDEX_LABELS)
    chars = int(width_in * 15)  # ~15 characters per inch at 8 pt
    return "\n".join([*textwrap.wrap(head, chars), *textwrap.wrap(line2, chars, break_on_hyphens=False)])


def _steps(t0: np.ndarray, y: np.ndarray, window_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Window starts and values -> step coordinates that also draw the last window to its end."""
    if len(t0) == 0:
        return t0, y
    return np.append(t0, t0[-1] + window_s), np.append(y, y[-1])


def plot_run(rt: RunTrace, out: str | Path | None = None, width: str | float = "page",
             formats: Sequence[str] | None = None):
    """Draw one run; write it to ``out`` (format by suffix) if given. Returns the Figure (open)."""
    w = style.width_in(width)
    has_power = rt.power_dBm is not None or (rt.eq5_dBm is not None and np.ptp(rt.eq5_dBm) > 1e-9)
    has_dist = rt.distance_m is not None
    ratios = [2.4, 1.3, 2.4, 1.3, 1.4] + ([1.4] if has_power else []) + ([1.1] if has_dist else [])
    # panel heights in inches plus room for each panel's legend row and the title
    height = (0.45 if w < 5 else 0.5) * sum(ratios) + (0.25 if w < 5 else 0.2) * len(ratios) + 0.6
    fig, axes = style.subplots(len(ratios), 1, width=w, height_in=height, sharex=True,
                               gridspec_kw={"height_ratios": ratios})
    ax_x, ax_ex, ax_f, ax_ef, ax_l = axes[:5]
    t = rt.t_s
    ax_x.plot(t, rt.xm_m * 1e3, "-", color="C0", label="$x_m$ (master, slave frame)")
    ax_x.plot(t, rt.xs_m * 1e3, "--", color="C3", label="$x_s$ (slave)")
    ax_x.set_ylabel("position (mm)")
    ax_ex.plot(t, rt.x_err_m * 1e3, "-", color="0.25", lw=0.7, label="$x_m - x_s$")
    ax_ex.set_ylabel("error (mm)")
    ax_f.plot(t, rt.fm_N / rt.H, "-", color="C0", label=f"$F_m/H$ (master, H = {rt.H:g})")
    ax_f.plot(t, rt.fs_N, "--", color="C3", label="$F_s$ (environment)")
    ax_f.set_ylabel("force (N)")
    ax_ef.plot(t, rt.f_err_N, "-", color="0.25", lw=0.7, label="$F_m/H - F_s$")
    ax_ef.set_ylabel("error (N)")
    for d, y in rt.loss.items():
        ax_l.step(*_steps(rt.loss_t_s, y * 100, rt.window_s), where="post", color=style.DIRECTION_COLORS[d], lw=0.8,
                  label=f"{DIRECTION_LABELS[d]}")
    ax_l.set_ylabel(f"loss (%)\nper {rt.window_s * 1e3:g} ms")
    ax_l.set_ylim(-3, 103)
    i = 5
    if has_power:
        ax_p = axes[i]
        i += 1
        if rt.power_dBm is not None and rt.power_t_s is not None:
            ax_p.step(*_steps(rt.power_t_s, rt.power_dBm, rt.window_s), where="post", color="C2", lw=0.8,
                      label=f"received (mean per {rt.window_s * 1e3:g} ms)")
        if rt.eq5_dBm is not None:
            ax_p.plot(rt.eq5_t_s, rt.eq5_dBm, "-", color="k", lw=1.0, label="Eq. 4 mean")
        if rt.pmin_dBm is not None:
            ax_p.axhline(rt.pmin_dBm, color="C3", ls=":", lw=1.0, label=f"Pmin = {rt.pmin_dBm:g} dBm")
        ax_p.set_ylabel("power (dBm)")
    if has_dist:
        ax_d = axes[i]
        ax_d.plot(rt.eq5_t_s, rt.distance_m, "-", color="C4", label="distance (scheduled)")
        ax_d.set_ylabel("d (m)")
    axes[-1].set_xlabel("time (s)")
    axes[-1].set_xlim(float(t[0]), max(float(t[-1]), float(rt.summary.get("duration_s") or 0.0)))
    for ax in axes:
        style.legend_above(ax)
    fig.align_ylabels(axes)
    fig.suptitle(title_lines(rt, w), x=0.01, ha="left")
    if out is not None:
        style.save(fig, out, formats, close=False)
    return fig


def plot_compare(runs: Sequence[RunTrace], out: str | Path | None = None, width: str | float = "page",
                 formats: Sequence[str] | None = None):
    """Position error, force error and loss per direction of several runs, overlaid (one colour per run)."""
    w = style.width_in(width)
    fig, axes = style.subplots(4, 1, width=w, height_in=w * (1.1 if w < 5 else 0.8) + 0.3 * len(runs), sharex=True,
                               gridspec_kw={"height_ratios": [2, 2, 1.4, 1.4]})
    ax_ex, ax_ef, ax_l1, ax_l2 = axes
    for k, rt in enumerate(runs):
        c = f"C{k % 10}"
        lab = f"{k + 1}: {rt.label}, {verdict_text(rt.summary, short=True)}"
        ax_ex.plot(rt.t_s, rt.x_err_m * 1e3, color=c, lw=0.6, alpha=0.8, label=lab)
        ax_ef.plot(rt.t_s, rt.f_err_N, color=c, lw=0.6, alpha=0.8, label=lab)
        for ax, d in ((ax_l1, "m2s"), (ax_l2, "s2m")):
            if d in rt.loss:
                ax.step(*_steps(rt.loss_t_s, rt.loss[d] * 100, rt.window_s), where="post", color=c, lw=0.8, label=lab)
    ax_ex.set_ylabel("$x_m - x_s$ (mm)")
    ax_ef.set_ylabel("$F_m/H - F_s$ (N)")
    ax_l1.set_ylabel(f"loss m→s (%)\nper {runs[0].window_s * 1e3:g} ms")
    ax_l2.set_ylabel(f"loss s→m (%)\nper {runs[0].window_s * 1e3:g} ms")
    for ax in (ax_l1, ax_l2):
        ax.set_ylim(-3, 103)
    axes[-1].set_xlabel("time (s)")
    fig.align_ylabels(axes)
    handles, labels = style.unique_handles([ax_ex])
    fig.legend(handles, labels, loc="outside upper left", ncols=1)
    if out is not None:
        style.save(fig, out, formats, close=False)
    return fig
