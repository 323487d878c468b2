"""``evaluation.md``: the claims with their verdicts, the tables and the figures.

Written from the content of ``evaluation.json`` only
(:func:`hsc_verify.reports.evaluate.evaluate`), so the report says nothing the
JSON does not hold.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from ..studies.evaluation import EvalRow
from ._report import Table, Verdict

__all__ = ["report_markdown"]

MARK = {True: "✓", False: "✗", None: "–"}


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


def _r(v: float | None, digits: int = 3) -> str:
    if v is None or not math.isfinite(v):
        return "–"
    return f"{v:.{digits}g}"


def _case_table(names: Sequence[str], keys: Sequence[str], cases: Sequence[Mapping[str, Any]],
                cell: Callable[[Any], str]) -> list[str]:
    """A per-case table: mode, w_HR, then ``cell`` of each column's entry."""
    return Table(["mode", "w_HR", *names], [
        [c["mode"], f"{c['w_hr']:g}", *(cell(c["cells"][k]) for k in keys)]
        for c in cases]).lines()


# ---------------------------------------------------------------- sections
#: Title and introduction of the two sections of claims with bounds.
_BOUNDED = {
    "acceptance": (
        "## Acceptance of the intent filter (issue 10)",
        "Each row is computed from the measured tables below; a ✗ is a finding, not an error. "
        "*acceptance*: the issue's bound; *extension*: the same bound on more cases (this "
        "evaluation's own); *aim*: reported beside, not required. Ratios are ∫|τ_T| dt over "
        "the clairvoyant reference of the same case, game and seed."),
    "project": ("## This project's claims about the learned policy (issue 11)",
                "The learned policy (ddpg) against the training-free bisection, the intent "
                "filter (infer) and the clairvoyant reference on the standard case set. "
                "*acceptance*: the issue's bound, with its verdict; *report*: a distance, "
                "measured without a bound. Computed from the tables below."),
}


def _bounded(section: str, claims: Sequence[Verdict]) -> list[str]:
    """The section ``acceptance`` or ``project`` of claims with bounds."""
    title, intro = _BOUNDED[section]
    L = [title, "", intro, "", "| | claim | measured | bound | kind | note |",
         "|---|---|---|---|---|---|"]
    L += [f"| {MARK[c.passed]} | {c.claim} | {c.measured} | {c.tolerance} | {c.bound.kind} | "
          f"{c.detail or ''} |" for c in claims]
    req = [c for c in claims if c.bound.kind == "acceptance"]
    ok = sum(c.passed is True for c in req)
    # the acceptance counts every claim not evaluated, the project's claims the required ones
    unevaluated = claims if section == "acceptance" else req
    L += ["", f"{ok} of {len(req)} acceptance claims hold; "
          f"{sum(c.passed is None for c in unevaluated)} not evaluated.", ""]
    return L


def _standard(std: Mapping[str, Any]) -> list[str]:
    keys = [f"{p}|{g}" for p, g in std["columns"]]
    names = [std["labels"][k] for k in keys]
    L = ["## The standard case set, sensor noise off", "",
         f"Humans w_HR ∈ {{{', '.join(f'{w:g}' for w in sorted({c[1] for c in std['cases']}))}}}"
         f" in each mode, the automation starting at w_AR0 = 1 − w_HR (w_HR = 0.2 is the "
         "Fig. 10 case, 0.8 the mirrored one). The w_HR = "
         f"{', '.join(f'{w:g}' for w in std['unranked_w_hr'])} humans collide even in "
         "agreement: reported, not ranked. Estimation off (the automation sees the exact "
         "state; infer's intent filter reads the exact τ_T). The clairvoyant is the "
         f"**{std['clairvoyant_label']}**; the ratio is {std['reference']}. "
         "**C** = collision.", "",
         "### ∫|τ_T| dt [N·m·s] (ratio to the clairvoyant reference)", ""]
    L += Table(["mode", "w_HR", "ranked", *names], [
        [c["mode"], f"{c['w_hr']:g}", "yes" if c["ranked"] else "no",
         *(f"{e['int_abs_tau_t']:.4g} ({_r(e['ratio'])})" + (" **C**" if e["collision"] else "")
           for e in (c["cells"][k] for k in keys))] for c in std["table"]]).lines()
    L += ["", "### Minimum clearance [m] (negative: inside the collision zone)", "",
          *_case_table(names, keys, std["table"], lambda e: _r(e["min_clearance"]))]
    L += ["", "### Per column, over the ranked cases", "",
          "| column | geometric mean of the ratio | max ratio | at | collisions (all cases) | "
          "where agreement does not collide |", "|---|---|---|---|---|---|"]
    for k, name in zip(keys, names, strict=True):
        s = std["summary"][k]
        where = ", ".join(f"{m} {w:g}" for m, w in s["collisions_where_agreement_does_not"])
        at = "–" if s["max_case"] is None else f"{s['max_case'][0]} {s['max_case'][1]:g}"
        L.append(f"| {name} | {_r(s['geomean_ratio'], 4)} | {_r(s['max_ratio'], 4)} | {at} | "
                 f"{s['collisions']} | {where or '–'} |")
    return [*L, ""]


def _ci(s: Mapping[str, float], digits: int = 3) -> str:
    if s["lo"] is None or not math.isfinite(s["lo"]):
        return _r(s["mean"], digits)
    return f"{_r(s['mean'], digits)} [{_r(s['lo'], digits)}, {_r(s['hi'], digits)}]"


def _noise(nz: Mapping[str, Any], std: Mapping[str, Any]) -> list[str]:
    if not nz.get("table"):
        return ["## The standard case set, sensor noise on", "",
                "Not run (`--seeds 0`).", ""]
    keys = [f"{p}|{g}" for p, g in std["columns"]]
    names = [std["labels"][k] for k in keys]
    L = ["## The standard case set, sensor noise on", "",
         f"The same cases and columns with `estimation.enabled = true` (sensors, Kalman "
         f"filter, the automation's MPC at x̂), {nz['n_seeds']} sensor-noise seeds per case "
         f"(seed generator: {nz['seed_generator']}; base seed {nz['base_seed']}); every "
         "column of a case uses the same seeds. Each run's ratio is to the clairvoyant run "
         "with the same seed and game; the tables give means over the seeds with 95 % "
         "Student-t intervals [lo, hi]; k/n = seeds that collide. The geometric mean per "
         "column is computed per seed index j over the ranked cases (G_j) and reported as "
         "the mean of G_j with its interval.", "",
         "### Ratio to the clairvoyant reference, mean [95 % CI]", ""]
    L += _case_table(names, keys, nz["table"], lambda e: _ci(e["ratio"]) + (
        f" **C {e['collisions']}/{e['n']}**" if e["collisions"] else ""))
    L += ["", "### ∫|τ_T| dt [N·m·s], mean [95 % CI]", "",
          *_case_table(names, keys, nz["table"], lambda e: _ci(e["int_abs_tau_t"]))]
    L += ["", "### Per column, over the ranked cases", "",
          "| column | geometric mean of the ratio, mean of G_j [95 % CI] | max case-mean ratio "
          "| at | colliding runs | where agreement (same seed) does not |",
          "|---|---|---|---|---|---|"]
    for k, name in zip(keys, names, strict=True):
        s = nz["summary"][k]
        at = "–" if s["max_case"] is None else f"{s['max_case'][0]} {s['max_case'][1]:g}"
        L.append(f"| {name} | {_ci(s['geomean_ratio'], 4)} | {_r(s['max_ratio'], 4)} | {at} "
                 f"| {s['collisions']} | {len(s['collisions_where_agreement_does_not'])} |")
    return [*L, ""]


def _paper_table(rows: Sequence[EvalRow]) -> list[str]:
    head = ["mode", "w_HR", "w_AR0", "policy", "collision", "clearance [m]", "∫|τ_T|dt [N·m·s]",
            "max|τ_T| [N·m]", "RMS lat. err. [m]", "final w_AR", "w_AR at obstacle", "return",
            "max Nash gap"]
    keys = ["mode", "w_hr", "w_ar0", "policy", "collision", "min_clearance", "int_abs_tau_t",
            "max_abs_tau_t", "rms_lat_err_human", "final_w_AR", "w_AR_at_obstacle", "return",
            "max_nash_gap"]
    return Table(head, [[_fmt(r.metric(k)) for k in keys] for r in rows]).lines()


def _paper(res: Mapping[str, Any]) -> list[str]:
    L = ["## The paper's Figs 9/10: the learned policy (ddpg)", "",
         "The paper's claims about the learned policy (Fig. 10 and the mirrored cases), and "
         "two of this evaluation's own on the held-out humans. `agreement` is the bound with "
         "the automation's weights equal to the human's from the start.", "",
         "| | claim | numbers |", "|---|---|---|"]
    for c in res["claims"]:
        nums = "; ".join(f"{k}: " + (", ".join(f"{kk} {_fmt(vv)}" for kk, vv in v.items())
                                    if isinstance(v, dict) else _fmt(v))
                         for k, v in c["numbers"].items())
        L.append(f"| {MARK[c['holds']]} | {c['claim']} | {nums} |")
    failed = [c for c in res["claims"] if not c["holds"]]
    L.append("")
    if failed:
        L.append(f"**{len(failed)} of {len(res['claims'])} claims fail** on this checkpoint "
                 "(numbers above; they are reported as measured, not tuned away).")
    else:
        L.append(f"All {len(res['claims'])} claims hold on this checkpoint.")
    dist = res["checkpoint"].get("episode_distribution") or {}
    if "population" in dist:
        first = (f"Trained over the population `{dist['population']}` (its "
                 f"{dist.get('split')} split, drivers.md), not over the model driver; the "
                 f"held-out humans w_HR = {res['held_out_w_hr']} are the model driver here")
    else:
        first = (f"Training distribution: modes {dist.get('modes')}, human w_HR uniform on "
                 f"{dist.get('w_hr_bands')}, initial w_AR uniform on "
                 f"{dist.get('w_ar0_range')}. Held-out humans w_HR = {res['held_out_w_hr']} "
                 f"lie outside that support ({res['held_out_outside_training_support']})")
    L += ["", first + "; humans with 0.24 < w_HR < 0.76 "
          "have a preferred path r̄_H that passes the obstacle by less than the collision "
          "half-width, so there even agreement collides.", ""]
    for group, title in (("fig10", "Fig. 10 cases (the neutral row is the Fig. 9 case)"),
                         ("mirrored", "Mirrored cases"), ("held_out", "Held-out humans")):
        L += [f"### {title}", ""]
        L += _paper_table([r for r in res["rows"] if r.group == group])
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
    return L


def _previous(prev: Mapping[str, Any] | None) -> str:
    if not prev:
        return ""
    return (f"; ddpg (previous): `{prev['path']}` (SHA-256 `{str(prev['sha256'])[:16]}…`, "
            f"{prev['episodes_done']} episodes, seed {prev['seed']})")


def report_markdown(res: Mapping[str, Any], figs: Mapping[str, str]) -> str:
    """evaluation.md: claims with verdicts and numbers, tables, figures."""
    ck = res["checkpoint"]
    L = ["# Intent adaptation: evaluation of the policies", ""]
    L.append(f"DDPG checkpoint `{ck['path']}` (SHA-256 `{str(ck['sha256'])[:16]}…`, "
             f"{ck['episodes_done']} episodes, seed {ck['seed']}"
             + (f", trained in {ck['training_s']:.0f} s" if ck.get("training_s") else "") + ")"
             + _previous(res.get("previous_checkpoint")) + ".")
    L += ["", "Every run: exact equilibrium (certified: KKT residual and Nash gap per update), "
          "linear plant, decisions every 200 plant steps (0.4 s) from k = 200. Policies: fixed, "
          "rule (eq. 11), ddpg, ddpg (previous), bisection, infer (the intent filter's "
          "estimate of w_HR) and "
          f"the {res['standard']['clairvoyant_label']}; agreement is the bound with w_AR = w_HR "
          "from the start. Settings: " + ", ".join(f"{k} = {v}" for k, v in
                                                  res["settings"].items()) + ".", ""]
    if res.get("project_claims"):
        L += _bounded("project", res["project_claims"])
    L += _bounded("acceptance", res["acceptance"])
    L += _standard(res["standard"])
    L += _noise(res["noise"], res["standard"])
    if res.get("claims"):
        L += _paper(res)
    L += ["## Figures", ""]
    for name, f in figs.items():
        L += [f"![{name}]({f})", ""]
    L += ["`evaluation.json` holds every number (each run's row, with its w_AR at the "
          "decisions); re-running `hsc-verify evaluate` with the same settings on this "
          f"checkpoint reproduces it to relative {res['tolerance']['rtol']:g}.", ""]
    return "\n".join(L)
