"""The report of ``hsc-verify friction``: claims derived from the data set, Markdown, JSON.

:func:`derive_claims` reads from the measured table alone, per speed, mode
and prediction model:

- a run is *safe* when it does not collide with the obstacle (game.md) and
  keeps control: its largest vehicle side-slip angle |beta| = |atan2(v_y, v_x)|
  stays at or below ``beta_max`` (default 0.1 rad, 5.7 deg: the runs at
  mu = 1 stay below 0.002 rad, a spinning car passes 0.5 rad), and its solve
  did not fail;
- ``first_unsafe_mu``: the highest friction of the grid at which the run is
  unsafe (None: safe everywhere); ``safe_down_to_mu``: the lowest friction
  down to which every run from the top of the grid is safe;
- the cells where the linear game's plan is unsafe and the nonlinear game's
  safe (the nonlinear game *keeps* it), and the reverse;
- clearance, side-slip and integral of |tau_T| of both, and the nonlinear
  game's certificate level (natural residual, sampled local Nash gap,
  fallbacks).

The claims are findings of the study, not pass/fail checks.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from ...studies.friction import METRICS
from .._report import Verdict

if TYPE_CHECKING:
    import xarray as xr

__all__ = ["BETA_MAX", "derive_claims", "markdown", "payload"]

#: Loss of control: largest |side-slip angle| above this, rad.
BETA_MAX = 0.1


def _safe(d: xr.Dataset, beta_max: float) -> np.ndarray:
    """Safe runs (mu axis) of a (v_x, mode, prediction) slice."""
    coll = d["collision"].values > 0.5
    failed = d["failed"].values > 0.5
    beta = d["max_abs_beta"].values
    return ~coll & ~failed & np.isfinite(beta) & (beta <= beta_max)


def _fnum(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def derive_claims(ds: xr.Dataset, beta_max: float = BETA_MAX) -> dict[str, Any]:
    """The study's claims from its data set (see the module docstring).

    Returns
    -------
    dict
        ``per_case``: one finding (:class:`Verdict`) per (v_x, mode, prediction),
        passed when it is safe on the whole grid, its record with the unsafe mu
        values, ``first_unsafe_mu`` and ``safe_down_to_mu``; ``newton_checked``:
        one finding per run re-run with Newton (passed: the same verdict); ``kept`` and
        ``lost``: the (mu, v_x, mode) cells where only the nonlinear (``kept``)
        or only the linear game (``lost``) is safe; ``linear_first_unsafe`` and
        ``nonlinear_first_unsafe`` per speed (the highest such mu over the
        modes); ``summary`` numbers.
    """
    mus = ds["mu"].values
    order = np.argsort(-mus)  # from the highest friction down
    preds = [str(p) for p in ds["prediction"].values]
    per_case, first = [], {p: {} for p in preds}
    for v in ds["v_x"].values:
        for mode in ds["mode"].values:
            for pred in preds:
                d = ds.sel(v_x=v, mode=mode, prediction=pred)
                ok = _safe(d, beta_max)
                unsafe = [float(mus[i]) for i in order if not ok[i]]
                down_to = None
                for i in order:
                    if not ok[i]:
                        break
                    down_to = float(mus[i])
                fu = unsafe[0] if unsafe else None
                per_case.append(Verdict(
                    f"{float(v):g} m/s {mode} {pred}", "none" if fu is None else f"μ {fu:g}",
                    f"safe (|β| ≤ {beta_max:g} rad, no collision) on the grid", fu is None,
                    finding=True, record={
                    "v_x": float(v), "mode": str(mode), "prediction": pred,
                    "unsafe_mu": unsafe, "first_unsafe_mu": fu, "safe_down_to_mu": down_to,
                    "collisions_mu": [float(mus[i]) for i in order
                                      if d["collision"].values[i] > 0.5],
                    "loss_of_control_mu": [float(mus[i]) for i in order
                                           if d["max_abs_beta"].values[i] > beta_max],
                    "failed_mu": [float(mus[i]) for i in order if d["failed"].values[i] > 0.5],
                }))
                cur = first[pred].get(float(v))
                if fu is not None and (cur is None or fu > cur):
                    first[pred][float(v)] = fu
                first[pred].setdefault(float(v), None)
    kept, lost = [], []
    if "linear" in preds and "nonlinear" in preds:
        for v in ds["v_x"].values:
            for mode in ds["mode"].values:
                sl = _safe(ds.sel(v_x=v, mode=mode, prediction="linear"), beta_max)
                sn = _safe(ds.sel(v_x=v, mode=mode, prediction="nonlinear"), beta_max)
                for i in order:
                    cell = {"mu": float(mus[i]), "v_x": float(v), "mode": str(mode)}
                    if not sl[i] and sn[i]:
                        kept.append(cell)
                    elif sl[i] and not sn[i]:
                        lost.append(cell)
    checked = []
    if "nonlinear" in preds:
        for v in ds["v_x"].values:
            for mode in ds["mode"].values:
                d = ds.sel(v_x=v, mode=mode, prediction="nonlinear")
                ok = _safe(d, beta_max)
                for i in order:
                    if not np.isfinite(d["check_failed"].values[i]):
                        continue
                    ck = d.isel(mu=i)
                    safe_ck = (float(ck["check_failed"]) < 0.5
                               and float(ck["check_collision"]) < 0.5
                               and float(ck["check_max_abs_beta"]) <= beta_max)
                    poor = float(d["poor_updates"].values[i])
                    agree = bool(ok[i]) == bool(safe_ck)
                    checked.append(Verdict(
                        f"μ {float(mus[i]):g} / {float(v):g} m/s / {mode}", bool(ok[i]),
                        "Newton's verdict", agree, finding=True, record={
                            "mu": float(mus[i]), "v_x": float(v), "mode": str(mode),
                            "poor_updates": int(poor) if math.isfinite(poor) else None,
                            "failed": bool(d["failed"].values[i] > 0.5),
                            "safe_cgmres": bool(ok[i]), "safe_newton": bool(safe_ck),
                            "beta_cgmres": _fnum(float(d["max_abs_beta"].values[i])),
                            "beta_newton": _fnum(float(ck["check_max_abs_beta"])),
                            "agree": agree}))
    return {"beta_max": beta_max, "per_case": per_case, "kept": kept, "lost": lost,
            "newton_checked": checked,
            "linear_first_unsafe": first.get("linear", {}),
            "nonlinear_first_unsafe": first.get("nonlinear", {}),
            "summary": _summary(ds, beta_max)}


def _summary(ds: xr.Dataset, beta_max: float) -> dict[str, Any]:
    out: dict[str, Any] = {}
    preds = [str(p) for p in ds["prediction"].values]
    for pred in preds:
        d = ds.sel(prediction=pred)
        out[pred] = {
            "runs": int(d["collision"].size),
            "collisions": int(np.nansum(d["collision"].values > 0.5)),
            "losses_of_control": int(np.nansum(d["max_abs_beta"].values > beta_max)),
            "failed": int(np.nansum(d["failed"].values > 0.5)),
            "max_abs_beta": _fnum(float(np.nanmax(d["max_abs_beta"].values))),
            "min_clearance": _fnum(float(np.nanmin(d["min_clearance"].values))),
            "median_int_abs_tau_t": _fnum(float(np.nanmedian(d["int_abs_tau_t"].values))),
            "max_kkt_residual": _fnum(float(np.nanmax(d["max_kkt_residual"].values))),
            "max_nash_gap_rel": _fnum(float(np.nanmax(d["max_nash_gap_rel"].values))),
            "fallback_updates": int(np.nansum(d["fallback_updates"].values)),
            "median_solve_ms": _fnum(float(np.nanmedian(d["median_solve_ms"].values))),
        }
    if "linear" in preds and "nonlinear" in preds:
        lin, nl = ds.sel(prediction="linear"), ds.sel(prediction="nonlinear")
        both = (_safe(lin, beta_max) & _safe(nl, beta_max))
        dc = (nl["min_clearance"] - lin["min_clearance"]).values
        ratio = (nl["int_abs_tau_t"] / lin["int_abs_tau_t"]).values
        out["clearance_nonlinear_minus_linear_where_both_safe"] = {
            "min": _fnum(float(np.nanmin(dc[both]))) if both.any() else None,
            "max": _fnum(float(np.nanmax(dc[both]))) if both.any() else None}
        out["int_abs_tau_t_ratio_nonlinear_over_linear"] = {
            "median": _fnum(float(np.nanmedian(ratio))), "min": _fnum(float(np.nanmin(ratio))),
            "max": _fnum(float(np.nanmax(ratio)))}
    return out


def _records(ds: xr.Dataset) -> list[dict[str, Any]]:
    rows = []
    for mu in ds["mu"].values:
        for v in ds["v_x"].values:
            for mode in ds["mode"].values:
                for pred in ds["prediction"].values:
                    c = ds.sel(mu=mu, v_x=v, mode=mode, prediction=pred)
                    row: dict[str, Any] = {"mu": float(mu), "v_x": float(v), "mode": str(mode),
                                           "prediction": str(pred)}
                    for k in METRICS:
                        x = float(c[k])
                        row[k] = (bool(x > 0.5) if k in ("collision", "failed")
                                  and math.isfinite(x) else _fnum(x))
                    rows.append(row)
    return rows


def payload(ds: xr.Dataset, claims: dict[str, Any], figures: Sequence[str]) -> dict[str, Any]:
    """The object written to ``friction.json``: settings, counts, claims, every run."""
    from ..._version import __version__

    keys = ("n_runs", "wall_seconds", "task_seconds", "backend", "n_jobs", "w_HR", "w_AR",
            "plant", "nonlinear_solver", "gap_every")
    return {"title": ds.attrs["title"], "version": __version__,
            "meta": {k: ds.attrs[k] for k in keys if k in ds.attrs},
            "mu": ds["mu"].values.tolist(), "v_x": ds["v_x"].values.tolist(),
            "modes": [str(m) for m in ds["mode"].values],
            "predictions": [str(p) for p in ds["prediction"].values],
            "claims": claims, "runs": _records(ds), "figures": list(figures),
            "config_toml": ds.attrs["config_toml"]}


def _mu_list(v: Sequence[float]) -> str:
    return ", ".join(f"{x:g}" for x in v) if v else "none"


def _claims_table(claims: dict[str, Any]) -> list[str]:
    L = ["| v_x [m/s] | mode | prediction | safe down to μ | first unsafe μ | collisions at μ |"
         " loss of control (\\|β\\| > β_max) at μ |", "|---|---|---|---|---|---|---|"]
    for c in (v.record for v in claims["per_case"]):
        sd = "—" if c["safe_down_to_mu"] is None else f"{c['safe_down_to_mu']:g}"
        fu = "—" if c["first_unsafe_mu"] is None else f"**{c['first_unsafe_mu']:g}**"
        failed = f" (solve failed at {_mu_list(c['failed_mu'])})" if c["failed_mu"] else ""
        L.append(f"| {c['v_x']:g} | {c['mode']} | {c['prediction']} | {sd} | {fu}{failed} | "
                 f"{_mu_list(c['collisions_mu'])} | {_mu_list(c['loss_of_control_mu'])} |")
    return L


def _speed_table(ds: xr.Dataset, v: float) -> list[str]:
    modes = [str(m) for m in ds["mode"].values]
    preds = [str(p) for p in ds["prediction"].values]
    head = " | ".join(f"{m} {p}" for m in modes for p in preds)
    L = [f"| μ | {head} |", "|---|" + "---|" * (len(modes) * len(preds))]
    for mu in ds["mu"].values:
        cells = []
        for m in modes:
            for p in preds:
                c = ds.sel(mu=mu, v_x=v, mode=m, prediction=p)
                if float(c["failed"]) > 0.5:
                    cells.append("failed")
                    continue
                s = (f"{float(c['min_clearance']):+.2f} m, β {float(c['max_abs_beta']):.3f}, "
                     f"{float(c['int_abs_tau_t']):.3g}")
                cells.append(f"**✗ {s}**" if float(c["collision"]) > 0.5 else s)
        L.append(f"| {float(mu):g} | " + " | ".join(cells) + " |")
    return L


def markdown(ds: xr.Dataset, claims: dict[str, Any], figures: Sequence[str]) -> str:
    """The Markdown report of the study."""
    a = ds.attrs
    s = claims["summary"]
    lf, nf = claims["linear_first_unsafe"], claims["nonlinear_first_unsafe"]
    L = ["# hsc_verify friction study (nonlinear_game.md)", "",
         f"{a['description']} {int(a['n_runs'])} runs in {float(a['wall_seconds']):.1f} s "
         f"({a['backend']}, n_jobs = {a['n_jobs']}). Grid: μ = "
         f"{_mu_list(ds['mu'].values.tolist())}; v_x = {_mu_list(ds['v_x'].values.tolist())}"
         f" m/s; modes {', '.join(str(m) for m in ds['mode'].values)}.", "",
         f"A run is *safe* when it does not collide and its largest side-slip angle |β| = "
         f"|atan2(v_y, v_x)| stays ≤ β_max = {claims['beta_max']:g} rad (loss of control "
         "beyond). Every claim below is read from the data set (`friction.nc`).", "",
         "## Claims", ""]
    preds = [str(p) for p in ds["prediction"].values]
    for v in ds["v_x"].values:
        fv = float(v)
        parts = []
        for pred, first in (("linear", lf), ("nonlinear", nf)):
            if pred not in preds:
                continue
            mu = first.get(fv)
            parts.append(f"the {pred} game's plan " + (
                "stays safe over the whole grid" if mu is None else
                f"stops being safe at μ = {mu:g} (the highest unsafe μ over the modes)"))
        L.append(f"- At {fv:g} m/s " + "; ".join(parts) + ".")
    kept, lost = claims["kept"], claims["lost"]

    def cells(cs: list[dict[str, Any]]) -> str:
        return ", ".join(f"μ {c['mu']:g} / {c['v_x']:g} m/s / {c['mode']}" for c in cs)

    if "linear" in preds and "nonlinear" in preds:
        L.append(f"- The nonlinear game keeps safe {len(kept)} cell(s) where the linear "
                 f"game's plan is not: {cells(kept) or 'none'}.")
        L.append(f"- The reverse (linear safe, nonlinear not): {len(lost)} cell(s)"
                 + (f": {cells(lost)}" if lost else "") + ".")
    ck = [v.record for v in claims["newton_checked"]]
    if ck:
        L.append(f"- {len(ck)} nonlinear run(s) had updates where the solver lagged the "
                 "equilibrium (natural residual > 0.05 rad) or stopped on a solver failure, "
                 "and were re-run with semismooth Newton: " + "; ".join(
                     f"μ {c['mu']:g} / {c['v_x']:g} m/s / {c['mode']}: "
                     + (f"{c['poor_updates']} poor updates, |β| {c['beta_cgmres']:.3g}"
                        if c["beta_cgmres"] is not None else "the run failed")
                     + " vs Newton "
                     + ("failed" if c["beta_newton"] is None else f"{c['beta_newton']:.3g}")
                     + f" rad ({'same verdict' if c['agree'] else 'VERDICTS DIFFER'})"
                     for c in ck) + ".")
    if "linear" in s and "nonlinear" in s:
        dc = s["clearance_nonlinear_minus_linear_where_both_safe"]
        r = s["int_abs_tau_t_ratio_nonlinear_over_linear"]
        both = ("no cell is safe with both" if dc["min"] is None else
                f"where both are safe the clearance differs by {dc['min']:+.3f} .. "
                f"{dc['max']:+.3f} m (nonlinear − linear)")
        tau = ("" if r["median"] is None else f"; ∫|τ_T| dt nonlinear / linear: median "
               f"{r['median']:.3g} (range {r['min']:.3g} .. {r['max']:.3g})")
        L.append(f"- {both[0].upper()}{both[1:]}{tau}.")
        n = s["nonlinear"]
        L.append(f"- The nonlinear game's runs: max natural residual {n['max_kkt_residual']:.3g}"
                 f" rad, max sampled Nash gap / max(1, J) {n['max_nash_gap_rel']:.3g}, "
                 f"{n['fallback_updates']} Newton fallbacks, {n['failed']} failed runs, median "
                 f"solve {n['median_solve_ms']:.3g} ms per update; largest side-slip: linear "
                 f"{s['linear']['max_abs_beta']:.3g} rad, nonlinear {n['max_abs_beta']:.3g} rad.")
    L += ["", "## Per case", "", *_claims_table(claims)]
    for v in ds["v_x"].values:
        L += ["", f"## v_x = {float(v):g} m/s: clearance, max |β| [rad], ∫|τ_T| dt [N m s]",
              "", "(**✗**: collision)", "", *_speed_table(ds, float(v))]
    L += ["", "## Figures", ""]
    for f in figures:
        L += [f"![{f}]({f})", ""]
    return "\n".join(L) + "\n"
