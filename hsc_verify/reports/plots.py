"""Figures of closed-loop runs and of a DDPG training (matplotlib, Agg backend, PNG)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Rectangle

from ..scenario.obstacle import paths
from ..util.atomic import atomic_savefig

if TYPE_CHECKING:
    from ..adapt.ddpg import DDPGSettings
    from ..sim import RunResult, Setup

__all__ = ["draw_scene", "plot_learning_curve", "plot_run", "plot_runs"]


def save_figure(fig: plt.Figure, path: str | Path, dpi: int = 110) -> Path:
    """Save ``fig`` atomically (:func:`~hsc_verify.util.atomic.atomic_savefig`), close it."""
    try:
        return atomic_savefig(fig, path, dpi=dpi)
    finally:
        plt.close(fig)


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
    ax.set(xlabel="X [m]", ylabel="y [m]")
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
    axs[1].set(ylabel="τ_T [N·m]", title="torque-sensor (differential) torque")
    axs[2].set_ylabel("intent [rad]")
    axs[2].set_title("intents held between updates (solid: human, dashed: automation)")
    axs[3].set(ylabel="equilibrium cost", title="horizon costs at each update")
    for ax in axs[1:]:
        ax.set_xlabel("t [s]")
    for ax in axs:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    if title:
        fig.suptitle(title)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, path)
    return path


def plot_run(setup: Setup, r: RunResult, path: str | Path, title: str = "") -> Path:
    """One run (see :func:`plot_runs`)."""
    return plot_runs(setup, [("run", r)], path, title)


def plot_learning_curve(log: dict[str, Any], path: str | Path, s: DDPGSettings) -> Path:
    """Training returns, the greedy validation's returns and its ratio to the clairvoyant.

    Three panels: the training returns (raw and 50-episode mean) with the
    greedy validation's mean return; the validation's ∫|τ_T| dt over the
    clairvoyant reference's (geometric mean and maximum over the validation
    cases) with its collisions; its mean abs(w_AR - w_HR) before the
    obstacle. ``log`` is a training log
    (:attr:`hsc_verify.adapt.train.TrainSummary.log`) and ``s`` its
    settings; this is the ``plot`` that ``hsc-verify train`` gives to
    :func:`hsc_verify.adapt.train.train`.
    """
    from ..adapt.validation import VALIDATION_CASES  # deferred: it imports torch

    e = log["episode"]
    R = np.asarray(e["return"], dtype=float)
    fig, axs = plt.subplots(3, 1, figsize=(8, 8.5), constrained_layout=True, sharex=True)
    ep = np.arange(1, R.size + 1)
    axs[0].plot(ep, R, color="0.75", lw=0.5, label="training episode return (with noise)")
    if R.size:
        k = min(50, R.size)
        ma = np.convolve(R, np.ones(k) / k, mode="valid")
        axs[0].plot(ep[k - 1:], ma, color="tab:blue", lw=1.5, label=f"{k}-episode mean")
    over_pop = log.get("yardstick") == "hindsight"  # trained over a population
    yard = "hindsight switch" if over_pop else "clairvoyant"
    n_val = len(log["validation_drivers"]) if over_pop else len(VALIDATION_CASES)
    what = "validation drivers" if over_pop else "validation cases"
    ev = log["eval"]
    if ev:
        x = [v["episode"] for v in ev]
        axs[0].plot(x, [v["mean_return"] for v in ev], "o-", color="tab:red", ms=3,
                    label=f"greedy, {n_val} {what} (mean)")
        if all("geomean_ratio" in v for v in ev):
            axs[1].plot(x, [v["geomean_ratio"] for v in ev], "o-", ms=3, color="tab:purple",
                        label=f"validation: geometric mean of ∫|τ_T| / {yard}'s")
            axs[1].plot(x, [v["max_ratio"] for v in ev], "s--", ms=3, color="tab:purple",
                        alpha=0.6, label="validation: maximum of the ratio")
            axs[1].axhline(1.0, color="k", ls=":", lw=1)
            rob = log.get("robust_reference")
            if rob:
                axs[1].axhline(rob["geomean_ratio"], color="tab:orange", ls="--", lw=1,
                               label=f"robust alone: geometric mean "
                                     f"{rob['geomean_ratio']:.3f}, "
                                     f"{rob['avoidable_collisions']} avoidable collisions")
        ax2 = axs[1].twinx()
        ax2.step(x, [v["collisions"] for v in ev], where="post", color="tab:red",
                 label="validation collisions")
        ax2.set_ylabel(f"validation collisions (of {n_val})", color="tab:red")
        if over_pop:
            ax2.step(x, [v["avoidable_collisions"] for v in ev], where="post",
                     color="darkred", ls="--", label="of them avoidable")
        ax2.set_ylim(-0.2, n_val + 0.2)
        axs[2].plot(x, [v["mean_abs_w_err"] for v in ev], "o-", ms=3, color="tab:green",
                    label="validation: mean |w_AR - w_HR| of the decisions before the obstacle")
    ref = log.get("agree_reference")
    if ref:
        axs[0].axhline(ref["mean_return"], color="k", ls=":", lw=1,
                       label="validation cases, clairvoyant (w_AR = w_HR from k = 200)")
    if R.size > 20:  # the first, untrained episodes would squash the axis
        lo = min([float(np.percentile(R, 1))] + [v["mean_return"] for v in ev])
        hi = float(R.max())
        axs[0].set_ylim(lo - 0.1 * (hi - lo), hi + 0.1 * (hi - lo))
    axs[0].set_ylabel(f"return (reward_scale {s.reward_scale:g})")
    wall = sum(e["wall_s"])
    axs[0].set_title(f"DDPG learning curve (seed {s.seed}, {R.size} episodes, "
                     f"{s.updates_per_step} update(s) per decision, {wall:.0f} s of episodes)")
    axs[1].set_ylabel(f"∫|τ_T| dt / {yard}'s")
    axs[2].set(ylabel="|w_AR - w_HR|", xlabel="episode")
    for i, ax in enumerate(axs):
        ax.grid(alpha=0.3)
        handles, labels = ax.get_legend_handles_labels()
        if i == 1 and ev:  # the collision steps are on axs[1]'s twin axis
            more = ax2.get_legend_handles_labels()
            handles, labels = handles + more[0], labels + more[1]
        if handles:  # a run stopped before any validation has none
            ax.legend(handles, labels, fontsize=8, loc="upper right")
    path = Path(path)
    save_figure(fig, path)
    return path
