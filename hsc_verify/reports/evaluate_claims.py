"""This project's claims about the learned policy (issue 11) and the robust policy
(issue 22), from the measured tables.

The paper's claims (:func:`~hsc_verify.reports.evaluate_tables.paper_claims`)
compare the learned policy with the fixed weight and the paper's rule only,
both weak. These claims rank it against the training-free bisection, the
intent filter (``infer``) and the clairvoyant reference, on the standard case
set of adaptation.md (noise off and on), and say how far it is from them:

- *acceptance*: the issue's bounds, each with a verdict;
- *report*: a distance, measured and stated without a bound (``holds`` None).

``robust`` is ranked against ``infer`` on the same cases: with the exact game
driver (the standard set) the model explains the driver, and safety against
other drivers (the population study) must not cost this matched case more
than 5 % (geometric mean).

Every number is read from :func:`~hsc_verify.reports.evaluate_tables.standard_table`
and :func:`~hsc_verify.reports.evaluate_tables.noise_table`; nothing is
simulated here.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

from ..studies.tables import rows
from ._report import Bound, Verdict
from .evaluate_tables import geomean, ratio

__all__ = ["ACCEPTANCE", "PROJECT_CLAIMS", "TIE_RTOL", "Bound", "acceptance_claims", "bounds",
           "project_claims"]

#: Relative slack of "never worse than bisection" (equal runs differ by rounding only).
TIE_RTOL = 1e-9
_ROW = re.compile(r"(\S+)\s+(–|[≤<] \S+)\s+(\S+)\s+(.*)")


def bounds(text: str) -> Mapping[str, Bound]:
    """The claims of a plain-text table (:func:`hsc_verify.studies.tables.rows`):
    ``id  bound  kind  text`` a line, the bound ``≤ v``, ``< v`` (strict), ``≤ v~``
    (up to :data:`TIE_RTOL`) or ``–`` (none)."""
    return MappingProxyType({cid: Bound(
        None if b == "–" else float(b[2:].rstrip("~")), kind, claim, strict=b[0] == "<",
        slack=TIE_RTOL if b.endswith("~") else 0.0)
        for cid, b, kind, claim in rows(text, _ROW, "a claim")})


#: The bounds of the intent filter's acceptance (issue 10).
ACCEPTANCE = bounds("""
infer.off.geomean               ≤ 1.15  acceptance  infer, noise off, complete information:
                                                    geometric mean of the ratio over the ranked
                                                    cases
infer.off.max                   ≤ 2.0   acceptance  infer, noise off, complete information:
                                                    maximum of the ratio over the ranked cases
infer.fig10.neutral             ≤ 1.4   acceptance  infer, Fig. 10 case neutral (w_HR = 0.2,
                                                    w_AR0 = 0.8): ratio
infer.fig10.active_safety       ≤ 1.03  acceptance  infer, Fig. 10 case active_safety: ratio
infer.fig10.assistive           ≤ 1.03  acceptance  infer, Fig. 10 case assistive: ratio
infer.mirrored.neutral          ≤ 1.4   extension   infer, mirrored Fig. 10 case neutral (w_HR =
                                                    0.8, w_AR0 = 0.2): ratio
infer.mirrored.active_safety    ≤ 1.03  extension   infer, mirrored case active_safety: ratio
infer.mirrored.assistive        ≤ 1.03  extension   infer, mirrored case assistive: ratio
infer.vs_bisection              ≤ 1.0~  acceptance  infer never worse than bisection: maximum
                                                    over the ranked cases of ∫|τ_T| infer /
                                                    ∫|τ_T| bisection
infer.no_extra_collision        ≤ 0.0   acceptance  infer collides nowhere agreement does not
                                                    (noise off, all cases): cases where it does
infer.noise.geomean             ≤ 1.2   acceptance  infer, noise on, complete information:
                                                    geometric mean of the ratio (mean over seeds)
infer.noise.no_extra_collision  ≤ 0.0   extension   infer, noise on: runs that collide where
                                                    agreement with the same seed does not
infer.belief.off.geomean        ≤ 1.3   aim         infer, belief game, noise off: geometric mean
                                                    of the ratio (to the clairvoyant in the
                                                    belief game)
infer.belief.noise.geomean      ≤ 1.3   aim         infer, belief game, noise on: geometric mean
                                                    of the ratio (mean over seeds)
""")
#: This project's claims about the learned policy (issue 11).
PROJECT_CLAIMS = bounds("""
ddpg.vs_bisection              < 1.0  acceptance  ddpg beats bisection on every ranked case
                                                  (agreement does not collide), noise off:
                                                  maximum of ∫|τ_T| ddpg / ∫|τ_T| bisection
ddpg.off.geomean               ≤ 1.4  acceptance  ddpg, noise off: geometric mean of the ratio to
                                                  the clairvoyant reference over the ranked cases
ddpg.noise.geomean             ≤ 1.5  acceptance  ddpg, noise on: geometric mean of the ratio
                                                  (mean of the per-seed geometric means G_j)
ddpg.no_extra_collision        ≤ 0.0  acceptance  ddpg collides nowhere agreement does not (noise
                                                  off, all cases): cases where it does
ddpg.noise.no_extra_collision  ≤ 0.0  acceptance  ddpg, noise on: runs that collide where
                                                  agreement with the same seed does not
ddpg.off.max                   –      report      ddpg, noise off: maximum of the ratio to the
                                                  clairvoyant reference over the ranked cases
ddpg.vs_infer.geomean          ≤ 1.05 acceptance  ddpg stays within 1.05x of infer against the
                                                  model driver (issue 23), noise off: geometric
                                                  mean over the ranked cases of ∫|τ_T| ddpg /
                                                  ∫|τ_T| infer
ddpg.vs_infer.range            –      report      ddpg vs infer, noise off: smallest and largest
                                                  ∫|τ_T| ddpg / ∫|τ_T| infer over the ranked
                                                  cases
ddpg.noise.vs_infer            –      report      ddpg vs infer, noise on: ratio of their
                                                  geometric-mean ratios to the clairvoyant
ddpg_previous.off.geomean      –      report      ddpg (previous, format 2, trained on the
                                                  model driver), noise off: geometric mean of
                                                  the ratio (max in the note)
robust.vs_infer.geomean        ≤ 1.05 acceptance  robust costs the matched driver nothing
                                                  (issue 22), noise off: geometric mean over
                                                  the ranked cases of ∫|τ_T| robust /
                                                  ∫|τ_T| infer
robust.no_extra_collision      ≤ 0.0  acceptance  robust collides nowhere agreement does not
                                                  (noise off, all cases): cases where it does
robust.noise.vs_infer          –      report      robust vs infer, noise on: ratio of their
                                                  geometric-mean ratios to the clairvoyant
""")


def _at(case: Any) -> str:
    return "" if case is None else f"at {case[0]} w_HR = {case[1]:g}"


def _versus(table: list[Mapping[str, Any]], a: str, b: str) -> list[tuple[float, str]]:
    """(∫ a / ∫ b, "mode w_HR") over the ranked cases."""
    return [(ratio(c["cells"][a]["int_abs_tau_t"], c["cells"][b]["int_abs_tau_t"]),
             f"{c['mode']} w_HR = {c['w_hr']:g}") for c in table
            if c["ranked"] and a in c["cells"] and b in c["cells"]]


def _extra(add: Any, cid: str, summary: Mapping[str, Any] | None) -> None:
    """The claim ``cid`` on a column's collisions where agreement does not collide."""
    ex = None if summary is None else summary["collisions_where_agreement_does_not"]
    add(cid, None if ex is None else float(len(ex)),
        "; ".join(f"{m} w_HR = {w:g}" + "".join(f" seed {s}" for s in seed)
                  for m, w, *seed in ex or []), None if ex is None else str(len(ex)))


def _noise_geomean(add: Any, cid: str, nz: Mapping[str, Any] | None) -> Any:
    """The claim ``cid`` on a column's noise-on geometric mean; returns that mean's stats."""
    g = None if nz is None else nz["geomean_ratio"]
    add(cid, None if g is None else g["mean"],
        "" if g is None else f"95 % CI [{g['lo']:.4f}, {g['hi']:.4f}] over {nz['n_seeds']} "
        f"seeds; max case-mean ratio {nz['max_ratio']:.4f} " + _at(nz["max_case"]))
    return g


def project_claims(standard: Mapping[str, Any], noise: Mapping[str, Any] | None,
                   complete: bool = True) -> list[Verdict]:
    """This project's claims about ``ddpg`` and ``robust`` (the module docstring), as
    :func:`acceptance_claims` (``holds`` None also for the reports)."""
    S, T = standard["summary"], standard["table"]
    out: list[Verdict] = []

    def add(cid: str, measured: float | None, note: str = "", text: str | None = None) -> None:
        out.append(PROJECT_CLAIMS[cid].claim(cid, measured, note, complete, text))

    d = S.get("ddpg|true")
    vb = _versus(T, "ddpg|true", "bisection|true") if d else []
    worst = max(vb, default=None)
    add("ddpg.vs_bisection", None if worst is None else worst[0],
        "" if worst is None else f"worst at {worst[1]}; not better in: " + (
            ", ".join(f"{w} ({q:.3f})" for q, w in vb if q >= 1.0) or "none"))
    add("ddpg.off.geomean", d and d["geomean_ratio"],
        "" if d is None else f"over {d['n_ranked']} ranked cases")
    nz = None if noise is None else noise["summary"].get("ddpg|true")
    g = _noise_geomean(add, "ddpg.noise.geomean", nz)
    _extra(add, "ddpg.no_extra_collision", d)
    _extra(add, "ddpg.noise.no_extra_collision", nz)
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
    rb = S.get("robust|true")
    vr = _versus(T, "robust|true", "infer|true") if rb else []
    add("robust.vs_infer.geomean", geomean([q for q, _ in vr]) if vr else None,
        "" if not vr else f"from {min(vr)[0]:.4f} ({min(vr)[1]}) to {max(vr)[0]:.4f} "
        f"({max(vr)[1]})")
    _extra(add, "robust.no_extra_collision", rb)
    nr = None if noise is None else noise["summary"].get("robust|true")
    gr = None if nr is None else nr["geomean_ratio"]
    add("robust.noise.vs_infer", None if gr is None or ni is None else
        gr["mean"] / ni["geomean_ratio"]["mean"],
        "" if gr is None or ni is None else f"robust {gr['mean']:.4f}, infer "
        f"{ni['geomean_ratio']['mean']:.4f}")
    return out


def acceptance_claims(standard: Mapping[str, Any], noise: Mapping[str, Any] | None,
                      complete: bool = True) -> list[Verdict]:
    """The intent filter's acceptance (issue 10), each claim from the measured tables.

    Parameters
    ----------
    standard
        :func:`standard_table`'s result (``table`` and ``summary``).
    noise
        :func:`noise_table`'s result, or None (no noise-on runs: those claims
        are "not evaluated", ``holds`` None).
    complete
        The tables cover the whole standard set (else every note says subset).

    Returns
    -------
    list of Verdict
        Acceptance verdicts (kind acceptance, their :class:`Bound`; ``passed``
        None when not evaluated); a claim holds when measured <= bound.
    """
    S, T = standard["summary"], standard["table"]
    out: list[Verdict] = []

    def add(cid: str, measured: float | None, detail: str = "",
            text: str | None = None) -> None:
        out.append(ACCEPTANCE[cid].claim(cid, measured, detail, complete, text))

    inf = S.get("infer|true")
    add("infer.off.geomean", inf and inf["geomean_ratio"],
        "" if inf is None else f"over {inf['n_ranked']} ranked cases")
    add("infer.off.max", inf and inf["max_ratio"], "" if inf is None else _at(inf["max_case"]))
    for group, w_hr in (("fig10", 0.2), ("mirrored", 0.8)):
        for mode in ("neutral", "active_safety", "assistive"):
            case = next((c for c in T if c["mode"] == mode and math.isclose(c["w_hr"], w_hr)),
                        None)
            add(f"infer.{group}.{mode}", None if case is None else
                case["cells"]["infer|true"]["ratio"])
    worse, worst = [], None
    for c in T:
        if not c["ranked"]:
            continue
        q = ratio(c["cells"]["infer|true"]["int_abs_tau_t"],
                  c["cells"]["bisection|true"]["int_abs_tau_t"])
        worst = q if worst is None else max(worst, q)
        if q > 1 + TIE_RTOL:
            worse.append(f"{c['mode']} w_HR = {c['w_hr']:g}: {q:.3f}")
    add("infer.vs_bisection", worst, "worse in: " + ", ".join(worse) if worse
        else "no ranked case worse")
    _extra(add, "infer.no_extra_collision", inf or None)
    nz = None if noise is None else noise["summary"].get("infer|true")
    _noise_geomean(add, "infer.noise.geomean", nz)
    _extra(add, "infer.noise.no_extra_collision", nz)
    b = S.get("infer|belief")
    add("infer.belief.off.geomean", b and b["geomean_ratio"],
        "" if b is None else f"max {b['max_ratio']:.4f} " + _at(b["max_case"]))
    nb = None if noise is None else noise["summary"].get("infer|belief")
    gb = None if nb is None else nb["geomean_ratio"]
    add("infer.belief.noise.geomean", None if gb is None else gb["mean"],
        "" if gb is None else f"95 % CI [{gb['lo']:.4f}, {gb['hi']:.4f}]")
    return out
