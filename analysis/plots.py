"""Figures of one trial, like the paper's Figs. 9, 13 and 14 (positions; forces with F_m/H)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")  # files only, no display needed
    import matplotlib.pyplot as plt

    return plt


def plot_trial(path: Path, trace: dict[str, np.ndarray], H: float, title: str) -> None:
    plt = _pyplot()
    t = trace["t_s"]
    fig, (ax_x, ax_f, ax_l) = plt.subplots(3, 1, figsize=(9, 7.5), sharex=True,
                                           gridspec_kw={"height_ratios": [3, 3, 1]})
    ax_x.plot(t, trace["xm_m"] * 1e3, "-", lw=1.2, label="$x_m$ (master, slave frame)")
    ax_x.plot(t, trace["xs_m"] * 1e3, "--", lw=1.2, label="$x_s$ (slave)")
    ax_x.set_ylabel("position (mm)")
    ax_x.legend(loc="upper right")
    ax_x.set_title(title)
    ax_f.plot(t, trace["fm_N"] / H, "--", lw=1.2, label=f"$F_m/H$ (H = {H:g})")
    ax_f.plot(t, trace["fs_N"], "-", lw=1.2, label="$F_s$ (environment)")
    ax_f.set_ylabel("force (N)")
    ax_f.legend(loc="upper right")
    # Running loss per direction over 100 ms, from the per-tick arrival counts.
    for col, lab in (("m2s_rx", "master→slave"), ("s2m_rx", "slave→master")):
        if col in trace:
            rx = np.clip(trace[col], 0, 1)
            n = max(1, int(round(0.1 / np.median(np.diff(t))))) if len(t) > 1 else 1
            loss = 1.0 - np.convolve(rx, np.ones(n) / n, mode="same")
            ax_l.plot(t, loss * 100, lw=1, label=lab)
    ax_l.set_ylabel("loss (%)\n100 ms")
    ax_l.set_xlabel("time (s)")
    ax_l.set_ylim(-5, 105)
    ax_l.legend(loc="upper right", fontsize="small")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
