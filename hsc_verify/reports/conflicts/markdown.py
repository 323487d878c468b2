"""The report of ``hsc-verify conflicts``: claims derived from the data set, Markdown, JSON.

:func:`derive_claims` reads, per form, from the measured table alone which
modes and which policies resolve it and which do not:

- a (mode, policy) pair *resolves* a form when it has no collision at any of
  the form's severities (the no-conflict one included);
- a mode resolves it when every policy resolves it in that mode; a policy
  resolves it when it resolves it in every mode;
- among those resolving it, the *best* is the one with the lowest mean
  ∫|τ_T| dt over the form's conflict severities (severity index > 0; for a
  mode the mean over the policies too, for a policy over the modes too);
- the rest are listed with the severities at which they collide.

The claims are findings of the study, not pass/fail checks, except one:
:func:`worse_than_fixed` lists, per adaptive policy, the cells (form x
severity x mode) where it collides and the fixed automation does not; for
``robust`` (adaptation.md: it must stay safe where the model does not explain
the situation) an empty list is a check (issue 22's acceptance), for the
others it is a finding.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from ...studies.conflicts import METRICS
from .._report import Verdict

if TYPE_CHECKING:
    import xarray as xr

__all__ = ["derive_claims", "markdown", "payload", "worse_than_fixed"]

#: The policies for which "no collision where fixed has none" is a check, not a finding.
MUST_NOT_BE_WORSE = ("robust",)


def _form_arrays(ds: xr.Dataset, form: str) -> dict[str, Any]:
    """The valid severities of a form and its (severity, mode, policy) arrays."""
    d = ds.sel(conflict=form)
    valid = ~np.isnan(d["severity_value"].values)  # (inf: detect_distance none)
    sev = d["severity"].values[valid]
    conflict = sev > 0
    if not conflict.any():
        conflict = np.ones_like(conflict)
    return {"labels": [str(s) for s in d["severity_label"].values[valid]],
            "coll": d["collision"].values[valid] > 0.5,
            "tau": d["int_abs_tau_t"].values[valid],
            "clr": d["min_clearance"].values[valid], "conflict": conflict}


def _best(names: Sequence[str], ok: Sequence[bool], score: Sequence[float]) -> str | None:
    """The name with the least score among those ok; scores within 1e-9 (relative)
    of the least are a tie, won by the first in ``names`` (a policy that chose
    what another chose scores the same up to rounding, which must not pick it)."""
    cand = [(s, n) for n, o, s in zip(names, ok, score, strict=True) if o]
    if not cand:
        return None
    least = min(s for s, _ in cand)
    return next(n for s, n in cand if s <= least + 1e-9 * abs(least))


def derive_claims(ds: xr.Dataset) -> list[Verdict]:
    """Per form: the modes, policies and pairs that resolve it, the best ones, and the rest.

    Parameters
    ----------
    ds
        The study's data set.

    Returns
    -------
    list of Verdict
        One finding per ``conflict``, in order: it passes when a mode × policy
        pair resolves the form; its record (the JSON) has the keys ``form``,
        ``title``, ``agent``, ``key``, ``modes_resolving``, ``best_mode``,
        ``policies_resolving``, ``best_policy``, ``pairs_resolving``,
        ``best_pair``, ``not_resolved``, ``mode_mean_int_abs_tau_t``,
        ``policy_mean_int_abs_tau_t``.
    """
    modes = [str(m) for m in ds["mode"].values]
    pols = [str(p) for p in ds["policy"].values]
    out = []
    for form in (str(c) for c in ds["conflict"].values):
        a = _form_arrays(ds, form)
        coll, tau, clr, cs = a["coll"], a["tau"], a["clr"], a["conflict"]
        pair_ok = ~coll.any(axis=0)  # (mode, policy)
        pair_tau = tau[cs].mean(axis=0)
        mode_ok, pol_ok = pair_ok.all(axis=1), pair_ok.all(axis=0)
        mode_tau, pol_tau = pair_tau.mean(axis=1), pair_tau.mean(axis=0)
        pairs = [(m, p) for m in range(len(modes)) for p in range(len(pols))]
        best = _best([f"{m}|{p}" for m, p in pairs], [pair_ok[m, p] for m, p in pairs],
                     [pair_tau[m, p] for m, p in pairs])
        best_pair = None
        if best is not None:
            m, p = (int(v) for v in best.split("|"))
            best_pair = {"mode": modes[m], "policy": pols[p],
                         "mean_int_abs_tau_t": float(pair_tau[m, p]),
                         "min_clearance": float(np.min(clr[:, m, p]))}
        d = ds.sel(conflict=form)
        out.append(Verdict(form, best or "none", "no collision at any severity",
                           best is not None, str(d["title"].values), finding=True, record={
            "form": form, "title": str(d["title"].values), "agent": str(d["agent"].values),
            "key": str(d["key"].values), "severities": a["labels"],
            "modes_resolving": [modes[m] for m in range(len(modes)) if mode_ok[m]],
            "best_mode": _best(modes, list(mode_ok), list(mode_tau)),
            "policies_resolving": [pols[p] for p in range(len(pols)) if pol_ok[p]],
            "best_policy": _best(pols, list(pol_ok), list(pol_tau)),
            "pairs_resolving": [{"mode": modes[m], "policy": pols[p]} for m, p in pairs
                                if pair_ok[m, p]],
            "best_pair": best_pair,
            "not_resolved": [{"mode": modes[m], "policy": pols[p],
                              "collides_at": [lab for lab, c in
                                              zip(a["labels"], coll[:, m, p], strict=True)
                                              if c]}
                             for m, p in pairs if not pair_ok[m, p]],
            "mode_mean_int_abs_tau_t": {modes[m]: float(mode_tau[m])
                                        for m in range(len(modes))},
            "policy_mean_int_abs_tau_t": {pols[p]: float(pol_tau[p]) for p in range(len(pols))},
        }))
    return out


def worse_than_fixed(ds: xr.Dataset) -> list[Verdict]:
    """Per policy but ``fixed``: the form x severity x mode cells where it collides and the
    fixed automation does not (empty: it is nowhere less safe). A check for the policies
    of :data:`MUST_NOT_BE_WORSE`, a finding for the others; nothing when ``fixed`` is not
    among the policies."""
    pols = [str(p) for p in ds["policy"].values]
    if "fixed" not in pols:
        return []
    f = pols.index("fixed")
    modes = [str(m) for m in ds["mode"].values]
    out = []
    for p, name in enumerate(pols):
        if p == f:
            continue
        cells = []
        for form in (str(c) for c in ds["conflict"].values):
            a = _form_arrays(ds, form)
            bad = a["coll"][:, :, p] & ~a["coll"][:, :, f]  # (severity, mode)
            cells += [f"{form} {a['labels'][s] or 'none'} {modes[m]}"
                      for s, m in zip(*np.nonzero(bad), strict=True)]
        finding = name not in MUST_NOT_BE_WORSE
        out.append(Verdict(f"{name}.no_collision_where_fixed_has_none", str(len(cells)),
                           "0 cells", not cells,
                           f"{name} collides nowhere the fixed automation does not "
                           "(form × severity × mode)", finding=finding,
                           record={"policy": name, "kind": "finding" if finding else "check",
                                   "passed": not cells, "cells": cells}))
    return out


def _records(ds: xr.Dataset) -> list[dict[str, Any]]:
    """Every cell of the table: form, severity, mode, policy and the metrics."""
    rows = []
    for form in (str(c) for c in ds["conflict"].values):
        d = ds.sel(conflict=form)
        for s, lab, val, var in zip(d["severity"].values, d["severity_label"].values,
                                    d["severity_value"].values, d["variant"].values,
                                    strict=True):
            if not math.isfinite(val) and lab == "":
                continue
            for m in ds["mode"].values:
                for p in ds["policy"].values:
                    c = d.sel(severity=s, mode=m, policy=p)
                    row = {"conflict": form, "severity": int(s), "severity_label": str(lab),
                           "severity_value": float(val), "variant": int(var), "mode": str(m),
                           "policy": str(p)}
                    for k in METRICS:
                        v = float(c[k])
                        row[k] = (bool(v > 0.5) if k == "collision" and math.isfinite(v)
                                  else (v if math.isfinite(v) else None))
                    rows.append(row)
    return rows


def payload(ds: xr.Dataset, claims: list[Verdict], safety: list[Verdict],
            figures: Sequence[tuple[str, str, str]]) -> dict[str, Any]:
    """The object written to ``conflicts.json``: settings, counts, claims, the safety
    verdicts (:func:`worse_than_fixed`), every run."""
    from ..._version import __version__

    keys = ("n_runs", "n_trace_runs", "n_distinct_configurations", "wall_seconds",
            "seconds_per_run", "backend", "n_jobs", "policies", "ddpg_checkpoint",
            "ddpg_checkpoint_sha256", "w_HR", "w_AR0", "plant", "solver",
            "no_conflict_shared", "driver")
    return {"title": "hsc_verify conflict study (conflicts.md)", "version": __version__,
            "meta": {k: ds.attrs[k] for k in keys if k in ds.attrs},
            "forms": [str(c) for c in ds["conflict"].values],
            "modes": [str(m) for m in ds["mode"].values],
            "policies": [str(p) for p in ds["policy"].values],
            "claims": claims, "safety": safety, "runs": _records(ds),
            "figures": [f for _, f, _ in figures], "config_toml": ds.attrs["config_toml"]}


def _n(n: int, one: str, many: str | None = None) -> str:
    return f"{n} {one if n == 1 else (many or one + 's')}"


def _cell(coll: float, tau: float, clr: float) -> str:
    if not math.isfinite(tau):
        return "–"
    s = f"{tau:.3g} / {clr:+.2f} m"
    return f"**✗ {s}**" if coll > 0.5 else s


def _list(v: Sequence[str]) -> str:
    return ", ".join(v) if v else "none"


def _claims_table(claims: list[Verdict]) -> list[str]:
    L = ["| form | agent | modes that resolve it (every policy) | best mode | policies that "
         "resolve it (every mode) | best policy | best mode × policy: ∫\\|τ_T\\| dt, min "
         "clearance | not resolved: collisions at |", "|---|---|---|---|---|---|---|---|"]
    for c in (v.record for v in claims):
        bp = c["best_pair"]
        bm, bpol = c["best_mode"], c["best_policy"]
        best_m = "none" if bm is None else (
            f"{bm} ({c['mode_mean_int_abs_tau_t'][bm]:.3g} N·m·s)")
        best_p = "none" if bpol is None else (
            f"{bpol} ({c['policy_mean_int_abs_tau_t'][bpol]:.3g} N·m·s)")
        pair = "none" if bp is None else (
            f"{bp['mode']} × {bp['policy']}: {bp['mean_int_abs_tau_t']:.3g} N·m·s, "
            f"{bp['min_clearance']:+.2f} m")
        bad = "; ".join(f"{r['mode']} × {r['policy']} ({', '.join(r['collides_at'])})"
                        for r in c["not_resolved"]) or "–"
        L.append(f"| {c['title']} | {c['agent']} | {_list(c['modes_resolving'])} | {best_m} | "
                 f"{_list(c['policies_resolving'])} | {best_p} | {pair} | {bad} |")
    return L


def _form_table(ds: xr.Dataset, form: str) -> list[str]:
    d = ds.sel(conflict=form)
    pols = [str(p) for p in ds["policy"].values]
    L = ["| severity | mode | " + " | ".join(pols) + " |", "|---|---|" + "---|" * len(pols)]
    for s, lab, val in zip(d["severity"].values, d["severity_label"].values,
                           d["severity_value"].values, strict=True):
        if lab == "" and not math.isfinite(val):
            continue
        for m in ds["mode"].values:
            c = d.sel(severity=s, mode=m)
            cells = [_cell(float(c["collision"].sel(policy=p)),
                           float(c["int_abs_tau_t"].sel(policy=p)),
                           float(c["min_clearance"].sel(policy=p))) for p in pols]
            L.append(f"| {lab} | {m} | " + " | ".join(cells) + " |")
    return L


def markdown(ds: xr.Dataset, claims: list[Verdict], safety: list[Verdict],
             figures: Sequence[tuple[str, str, str]]) -> str:
    """The text of ``conflicts.md``."""
    a = ds.attrs
    n_modes, n_pols = ds.sizes["mode"], ds.sizes["policy"]
    ck = a.get("ddpg_checkpoint")
    drv = (f" The simulated driver is the `{a['driver']}` family of drivers.md, not the "
           "automation's model." if "driver" in a else "")
    L = ["# Conflicts beyond the weights: perception, timing, road disturbances", "",
         f"hsc_verify {a['hsc_verify_version']}.{drv} In each of {_n(n_modes, 'mode')} "
         f"({', '.join(map(str, ds['mode'].values))}), the human and the automation in weight "
         f"agreement (human w_HR = {a['w_HR']:g}, automation starting at w_AR = "
         f"{a['w_AR0']:g}) under {_n(ds.sizes['conflict'], 'conflict form')} with "
         f"{_n(n_pols, 'policy', 'policies')} ({a['policies'].replace(' ', ', ')}). "
         f"**{a['n_runs']} closed-loop runs** ({a['n_distinct_configurations']} distinct "
         f"configurations × {_n(n_modes, 'mode')} × {_n(n_pols, 'policy', 'policies')}) in "
         f"**{a['wall_seconds']:.1f} s** wall ({a['backend']} backend, "
         f"{1e3 * a['seconds_per_run']:.0f} ms per run in the workers), plus "
         f"{a['n_trace_runs']} runs again for the time histories. Every run: exact "
         f"equilibrium, linear plant, certified (Nash gap at every update).", "",
         f"Settings: v_x = {a['config.plant.v_x']:g} m/s, obstacle at X = "
         f"{a['config.scenario.obstacle_x']:g} m, path offset {a['config.scenario.offset']:g} m, "
         f"game update every {a['config.mpc.dt']:g} s, plant step {a['config.mpc.sim_dt']:g} s, "
         f"a policy decision every {a['config.adapt.hold_steps']} plant steps, "
         f"{a['config.scenario.duration']:g} s per run; the whole configuration is the "
         "`config_toml` attribute of `conflicts.nc`.", "",
         f"Deduplication: {a['no_conflict_shared']}.", ""]
    if ck:
        L += [f"DDPG policy: checkpoint `{ck}` (sha256 `{a.get('ddpg_checkpoint_sha256')}`).",
              ""]
    L += ["The conflicts (conflicts.md); severity 0 is \"no conflict\":", "",
          "| form | agent | key | severities | also set |", "|---|---|---|---|---|"]
    for form in (str(c) for c in ds["conflict"].values):
        d = ds.sel(conflict=form)
        labs = [str(s) for s in d["severity_label"].values if str(s)]
        L.append(f"| {d['title'].values} | {d['agent'].values} | `{d['key'].values}` | "
                 f"{', '.join(labs)} | {d['fixed_keys'].values or '–'} |")
    L += ["", "## Claims (from the measured table)", "",
          "A mode × policy pair resolves a form when it has no collision at any of the "
          "form's severities; a mode resolves it when every policy does in that mode, a "
          "policy when it does in every mode. \"Best\": the lowest mean ∫|τ_T| dt over the "
          "form's conflict severities among those that resolve it (for a mode also over "
          "the policies, for a policy over the modes). These are findings, not pass/fail "
          "checks.", ""]
    L += _claims_table(claims)
    L += ["", "## Collisions where the fixed automation has none", "",
          "Per policy, the form × severity × mode cells where it collides and the fixed "
          "automation (the paper's non-adaptive case) does not. For robust this is a check "
          "(adaptation.md: it must stay safe when the model does not explain the situation); "
          "for the others a finding.", "",
          "| policy | kind | cells | verdict | where |", "|---|---|---|---|---|"]
    for v in safety:
        kind = "finding" if v.finding else "check"
        mark = "✓" if v.passed else ("✗ finding" if v.finding else "✗ FAIL")
        L.append(f"| {v.record['policy']} | {kind} | {v.measured} | {mark} | "
                 f"{', '.join(v.record['cells']) or '–'} |")
    L += ["", "## Per-form results", "",
          "Each cell: ∫|τ_T| dt [N·m·s] / minimum clearance to the true obstacle [m]; "
          "**✗ bold**: collision.", ""]
    by_form: dict[str, list[tuple[str, str]]] = {}
    for form, f, cap in figures:
        by_form.setdefault(form, []).append((f, cap))
    for form in (str(c) for c in ds["conflict"].values):
        d = ds.sel(conflict=form)
        i = int(d["worst_severity"].values)
        L += [f"### {d['title'].values}", "",
              f"Agent: {d['agent'].values}; key `{d['key'].values}`"
              + (f"; also set: {d['fixed_keys'].values}" if str(d['fixed_keys'].values) else "")
              + f". Worst case: severity {d['severity_label'].sel(severity=i).values}, "
              f"{d['worst_mode'].values} mode, {d['worst_policy'].values} policy.", ""]
        L += _form_table(ds, form)
        L.append("")
        for f, cap in by_form.get(form, []):
            L += [f"![{cap}]({f})", "", f"*{cap}*", ""]
    return "\n".join(L)
