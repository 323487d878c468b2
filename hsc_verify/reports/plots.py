"""Figures of closed-loop runs (matplotlib, Agg backend, PNG)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Rectangle

from ..scenario.obstacle import paths

if TYPE_CHECKING:
    from ..sim.engine import RunResult, Setup

__all__ = ["draw_scene", "plot_run", "plot_runs"]


def draw_scene(ax: plt.Axes, setup: Setup, X_max: float) -> None:
    """Both paths and the obstacle box on a y-vs-X axis."""
    sc = setup.scenario
    Xg = np.linspace(0.0, X_max, 600)
    rR, rL = paths(sc, Xg)
    ax.plot(Xg, rR, "--", color="tab:red", lw=1, label="$r_R$ (right path)")
    ax.plot(Xg, rL, "--", color="tab:blue", lw=1, label="$r_L$ (left path)")
    ax.add_patch(Rectangle((sc.obstacle_x - sc.obstacle_length / 2, -sc.obstacle_width / 2),
                           sc.obstacle_length, sc.obstacle_width, color="0.3", alpha=0.8,
                           label="obstacle"))
    half = 0.5 * (sc.obstacle_width + sc.ego_width)
    ax.add_patch(Rectangle((sc.obstacle_x - 0.5 * (sc.obstacle_length + sc.ego_length), -half),
                           sc.obstacle_length + sc.ego_length, 2 * half, fill=False,
                           ls=":", color="0.3", label="collision zone (CG)"))
    ax.set_xlabel("X [m]")
    ax.set_ylabel("y [m]")
    ax.axhline(0, color="0.8", lw=0.5)


def plot_runs(setup: Setup, runs: Sequence[tuple[str, RunResult]], path: str | Path,
              title: str = "") -> Path:
    """Overlay several runs: y with paths and obstacle, tau_T, intents, J_H/J_A."""
    fig, axs = plt.subplots(4, 1, figsize=(9, 11), constrained_layout=True)
    X_max = max(float(r.X[-1]) for _, r in runs)
    draw_scene(axs[0], setup, X_max)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, (label, r) in enumerate(runs):
        c = colors[(i + 2) % len(colors)] if len(runs) > 1 else "k"
        m = r.metrics
        lab = (f"{label}: clearance {m['min_clearance']:.2f} m"
               + (" (COLLISION)" if m["collision"] else ""))
        axs[0].plot(r.X, r.y, color=c, lw=1.6, label=lab)
        axs[1].plot(r.t, r.tau_T, color=c, lw=1.2, label=f"{label}: max |τ_T| "
                    f"{m['max_abs_tau_t']:.2f} N·m")
        axs[2].plot(r.t, r.intents[:, 0], color=c, lw=1.2, label=f"{label}: θ_H")
        axs[2].plot(r.t, r.intents[:, 1], color=c, lw=1.2, ls="--", label=f"{label}: θ_A")
        axs[3].semilogy(r.t_update, np.maximum(r.J[:, 0], 1e-6), color=c, lw=1.2,
                        label=f"{label}: $J_H^*$")
        axs[3].semilogy(r.t_update, np.maximum(r.J[:, 1], 1e-6), color=c, lw=1.2, ls="--",
                        label=f"{label}: $J_A^*$")
    axs[0].set_title("lateral position")
    axs[1].set_ylabel("τ_T [N·m]")
    axs[1].set_title("torque-sensor (differential) torque")
    axs[2].set_ylabel("intent [rad]")
    axs[2].set_title("intents held between updates (solid: human, dashed: automation)")
    axs[3].set_ylabel("equilibrium cost")
    axs[3].set_title("horizon costs at each update")
    for ax in axs[1:]:
        ax.set_xlabel("t [s]")
    for ax in axs:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    if title:
        fig.suptitle(title)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_run(setup: Setup, r: RunResult, path: str | Path, title: str = "") -> Path:
    """One run (see :func:`plot_runs`)."""
    return plot_runs(setup, [("run", r)], path, title)
