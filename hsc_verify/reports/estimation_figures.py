"""Figures of the estimation report (:mod:`hsc_verify.reports.estimation`), PNG via Agg.

Each function draws one figure from the report's results into ``out`` and
returns the file name (relative to ``out``) for the Markdown.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..estimate.state import AUG_STATES
from .plots import save_figure

__all__ = ["fig_belief", "fig_consistency", "fig_traces"]

#: The states drawn against the truth: (index in z, label, unit, scale to the unit).
TRACE_STATES: tuple[tuple[int, str, str, float], ...] = (
    (AUG_STATES.index("theta_SW"), "θ_SW (wheel)", "mrad", 1e3),
    (AUG_STATES.index("theta_S"), "θ_S (shaft)", "mrad", 1e3),
    (AUG_STATES.index("y"), "y (lateral position)", "m", 1.0),
    (AUG_STATES.index("theta_H"), "θ_H (human intent, not measured)", "mrad", 1e3),
)
_COLOURS = {"neutral": "tab:blue", "assistive": "tab:green", "active_safety": "tab:red"}


def _plt() -> Any:
    """matplotlib.pyplot on the non-interactive Agg backend (imported on first use)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def fig_traces(out: Path, traces: dict[str, dict[str, Any]]) -> str:
    """Per mode (columns) and key state (row pairs): estimate vs truth, and its error ±2σ.

    ``traces[mode]`` holds ``t`` (N,), ``truth`` and ``est`` (N, 9), ``sigma`` (N, 9).
    """
    plt = _plt()
    modes = list(traces)
    nr = 2 * len(TRACE_STATES)
    fig, axs = plt.subplots(nr, len(modes), figsize=(5.2 * len(modes), 1.55 * nr + 0.6),
                            sharex=True, squeeze=False, constrained_layout=True,
                            gridspec_kw={"height_ratios": [1.25, 1.0] * len(TRACE_STATES)})
    for j, mode in enumerate(modes):
        tr = traces[mode]
        t = np.asarray(tr["t"])
        Z, E, S = (np.asarray(tr[k]) for k in ("truth", "est", "sigma"))
        c = _COLOURS.get(mode, "tab:blue")
        for i, (iz, label, unit, sc) in enumerate(TRACE_STATES):
            ax, ae = axs[2 * i, j], axs[2 * i + 1, j]
            ax.plot(t, sc * E[:, iz], color=c, lw=1.0, label="estimate")
            ax.plot(t, sc * Z[:, iz], color="k", lw=0.9, ls="--", label="truth", zorder=3)
            ax.fill_between(t, sc * (E[:, iz] - 2 * S[:, iz]), sc * (E[:, iz] + 2 * S[:, iz]),
                            color=c, alpha=0.25, lw=0, label="±2σ")
            err = sc * (E[:, iz] - Z[:, iz])
            inside = float(np.mean(np.abs(E[:, iz] - Z[:, iz]) <= 2 * S[:, iz]))
            ae.fill_between(t, -2 * sc * S[:, iz], 2 * sc * S[:, iz], color=c, alpha=0.25, lw=0)
            ae.plot(t, err, color=c, lw=0.6)
            ae.axhline(0.0, color="k", lw=0.5)
            lim = 4 * sc * float(np.median(S[len(t) // 10:, iz]))
            ae.set_ylim(-max(lim, np.abs(err).max() * 1.05 if lim == 0 else lim),
                        max(lim, np.abs(err).max() * 1.05 if lim == 0 else lim))
            ae.text(0.99, 0.92, f"within ±2σ {100 * inside:.0f} % of the time",
                    transform=ae.transAxes, ha="right", va="top", fontsize=7)
            ax.set_ylabel(f"{label.split(' ')[0]} [{unit}]", fontsize=8)
            ae.set_ylabel(f"error [{unit}]", fontsize=8)
            ax.set_title(f"{mode.upper()}\n{label}" if i == 0 else label, fontsize=9)
            for a in (ax, ae):
                a.tick_params(labelsize=7)
                a.grid(alpha=0.3)
            if i == 0 and j == 0:
                ax.legend(fontsize=7, loc="upper left", ncol=3)
        axs[-1, j].set_xlabel("t [s]")
    name = "estimation_traces.png"
    save_figure(fig, out / name)
    return name


def fig_belief(out: Path, beliefs: dict[str, dict[str, Any]], clip: float = 20.0,
               zoom: float = 0.06) -> str:
    """Per mode: the log posterior over w_HR (y) per decision (x), with truth and w_AR.

    Top row: all of [0, 1]; bottom row: truth ± ``zoom``, where the grid's cells
    show. Column i spans the window after decision i (the belief in force while
    the automation plays the w_AR decided from it); the first column, before any
    decision, is the uniform prior. ``beliefs[mode]`` holds ``h`` (n,),
    ``log_posterior`` (D, n), ``t_decision`` (D,), ``lo``/``hi`` (D,),
    ``t_update``/``w_AR`` (M,), ``t_end`` and ``w_hr``.
    """
    plt = _plt()
    modes = list(beliefs)
    fig, axs = plt.subplots(2, len(modes), figsize=(5.0 * len(modes), 7.4), squeeze=False,
                            constrained_layout=True, gridspec_kw={"height_ratios": [1.3, 1]})
    im = None
    for j, mode in enumerate(modes):
        b = beliefs[mode]
        h = np.asarray(b["h"])
        L = np.asarray(b["log_posterior"], dtype=float)
        with np.errstate(invalid="ignore"):
            rel = L - np.max(L, axis=1, keepdims=True)
        rel = np.clip(np.nan_to_num(rel, nan=-clip, neginf=-clip), -clip, 0.0)
        rel = np.vstack([np.zeros((1, h.size)), rel])  # the prior before the first decision
        td = np.asarray(b["t_decision"], dtype=float)
        t_end = float(b["t_end"])
        edges_t = np.concatenate([[0.0], td, [max(t_end, td[-1])]])
        dh = h[1] - h[0]
        edges_h = np.concatenate([h - dh / 2, [h[-1] + dh / 2]])
        tt = np.concatenate([[0.0], td])
        lo = np.concatenate([[0.0], b["lo"]])
        hi = np.concatenate([[1.0], b["hi"]])
        for i, (ylo, yhi) in enumerate(((-dh / 2, 1 + dh / 2),
                                        (b["w_hr"] - zoom, b["w_hr"] + zoom))):
            ax = axs[i, j]
            im = ax.pcolormesh(edges_t, edges_h, rel.T, cmap="magma", vmin=-clip, vmax=0.0,
                               shading="flat")
            ax.step(tt, lo, where="post", color="w", lw=0.8, alpha=0.9, label="95 % interval")
            ax.step(tt, hi, where="post", color="w", lw=0.8, alpha=0.9)
            ax.step(np.asarray(b["t_update"]), np.asarray(b["w_AR"]), where="post",
                    color="tab:orange", lw=1.8, label="w_AR (automation)")
            ax.axhline(b["w_hr"], color="deepskyblue", ls=(0, (4, 3)), lw=1.3, zorder=4,
                       label=f"true w_HR = {b['w_hr']:g}")
            ax.set_ylim(max(ylo, -dh / 2), min(yhi, 1 + dh / 2))
            ax.set_xlim(0.0, float(edges_t[-1]))
            ax.set_ylabel("w_HR hypothesis" + (" (zoom)" if i else ""))
            if i == 0:
                ax.set_title(f"{mode}: belief over w_HR", fontsize=10)
                ax.legend(fontsize=7, loc="upper right", framealpha=0.75)
            else:
                ax.set_xlabel("t [s] (a column per decision; the first is the prior)")
    if im is not None:
        cb = fig.colorbar(im, ax=axs.ravel().tolist(), shrink=0.8)
        cb.set_label("log p(h) − max log p [nats] (per decision)")
    name = "estimation_belief.png"
    save_figure(fig, out / name)
    return name


def fig_consistency(out: Path, summary: dict[str, dict[str, Any]]) -> str:
    """Per mode: per-seed time-averaged NEES and NIS, their mean and its 95 % band."""
    plt = _plt()
    modes = list(summary)
    fig, axs = plt.subplots(2, len(modes), figsize=(4.6 * len(modes), 6.0), squeeze=False,
                            constrained_layout=True)
    for j, mode in enumerate(modes):
        sm = summary[mode]
        for i, (key, per) in enumerate((("nees", "per_seed_nees"), ("nis", "per_seed_nis"))):
            ax = axs[i, j]
            v = np.asarray(sm[per])
            tst = sm[key]
            seeds = np.arange(v.size)
            c = _COLOURS.get(mode, "tab:blue")
            ax.axhspan(tst["lower"], tst["upper"], color="tab:green", alpha=0.2,
                       label=f"95 % band [{tst['lower']:.2f}, {tst['upper']:.2f}]")
            ax.axhline(tst["dof"], color="k", ls=":", lw=1.0, label=f"dof {tst['dof']}")
            ax.plot(seeds, v, "o", ms=3.5, color=c, label="per seed")
            ok = "inside" if tst["inside"] else "OUTSIDE"
            ax.axhline(tst["average"], color=c, lw=1.6,
                       label=f"mean {tst['average']:.3f} ({ok})")
            lo = min(float(v.min()), tst["lower"]) * 0.9
            hi = max(float(v.max()), tst["upper"], tst["dof"])
            ax.set_ylim(lo, lo + (hi - lo) * 1.45)  # room for the legend above the data
            ax.set(xlabel="seed", ylabel=f"time-averaged {key.upper()}")
            ax.set_title(f"{mode}: {key.upper()} ({tst['dof']} dof)", fontsize=10)
            ax.legend(fontsize=7, loc="upper center", ncol=2, framealpha=0.8)
            ax.grid(alpha=0.3)
    name = "estimation_consistency.png"
    save_figure(fig, out / name)
    return name
