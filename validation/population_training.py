"""The training variants of DDPG over a population (issue 23), side by side.

Reads the ``training.json`` of each training directory given (``NAME=DIR``), and
writes a Markdown table (per variant: its settings that differ from the
defaults, episodes, training time, the robust policy's and the best validation's
avoidable collisions and geometric-mean ratio to the hindsight switch) and one
figure of their validation curves (geometric-mean ratio and avoidable
collisions over the episodes, the robust policy alone as the reference line).
The numbers are the trainings' own logs; nothing is run here.

Usage: ``python validation/population_training.py --out DIR NAME=DIR [NAME=DIR ...]``
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from hsc_verify.adapt.ddpg import DDPGSettings
from hsc_verify.util.atomic import atomic_write_text


def _differs(settings: dict) -> str:
    base = DDPGSettings().to_dict()
    keys = [k for k in sorted(settings) if k in base and settings[k] != base[k]
            and k not in ("episodes", "eval_every", "checkpoint_every")]
    return ", ".join(f"{k} = {settings[k]}" for k in keys) or "defaults"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="directory of the table and the figure")
    ap.add_argument("runs", nargs="+", metavar="NAME=DIR")
    a = ap.parse_args(argv)
    runs = []
    for item in a.runs:
        name, _, d = item.rpartition("=")  # a name may hold "=", a directory not
        path = Path(d) / "training.json"
        if not path.is_file():
            print(f"population_training: {path} does not exist", file=sys.stderr)
            return 2
        runs.append((name, json.loads(path.read_text())))
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    fig, axs = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True, constrained_layout=True)
    lines = ["| variant | settings (beside the defaults) | episodes | training, s | robust alone "
             "(avoidable, geo. mean) | best validation (episode: avoidable, geo. mean) | last "
             "validation (avoidable, geo. mean) |", "|---|---|---|---|---|---|---|"]
    rob = None
    for name, log in runs:
        ev = log["eval"]
        x = [e["episode"] for e in ev]
        (p,) = axs[0].plot(x, [e["geomean_ratio"] for e in ev], "o-", ms=3, label=name)
        axs[1].step(x, [e["avoidable_collisions"] for e in ev], where="post",
                    color=p.get_color(), label=name)
        # the reference is robust's only where the training observes robust (a training of
        # format 2 before commit "robust reference whatever the observation" recorded the
        # w_AR0-held run under that name; it is not shown)
        r = (log.get("robust_reference") or {}) if log["settings"].get(
            "observation") == "robust" else {}
        rob = r or rob
        best = min(ev, key=lambda e: (e["avoidable_collisions"], e["geomean_ratio"]))
        last = ev[-1]
        lines.append(
            f"| {name} | {_differs(log['settings'])} | {log['episodes_done']} | "
            f"{log['training_s']:.0f} | {r.get('avoidable_collisions', '?')}, "
            f"{r.get('geomean_ratio', float('nan')):.3f} | {best['episode']}: "
            f"{best['avoidable_collisions']}, {best['geomean_ratio']:.3f} | "
            f"{last['avoidable_collisions']}, {last['geomean_ratio']:.3f} |")
    if rob:
        axs[0].axhline(rob["geomean_ratio"], color="k", ls="--", lw=1,
                       label=f"robust alone ({rob['geomean_ratio']:.3f})")
        axs[1].axhline(rob["avoidable_collisions"], color="k", ls="--", lw=1,
                       label="robust alone")
    n = len(runs[0][1].get("validation_drivers") or [])
    axs[0].set(ylabel="∫|τ_T| / hindsight switch's\n(geometric mean)",
               title=f"DDPG over the population: greedy validation on {n} validation drivers")
    axs[1].set(ylabel="avoidable collisions", xlabel="episode")
    for ax in axs:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.savefig(out / "variants.png", dpi=120)
    text = ("# DDPG over a population: training variants\n\n"
            "Each variant's greedy validation on the population's validation drivers "
            "(their hindsight switch computed once per training), from its `training.json`. "
            "Avoidable collision: a collision on a driver the hindsight switch ranks.\n\n"
            + "\n".join(lines) + "\n\n![validation curves](variants.png)\n")
    atomic_write_text(out / "variants.md", text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
