"""Figures of the stability report (:mod:`hsc_verify.reports.stability`), PNG via Agg.

Each function draws one figure from the analysis results into ``out`` and
returns the file name (relative to ``out``) for the report's Markdown.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ..analysis.stability import DecayRun
from ..analysis.verdicts import StabilityVerdict
from ..params import MODES
from ..util.atomic import atomic_savefig

__all__ = ["envelope", "fig_decay", "fig_poles", "fig_speed_ratio", "fig_weight_maps"]


def _plt() -> Any:
    """matplotlib.pyplot on the non-interactive Agg backend (imported on first use)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def fig_weight_maps(out: Path, grids: dict[str, Any]) -> str:
    """ρ over the convention grid (top) and the effort weights (bottom), per mode.

    ``grids`` holds ``w``, ``w_theta`` and per mode the maps ``conv[m]``, ``effort[m]``.
    """
    plt = _plt()
    fig, axs = plt.subplots(2, 3, figsize=(13, 8), constrained_layout=True)
    w = grids["w"]
    th = grids["w_theta"]
    allv = np.concatenate([np.ravel(grids["conv"][m]) for m in MODES]
                          + [np.ravel(grids["effort"][m]) for m in MODES])
    vmin, vmax = float(np.min(allv)), float(np.max(allv))
    for j, m in enumerate(MODES):
        R = grids["conv"][m]
        ax = axs[0, j]
        im = ax.pcolormesh(w, w, R.T, shading="nearest", vmin=vmin, vmax=vmax, cmap="viridis")
        spread = float(np.max(R) - np.min(R))
        ax.set_title(f"{m}: ρ(A_cl) = {np.mean(R):.5f}\n(spread over grid {spread:.1e})",
                     fontsize=10)
        ax.set_xlabel("w_HR (human weight on right path)")
        ax.set_ylabel("w_AR (automation weight on right path)")
        R2 = grids["effort"][m]
        ax = axs[1, j]
        ax.pcolormesh(th, th, R2.T, shading="gouraud", vmin=vmin, vmax=vmax, cmap="viridis")
        cs = ax.contour(th, th, R2.T, levels=[0.96, 0.97, 0.98, 0.99, 0.995, 0.999],
                        colors="w", linewidths=0.8)
        ax.clabel(cs, fontsize=7, fmt="%.3f")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(f"{m}: vs effort weights w_Hθ, w_Aθ", fontsize=10)
        ax.set_xlabel("w_Hθ (human effort weight)")
        ax.set_ylabel("w_Aθ (automation effort weight)")
    fig.colorbar(im, ax=axs, shrink=0.8, label="spectral radius ρ(A_cl) per update (dt = 0.02 s)")
    fig.suptitle("Unbounded Nash closed loop: spectral radius over the weights "
                 "(top: convention grid, flat; bottom: effort weights)")
    atomic_savefig(fig, out / "stability_weight_maps.png", dpi=110)
    plt.close(fig)
    return "stability_weight_maps.png"


def fig_speed_ratio(out: Path, sw: dict[str, Any]) -> str:
    """ρ over speed × impedance ratio for both road torques, and cuts at fixed speed.

    ``sw`` holds the axes ``v`` (m/s), ``ratio`` and the maps ``none``, ``trail``.
    """
    plt = _plt()
    fig, axs = plt.subplots(1, 3, figsize=(15, 4.6), constrained_layout=True)
    v, r = sw["v"], sw["ratio"]
    vmin = min(float(np.min(sw[k])) for k in ("none", "trail"))
    vmax = max(float(np.max(sw[k])) for k in ("none", "trail"))
    for ax, rt in zip(axs[:2], ("none", "trail"), strict=True):
        im = ax.pcolormesh(r, v, sw[rt], shading="nearest", vmin=vmin, vmax=vmax, cmap="viridis")
        cs = ax.contour(r, v, sw[rt], levels=[0.96, 0.97, 0.98, 0.99, 0.995], colors="w",
                        linewidths=0.8)
        ax.clabel(cs, fontsize=7, fmt="%.3f")
        ax.set_xscale("log")
        ax.set_xlabel("impedance ratio ρ_z = k_A/k_H")
        ax.set_ylabel("speed v_x [m/s]")
        ax.set_title(f"road torque = {rt}: max ρ(A_cl) = {np.max(sw[rt]):.4f}")
        for rr in (0.1, 1.0, 10.0):
            ax.axvline(rr, color="w", ls=":", lw=0.7)
    fig.colorbar(im, ax=axs[:2], label="spectral radius per update")
    ax = axs[2]
    for rt, ls in (("none", "-"), ("trail", "--")):
        for i in range(0, v.size, max(1, v.size // 5)):
            ax.semilogx(r, sw[rt][i], ls, lw=1.2, label=f"{rt}, v_x={v[i]:.0f} m/s")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xlabel("impedance ratio ρ_z")
    ax.set_ylabel("spectral radius per update")
    ax.set_title("cuts at fixed speed (1 = stability limit)")
    ax.legend(fontsize=7, ncol=2)
    atomic_savefig(fig, out / "stability_speed_ratio.png", dpi=110)
    plt.close(fig)
    return "stability_speed_ratio.png"


def envelope(norms: np.ndarray, rho: float) -> np.ndarray:
    """c ρ^k with c = max over the last third of |x_k| / ρ^k: the predicted envelope."""
    k = np.arange(1, norms.size + 1)
    tail = slice(2 * norms.size // 3, None)
    logc = float(np.max(np.log(norms[tail]) - k[tail] * math.log(rho)))
    return np.exp(logc + k * math.log(rho))


def fig_decay(out: Path, runs: list[dict[str, Any]]) -> str:
    """|x_k| of the simulated decay runs against c ρ^k (stable left, the rest right).

    Each run is a dict with ``label``, ``cert`` (LyapunovCertificate) and ``decay`` (DecayRun).
    """
    plt = _plt()
    stable = [r for r in runs if r["cert"].verdict is StabilityVerdict.STABLE]
    other = [r for r in runs if r["cert"].verdict is not StabilityVerdict.STABLE]
    fig, axs = plt.subplots(1, 2, figsize=(13, 4.8), constrained_layout=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, r in enumerate(stable):
        d: DecayRun = r["decay"]
        c = colors[i % len(colors)]
        rho = r["cert"].spectral_radius
        axs[0].semilogy(d.t, d.norms, color=c, lw=1.3,
                        label=f"{r['label']}: sim rate {d.rate:.5f}, ρ={rho:.5f}")
        axs[0].semilogy(d.t, envelope(d.norms, rho), color=c, ls=":", lw=1)
    axs[0].set_xlabel("t [s]")
    axs[0].set_ylabel("|x_k| (simulated, at updates)")
    axs[0].set_title("stable loops: simulated |x_k| (solid), envelope c·ρ^k (dotted)",
                     fontsize=10)
    axs[0].legend(fontsize=7)
    for i, r in enumerate(other):
        d = r["decay"]
        c = colors[(i + 6) % len(colors)]
        rho = r["cert"].spectral_radius
        axs[1].plot(d.t, d.norms, color=c, lw=1.0,
                    label=f"{r['label']}: sim rate−1 = {d.rate - 1:.3g}, ρ−1 = {rho - 1:.3g}")
        axs[1].plot(d.t, envelope(d.norms, rho), color=c, ls="--", lw=1.2)
    axs[1].set_xlabel("t [s]")
    axs[1].set_ylabel("|x_k| (simulated, at updates)")
    axs[1].set_title("unstable (paper_literal, dt = 2 ms): |x_k| (solid), c·ρ^k (dashed)",
                     fontsize=10)
    axs[1].legend(fontsize=7, loc="upper left")
    atomic_savefig(fig, out / "stability_decay.png", dpi=110)
    plt.close(fig)
    return "stability_decay.png"


def fig_poles(out: Path, ratios: np.ndarray, poles: dict[str, np.ndarray]) -> str:
    """The plant's poles against the impedance ratio (analysis.stability.plant_poles)."""
    plt = _plt()
    fig, axs = plt.subplots(2, 3, figsize=(15, 8.6), constrained_layout=True)
    lr = np.log10(ratios)
    for row, rt in enumerate(("none", "trail")):
        P = poles[rt]
        c = np.repeat(lr, P.shape[1])
        for ax in axs[row, :2]:
            sc = ax.scatter(P.real.ravel(), P.imag.ravel(), c=c, s=5, cmap="plasma",
                            vmin=lr[0], vmax=lr[-1])
            for rr, mk in ((0.1, "s"), (1.0, "o"), (10.0, "^")):
                i = int(np.argmin(np.abs(ratios - rr)))
                ax.plot(P[i].real, P[i].imag, mk, mfc="none", mec="k", ms=7,
                        label=f"mode ρ_z = {rr:g}")
            ax.axvline(0, color="k", lw=0.6)
            ax.set_xlabel("Re s [1/s]")
            ax.set_ylabel("Im s [rad/s]")
            ax.legend(fontsize=7, loc="lower left")
        axs[row, 0].set_title(f"road torque {rt}: all poles (torsion pair ≈ ±426j)",
                              fontsize=10)
        axs[row, 1].set_xlim(-45, 3)
        axs[row, 1].set_ylim(-26, 26)
        axs[row, 1].set_title(f"road torque {rt}: zoom (slow column, vehicle; ψ, y at 0)",
                              fontsize=10)
        ax = axs[row, 2]
        for j in range(P.shape[1]):
            ax.semilogx(ratios, P[:, j].real, ".", ms=2.5, color="tab:blue")
        ax.set_yscale("symlog", linthresh=1.0)
        ax.set_xlabel("impedance ratio ρ_z = k_A/k_H")
        ax.set_ylabel("Re s [1/s] (symlog)")
        ax.set_title(f"road torque {rt}: Re s vs ρ_z (ψ, y at 0)", fontsize=10)
        for rr in (0.1, 1.0, 10.0):
            ax.axvline(rr, color="0.6", ls=":", lw=0.8)
        ax.axhline(0, color="k", lw=0.6)
    fig.colorbar(sc, ax=axs[:, :2], shrink=0.6, label="log10 ρ_z (k_A/k_H)")
    atomic_savefig(fig, out / "stability_plant_poles.png", dpi=110)
    plt.close(fig)
    return "stability_plant_poles.png"
