"""The Figs 9/10 evaluation of an intent-adaptation checkpoint (adaptation.md).

Cases (mode, human w_HR, automation's initial w_AR0), each run with the
policies ``fixed``, ``rule``, ``ddpg`` and beside them the ``agree`` bound (the
automation's weights equal to the human's from the start, fixed):

- ``fig10``: every mode, w_HR = 0.2, w_AR0 = 0.8 (the neutral one is the
  paper's Fig. 9 case);
- ``mirrored``: every mode, w_HR = 0.8, w_AR0 = 0.2 (the rule cannot help:
  it only moves the automation toward the left path);
- ``held_out``: every mode, w_HR in :data:`~hsc_verify.adapt.env.HELD_OUT_W_HR`
  (outside the training distribution's support), w_AR0 = 1 - w_HR.

Every run is the real closed loop (:func:`hsc_verify.sim.engine.run`, exact
equilibrium, linear plant, certified: KKT residual and Nash gap per update).
Outputs in ``--out``: ``evaluation.json`` (every number), ``evaluation.md``
(the claims with their verdicts, the tables), and the figures
``fig9_neutral.png``, ``fig10.png``, ``fig10_mirrored.png``, ``held_out.png``.
The closed loop and the actor are deterministic: re-running on the same
checkpoint reproduces ``evaluation.json`` (the tests check 1e-6 relative).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..adapt.checkpoint import write_json
from ..adapt.env import HELD_OUT_W_HR, EpisodeDistribution, window_reward
from ..config import Config, models_dir
from ..params import MODES
from ..sim import RunResult, Setup, Window, run
from ..util.atomic import atomic_write_text

__all__ = ["CASES", "POLICIES", "evaluate", "evaluate_command", "run_case"]

#: The compared policies; ``agree`` is the bound with w_A = w_H throughout.
POLICIES: tuple[str, ...] = ("fixed", "rule", "ddpg", "agree")
#: (group, mode, w_HR, w_AR0) of every evaluated case.
CASES: tuple[tuple[str, str, float, float], ...] = (
    *(("fig10", m, 0.2, 0.8) for m in MODES),
    *(("mirrored", m, 0.8, 0.2) for m in MODES),
    *(("held_out", m, w, round(1.0 - w, 10)) for w in HELD_OUT_W_HR for m in MODES),
)
#: Metrics of each row (besides the case), in table order.
METRICS: tuple[str, ...] = ("collision", "min_clearance", "int_abs_tau_t", "max_abs_tau_t",
                            "rms_lat_err_human", "final_w_AR", "w_AR_at_obstacle", "return",
                            "mean_J_coop", "mean_J_comp", "max_nash_gap")
#: Fixed automation weights of the assistive-mode context sweep (human w_HR = 0.2).
SWEEP_W_AR: tuple[float, ...] = (0.0, 0.1, 0.2, 0.4, 0.6, 0.8, 1.0)


def episode_return(setup: Setup, r: RunResult, hold: int, scale: float) -> float:
    """The run's return as the environment counts it: eq. 10 over the decision windows."""
    spu = setup.mpc.steps_per_update
    N = r.tau_T.size
    total = 0.0
    for k0 in range(hold, N, hold):
        k1 = min(N, k0 + hold)
        J = r.J[k0 // spu:k1 // spu]
        total += window_reward(Window(k0, k1, r.x[k0:k1], r.tau_T[k0:k1], J, 0.0), spu, scale)
    return total


def run_case(cfg: Config, mode: str, w_hr: float, w_ar0: float, policy: str, ddpg: Any
             ) -> tuple[Setup, RunResult]:
    """One certified closed-loop run of a case with one policy."""
    from ..adapt.policies import FixedPolicy, RulePolicy
    from ..solvers.exact import ExactSolver

    setup = Setup.build(cfg, mode)  # fresh: its weighted-game cache dies with the case
    if policy == "agree":
        return setup, run(setup, w_hr, w_hr, ExactSolver(), "linear", certify=True)
    pol = {"fixed": FixedPolicy(), "rule": RulePolicy(), "ddpg": ddpg}[policy]
    pol.reset()
    return setup, run(setup, w_hr, w_ar0, ExactSolver(), "linear", certify=True, policy=pol)


def _row(group: str, mode: str, w_hr: float, w_ar0: float, policy: str, setup: Setup,
         r: RunResult, cfg: Config) -> dict[str, Any]:
    m = r.metrics
    row: dict[str, Any] = {"group": group, "mode": mode, "w_hr": w_hr,
                           "w_ar0": w_hr if policy == "agree" else w_ar0, "policy": policy}
    for k in METRICS:
        if k == "return":
            row[k] = episode_return(setup, r, cfg["adapt.hold_steps"], cfg["adapt.reward_scale"])
        elif k == "w_AR_at_obstacle":  # the weight of the update nearest X = obstacle_x
            Xu = setup.params.v_x * r.t_update
            row[k] = float(r.w_AR[int(np.argmin(np.abs(Xu - setup.scenario.obstacle_x)))])
        else:
            v = m[k]
            row[k] = bool(v) if k == "collision" else (None if v is None else float(v))
    spu = setup.mpc.steps_per_update
    hold = cfg["adapt.hold_steps"]
    row["w_AR_decisions"] = [float(w) for w in r.w_AR[::hold // spu]]
    return row


def evaluate(cfg: Config, checkpoint: str | Path | None, out: str | Path,
             progress: bool = False) -> dict[str, Any]:
    """Run every case and policy; write the table, the report and the figures.

    Parameters
    ----------
    cfg
        Configuration (the checkpoint's decision period must match it).
    checkpoint
        DDPG checkpoint directory (default ``models/ddpg_default``).
    out
        Output directory.
    progress
        Show a progress bar on stderr.

    Returns
    -------
    dict
        The content of ``evaluation.json``.
    """
    from ..adapt.policies import make_policy

    ddpg = make_policy("ddpg", cfg, checkpoint)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    keep: dict[tuple[str, str], tuple[Setup, dict[str, RunResult]]] = {}
    bar = None
    if progress:
        import sys

        from tqdm import tqdm

        bar = tqdm(total=len(CASES) * len(POLICIES), unit="run", file=sys.stderr, leave=False)
    for group, mode, w_hr, w_ar0 in CASES:
        runs: dict[str, RunResult] = {}
        setup = None
        for pol in POLICIES:
            setup, r = run_case(cfg, mode, w_hr, w_ar0, pol, ddpg)
            rows.append(_row(group, mode, w_hr, w_ar0, pol, setup, r, cfg))
            if group != "held_out":
                runs[pol] = r
            if bar is not None:
                bar.update(1)
        if group != "held_out":
            assert setup is not None
            keep[(group, mode)] = (setup, runs)
    if bar is not None:
        bar.close()
    sweep = assistive_sweep(cfg)
    claims = check_claims(rows)
    side = ddpg.sidecar
    dist = EpisodeDistribution.from_dict(side["episode_distribution"]) \
        if "episode_distribution" in side else EpisodeDistribution()
    src = Path(str(ddpg.source)).resolve()
    try:  # repository-relative when it is the committed one (no machine paths in reports)
        src = src.relative_to(models_dir().resolve().parent)
    except ValueError:
        pass
    result = {
        "checkpoint": {"path": str(src), "sha256": side.get("sha256"),
                       "episodes_done": side.get("episodes_done"),
                       "seed": side.get("settings", {}).get("seed"),
                       "training_s": side.get("training_s"),
                       "episode_distribution": side.get("episode_distribution")},
        "held_out_w_hr": list(HELD_OUT_W_HR),
        "held_out_outside_training_support": [not dist.contains(w) for w in HELD_OUT_W_HR],
        "policies": list(POLICIES),
        "rows": rows,
        "claims": claims,
        "assistive_sweep": sweep,
        "tolerance": {"rtol": 1e-6, "note": "evaluate on the same checkpoint reproduces every "
                      "number to this relative tolerance (deterministic closed loop and actor)"},
    }
    write_json(out / "evaluation.json", result)
    figs = make_figures(keep, rows, out)
    atomic_write_text(out / "evaluation.md", report_markdown(result, figs))
    return result


def assistive_sweep(cfg: Config) -> list[dict[str, Any]]:
    """Context for the assistive claim: fixed w_AR against the human w_HR = 0.2.

    Shows which constant automation weight gives the lowest RMS lateral error
    to the human's path and the highest eq. 10 return.
    """
    from ..solvers.exact import ExactSolver

    out = []
    for w in SWEEP_W_AR:
        setup = Setup.build(cfg, "assistive")
        r = run(setup, 0.2, w, ExactSolver(), "linear", certify=False)
        out.append({"w_AR": w, "rms_lat_err_human": r.metrics["rms_lat_err_human"],
                    "int_abs_tau_t": r.metrics["int_abs_tau_t"],
                    "return": episode_return(setup, r, cfg["adapt.hold_steps"],
                                             cfg["adapt.reward_scale"])})
    return out


# ------------------------------------------------------------------- claims
def _get(rows: Sequence[dict[str, Any]], group: str, mode: str, policy: str,
         w_hr: float | None = None) -> dict[str, Any]:
    for r in rows:
        if r["group"] == group and r["mode"] == mode and r["policy"] == policy and (
                w_hr is None or r["w_hr"] == w_hr):
            return r
    raise KeyError((group, mode, policy, w_hr))


def check_claims(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """The paper's claims about the learned policy, each with a verdict and its numbers."""
    claims: list[dict[str, Any]] = []

    def add(cid: str, text: str, ok: bool, numbers: dict[str, Any]) -> None:
        claims.append({"id": cid, "claim": text, "holds": bool(ok), "numbers": numbers})

    for group, label in (("fig10", "Fig. 10 cases (w_HR = 0.2, w_AR0 = 0.8)"),
                         ("mirrored", "mirrored cases (w_HR = 0.8, w_AR0 = 0.2)")):
        cols = {m: _get(rows, group, m, "ddpg")["collision"] for m in MODES}
        clr = {m: _get(rows, group, m, "ddpg")["min_clearance"] for m in MODES}
        add(f"{group}.no_collision", f"{label}: the learned policy never collides",
            not any(cols.values()), {"collision": cols, "min_clearance": clr})
        for mode in ("neutral", "active_safety"):
            v = {p: _get(rows, group, mode, p)["int_abs_tau_t"] for p in POLICIES}
            add(f"{group}.{mode}.int_abs_tau", f"{label}, {mode}: the learned policy has a "
                "lower integral of abs(tau_T) dt than fixed and rule",
                v["ddpg"] < v["fixed"] and v["ddpg"] < v["rule"],
                {"int_abs_tau_t": v, "ddpg / min(fixed, rule)": v["ddpg"] / min(v["fixed"],
                                                                              v["rule"])})
        v = {p: _get(rows, group, "assistive", p)["rms_lat_err_human"] for p in POLICIES}
        nums: dict[str, Any] = {"rms_lat_err_human": v, "ddpg - rule [m]": v["ddpg"] - v["rule"]}
        if abs(v["ddpg"] - v["rule"]) < 1e-3:
            nums["note"] = "margin below 1 mm: a tie in practice"
        add(f"{group}.assistive.rms_lat_err", f"{label}, assistive: the learned policy has a "
            "lower RMS lateral error to the human's path than rule", v["ddpg"] < v["rule"], nums)
    mir = [c for c in claims if c["id"].startswith("mirrored.")]
    add("mirrored.all", "the learned policy handles the mirrored cases (every claim above "
        "holds for them too)", all(c["holds"] for c in mir), {c["id"]: c["holds"] for c in mir})
    ho = [r for r in rows if r["group"] == "held_out"]
    ddpg_cols = [(r["mode"], r["w_hr"]) for r in ho if r["policy"] == "ddpg" and r["collision"]]
    agree_cols = [(r["mode"], r["w_hr"]) for r in ho if r["policy"] == "agree" and r["collision"]]
    add("held_out.no_collision_beyond_agree", "held-out humans: the learned policy collides "
        "only where the agree bound collides too (the human's own path hits the obstacle)",
        set(ddpg_cols) <= set(agree_cols),
        {"ddpg_collisions": [list(c) for c in ddpg_cols],
         "agree_collisions": [list(c) for c in agree_cols]})
    tau_cases = [(r["mode"], r["w_hr"]) for r in ho if r["policy"] == "ddpg"
                 and r["mode"] in ("neutral", "active_safety")]
    worse = []
    for mode, w in tau_cases:
        v = {p: _get(rows, "held_out", mode, p, w)["int_abs_tau_t"] for p in ("fixed", "rule",
                                                                             "ddpg")}
        if not (v["ddpg"] < v["fixed"] and v["ddpg"] < v["rule"]):
            worse.append([mode, w, v])
    add("held_out.int_abs_tau", "held-out humans, neutral and active_safety: the learned "
        "policy has a lower integral of abs(tau_T) dt than fixed and rule in every case",
        not worse, {"cases": len(tau_cases), "failing": worse})
    return claims


# ------------------------------------------------------------------ figures
_STYLE = {"fixed": ("tab:gray", "-"), "rule": ("tab:orange", "-"), "ddpg": ("tab:green", "-"),
          "agree": ("k", ":")}


def _panel_row(axs: Sequence[Any], setup: Setup, runs: dict[str, RunResult], w_hr: float,
               legend: bool) -> None:
    from .plots import draw_scene

    X_max = max(float(r.X[-1]) for r in runs.values())
    draw_scene(axs[0], setup, X_max)
    for pol, r in runs.items():
        c, ls = _STYLE[pol]
        m = r.metrics
        lab = f"{pol}" + (" (COLLISION)" if m["collision"] else "")
        axs[0].plot(r.X, r.y, color=c, ls=ls, lw=1.4, label=lab)
        axs[1].plot(r.t, r.tau_T, color=c, ls=ls, lw=1.1,
                    label=f"{pol}: ∫|τ_T|dt = {m['int_abs_tau_t']:.2f} N·m·s")
        axs[2].step(r.t_update, r.w_AR, where="post", color=c, ls=ls, lw=1.3,
                    label=f"{pol}: final {m['final_w_AR']:.2f}")
    axs[2].axhline(w_hr, color="tab:purple", lw=0.8, ls="--", label=f"human $w_{{HR}}$ = {w_hr}")
    axs[1].set_ylabel("τ_T [N·m]")
    axs[1].set_xlabel("t [s]")
    axs[2].set_ylabel("$w_{AR}$")
    axs[2].set_xlabel("t [s]")
    axs[2].set_ylim(-0.05, 1.05)
    for ax in axs:
        ax.grid(alpha=0.3)
    axs[0].set_ylim(-4.2, 6.3)  # room above the paths for the legend
    if legend:
        axs[0].legend(fontsize=6, loc="upper center", ncol=4)
        for ax in axs[1:]:
            ax.legend(fontsize=6.5, loc="best")


def make_figures(keep: dict[tuple[str, str], tuple[Setup, dict[str, RunResult]]],
                 rows: Sequence[dict[str, Any]], out: Path) -> dict[str, str]:
    """The paper-like figures; returns {name: file name}."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figs: dict[str, str] = {}
    # Fig. 9: neutral, w_HR = 0.2, w_AR0 = 0.8 (plus J_comp over time)
    setup, runs = keep[("fig10", "neutral")]
    fig, axs = plt.subplots(4, 1, figsize=(8.5, 11), constrained_layout=True)
    _panel_row(axs[:3], setup, runs, 0.2, legend=True)
    for pol, r in runs.items():
        c, ls = _STYLE[pol]
        jc = 0.5 * (r.J[:, 0] - r.J[:, 1])
        axs[3].plot(r.t_update, jc, color=c, ls=ls, lw=1.2, label=pol)
    axs[3].axhline(0, color="0.6", lw=0.6)
    axs[3].set_ylabel("$J_{comp}$ = ($J_H$ - $J_A$)/2")
    axs[3].set_xlabel("t [s]")
    axs[3].grid(alpha=0.3)
    axs[3].legend(fontsize=7)
    axs[0].set_title("lateral position y and the two paths")
    axs[1].set_title("differential torque τ_T")
    axs[2].set_title("automation weight $w_{AR}$ (decisions every 0.4 s)")
    axs[3].set_title("competitive cost of each update's equilibrium")
    fig.suptitle("Fig. 9 case: neutral mode, human $w_{HR}$ = 0.2, automation starting at "
                 "$w_{AR}$ = 0.8")
    fig.savefig(out / "fig9_neutral.png", dpi=100)
    plt.close(fig)
    figs["fig9"] = "fig9_neutral.png"
    for group, fname, title in (
            ("fig10", "fig10.png", "Fig. 10 cases: human $w_{HR}$ = 0.2, automation starting "
             "at $w_{AR}$ = 0.8"),
            ("mirrored", "fig10_mirrored.png", "Mirrored cases: human $w_{HR}$ = 0.8, "
             "automation starting at $w_{AR}$ = 0.2")):
        fig, axs = plt.subplots(3, 3, figsize=(16, 10.5), constrained_layout=True)
        w = 0.2 if group == "fig10" else 0.8
        for i, mode in enumerate(("active_safety", "neutral", "assistive")):
            setup, runs = keep[(group, mode)]
            _panel_row(axs[i], setup, runs, w, legend=True)
            axs[i, 0].set_title(f"{mode}: y")
            axs[i, 1].set_title(f"{mode}: τ_T")
            axs[i, 2].set_title(f"{mode}: $w_{{AR}}$")
        fig.suptitle(title)
        fig.savefig(out / fname, dpi=90)
        plt.close(fig)
        figs[group] = fname
    # held-out humans: bars of the integral of |tau_T| and the RMS lateral error
    ho = [r for r in rows if r["group"] == "held_out"]
    cases = sorted({(r["mode"], r["w_hr"]) for r in ho}, key=lambda c: (MODES.index(c[0]), c[1]))
    fig, axs = plt.subplots(2, 1, figsize=(13, 8), constrained_layout=True)
    xs = np.arange(len(cases))
    width = 0.2
    for j, pol in enumerate(POLICIES):
        c, _ = _STYLE[pol]
        for ax, key in zip(axs, ("int_abs_tau_t", "rms_lat_err_human"), strict=True):
            vals = [_get(rows, "held_out", m, pol, w)[key] for m, w in cases]
            ax.bar(xs + (j - 1.5) * width, vals, width, color=c if pol != "agree" else "0.2",
                   label=pol)
            for x, (m, w) in zip(xs, cases, strict=True):
                if _get(rows, "held_out", m, pol, w)["collision"]:
                    ax.text(x + (j - 1.5) * width, 0, "×", ha="center", va="bottom",
                            color="red", fontsize=11, fontweight="bold")
    for ax, lab in zip(axs, ("∫|τ_T| dt [N·m·s]", "RMS lateral error to $\\bar r_H$ [m]"),
                       strict=True):
        ax.set_xticks(xs, [f"{m}\n$w_{{HR}}$={w:g}" for m, w in cases], fontsize=7)
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3, axis="y")
        ax.legend(fontsize=8)
    axs[0].set_title("Held-out humans (outside the training support), automation starting at "
                     "1 - $w_{HR}$; red × = collision")
    fig.savefig(out / "held_out.png", dpi=90)
    plt.close(fig)
    figs["held_out"] = "held_out.png"
    return figs


# ------------------------------------------------------------------- report
def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return "**yes**" if v else "no"
    if v is None:
        return "–"
    if isinstance(v, float):
        if not math.isfinite(v):
            return str(v)
        return f"{v:.4g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.2e}"
    return str(v)


def _table(rows: Sequence[dict[str, Any]]) -> list[str]:
    head = ["mode", "w_HR", "w_AR0", "policy", "collision", "clearance [m]", "∫|τ_T|dt [N·m·s]",
            "max|τ_T| [N·m]", "RMS lat. err. [m]", "final w_AR", "w_AR at obstacle", "return",
            "max Nash gap"]
    keys = ["mode", "w_hr", "w_ar0", "policy", "collision", "min_clearance", "int_abs_tau_t",
            "max_abs_tau_t", "rms_lat_err_human", "final_w_AR", "w_AR_at_obstacle", "return",
            "max_nash_gap"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        out.append("| " + " | ".join(_fmt(r[k]) for k in keys) + " |")
    return out


def report_markdown(res: dict[str, Any], figs: dict[str, str]) -> str:
    """evaluation.md: claims with verdicts and numbers, tables, figures."""
    ck = res["checkpoint"]
    L = ["# DDPG intent adaptation: the Figs 9/10 evaluation", ""]
    L.append(f"Checkpoint `{ck['path']}` (SHA-256 `{str(ck['sha256'])[:16]}…`, "
             f"{ck['episodes_done']} episodes, seed {ck['seed']}"
             + (f", trained in {ck['training_s']:.0f} s" if ck.get("training_s") else "") + ").")
    L += ["", "Every run: exact equilibrium (certified: max Nash gap per run in the tables), "
          "linear plant, decisions every 200 plant steps (0.4 s) from k = 200. `agree` is the "
          "bound with the automation's weights equal to the human's from the start.", ""]
    L += ["## Claims", "", "The paper's claims about the learned policy (Fig. 10 and the mirrored "
          "cases), and two of this evaluation's own on the held-out humans.", "",
          "| | claim | numbers |", "|---|---|---|"]
    for c in res["claims"]:
        mark = "✓" if c["holds"] else "✗"
        nums = "; ".join(f"{k}: " + (", ".join(f"{kk} {_fmt(vv)}" for kk, vv in v.items())
                                    if isinstance(v, dict) else _fmt(v))
                         for k, v in c["numbers"].items())
        L.append(f"| {mark} | {c['claim']} | {nums} |")
    failed = [c for c in res["claims"] if not c["holds"]]
    L.append("")
    if failed:
        L.append(f"**{len(failed)} of {len(res['claims'])} claims fail** on this checkpoint "
                 "(numbers above; they are reported as measured, not tuned away).")
    else:
        L.append(f"All {len(res['claims'])} claims hold on this checkpoint.")
    dist = ck.get("episode_distribution") or {}
    L += ["", "## Cases", "",
          f"Training distribution: modes {dist.get('modes')}, human w_HR uniform on "
          f"{dist.get('w_hr_bands')}, initial w_AR uniform on {dist.get('w_ar0_range')}. "
          f"Held-out humans w_HR = {res['held_out_w_hr']} lie outside that support "
          f"({res['held_out_outside_training_support']}); humans with 0.24 < w_HR < 0.76 "
          "have a preferred path r̄_H that passes the obstacle by less than the collision "
          "half-width, so there even the agree bound collides.", ""]
    for group, title in (("fig10", "Fig. 10 cases (the neutral row is the Fig. 9 case)"),
                         ("mirrored", "Mirrored cases"), ("held_out", "Held-out humans")):
        L += [f"### {title}", ""]
        L += _table([r for r in res["rows"] if r["group"] == group])
        L.append("")
    sw = res.get("assistive_sweep")
    if sw:
        best_rms = min(sw, key=lambda d: d["rms_lat_err_human"])
        best_ret = max(sw, key=lambda d: d["return"])
        L += ["### Context: the assistive mode with a fixed automation weight", "",
              "Human w_HR = 0.2, automation fixed at w_AR from the start (no adaptation). The "
              "RMS lateral error to the human's path is smallest at w_AR = "
              f"{best_rms['w_AR']:g} ({best_rms['rms_lat_err_human']:.4f} m); the eq. 10 "
              f"return is highest at w_AR = {best_ret['w_AR']:g}. In this mode the human "
              "dominates the column and the differences in lateral error are millimetres: a "
              "policy that maximises eq. 10 (agreement) is not one that minimises this error.",
              "", "| w_AR | RMS lat. err. [m] | ∫|τ_T|dt [N·m·s] | return |", "|---|---|---|---|"]
        for d in sw:
            L.append(f"| {d['w_AR']:g} | {d['rms_lat_err_human']:.4f} | "
                     f"{d['int_abs_tau_t']:.3f} | {d['return']:.3f} |")
        L.append("")
    L += ["## Figures", ""]
    for name, f in figs.items():
        L.append(f"![{name}]({f})")
        L.append("")
    L += ["`evaluation.json` holds every number and each run's w_AR at the decisions; "
          f"re-running `hsc-verify evaluate` on this checkpoint reproduces it to relative "
          f"{res['tolerance']['rtol']:g}.", ""]
    return "\n".join(L)


def evaluate_command(cfg: Config, args: argparse.Namespace) -> int:
    """``hsc-verify evaluate --checkpoint DIR --out DIR``."""
    import sys

    res = evaluate(cfg, args.checkpoint, args.out,
                   progress=not args.quiet and sys.stderr.isatty())
    n_ok = sum(c["holds"] for c in res["claims"])
    print(f"evaluation written to {args.out}: {n_ok} of {len(res['claims'])} claims hold")
    for c in res["claims"]:
        print(f"  {'✓' if c['holds'] else '✗'} {c['claim']}")
    return 0
