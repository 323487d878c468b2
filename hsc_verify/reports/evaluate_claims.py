"""This project's claims about the learned policy (issue 11), from the measured tables.

The paper's claims (:func:`~hsc_verify.reports.evaluate_tables.paper_claims`)
compare the learned policy with the fixed weight and the paper's rule only,
both weak. These claims rank it against the training-free bisection, the
intent filter (``infer``) and the clairvoyant reference, on the standard case
set of adaptation.md (noise off and on), and say how far it is from them:

- *acceptance*: the issue's bounds, each with a verdict;
- *report*: a distance, measured and stated without a bound (``holds`` None).

Every number is read from :func:`~hsc_verify.reports.evaluate_tables.standard_table`
and :func:`~hsc_verify.reports.evaluate_tables.noise_table`; nothing is
simulated here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from .evaluate_tables import geomean, ratio

__all__ = ["PROJECT_CLAIMS", "project_claims"]

#: id -> (bound or None, kind, text). A claim with a bound holds when measured
#: <= bound, except ``ddpg.vs_bisection`` (strictly below: it must *beat* it).
PROJECT_CLAIMS: dict[str, tuple[float | None, str, str]] = {
    "ddpg.vs_bisection": (1.0, "acceptance", "ddpg beats bisection on every ranked case "
                          "(agreement does not collide), noise off: maximum of ∫|τ_T| ddpg / "
                          "∫|τ_T| bisection"),
    "ddpg.off.geomean": (1.4, "acceptance", "ddpg, noise off: geometric mean of the ratio to "
                         "the clairvoyant reference over the ranked cases"),
    "ddpg.noise.geomean": (1.5, "acceptance", "ddpg, noise on: geometric mean of the ratio "
                           "(mean of the per-seed geometric means G_j)"),
    "ddpg.no_extra_collision": (0.0, "acceptance", "ddpg collides nowhere agreement does not "
                                "(noise off, all cases): cases where it does"),
    "ddpg.noise.no_extra_collision": (0.0, "acceptance", "ddpg, noise on: runs that collide "
                                      "where agreement with the same seed does not"),
    "ddpg.off.max": (None, "report", "ddpg, noise off: maximum of the ratio to the "
                     "clairvoyant reference over the ranked cases"),
    "ddpg.vs_infer.geomean": (None, "report", "ddpg vs infer, noise off: geometric mean over "
                              "the ranked cases of ∫|τ_T| ddpg / ∫|τ_T| infer"),
    "ddpg.vs_infer.range": (None, "report", "ddpg vs infer, noise off: smallest and largest "
                            "∫|τ_T| ddpg / ∫|τ_T| infer over the ranked cases"),
    "ddpg.noise.vs_infer": (None, "report", "ddpg vs infer, noise on: ratio of their "
                            "geometric-mean ratios to the clairvoyant"),
    "ddpg_previous.off.geomean": (None, "report", "ddpg (previous, format 1, no belief), "
                                  "noise off: geometric mean of the ratio (max in the note)"),
}


def _claim(cid: str, measured: float | None, note: str = "", complete: bool = True,
           text: str | None = None) -> dict[str, Any]:
    bound, kind, claim = PROJECT_CLAIMS[cid]
    ok = measured is not None and math.isfinite(measured)
    if bound is None or not ok:
        holds = None
    elif cid == "ddpg.vs_bisection":
        holds = bool(measured < bound)
    else:
        holds = bool(measured <= bound)
    mt = "not evaluated" if measured is None else (text or f"{measured:.4f}")
    bt = "–" if bound is None else (f"< {bound:g}" if cid == "ddpg.vs_bisection"
                                    else f"≤ {bound:g}")
    if not complete:
        note = ("on a subset of the standard set; " + note).rstrip("; ")
    return {"id": cid, "claim": claim, "kind": kind, "measured": measured, "bound": bound,
            "holds": holds, "measured_text": mt, "bound_text": bt, "note": note}


def _at(case: Any) -> str:
    return "" if case is None else f"at {case[0]} w_HR = {case[1]:g}"


def _versus(table: list[Mapping[str, Any]], a: str, b: str) -> list[tuple[float, str]]:
    """(∫ a / ∫ b, "mode w_HR") over the ranked cases."""
    return [(ratio(c["cells"][a]["int_abs_tau_t"], c["cells"][b]["int_abs_tau_t"]),
             f"{c['mode']} w_HR = {c['w_hr']:g}") for c in table
            if c["ranked"] and a in c["cells"] and b in c["cells"]]


def project_claims(standard: Mapping[str, Any], noise: Mapping[str, Any] | None,
                   complete: bool = True) -> list[dict[str, Any]]:
    """This project's claims about ``ddpg`` (see the module docstring).

    Parameters
    ----------
    standard
        The standard set's noise-off table (``table`` and ``summary``).
    noise
        The noise-on table, or None (those claims are not evaluated).
    complete
        The tables cover the whole standard set (else every note says subset).

    Returns
    -------
    list of dict
        {id, claim, kind, measured, bound, holds (None for reports and
        claims not evaluated), measured_text, bound_text, note}.
    """
    S, T = standard["summary"], standard["table"]
    out: list[dict[str, Any]] = []

    def add(cid: str, measured: float | None, note: str = "", text: str | None = None) -> None:
        out.append(_claim(cid, measured, note, complete, text))

    d = S.get("ddpg|true")
    vb = _versus(T, "ddpg|true", "bisection|true") if d else []
    worst = max(vb, default=None)
    add("ddpg.vs_bisection", None if worst is None else worst[0],
        "" if worst is None else f"worst at {worst[1]}; not better in: " + (
            ", ".join(f"{w} ({q:.3f})" for q, w in vb if q >= 1.0) or "none"))
    add("ddpg.off.geomean", d and d["geomean_ratio"],
        "" if d is None else f"over {d['n_ranked']} ranked cases")
    nz = None if noise is None else noise["summary"].get("ddpg|true")
    g = None if nz is None else nz["geomean_ratio"]
    add("ddpg.noise.geomean", None if g is None else g["mean"],
        "" if g is None else f"95 % CI [{g['lo']:.4f}, {g['hi']:.4f}] over {nz['n_seeds']} "
        f"seeds; max case-mean ratio {nz['max_ratio']:.4f} " + _at(nz["max_case"]))
    extra = None if d is None else d["collisions_where_agreement_does_not"]
    add("ddpg.no_extra_collision", None if extra is None else float(len(extra)),
        "; ".join(f"{m} w_HR = {w:g}" for m, w in extra or []),
        None if extra is None else str(len(extra)))
    ex = None if nz is None else nz["collisions_where_agreement_does_not"]
    add("ddpg.noise.no_extra_collision", None if ex is None else float(len(ex)),
        "; ".join(f"{m} w_HR = {w:g} seed {s}" for m, w, s in ex or []),
        None if ex is None else str(len(ex)))
    add("ddpg.off.max", d and d["max_ratio"], "" if d is None else _at(d["max_case"]))
    vi = _versus(T, "ddpg|true", "infer|true") if d else []
    add("ddpg.vs_infer.geomean", geomean([q for q, _ in vi]) if vi else None,
        "" if not vi else f"ddpg's geometric-mean ratio {d['geomean_ratio']:.4f} vs infer's "
        f"{S['infer|true']['geomean_ratio']:.4f}")
    lo, hi = (min(vi), max(vi)) if vi else (None, None)
    add("ddpg.vs_infer.range", None if hi is None else hi[0],
        "" if hi is None else f"from {lo[0]:.4f} ({lo[1]}) to {hi[0]:.4f} ({hi[1]})",
        None if hi is None else f"{lo[0]:.4f} – {hi[0]:.4f}")
    ni = None if noise is None else noise["summary"].get("infer|true")
    add("ddpg.noise.vs_infer", None if g is None or ni is None else
        g["mean"] / ni["geomean_ratio"]["mean"],
        "" if g is None or ni is None else f"ddpg {g['mean']:.4f}, infer "
        f"{ni['geomean_ratio']['mean']:.4f}")
    p = S.get("ddpg_previous|true")
    add("ddpg_previous.off.geomean", p and p["geomean_ratio"],
        "" if p is None else f"max {p['max_ratio']:.4f} " + _at(p["max_case"]))
    return out
