"""Figures of the passivity report (:mod:`hsc_verify.reports.passivity`), PNG via Agg.

Each function draws one figure from the analysis results into ``out`` and
returns the file name (relative to ``out``) for the report's Markdown.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..util.atomic import atomic_savefig

if TYPE_CHECKING:
    from ..analysis.passivity import PassivityResult

__all__ = ["fig_energy", "fig_ratio", "fig_sweeps"]


def _plt() -> Any:
    """matplotlib.pyplot on the non-interactive Agg backend (imported on first use)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def fig_sweeps(out: Path, results: dict[tuple[str, str, str], PassivityResult]) -> str:
    """Re G(jω) of every port (rows: hand, motor; columns: road torque), witnesses marked."""
    plt = _plt()
    fig, axs = plt.subplots(2, 2, figsize=(13, 8.5), constrained_layout=True)
    colors = {"assistive": "tab:blue", "neutral": "tab:green", "active_safety": "tab:red",
              "-": "k"}
    for j, rt in enumerate(("none", "trail")):
        for i, port in enumerate(("hand", "motor")):
            ax = axs[i, j]
            for (p, m, r), res in results.items():
                if p != port and not (port == "motor" and p == "motor_added"):
                    continue
                if r != rt:
                    continue
                sw = res.sweep
                ls = "--" if p == "motor_added" else "-"
                lab = f"{p} / {m}: {res.verdict}, ν* = {res.index:.3g}"
                msk = sw.w > 0
                ax.semilogx(sw.w[msk], sw.h[msk], ls, color=colors[m], lw=1.2, label=lab)
                if res.witness is not None:
                    ax.plot(res.witness[0], res.witness[1], "kv", ms=8)
                    ax.annotate(f"witness ω = {res.witness[0]:.3g} rad/s\n"
                                f"Re G = {res.witness[1]:.3g}", res.witness,
                                textcoords="offset points", xytext=(10, -25), fontsize=8)
            ax.axhline(0, color="k", lw=0.7)
            ax.set_yscale("symlog", linthresh=1e-3)
            ax.set_xlabel("ω [rad/s]")
            ax.set_ylabel("Re G(jω) [rad/s per N·m] (symlog)")
            ax.set_title(f"{port} port{' (+ motor_added, dashed)' if port == 'motor' else ''}, "
                         f"road torque {rt}", fontsize=10)
            ax.legend(fontsize=7, loc="upper right")
    atomic_savefig(fig, out / "passivity_sweeps.png", dpi=110)
    plt.close(fig)
    return "passivity_sweeps.png"


def fig_ratio(out: Path, data: dict[str, Any]) -> str:
    """The hand port's index (sweep and LMI) against the impedance ratio, ρ_z,crit marked."""
    plt = _plt()
    fig, ax = plt.subplots(1, 1, figsize=(8, 4.8), constrained_layout=True)
    r = data["ratios"]
    for rt, c in (("none", "tab:blue"), ("trail", "tab:red")):
        ax.semilogx(r, data[f"sweep_{rt}"], "-", color=c, lw=1.5,
                    label=f"road torque {rt}: sweep inf Re G")
        ax.semilogx(r, data[f"lmi_{rt}"], "o", color=c, mfc="none", ms=5,
                    label=f"road torque {rt}: LMI index ν*")
    rc = data.get("rho_crit")
    if rc is not None:
        ax.axvline(rc, color="tab:red", ls=":", lw=1)
        ax.annotate(f"ρ_z,crit ≈ {rc:.3g}", (rc, min(data["sweep_trail"]) / 2),
                    textcoords="offset points", xytext=(6, 0), fontsize=9, color="tab:red")
    for rr in (0.1, 1.0, 10.0):
        ax.axvline(rr, color="0.7", ls="--", lw=0.7)
    ax.axhline(0, color="k", lw=0.7)
    ax.set_xlabel("impedance ratio ρ_z = k_A/k_H (automation impedance at the hand port)")
    ax.set_ylabel("IFP index ν [rad/s per N·m]")
    ax.set_title("hand port: input-feedforward passivity index vs ρ_z (ν = 0: passive)")
    ax.legend(fontsize=8)
    atomic_savefig(fig, out / "passivity_vs_ratio.png", dpi=110)
    plt.close(fig)
    return "passivity_vs_ratio.png"


def fig_energy(out: Path, runs: list[dict[str, Any]]) -> str:
    """Supplied energy W(t) (and the stored E(t) where known) of each energy run."""
    plt = _plt()
    import textwrap

    ncol = 2
    nrow = math.ceil(len(runs) / ncol)
    fig, axs = plt.subplots(nrow, ncol, figsize=(12, 4.2 * nrow), constrained_layout=True)
    axs = np.atleast_1d(axs).ravel()
    for ax in axs[len(runs):]:
        ax.set_visible(False)
    for ax, r in zip(axs, runs, strict=False):
        ax.plot(r["t"], r["W"] * 1e3, color="k", lw=1.3, label="supplied W(t) = ∫τ ω_SW dt")
        if "E" in r:
            ax.plot(r["t"], r["E"] * 1e3, color="tab:green", lw=1.0, ls="--",
                    label="stored E(t) (saturated-spring storage)")
        ax.axhline(0, color="0.5", lw=0.7)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("energy [mJ]")
        ax.set_title("\n".join(textwrap.wrap(r["title"], 70)), fontsize=9)
        ax.legend(fontsize=7, loc="best")
    atomic_savefig(fig, out / "passivity_energy.png", dpi=110)
    plt.close(fig)
    return "passivity_energy.png"
