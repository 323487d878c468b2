"""Passivity of a general python-control system: a KYP certificate or a witness.

A square system G (m inputs, m outputs) with realization (A, B, C, D) is
passive when a storage V(x) = x'Px/2 with P ⪰ 0 satisfies dV/dt ≤ u'y
(discrete: V(x⁺) − V(x) ≤ u'y), i.e. (the KYP lemma) when the LMI

    continuous:  L(P) = [[A'P + PA, PB − C'], [B'P − C, −(D + D')]]            ⪯ 0
    discrete:    L(P) = [[A'PA − P, A'PB − C'], [B'PA − C, B'PB − (D + D')]]   ⪯ 0

has a solution P ⪰ 0 (python-control's ``ispassive`` asks the same LMI of
cvxopt). :func:`check_passivity` decides it (:class:`~.verdicts.PassivityVerdict`):

``not passive`` — a witness (:class:`PassivityWitness`), each a proof for every P ⪰ 0:

- ``unstable mode``: an eigenvector v of A with Re λ > 0 (|λ| > 1) and Cv ≠ 0.
  From [v; 0]: 2 Re λ · vᴴPv ≤ 0 forces Pv = 0; then [v; −αCv] gives
  2α|Cv|² − α²(Cv)ᴴ(D + D')Cv > 0 for small α > 0. (Observability of the
  mode suffices; a minimal system's unstable pole is such a mode.)
- ``frequency``: a point s = jω (discrete: z = e^{jωdt}) with
  λ_min((G(s) + G(s)ᴴ)/2) < 0: with x = (sI − A)⁻¹Bu, [x; u]ᴴL(P)[x; u] =
  −uᴴ(G + Gᴴ)u.
- ``near pole``: a point s = μ + εe^{jφ} (|φ| < π/2) next to a boundary pole μ
  (discrete: z = μ(1 + εe^{jφ})), where the same identity gives
  uᴴ(G + Gᴴ)u ≥ 2 Re s · xᴴPx ≥ 0 (discrete (|z|² − 1)xᴴPx): a double pole on
  the axis, or a simple one whose residue is not Hermitian ⪰ 0 (−1/s has
  Re G(jω) = 0 everywhere, but G(ε) = −1/ε).

Every witness is recomputed with a fresh solve and must be below
−:data:`WITNESS_RTOL` × the size of the terms of G(s) (and above the
solve's rounding, which grows with cond(sI − A)).

``passive`` — a KYP solution (:class:`~.kyp.KYPCertificate`) from
Clarabel's PSD cone in scaled coordinates
(:func:`~.storage.storage_certificate`: min t s.t. L(P) ⪯ tI, P ⪰ 0 —
on the affine set PB = C' along the null space of D + D' first, then the
whole LMI, then a lossless split for poles on the boundary), re-checked with
numpy: λ_max L(P) ≤ NONSTRICT_RTOL × the size of L's terms and
λ_min P ≥ −NONSTRICT_RTOL |P| (:data:`~.kyp.NONSTRICT_RTOL`; the LMI of a
lossless or strictly proper system is only non-strictly feasible, so an
interior-point solution is feasible to about its tolerance). Poles on the
axis need no special case in the decision: the integrator 1/s has the exact
solution P = 1 (L = 0), the double integrator a frequency witness.

``inconclusive`` — neither was obtained.

Discrete time uses the discrete KYP lemma directly (no bilinear transform):
the same witnesses on and outside the unit circle, the same LMI ladder.

Indices, when no witness rules them out (an unstable mode, a non-PR pole on the
boundary or a Jordan chain seen at the output): the input-feedforward index
ν (the largest ν with G − νI passive; for a stable G, inf over ω of
λ_min((G + Gᴴ)/2), = min Re G(jω) for SISO) from max ν s.t. L(P) + 2ν
diag(0, I) ⪯ 0, and the output-feedback index ρ (u'y ≥ ρ|y|²; G in positive
feedback with gain ρ is passive; for stable SISO G, inf Re 1/G(jω)) from max ρ
s.t. L(P) + 2ρ [C D]'[C D] ⪯ 0 — both LMIs on Clarabel, confirmed by the
frequency sweep (:func:`~.lti.frequency_sweep`; see :class:`PassivityIndex`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..numerics.clarabel_ import solved
from .kyp import KYPCertificate, Problem, ScaledLTI, scale_system, solve_kyp
from .lti import FrequencySweep, LTIArrays, Timings, frequency_sweep, hermitian_min, lti_arrays
from .lti_stability import Mode, StabilityCheck, _mode, boundary_clusters, check_stability
from .storage import storage_certificate
from .verdicts import PassivityVerdict

__all__ = [
    "INDEX_ATOL",
    "NEAR_POLE_REL",
    "OBSERVABLE_RTOL",
    "WITNESS_RTOL",
    "PassivityCheck",
    "PassivityIndex",
    "PassivityWitness",
    "check_passivity",
]

#: A witness must have λ_min((G + Gᴴ)/2) below −WITNESS_RTOL × (|C|₂|(sI − A)⁻¹B|₂ + |D|₂):
#: a decision margin far above rounding (eps·cond) and below the indices' 1e-6 tests.
WITNESS_RTOL = 1e-8
#: An unstable mode is observable when |Cv| > OBSERVABLE_RTOL |C|₂ |v| (rounding: eps·cond).
OBSERVABLE_RTOL = 1e-8
#: LMI index vs the sweep's, relative to the magnitude g of G (resp. 1/g for ρ):
#: Clarabel at 1e-10 gives ~1e-9; the sweep's refined minimum is exact to rounding.
INDEX_ATOL = 1e-6
#: Distance ε of the near-pole points, relative to the nearest other eigenvalue
#: (and to max(|A|, |μ|, 1) rad/s; discrete: relative to 1).
NEAR_POLE_REL = 1e-3


# ---------------------------------------------------------------- results
@dataclass(frozen=True)
class PassivityWitness:
    """A proof that no P ⪰ 0 solves the KYP LMI (see the module docstring).

    Attributes
    ----------
    kind
        ``unstable mode``, ``frequency`` or ``near pole``.
    point
        s (continuous) or z (discrete) where G was evaluated; NaN for an unstable
        mode, and for the ω → ∞ limit (then G = D).
    omega
        The frequency, rad/s (``frequency`` only; inf for the limit).
    value
        λ_min((G + Gᴴ)/2) at the point (Re G for SISO), units of G.
    threshold
        The value must be below −threshold (WITNESS_RTOL and rounding).
    direction
        The input direction u (unit, complex m) with uᴴ(G + Gᴴ)u / 2 = value.
    G
        G at the point (m × m complex).
    mode
        ``unstable mode``: the eigenpair with its observability |Cv|/|C|.
    pole
        ``near pole``: the boundary pole μ.
    """

    kind: str
    point: complex
    omega: float | None
    value: float
    threshold: float
    direction: np.ndarray | None
    G: np.ndarray | None
    mode: Mode | None = None
    pole: complex | None = None


@dataclass(frozen=True)
class PassivityIndex:
    """A passivity index, computed by an LMI and confirmed by the frequency sweep.

    Attributes
    ----------
    value
        The index (ν in units of G, ρ in units of 1/G; inf when unbounded).
    sweep
        The sweep's value: inf over the boundary of λ_min((G + Gᴴ)/2) for ν, of the
        Hermitian part of G⁻¹ for ρ (the index of a stable G); None when undefined.
    width
        The index is certified in [value − width, value + width] (``lmi``: the
        LMI's distance to the sweep; ``bracket``: the step below the sweep's value
        at which the KYP LMI re-checks).
    method
        ``lmi`` (the maximisation's optimum, re-checked, within INDEX_ATOL of the
        sweep) or ``bracket`` (the sweep's value; the margin LMI re-checks G − (ν − width),
        resp. ρ − width, and the sweep's minimum bounds the index above).
    certificate
        The re-checked KYP solution behind it.
    """

    value: float
    sweep: float | None
    width: float
    method: str
    certificate: KYPCertificate


@dataclass(frozen=True)
class PassivityCheck:
    """The passivity verdict of one system and everything that backs it.

    Attributes
    ----------
    verdict
        :class:`~.verdicts.PassivityVerdict`.
    reason
        One sentence: what proves the verdict.
    dt
        Sampling period, s (0: continuous).
    certificate
        ``passive``: the re-checked KYP solution (also computed, with t* > 0, when
        the LMI fails).
    witness
        ``not passive``: the witness.
    ifp
        The input-feedforward index ν (units of G; G − νI is passive), or None.
    ofp
        The output-feedback index ρ (units of 1/G; u'y ≥ ρ|y|²), or None.
    sweep
        The frequency sweep (None for an unstable-mode witness).
    stability
        :func:`~.lti_stability.check_stability` of the same realization.
    timings
        ``witness``, ``kyp``, ``indices`` and total wall time, s.
    """

    verdict: PassivityVerdict
    reason: str
    dt: float
    certificate: KYPCertificate | None
    witness: PassivityWitness | None
    ifp: PassivityIndex | None
    ofp: PassivityIndex | None
    sweep: FrequencySweep | None
    stability: StabilityCheck
    timings: Timings

    @property
    def index(self) -> float | None:
        """The input-feedforward index ν (units of G), None when it does not exist."""
        return None if self.ifp is None else self.ifp.value

    @property
    def output_index(self) -> float | None:
        """The output-feedback index ρ (units of 1/G; inf: unbounded), or None."""
        return None if self.ofp is None else self.ofp.value


# ---------------------------------------------------------------- witnesses
def _witness_at(S: LTIArrays, s: complex, kind: str, omega: float | None = None,
                pole: complex | None = None) -> PassivityWitness | None:
    """Recompute G(s) with a fresh solve; a witness when λ_min He G/2 < −threshold."""
    n = S.n
    eps = np.finfo(float).eps
    if n:
        M = s * np.eye(n) - S.A
        cond = float(np.linalg.cond(M))
        if not math.isfinite(cond):
            return None
        X = np.linalg.solve(M, S.B.astype(complex))
        G = S.C @ X + S.D
        size = float(np.linalg.norm(S.C, 2) * np.linalg.norm(X, 2) + np.linalg.norm(S.D, 2))
    else:
        cond, G = 1.0, S.D.astype(complex)
        size = float(np.linalg.norm(S.D, 2))
    H = 0.5 * (G + G.conj().T)
    ev, U = np.linalg.eigh(H)
    thr = size * max(WITNESS_RTOL, 100 * max(n, 1) * eps * cond)
    if not (ev[0] < -thr):
        return None
    return PassivityWitness(kind, complex(s), omega, float(ev[0]), thr, U[:, 0], G, None, pole)


def _unstable_mode_witness(S: LTIArrays, lam: np.ndarray, V: np.ndarray
                           ) -> PassivityWitness | None:
    """The most observable eigenvector beyond the boundary (|Cv| > OBSERVABLE_RTOL |C|)."""
    best: Mode | None = None
    for i in np.flatnonzero(S.distance(lam) > S.boundary_tol()):
        md = _mode(S, lam[i], V[:, i])
        if md.output_norm > OBSERVABLE_RTOL and (best is None
                                                 or md.output_norm > best.output_norm):
            best = md
    if best is None:
        return None
    return PassivityWitness("unstable mode", complex(np.nan, np.nan), None, float("nan"),
                            OBSERVABLE_RTOL, None, None, best)


def _frequency_witness(S: LTIArrays, sw: FrequencySweep) -> PassivityWitness | None:
    """The sweep's minimum (or the ω → ∞ limit, tried at finite ω first), recomputed."""
    order = np.argsort(np.where(np.isfinite(sw.h), sw.h, np.inf))[:8]
    cands = [sw.w_min, *sw.w[order[np.isfinite(sw.h[order]) & (sw.h[order] < 0)]]]
    for w in cands:
        if np.isfinite(w):
            wit = _witness_at(S, complex(S.point(np.array([w]))[0]), "frequency", float(w))
            if wit is not None:
                return wit
    if not S.discrete and np.isfinite(sw.h_inf) and sw.h_inf < 0:
        top = float(sw.w[-1]) if sw.w.size else 1.0
        for k in range(1, 7):
            w = top * 10.0**k
            wit = _witness_at(S, 1j * w, "frequency", w)
            if wit is not None:
                return wit
        D = S.D.astype(complex)
        ev, U = np.linalg.eigh(0.5 * (D + D.conj().T))
        thr = WITNESS_RTOL * float(np.linalg.norm(S.D, 2))
        if ev[0] < -thr:
            return PassivityWitness("frequency", complex(np.nan, np.nan), math.inf,
                                    float(ev[0]), thr, U[:, 0], D)
    return None


def _near_pole_witness(S: LTIArrays, lam: np.ndarray) -> PassivityWitness | None:
    """Points s = μ + εe^{jφ} next to each boundary pole μ (see the module docstring)."""
    phis = np.linspace(-0.45 * math.pi, 0.45 * math.pi, 7)
    scale = max(float(np.linalg.norm(S.A, 2)) if S.n else 0.0, 1.0)
    for bp, members in boundary_clusters(S, lam):
        others = np.delete(lam, members)
        mu = bp.value
        if S.discrete:
            gap = float(np.min(np.abs(others - mu))) if others.size else 1.0
            eps = NEAR_POLE_REL * min(gap, 1.0)
            pts = mu * (1.0 + eps * np.exp(1j * phis))
        else:
            gap = float(np.min(np.abs(others - mu))) if others.size else scale
            eps = NEAR_POLE_REL * min(gap, max(scale, abs(mu)))
            pts = mu + eps * np.exp(1j * phis)
        h = hermitian_min(S.response(pts))
        wit = _witness_at(S, complex(pts[int(np.argmin(h))]), "near pole", None, mu)
        if wit is not None:
            return wit
    return None


# ------------------------------------------------------------------ check
def check_passivity(sys: Any, indices: bool = True) -> PassivityCheck:
    """Decide the passivity of a square python-control system, with certificate or witness.

    Parameters
    ----------
    sys
        :class:`control.StateSpace` or :class:`control.TransferFunction`, continuous
        or discrete time, with as many outputs as inputs; or an
        :class:`~.lti.LTIArrays`.
    indices
        Also compute the indices ν and ρ (two to six more SDPs).

    Returns
    -------
    PassivityCheck
        ``passive`` (re-checked KYP solution), ``not passive`` (a witness) or
        ``inconclusive``; the indices ν and ρ when no unstable mode rules them out.

    Raises
    ------
    ValueError
        For a non-square system, or non-finite matrices (one line).
    TypeError
        For an object that is not a python-control system.

    Examples
    --------
    >>> import control as ct
    >>> from hsc_verify.analysis import check_passivity
    >>> r = check_passivity(ct.tf([1, 2], [1, 1]))
    >>> str(r.verdict), round(r.index, 6)
    ('passive', 1.0)
    """
    t0 = time.perf_counter()
    S = sys if isinstance(sys, LTIArrays) else lti_arrays(sys)
    p, m = S.D.shape
    if p != m:
        raise ValueError(f"passivity needs a square system (as many outputs as inputs), "
                         f"got outputs × inputs = {p} × {m}")
    stab = check_stability(S)
    lam, V = np.linalg.eig(S.A)
    parts: list[tuple[str, float]] = []

    def result(verdict: PassivityVerdict, reason: str, cert: KYPCertificate | None,
               wit: PassivityWitness | None, sw: FrequencySweep | None,
               idx: tuple[PassivityIndex | None, ...] = (None, None)) -> PassivityCheck:
        return PassivityCheck(verdict, reason, S.dt, cert, wit, *idx, sw, stab,
                              Timings(time.perf_counter() - t0, tuple(parts)))

    wit = _unstable_mode_witness(S, lam, V)
    if wit is not None:
        parts.append(("witness", time.perf_counter() - t0))
        md = wit.mode
        return result(PassivityVerdict.NOT_PASSIVE,
                      f"observable unstable mode λ = {md.eigenvalue:.6g} (|Cv|/|C| = "
                      f"{md.output_norm:.3g}, eigenvector residual {md.residual:.2g})",
                      None, wit, None)
    sw = frequency_sweep(S)
    near = _near_pole_witness(S, lam)
    wit = _frequency_witness(S, sw) or near
    t1 = time.perf_counter()
    parts.append(("witness", t1 - t0))
    Z = scale_system(S)
    cert = None
    if wit is None:
        cert = storage_certificate(S, Z)
        parts.append(("kyp", time.perf_counter() - t1))
    # no ν or ρ repairs a pole of G beyond the boundary, a non-PR boundary pole or a
    # Jordan chain seen at the output: then the indices do not exist
    jm = stab.unstable_mode
    chain = jm is not None and jm.generalized is not None and jm.output_norm > OBSERVABLE_RTOL
    t2 = time.perf_counter()
    idx = (None, None) if near is not None or chain or not indices else _indices(S, Z, sw)
    parts.append(("indices", time.perf_counter() - t2))
    if wit is not None:
        where = (f"ω = {wit.omega:.6g} rad/s" if wit.kind == "frequency"
                 else f"s = {wit.point:.6g} next to the pole {wit.pole:.6g}")
        return result(PassivityVerdict.NOT_PASSIVE,
                      f"{wit.kind} witness: λ_min((G + Gᴴ)/2) = {wit.value:.6g} < "
                      f"−{wit.threshold:.2g} at {where}", None, wit, sw, idx)
    if cert.ok:
        return result(PassivityVerdict.PASSIVE,
                      f"KYP solution re-checked: λ_max L(P) = {cert.lam_max_L:.2g} ≤ "
                      f"{cert.tol:.2g}, λ_min P = {cert.lam_min_P:.3g} (scaled; margin t* = "
                      f"{cert.value:.3g}, {cert.status})", cert, None, sw, idx)
    return result(PassivityVerdict.INCONCLUSIVE,
                  f"no witness (sweep min {sw.nu:.3g}) and the KYP LMI does not re-check "
                  f"(λ_max L = {cert.lam_max_L:.3g} > {cert.tol:.2g}, t* = {cert.value:.3g}, "
                  f"{cert.status})", cert, None, sw, idx)


def _indices(S: LTIArrays, Z: ScaledLTI, sw: FrequencySweep
             ) -> tuple[PassivityIndex | None, PassivityIndex | None]:
    """The indices ν and ρ, each computed by an LMI and confirmed by the sweep.

    The LMI's optimum is accepted (``lmi``) when it re-checks and lies within
    tol = INDEX_ATOL · max(g, |ref|) of the sweep's value ref (g: the magnitude
    of G; 1/g for ρ). Otherwise — at an optimum where the LMI is degenerate
    (ν at the ω → ∞ limit λ_min(D + D')/2, say) Clarabel may stop short
    (``AlmostSolved``, ``InsufficientProgress``) — the sweep's value is accepted
    (``bracket``) when the margin LMI re-checks G − (ref − δ) (resp. ρ = ref − δ)
    for δ = tol, 10 tol, 100 tol or 1000 tol: the index then lies in [ref − δ, ref],
    the sweep's minimum bounding it above.
    """
    out: list[PassivityIndex | None] = []
    for kind, ref, unit in ((Problem.IFP, sw.nu, Z.g), (Problem.OFP, sw.r_min, 1.0 / Z.g)):
        c = solve_kyp(S, Z, kind)
        res = None
        if math.isfinite(ref):
            tol = INDEX_ATOL * max(unit, abs(ref))
            if solved(c.status) and c.ok and abs(c.value - ref) <= tol:
                res = PassivityIndex(c.value, float(ref), abs(c.value - ref), "lmi", c)
            else:
                for k in range(4):
                    d = tol * 10.0**k
                    shift = {"nu": ref - d} if kind is Problem.IFP else {"rho": ref - d}
                    cb = solve_kyp(S, Z, Problem.MARGIN, **shift)
                    if cb.ok:
                        res = PassivityIndex(float(ref), float(ref), d, "bracket", cb)
                        break
        elif kind is Problem.OFP and c.value == math.inf and c.ok and np.all(np.isnan(sw.r)):
            # G ≡ 0 (or singular everywhere): u'y ≥ ρ|y|² for every ρ
            res = PassivityIndex(math.inf, None, 0.0, "lmi", c)
        out.append(res)
    return out[0], out[1]
