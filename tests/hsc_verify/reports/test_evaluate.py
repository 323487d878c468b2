"""Tests of :mod:`hsc_verify.reports.evaluate` and :mod:`~hsc_verify.reports.evaluate_tables`.

Oracles: hand-computed ratios, geometric means and Student-t intervals (the
closed-form quantiles t_{p, 1} = tan(pi (p - 1/2)) and t_{p, 2} = (2p - 1)
sqrt(2 / (4 p (1 - p)))); synthetic tables whose acceptance verdicts are known by
construction (one that passes every claim, one that fails the chosen ones);
the real console script on a tiny budget, whose rows must equal those of the
same evaluation run in-process on another backend (the output does not depend
on the backend or the completion order).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from hsc_verify.adapt.policies import CLAIRVOYANT_LABEL, default_checkpoint
from hsc_verify.reports.evaluate import COLUMNS, EvaluateSettings, case_seeds, evaluate
from hsc_verify.reports.evaluate_claims import acceptance_claims
from hsc_verify.reports.evaluate_tables import (
    geomean,
    noise_table,
    ratio,
    standard_table,
    t_interval,
)
from hsc_verify.studies.evaluation import EvalRow
from hsc_verify.util.jsonable import jsonable
from tests.processes import run_process

MODES3 = ("assistive", "neutral", "active_safety")
HUMANS = (0.2, 0.55, 0.8)


# ------------------------------------------------------------------ helpers
def test_ratio_geomean_and_t_interval_by_hand() -> None:
    assert ratio(3.0, 2.0) == 1.5
    assert ratio(1.0, 0.0) == math.inf and math.isnan(ratio(0.0, 0.0))
    assert geomean([1.0, 4.0, 16.0]) == pytest.approx(4.0, rel=1e-15)
    assert geomean([2.0]) == pytest.approx(2.0)
    assert math.isnan(geomean([]))
    m, lo, hi = t_interval([1.0, 2.0, 3.0])  # s = 1, n = 3
    t2 = 0.95 * math.sqrt(2 / (4 * 0.975 * 0.025))  # t_{0.975, 2} = 4.3027
    half = t2 / math.sqrt(3)
    assert (m, lo, hi) == pytest.approx((2.0, 2.0 - half, 2.0 + half), rel=1e-12)
    m, lo, hi = t_interval([1.1, 1.2])  # s = 0.05 sqrt(2), n = 2
    half = math.tan(math.pi * 0.475) * 0.05 * math.sqrt(2) / math.sqrt(2)  # t_{0.975, 1}
    assert (m, lo, hi) == pytest.approx((1.15, 1.15 - half, 1.15 + half), rel=1e-12)
    m, lo, hi = t_interval([5.0])
    assert m == 5.0 and math.isnan(lo) and math.isnan(hi)


def test_case_seeds_are_reproducible_prefixes_and_differ_between_cases() -> None:
    a = case_seeds(7, "neutral", 0.2, 5)
    assert a == case_seeds(7, "neutral", 0.2, 5)
    assert case_seeds(7, "neutral", 0.2, 2) == a[:2]
    assert case_seeds(7, "neutral", 0.8, 5) != a
    assert case_seeds(7, "assistive", 0.2, 5) != a
    assert case_seeds(8, "neutral", 0.2, 5) != a
    assert all(0 <= s < 2**31 for s in a) and len(set(a)) == 5


def test_settings_refuse_bad_values_in_one_line() -> None:
    from hsc_verify.config import ConfigError

    for kw in ({"n_seeds": -1}, {"modes": ("sideways",)}, {"humans": (1.5,)},
               {"backend": "threads"}, {"humans": ()}):
        with pytest.raises(ConfigError):
            EvaluateSettings(**kw)


# ------------------------------------------------------- synthetic tables
def _rows(infer: dict[str, float], bisection: dict[str, float], seed: int | None = None,
          infer_collides: tuple[tuple[str, float], ...] = (), scale: float = 1.0,
          ddpg: float = 3.0) -> list[EvalRow]:
    """Rows of every column and case: the clairvoyant's integral is 2 everywhere,
    infer's 2 * infer[mode] * scale, bisection's 2 * bisection[mode]; every
    w_HR = 0.55 run collides (agreement too)."""
    rows = []
    for mode in MODES3:
        for w in HUMANS:
            for p, g in COLUMNS:
                v = {"infer": infer[mode] * scale, "bisection": bisection[mode],
                     "agreement": 0.7, "fixed": 5.0, "rule": 5.0, "ddpg": ddpg,
                     "ddpg_previous": 2.5}.get(p, 1.0)
                col = w == 0.55 or (p == "infer" and (mode, w) in infer_collides)
                rows.append(EvalRow(mode, w, round(1 - w, 10), p, g, seed is not None, seed,
                                    col, -1.0 if col else 0.5, 2.0 * v, None, None, None, None))
    return rows


def _tables(infer, bisection, collides=(), seed_scales=(1.1 / 1.3, 1.2 / 1.3)):
    std = standard_table(_rows(infer, bisection, infer_collides=collides), COLUMNS, (0.55,))
    noisy = []
    for s, sc in enumerate(seed_scales):
        noisy += _rows(infer, bisection, seed=100 + s, infer_collides=collides, scale=sc)
    return std, noise_table(noisy, COLUMNS, (0.55,))


def test_tables_of_a_synthetic_set() -> None:
    infer = {"assistive": 1.0, "neutral": 1.3, "active_safety": 1.0}
    std, nz = _tables(infer, {m: 1.5 for m in MODES3})
    s = std["summary"]["infer|true"]
    assert s["n_ranked"] == 6
    assert s["geomean_ratio"] == pytest.approx(1.3 ** (2 / 6), rel=1e-12)
    assert s["max_ratio"] == pytest.approx(1.3) and s["max_case"][0] == "neutral"
    assert s["collisions"] == 3 and s["collisions_where_agreement_does_not"] == []
    assert std["summary"]["agreement|true"]["geomean_ratio"] == pytest.approx(0.7)
    cell = next(c for c in std["table"] if c["mode"] == "neutral" and c["w_hr"] == 0.2)
    assert cell["ranked"] and cell["cells"]["infer|true"]["ratio"] == pytest.approx(1.3)
    assert not next(c for c in std["table"] if c["w_hr"] == 0.55)["ranked"]
    # noise: the per-seed geometric means G_j, their mean and t-interval
    n = nz["summary"]["infer|true"]
    G = [1.3 ** (2 / 6) * sc for sc in (1.1 / 1.3, 1.2 / 1.3)]
    assert n["geomean_per_seed"] == pytest.approx(G, rel=1e-12)
    m, lo, hi = t_interval(G)
    assert (n["geomean_ratio"]["mean"], n["geomean_ratio"]["lo"], n["geomean_ratio"]["hi"]) \
        == pytest.approx((m, lo, hi), rel=1e-12)
    c = next(c for c in nz["table"] if c["mode"] == "neutral" and c["w_hr"] == 0.2)
    assert c["seeds"] == [100, 101]
    assert c["cells"]["infer|true"]["ratios"] == pytest.approx([1.1, 1.2])
    assert c["cells"]["fixed|true"]["collisions"] == 0
    assert next(c for c in nz["table"] if c["w_hr"] == 0.55)["cells"]["infer|true"][
        "collisions"] == 2


def test_acceptance_verdicts_of_a_passing_and_a_failing_table() -> None:
    ok = {c.name: c.as_json() for c in acceptance_claims(*_tables(
        {"assistive": 1.0, "neutral": 1.3, "active_safety": 1.0}, {m: 1.5 for m in MODES3}))}
    assert all(c["holds"] is True for c in ok.values()), {k: c["measured"] for k, c in
                                                          ok.items() if not c["holds"]}
    assert ok["infer.off.geomean"]["measured"] == pytest.approx(1.3 ** (1 / 3))
    assert ok["infer.noise.geomean"]["measured"] == pytest.approx(1.3 ** (1 / 3) * 1.15 / 1.3)
    assert ok["infer.vs_bisection"]["measured"] == pytest.approx(1.3 / 1.5)
    bad = {c.name: c.as_json() for c in acceptance_claims(*_tables(
        {"assistive": 1.0, "neutral": 1.5, "active_safety": 1.05},
        {"assistive": 1.5, "neutral": 1.2, "active_safety": 1.5},
        collides=(("neutral", 0.2),), seed_scales=(1.3, 1.4)))}
    failing = {k for k, c in bad.items() if c["holds"] is False}
    assert failing == {"infer.off.geomean", "infer.fig10.neutral", "infer.fig10.active_safety",
                       "infer.mirrored.neutral", "infer.mirrored.active_safety",
                       "infer.vs_bisection", "infer.no_extra_collision",
                       "infer.noise.geomean", "infer.noise.no_extra_collision",
                       "infer.belief.noise.geomean"}  # (infer|belief has infer's numbers)
    assert bad["infer.off.geomean"]["measured"] == pytest.approx((1.5 * 1.05) ** (1 / 3))
    assert bad["infer.vs_bisection"]["measured"] == pytest.approx(1.25)
    assert bad["infer.no_extra_collision"]["measured"] == 1.0
    assert bad["infer.noise.no_extra_collision"]["measured"] == 2.0  # both seeds
    # without noise-on runs those claims are not evaluated (None), not failed
    std, _ = _tables({"assistive": 1.0, "neutral": 1.3, "active_safety": 1.0},
                     {m: 1.5 for m in MODES3})
    none = {c.name: c.as_json() for c in acceptance_claims(std, None)}
    assert none["infer.noise.geomean"]["holds"] is None
    assert none["infer.noise.geomean"]["measured_text"] == "not evaluated"


def test_project_claims_of_a_passing_and_a_failing_table() -> None:
    from hsc_verify.reports.evaluate_claims import project_claims

    infer = {"assistive": 1.0, "neutral": 1.3, "active_safety": 1.0}
    bis = {m: 1.5 for m in MODES3}

    def claims(ddpg: float, noisy: float) -> dict:
        std = standard_table(_rows(infer, bis, ddpg=ddpg), COLUMNS, (0.55,))
        nz = noise_table(_rows(infer, bis, seed=1, ddpg=noisy)
                         + _rows(infer, bis, seed=2, ddpg=noisy), COLUMNS, (0.55,))
        return {c.name: c.as_json() for c in project_claims(std, nz)}

    # ddpg 1.1 in every mode against infer's (1.0, 1.3, 1.0): 1.1 / 1.3^(1/3) = 1.008 x infer
    ok = claims(1.1, 1.45)
    assert all(c["holds"] is True for c in ok.values() if c["kind"] == "acceptance")
    assert all(c["holds"] is None and c["bound"] is None for c in ok.values()
               if c["kind"] == "report")
    assert ok["ddpg.vs_bisection"]["measured"] == pytest.approx(1.1 / 1.5)
    assert ok["ddpg.off.geomean"]["measured"] == pytest.approx(1.1)
    assert ok["ddpg.noise.geomean"]["measured"] == pytest.approx(1.45)
    assert ok["ddpg.vs_infer.geomean"]["measured"] == pytest.approx(1.1 / 1.3 ** (1 / 3))
    assert ok["ddpg.vs_infer.range"]["measured"] == pytest.approx(1.1)
    assert ok["ddpg_previous.off.geomean"]["measured"] == pytest.approx(2.5)
    # issue 23: 1.2 / 1.3^(1/3) = 1.0995 x infer is beyond its 1.05
    assert claims(1.2, 1.45)["ddpg.vs_infer.geomean"]["holds"] is False
    bad = claims(1.5, 1.6)  # equal to bisection is not beating it
    assert bad["ddpg.vs_bisection"]["holds"] is False
    assert bad["ddpg.off.geomean"]["holds"] is False
    assert bad["ddpg.noise.geomean"]["holds"] is False
    assert bad["ddpg.no_extra_collision"]["holds"] is True


# ---------------------------------------------------------- the real CLI
needs_default = pytest.mark.skipif(not (default_checkpoint() / "policy.json").exists(),
                                   reason="models/ddpg_default is not present")


@pytest.mark.slow  # 17 s (budget); backends agree: maps/test_sweep.py, util/test_parallel.py
@needs_default
def test_tiny_evaluate_through_the_cli_equals_another_backend(cli: Path, cfg,
                                                             tmp_path: Path) -> None:
    out = tmp_path / "ev"
    p = run_process([str(cli), "evaluate", "--out", str(out), "--no-paper", "--modes",
                        "neutral", "--humans", "0.2", "--seeds", "2", "--jobs", "2",
                        "--quiet"], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "intent-filter acceptance (issue 10)" in p.stdout
    for f in ("evaluation.json", "evaluation.md", "ratio_heatmap.png",
              "ratio_heatmap_noise.png", "w_AR_traces.png"):
        assert (out / f).stat().st_size > 0, f
    res = json.loads((out / "evaluation.json").read_text())
    std, nz = res["standard"], res["noise"]
    assert len(std["rows"]) == len(COLUMNS) and len(nz["rows"]) == 2 * len(COLUMNS)
    assert {r["seed"] for r in nz["rows"]} == set(case_seeds(nz["base_seed"], "neutral", 0.2, 2))
    assert std["labels"]["clairvoyant|true"] == CLAIRVOYANT_LABEL
    assert std["table"][0]["cells"]["clairvoyant|true"]["ratio"] == 1.0
    assert "rows" not in res  # no paper part
    md = (out / "evaluation.md").read_text()
    assert CLAIRVOYANT_LABEL in md and "on a subset of the standard set" in md
    for c in res["acceptance"]:  # (the JSON's)
        assert c["holds"] in (True, False, None) and c["bound"] >= 0
    # the same evaluation in this process, sequentially: the same rows bit for bit
    st = EvaluateSettings(n_seeds=2, modes=("neutral",), humans=(0.2,), paper=False,
                          backend="sequential")
    again = evaluate(cfg, None, tmp_path / "seq", settings=st)
    assert json.loads(json.dumps(jsonable(again["standard"]["rows"]))) == std["rows"]
    assert json.loads(json.dumps(jsonable(again["noise"]["rows"]))) == nz["rows"]


def test_bounds_of_the_claim_tables() -> None:
    """A bound's verdict: ≤, strictly <, ≤ up to TIE_RTOL, none; its text as printed."""
    from hsc_verify.reports.evaluate_claims import TIE_RTOL, bounds

    b = bounds("""
le     ≤ 1.5   acceptance  at most
                           one and a half
lt     < 1.0   acceptance  strictly below one
tie    ≤ 1.0~  acceptance  one up to rounding
none   –       report      no bound
""")
    assert b["le"].text == "at most one and a half" and b["le"].bound_text == "≤ 1.5"
    assert b["le"].holds(1.5) and not b["le"].holds(1.5000001)
    assert not b["lt"].holds(1.0) and b["lt"].holds(0.999) and b["lt"].bound_text == "< 1"
    assert b["tie"].holds(1.0 + TIE_RTOL / 2) and not b["tie"].holds(1.0 + 2 * TIE_RTOL)
    assert b["none"].holds(0.0) is None and b["none"].bound_text == "–"
    assert b["le"].holds(float("nan")) is None and b["le"].holds(None) is None
    c = b["le"].claim("le", 1.2, "x", complete=False).as_json()
    assert (c["holds"], c["measured_text"], c["note"]) == (
        True, "1.2000", "on a subset of the standard set; x")
