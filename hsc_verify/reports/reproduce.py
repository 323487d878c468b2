"""``hsc-verify reproduce``: the paper's Figs 4-7 and a report of its §4 claims.

Writes into ``--out DIR``:

- ``maps.nc``: the convention map of all three modes (:mod:`hsc_verify.maps.sweep`,
  :mod:`hsc_verify.maps.dataset`);
- ``fig4_maps.png`` (J_coop / J_comp heat maps, collision region, marked
  points) and ``fig4_values.png`` (the paper's view, V = -J surfaces);
- ``fig5_neutral.png``, ``fig6_assistive.png``, ``fig7_active_safety.png``: the
  three marked cases (w_HR = 1; w_AR = 0, 0.5, 1) of each mode;
- ``reproduce.md`` and ``reproduce.json``: every claim of the paper's §4 about
  Figs 4-7 and the properties of conventions.md on the default map, each with
  the number that decides it, its criterion, the verdict (✓/✗) and whether that
  verdict is the one the specification expects;
- with ``hsc-verify reproduce`` also the subdirectories of the other reports
  (``crosscheck/``, ``evaluate/``, ``conflicts/`` — the conflict study of
  conflicts.md, :mod:`hsc_verify.reports.conflicts` —, ``stability/``,
  ``passivity/``, ``estimation/``), linked from a section of ``reproduce.md``.

Exit status 0 when every verdict is the expected one, 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from ..config import Config
from ..maps.conventions import interaction_class, thresholds
from ..params import MODES
from ..scenario.obstacle import Scenario, preferred_path
from ..util.heartbeat import Heartbeat
from ..util.jsonable import jsonable
from ._report import Outcome, Verdict, paper_claim

__all__ = ["reproduce", "reproduce_command"]

#: Figure number of each mode's marked cases in the paper.
FIGURE_OF_MODE: Mapping[str, int] = MappingProxyType(
    {"neutral": 5, "assistive": 6, "active_safety": 7})
#: K_T values (N m/rad) of the role-swap study (property 6).
ROLE_SWAP_K_T = (1e3, 1e4, 1e5)
#: Grid of the role-swap study maps (small: the asymmetry is smooth in the weights).
ROLE_SWAP_GRID = 5
#: "Follows a path": |y - path| at the obstacle within this, m (a third of the
#: 1.8 m clearance margin of the 3.5 m offset; the cases measured are < 0.1 m).
PATH_TOL = 0.5
#: "Several times": conflict / agreement ratio of max |tau_T| at least this.
SEVERAL = 3.0


def _fmt(v: float, digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return str(v)
    return f"{v:.{digits}g}"


def _marked_runs(cfg: Config) -> dict[str, list[tuple[float, float, Any]]]:
    """For each mode the three marked runs (w_HR = 1) and their mirror images."""
    from ..sim import Setup, run
    from ..solvers.exact import ExactSolver
    from ..util.blas import blas_threads
    from .maps import MARKED_W_AR, MARKED_W_HR

    out: dict[str, list[tuple[float, float, Any]]] = {}
    with blas_threads(1):
        for mode in MODES:
            setup = Setup.build(cfg, mode)
            rows = []
            for w_ar in MARKED_W_AR:
                rows.append((MARKED_W_HR, w_ar, run(setup, MARKED_W_HR, w_ar, ExactSolver())))
                rows.append((1.0 - MARKED_W_HR, 1.0 - w_ar,
                             run(setup, 1.0 - MARKED_W_HR, 1.0 - w_ar, ExactSolver())))
            out[mode] = rows
    return out


def _marked(runs: dict[str, list[tuple[float, float, Any]]], mode: str
            ) -> list[tuple[float, float, Any]]:
    """The mode's three marked runs (w_HR = 1), without their mirror images."""
    return [r for r in runs[mode] if r[0] == 1.0]


def _row_of(runs: dict[str, list[tuple[float, float, Any]]], mode: str, w_ar: float) -> Any:
    """The mode's marked run with automation weight ``w_ar``."""
    return next(r for h, a, r in _marked(runs, mode) if abs(a - w_ar) < 1e-12)


def _path_deviation(cfg: Config, sc: Scenario, rows: list[tuple[float, float, Any]],
                    agent: int) -> float:
    """Max over ``rows`` of |y - the agent's preferred path| at the obstacle, m.

    ``agent`` 0 is the human (w_HR), 1 the automation (w_AR).
    """
    sc_x = cfg["scenario.obstacle_x"]
    return max(abs(row[2].metrics["y_at_obstacle"]
                   - float(preferred_path(sc, sc_x, row[agent], 1 - row[agent])))
               for row in rows)


def _claims_fig4(ds: Any) -> list[Verdict]:
    """Fig. 4 and conventions.md properties 4-5: the maps' corners."""
    from ..maps.properties import corner_values

    claims: list[Verdict] = []
    for mode in MODES:
        c = corner_values(ds, mode, "J_coop")
        jmin = float(ds["J_coop"].sel(mode=mode).min())
        jmax = float(ds["J_coop"].sel(mode=mode).max())
        matched = min(c["00"], c["11"])
        claims.append(paper_claim(
            f"4.coop-best.{mode}", "Fig. 4, §4",
            f"{mode}: the cooperative surface is best (V_coop max, J_coop min) at the matched "
            "corners (0, 0) and (1, 1)",
            f"J_coop(0,0) = {_fmt(c['00'])}, J_coop(1,1) = {_fmt(c['11'])}; map min "
            f"{_fmt(jmin)}", "matched corners hold the map's minimum",
            matched <= jmin * (1 + 1e-9) + 1e-12, value=matched))
        opp = max(c["01"], c["10"])
        if mode == "neutral":
            gap = 1.0 - opp / jmax
            claims.append(paper_claim(
                f"4.coop-worst.{mode}", "conventions.md property 4",
                "neutral: both intents saturate in conflict, the opposite corners lie within "
                "2 % of the map's maximum J_coop",
                f"J_coop(0,1) = {_fmt(opp)}, map max {_fmt(jmax)} ({100 * gap:.2f} % below)",
                "≤ 2 % below the maximum", gap <= 0.02, value=gap))
        else:
            claims.append(paper_claim(
                f"4.coop-worst.{mode}", "conventions.md property 4",
                f"{mode}: J_coop is largest at the opposite corners (0, 1), (1, 0)",
                f"J_coop(0,1) = {_fmt(c['01'])}, J_coop(1,0) = {_fmt(c['10'])}; map max "
                f"{_fmt(jmax)}", "opposite corners hold the map's maximum",
                opp >= jmax * (1 - 1e-9), value=opp))
        p = corner_values(ds, mode, "J_comp")
        amax = float(np.abs(ds["J_comp"].sel(mode=mode)).max())
        popp = max(abs(p["01"]), abs(p["10"]))
        claims.append(paper_claim(
            f"4.comp-extreme.{mode}", "Fig. 4, §4",
            f"{mode}: the competitive surface is extreme (|J_comp| largest) at the opposite "
            "corners (0, 1), (1, 0)",
            f"|J_comp(0,1)| = {_fmt(abs(p['01']))}, |J_comp(1,0)| = {_fmt(abs(p['10']))}; "
            f"map max |J_comp| {_fmt(amax)}", "opposite corners hold the map's max |J_comp|",
            popp >= amax * (1 - 1e-9), expected=(mode != "neutral"),
            note=("conventions.md property 5 claims it for the assistive and active-safety "
                  "modes only: in the neutral mode the intents cancel at the corners and "
                  "|J_comp| peaks next to the matched corners") if mode == "neutral" else "",
            value=popp / amax if amax else None))
    for mode, sign, who in (("assistive", -1, "the human prevails: J_comp < 0"),
                            ("active_safety", 1, "the automation prevails: J_comp > 0")):
        p = corner_values(ds, mode, "J_comp")
        claims.append(paper_claim(
            f"4.comp-sign.{mode}", "conventions.md property 5",
            f"{mode}: at the opposite corners {who}",
            f"J_comp(0,1) = {_fmt(p['01'])}, J_comp(1,0) = {_fmt(p['10'])}",
            "sign " + ("< 0" if sign < 0 else "> 0") + " at both",
            all(sign * p[k] > 0 for k in ("01", "10")), value=p["10"]))
    return claims


def _marked_table(cfg: Config, sc: Scenario,
                  runs: dict[str, list[tuple[float, float, Any]]]) -> list[dict[str, Any]]:
    """One row per marked point (Figs 5-7): class, paths at the obstacle, metrics."""
    eps = thresholds(cfg)
    sc_x = cfg["scenario.obstacle_x"]
    table: list[dict[str, Any]] = []
    for mode in MODES:
        for w_hr, w_ar, r in _marked(runs, mode):
            m = r.metrics
            rH = float(preferred_path(sc, sc_x, w_hr, 1 - w_hr))
            rA = float(preferred_path(sc, sc_x, w_ar, 1 - w_ar))
            table.append({"mode": mode, "figure": FIGURE_OF_MODE[mode], "w_HR": w_hr,
                          "w_AR": w_ar, "class": interaction_class(w_hr, w_ar, **eps),
                          "y_at_obstacle": m["y_at_obstacle"], "human_path": rH,
                          "automation_path": rA, "collision": m["collision"],
                          "min_clearance": m["min_clearance"],
                          "max_abs_tau_t": m["max_abs_tau_t"], "rms_tau_t": m["rms_tau_t"],
                          "J_coop": m["mean_J_coop"], "J_comp": m["mean_J_comp"],
                          "max_nash_gap": m["max_nash_gap"]})
    return table


def _claims_fig5(cfg: Config, sc: Scenario, ds: Any,
                 runs: dict[str, list[tuple[float, float, Any]]]) -> list[Verdict]:
    """Fig. 5: the neutral mode's marked cases."""
    sc_x = cfg["scenario.obstacle_x"]
    claims: list[Verdict] = []
    n0, nh, n1 = (_row_of(runs, "neutral", w).metrics for w in (0.0, 0.5, 1.0))
    claims.append(paper_claim(
        "5.conflict-collides", "Fig. 5, §4",
        "neutral, opposite intents (w_AR = 0): the commands cancel and the vehicle hits "
        "the obstacle",
        f"collision = {n0['collision']}, y at obstacle {n0['y_at_obstacle']:+.2f} m, "
        f"clearance {n0['min_clearance']:.2f} m", "collision", bool(n0["collision"]),
        value=n0["min_clearance"]))
    ratio = min(n0["max_abs_tau_t"], nh["max_abs_tau_t"]) / max(n1["max_abs_tau_t"], 1e-300)
    claims.append(paper_claim(
        "5.agree-small-torque", "Fig. 5, §4",
        "neutral, same intent (w_AR = w_HR = 1): τ_T much smaller than in the uncooperative "
        "and undecided cases",
        f"max |τ_T| = {n1['max_abs_tau_t']:.3g} N·m vs {n0['max_abs_tau_t']:.3g} and "
        f"{nh['max_abs_tau_t']:.3g} N·m (ratio {ratio:.3g})", f"ratio ≥ {SEVERAL:g}",
        ratio >= SEVERAL, value=ratio))
    dev = abs(nh["y_at_obstacle"] - float(preferred_path(sc, sc_x, 1.0, 0.0)))
    claims.append(paper_claim(
        "5.undecided", "Fig. 5, §4",
        "neutral, undecided automation (w_AR = 0.5): τ_T is not zero and the vehicle is "
        "not on the right path",
        f"max |τ_T| = {nh['max_abs_tau_t']:.3g} N·m; |y − r_R| at the obstacle "
        f"{dev:.2f} m", f"max |τ_T| > 0.1 N·m and |y − r_R| > {PATH_TOL:g} m",
        nh["max_abs_tau_t"] > 0.1 and dev > PATH_TOL, value=dev))
    scale = float(ds["J_coop"].sel(mode="neutral").max())
    dcomp = abs(n0["mean_J_comp"] - nh["mean_J_comp"]) / scale
    claims.append(paper_claim(
        "5.comp-similar", "Fig. 5, §4",
        "neutral: the competitive values of the uncooperative and undecided points are "
        "approximately the same (their cooperative values differ)",
        f"J_comp = {n0['mean_J_comp']:.3g} vs {nh['mean_J_comp']:.3g} "
        f"(difference {100 * dcomp:.1f} % of max J_coop); J_coop = "
        f"{n0['mean_J_coop']:.4g} vs {nh['mean_J_coop']:.4g}",
        "difference ≤ 10 % of the map's max J_coop", dcomp <= 0.10, value=dcomp,
        note="the paper gives no number; the criterion is ours"))
    return claims


def _claims_fig6(cfg: Config, sc: Scenario,
                 runs: dict[str, list[tuple[float, float, Any]]]) -> list[Verdict]:
    """Fig. 6: the assistive mode's marked cases."""
    a_rows = _marked(runs, "assistive")
    devH = _path_deviation(cfg, sc, a_rows, 0)
    coll = any(r.metrics["collision"] for _, _, r in a_rows)
    tau_a = max(r.metrics["max_abs_tau_t"] for _, _, r in a_rows)
    tau_conf = min(_row_of(runs, "neutral", 0.0).metrics["max_abs_tau_t"],
                   _row_of(runs, "active_safety", 0.0).metrics["max_abs_tau_t"])
    return [
        paper_claim("6.follows-human", "Fig. 6, §4",
              "assistive: in all three cases the vehicle follows the human's path",
              f"max |y − r̄_H| at the obstacle {devH:.3f} m; any collision: {coll}",
              f"≤ {PATH_TOL:g} m and no collision", devH <= PATH_TOL and not coll,
              value=devH),
        paper_claim("6.small-torque", "Fig. 6, §4",
              "assistive: the differential torque is relatively small in all three cases",
              f"max |τ_T| ≤ {tau_a:.3g} N·m vs {tau_conf:.3g} N·m in the "
              "neutral/active-safety conflicts", f"≤ 1/{SEVERAL:g} of the smaller conflict "
              "torque", tau_a <= tau_conf / SEVERAL, value=tau_a / tau_conf),
    ]


def _claims_fig7(cfg: Config, sc: Scenario,
                 runs: dict[str, list[tuple[float, float, Any]]]) -> list[Verdict]:
    """Fig. 7: the active-safety mode's marked cases."""
    devA = _path_deviation(cfg, sc, _marked(runs, "active_safety"), 1)
    und = _row_of(runs, "active_safety", 0.5).metrics
    s0, s1 = (_row_of(runs, "active_safety", w).metrics for w in (0.0, 1.0))
    rs = s0["max_abs_tau_t"] / max(s1["max_abs_tau_t"], 1e-300)
    return [
        paper_claim("7.follows-automation", "Fig. 7, §4",
              "active safety: in all three cases the vehicle follows the automation's path",
              f"max |y − r̄_A| at the obstacle {devA:.3f} m", f"≤ {PATH_TOL:g} m",
              devA <= PATH_TOL, value=devA,
              note=("the undecided automation's path is the centre line, so that case "
                    f"collides (clearance {und['min_clearance']:.2f} m)")
              if und["collision"] else ""),
        paper_claim("7.conflict-torque", "Fig. 7, §4; conventions.md property 8",
              "active safety: max |τ_T| under conflict is several times that under agreement",
              f"{s0['max_abs_tau_t']:.3g} / {s1['max_abs_tau_t']:.3g} N·m = {rs:.3g}",
              f"ratio ≥ {SEVERAL:g}", rs >= SEVERAL, value=rs),
    ]


def _claims_identity_mirror_nash(cfg: Config, ds: Any,
                                 runs: dict[str, list[tuple[float, float, Any]]]
                                 ) -> list[Verdict]:
    """conventions.md properties 1-3 on the default map and the marked runs."""
    ident = max(float(np.nanmax(np.abs(ds["J_H"] - ds["J_coop"] - ds["J_comp"]))),
                float(np.nanmax(np.abs(ds["J_A"] - ds["J_coop"] + ds["J_comp"]))))
    jscale = float(np.nanmax(np.abs(ds["J_coop"])))
    mir = 0.0
    for mode in MODES:
        rr = runs[mode]
        for k in range(0, len(rr), 2):
            r, rm = rr[k][2], rr[k + 1][2]
            for key in ("mean_J_H", "mean_J_A", "max_abs_tau_t"):
                a, b = r.metrics[key], rm.metrics[key]
                mir = max(mir, abs(a - b) / max(1.0, abs(a)))
            mir = max(mir, float(np.max(np.abs(r.y + rm.y))) / cfg["scenario.offset"])
    gap = float(np.nanmax(ds["max_nash_gap"]))
    return [
        paper_claim("P1.identity", "conventions.md property 1",
              "J_H = J_coop + J_comp and J_A = J_coop − J_comp at every map point",
              f"max residual {ident:.2g} (costs up to {jscale:.4g})", "≤ 1e-9 × max J_coop",
              ident <= 1e-9 * jscale, value=ident),
        paper_claim("P2.mirror", "conventions.md property 2",
              "mirror symmetry: costs at (w_HR, w_AR) equal those at (1 − w_HR, 1 − w_AR) and "
              "y is mirrored (the marked runs and their mirror runs)",
              f"max relative difference {mir:.2g}", "≤ 1e-9", mir <= 1e-9, value=mir),
        paper_claim("P3.nash", "conventions.md property 3",
              "every map point is a Nash equilibrium at every update",
              f"max Nash gap {gap:.2g} (costs up to {jscale:.4g})", "≤ 1e-6 × max(1, |J|)",
              gap <= 1e-6 * max(1.0, jscale), value=gap),
    ]


def _claims_swap_duality(cfg: Config, ds: Any, swap: dict[float, dict[str, float]]
                         ) -> list[Verdict]:
    """conventions.md properties 6 (role swap against K_T) and 7 (duality of the modes)."""
    from ..maps.properties import duality_size, role_swap_asymmetry

    ks = sorted(swap)
    sizes = [swap[k]["coop"] + swap[k]["comp"] for k in ks]
    mono = all(sizes[i + 1] < sizes[i] for i in range(len(sizes) - 1))
    full = role_swap_asymmetry(ds, "neutral")
    desc = "; ".join(f"K_T = {k:g}: coop {swap[k]['coop']:.2g}, comp {swap[k]['comp']:.2g}"
                     for k in ks) + (f" ({ROLE_SWAP_GRID} × {ROLE_SWAP_GRID} grid); on the "
                                     f"{ds.sizes['w_HR']} × {ds.sizes['w_AR']} map at K_T = "
                                     f"{cfg['plant.K_T']:g}: coop {full['coop']:.2g}, comp "
                                     f"{full['comp']:.2g}")
    dual = duality_size(ds)
    return [
        paper_claim("P6.role-swap", "conventions.md property 6",
              "neutral: J_coop(a, b) ≈ J_coop(b, a) and J_comp(a, b) ≈ −J_comp(b, a), the "
              "asymmetry vanishing as K_T → ∞",
              desc + " (max differences / max J_coop)",
              "decreasing in K_T, and ≤ 1 % at the largest K_T",
              mono and sizes[-1] <= 0.01, value=sizes[0]),
        paper_claim("P7.duality", "conventions.md property 7",
              "the assistive map equals the active-safety map with the roles swapped",
              f"coop {dual['coop']:.2g}, comp {dual['comp']:.2g} (max differences / max "
              "J_coop)", "≤ 1 %", max(dual["coop"], dual["comp"]) <= 0.01,
              value=max(dual["coop"], dual["comp"])),
    ]


def _claims(cfg: Config, ds: Any, runs: dict[str, list[tuple[float, float, Any]]],
            swap: dict[float, dict[str, float]]) -> tuple[list[Verdict], list[dict[str, Any]]]:
    """Every claim, in report order (Figs 4, 5, 6, 7, then properties), and the marked table."""
    sc = Scenario.from_config(cfg)
    claims = _claims_fig4(ds)
    table = _marked_table(cfg, sc, runs)
    claims += _claims_fig5(cfg, sc, ds, runs)
    claims += _claims_fig6(cfg, sc, runs)
    claims += _claims_fig7(cfg, sc, runs)
    claims += _claims_identity_mirror_nash(cfg, ds, runs)
    claims += _claims_swap_duality(cfg, ds, swap)
    return claims, table


def reproduce(cfg: Config, out: str | Path, grid: int | None = None, *, progress: bool = False,
              backend: str = "loky", n_jobs: int = -1) -> dict[str, Any]:
    """Compute the maps, the marked runs, the figures and the claims; write the report.

    Parameters
    ----------
    cfg
        The configuration (the paper's claims are for the defaults).
    out
        Output directory (created).
    grid
        Map grid (default ``cfg["map.grid"]``).
    progress
        tqdm bars on stderr.
    backend, n_jobs
        As in :func:`hsc_verify.maps.sweep.compute_map`.

    Returns
    -------
    dict
        The JSON payload written to ``reproduce.json``.
    """
    from .._version import __version__
    from ..maps.dataset import write_netcdf
    from ..maps.properties import role_swap_asymmetry
    from ..maps.sweep import compute_map
    from ..sim import Setup
    from ..util.atomic import atomic_write_text
    from .maps import plot_map_heatmaps, plot_map_values, plot_marked_cases

    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if grid is not None:
        cfg = cfg.with_values({"map.grid": grid})
    ds = compute_map(cfg, MODES, backend=backend, n_jobs=n_jobs, progress=progress)
    t_map = time.perf_counter() - t0
    write_netcdf(ds, out / "maps.nc")
    swap: dict[float, dict[str, float]] = {}
    for kt in ROLE_SWAP_K_T:
        d = compute_map(cfg.with_values({"plant.K_T": kt}), ("neutral",), ROLE_SWAP_GRID,
                        backend=backend, n_jobs=n_jobs)
        swap[kt] = role_swap_asymmetry(d, "neutral")
    runs = _marked_runs(cfg)
    claims, table = _claims(cfg, ds, runs, swap)
    figs = [("fig4_maps.png", "Fig. 4 (costs): J_coop and J_comp per mode; hatched: collision; "
             "dots: the Figs 5–7 points"),
            ("fig4_values.png", "Fig. 4 as in the paper: values V = −J")]
    plot_map_heatmaps(ds, out / figs[0][0])
    plot_map_values(ds, out / figs[1][0])
    for mode in ("neutral", "assistive", "active_safety"):
        n = FIGURE_OF_MODE[mode]
        name = f"fig{n}_{mode}.png"
        setup = Setup.build(cfg, mode)
        rows = [r for r in runs[mode] if r[0] == 1.0]
        plot_marked_cases(setup, rows, out / name, ds=ds, prefix=f"Fig. {n}: ")
        figs.append((name, f"Fig. {n}: {mode} mode, w_HR = 1 and w_AR = 0, 0.5, 1"))
    wall = time.perf_counter() - t0
    ok = all(c.as_expected for c in claims)
    payload: dict[str, Any] = {
        "title": "hsc_verify reproduction of the paper's §4 (Figs 4–7)",
        "version": __version__,
        "all_as_expected": ok,
        "n_claims": len(claims),
        "n_hold": sum(c.passed for c in claims),
        "claims": [c.as_json() for c in claims],
        "marked_points": table,
        "role_swap": {f"{k:g}": v for k, v in swap.items()},
        "role_swap_default_map": role_swap_asymmetry(ds, "neutral"),
        "map": {"grid": int(ds.sizes["w_HR"]), "n_runs": int(ds.attrs["n_runs"]),
                "wall_seconds": t_map, "seconds_per_run": float(ds.attrs["seconds_per_run"]),
                "mirror_symmetry_used": int(ds.attrs["mirror_symmetry_used"])},
        "wall_seconds": wall,
        "figures": [f for f, _ in figs],
        "config_toml": ds.attrs["config_toml"],
    }
    atomic_write_text(out / "reproduce.json", json.dumps(jsonable(payload), indent=1))
    atomic_write_text(out / "reproduce.md", _markdown(payload, claims, table, figs, ds))
    return payload


def _markdown(p: dict[str, Any], claims: list[Verdict], table: list[dict[str, Any]],
              figs: list[tuple[str, str]], ds: Any) -> str:
    m = p["map"]
    L = [f"# {p['title']}", "",
         f"hsc_verify {p['version']}. {p['n_hold']} of {p['n_claims']} claims hold; "
         + ("every verdict is the one the specification expects."
            if p["all_as_expected"] else "**some verdicts differ from the specification's "
            "expectation.**"),
         "",
         f"Map: {m['grid']} × {m['grid']} × 3 modes, {m['n_runs']} exact closed-loop runs "
         f"(mirror symmetry {'used' if m['mirror_symmetry_used'] else 'not used'}), "
         f"{m['wall_seconds']:.1f} s wall, {1e3 * m['seconds_per_run']:.1f} ms per run. "
         f"Whole reproduction {p['wall_seconds']:.1f} s.",
         "",
         "Costs are stored (low J_coop = good); the paper's Fig. 4 plots V = −J, so its "
         "maxima of V_coop are minima of J_coop here.",
         "",
         "## Claims", "",
         "| id | source | claim | measured | criterion | verdict |",
         "|---|---|---|---|---|---|"]
    L += [c.row() for c in claims]
    notes = [c for c in claims if c.detail and c.expected]
    if notes:
        L += ["", "Notes:", ""] + [f"- {c.name}: {c.detail}." for c in notes]
    L += ["", "## The marked points (Figs 5–7) and their interaction classes", "",
          "Interaction classes of §3.1 (hsc_verify.maps.conventions; thresholds "
          + ", ".join(f"{k} = {v:g}" for k, v in ds["interaction_class"].attrs.items()
                      if k.startswith("eps")) + "; precedence uncooperative > undecided > "
          "cooperative).", "",
          "| Fig. | mode | w_HR | w_AR | class | y at obstacle [m] | human path [m] | "
          "automation path [m] | collision | clearance [m] | max abs τ_T [N·m] | "
          "J_coop | J_comp |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for t in sorted(table, key=lambda t: (t["figure"], t["w_AR"])):
        L.append(f"| {t['figure']} | {t['mode']} | {t['w_HR']:g} | {t['w_AR']:g} | "
                 f"{t['class']} | {t['y_at_obstacle']:+.3f} | {t['human_path']:+.2f} | "
                 f"{t['automation_path']:+.2f} | {'yes' if t['collision'] else 'no'} | "
                 f"{t['min_clearance']:.3f} | {t['max_abs_tau_t']:.3f} | "
                 f"{t['J_coop']:.4g} | {t['J_comp']:.4g} |")
    L += ["", "## Role-swap asymmetry against K_T (property 6, neutral mode, "
          f"{ROLE_SWAP_GRID} × {ROLE_SWAP_GRID} grid)", "",
          "| K_T [N·m/rad] | max abs(J_coop(a,b) − J_coop(b,a)) / max J_coop | "
          "max abs(J_comp(a,b) + J_comp(b,a)) / max J_coop |", "|---|---|---|"]
    for k, v in p["role_swap"].items():
        L.append(f"| {k} | {v['coop']:.3g} | {v['comp']:.3g} |")
    L += ["", "## Figures", ""]
    for f, cap in figs:
        L += [f"![{cap}]({f})", "", f"*{cap}*", ""]
    return "\n".join(L)


def reproduce_command(cfg: Config, args: argparse.Namespace) -> int:
    """``hsc-verify reproduce --out DIR [--grid N]``; exit 1 when a verdict is unexpected."""
    if args.grid is not None:
        cfg = cfg.with_values({"map.grid": args.grid})
    quiet = getattr(args, "quiet", False)
    progress = not quiet and sys.stderr.isatty()
    # a line every 10 s on stderr while each step runs (a log shows no progress bar)
    with Heartbeat("maps, marked runs, Figs 4-7", enabled=not quiet) as hb:
        p = reproduce(cfg, args.out, progress=progress)
    p["steps"] = [{"step": "maps, marked runs, Figs 4-7", "seconds": round(hb.seconds, 1)}]
    out = Path(args.out)
    print(f"{p['n_hold']} of {p['n_claims']} claims hold"
          + ("" if p["all_as_expected"] else "; SOME VERDICTS ARE UNEXPECTED")
          + f" ({p['wall_seconds']:.1f} s)")
    print(f"wrote {out / 'reproduce.md'}")
    print(f"wrote {out / 'reproduce.json'}")
    for f in p["figures"]:
        print(f"wrote {out / f}")
    ok_extra = _analyses(cfg, out, p, quiet)
    return 0 if (p["all_as_expected"] and ok_extra) else 1


def _crosscheck(cfg: Config, out: Path, quiet: bool) -> Outcome:
    from .crosscheck import run_crosscheck

    rc = run_crosscheck(cfg, out / "crosscheck", quiet=quiet)
    return Outcome("crosscheck", rc == 0, "crosscheck/crosscheck.md")


def _evaluation(cfg: Config, out: Path, quiet: bool) -> Outcome:
    from .evaluate import evaluate

    ev = evaluate(cfg, None, out / "evaluate", progress=False)
    n_ok = sum(c["holds"] for c in ev["claims"])
    # the paper's Figs 9/10 claims are findings: a failing one is reported, not an error
    return Outcome("evaluate (Figs 9, 10)", True, "evaluate/evaluation.md",
                   f"findings (reported, not checks): {n_ok} of {len(ev['claims'])} of the "
                   "paper's DDPG claims hold (committed default policy)")


def _conflicts(cfg: Config, out: Path, quiet: bool) -> Outcome:
    from .conflicts import conflict_study

    cf = conflict_study(cfg, out / "conflicts", progress=not quiet and sys.stderr.isatty())
    n_res = sum(bool(c.passed) for c in cf["claims"])  # findings: resolved by some pair
    # the claims are findings (which mode and policy resolve each form); robust's "no
    # collision where fixed has none" is a check
    checks = [v for v in cf["safety"] if not v.finding]
    worse = "; ".join(f"{v.record['policy']} collides where fixed does not in "
                      f"{len(v.record['cells'])} cells" for v in cf["safety"])
    return Outcome("conflicts (conflicts.md)", all(v.passed for v in checks),
                   "conflicts/conflicts.md",
                   f"{sum(v.passed for v in checks)} of {len(checks)} checks passed "
                   f"({worse}); findings (reported, not checks): {n_res} of "
                   f"{len(cf['claims'])} conflict forms resolved by some mode × policy pair; "
                   f"{cf['meta']['n_runs']} runs in {cf['meta']['wall_seconds']:.0f} s")


def _population(cfg: Config, out: Path, quiet: bool) -> Outcome:
    from .population import fallback_settings, population_study

    tty = not quiet and sys.stderr.isatty()
    # the design of robust's fallback, compared on the validation split (its choice was
    # made there), then every policy on the test split
    population_study(cfg, out / "population" / "fallbacks", fallback_settings(), progress=tty)
    p = population_study(cfg, out / "population", progress=tty)
    rows = {r["policy"]: r for r in p["overall"]}
    worst = max((r for r in p["overall"] if r["deployable"]),
                key=lambda r: r["avoidable_collisions"])
    acc = p["acceptance"]
    return Outcome("population (drivers.md)", all(v.passed for v in acc),
                   "population/population.md",
                   f"{p['meta']['n_drivers']} drivers of the test split; most avoidable "
                   f"collisions: {worst['policy']} ({worst['avoidable_collisions']}); "
                   + ", ".join(f"{n} {r['geomean_ratio']:.2f}" for n, r in rows.items()
                               if r["geomean_ratio"] is not None)
                   + " × the hindsight switch (geo. mean); robust's acceptance: "
                   + "; ".join(f"{v.detail} {'✓' if v.passed else '✗'}" for v in acc)
                   + "; the fallbacks compared on the validation split: "
                   "population/fallbacks/population.md")


def _sections(name: str) -> Callable[[Config, Path, bool], Outcome]:
    """The outcome of the report of sections ``name`` (stability, passivity, estimation)."""
    def outcome(cfg: Config, out: Path, quiet: bool) -> Outcome:  # named ``name`` below
        from . import estimation, passivity, stability

        report = {"stability": stability.stability_report,
                  "passivity": passivity.passivity_report,
                  "estimation": estimation.estimation_report}[name]
        return Outcome.of_report(name, report(cfg, out / name, quiet=quiet))

    outcome.__name__ = name
    return outcome


#: The reports ``hsc-verify reproduce`` adds, in order.
ANALYSES: tuple[Callable[[Config, Path, bool], Outcome], ...] = (
    _crosscheck, _evaluation, _conflicts, _sections("stability"), _sections("passivity"),
    _sections("estimation"), _population)


def _analyses(cfg: Config, out: Path, payload: dict[str, Any], quiet: bool) -> bool:
    """Add the cross-check, the Figs 9/10 evaluation, the conflict study (conflicts.md),
    the stability, passivity and estimation reports and the population study of
    drivers.md (:data:`ANALYSES`).

    Each is written in its own subdirectory; ``reproduce.md`` and
    ``reproduce.json`` gain a section that links them with their verdicts.
    """
    from ..util.atomic import atomic_write_text

    results = []
    payload.setdefault("steps", [])
    for analysis in ANALYSES:
        step = analysis.__name__.strip("_")
        with Heartbeat(step, enabled=not quiet) as hb:
            results.append(analysis(cfg, out, quiet))
        payload["steps"].append({"step": step, "seconds": round(hb.seconds, 1)})
    for r in results:
        print(f"{r.name}: {r.verdict}; wrote {out / r.report}")
    total = sum(st["seconds"] for st in payload["steps"])
    print("steps: " + ", ".join(f"{st['step']} {st['seconds']:.0f} s"
                                for st in payload["steps"]) + f" (total {total:.0f} s)")
    lines = ["", "## Figs 9–10, cross-check, conflicts, stability, passivity, estimation and "
             "population reports", "",
             "| report | verdict | link |", "|---|---|---|", *(r.row() for r in results),
             "", "## Wall time per step", "", "| step | s |", "|---|---:|",
             *(f"| {st['step']} | {st['seconds']:.1f} |" for st in payload["steps"])]
    md = (out / "reproduce.md").read_text(encoding="utf-8") + "\n".join(lines) + "\n"
    atomic_write_text(out / "reproduce.md", md)
    payload["reports"] = {r.name: r.as_json() for r in results}
    atomic_write_text(out / "reproduce.json", json.dumps(jsonable(payload), indent=1))
    return all(r.passed for r in results)
