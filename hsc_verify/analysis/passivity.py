"""Passivity of the steering column's ports: the decision, the index to δ, the energy runs.

:func:`passivity_verdict` decides one port (:mod:`hsc_verify.analysis.ports`)
with the one LTI stack: its KYP LMIs (:mod:`hsc_verify.analysis.kyp`, in
the port's scaled coordinates), the frequency sweep on the column's grid
(:func:`port_sweep`) and the general check
(:func:`~hsc_verify.analysis.lti_passivity.check_passivity`). What is the
column's own: the strict-certificate ladder (:func:`strict_certificate`: the
strict margin LMI, the Riccati polish, the mechanical energy plus a Lyapunov
term) and the IFP index to δ (:func:`ifp_index`, a bisection on strict
certificates). For a stable G the index equals inf_ω Re G(jω), the ω → ∞
limit (= D = 0 here) included. Because D = 0 the index of a passive port is
exactly 0 and the LMI at ν = 0 is only non-strictly feasible; the strict
certificates are for ν = index − δ. :func:`hand_energy_run` measures the
energy supplied at the hand port in the nonlinear simulator (the motor
torque limit).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..numerics.clarabel_ import solved
from ..params import Impedances, PlantParams
from .kyp import (
    NONSTRICT_RTOL,
    KYPCertificate,
    Problem,
    ScaledLTI,
    Source,
    recheck,
    riccati_certificate,
    solve_kyp,
)
from .lti import FrequencySweep, frequency_sweep
from .lti_passivity import PassivityCheck, check_passivity
from .ports import PortSystem, pbh_margin, scaled
from .verdicts import PassivityVerdict

__all__ = [
    "DELTA",
    "SWEEP_DECADES",
    "SWEEP_POINTS",
    "PassivityResult",
    "PassivityVerdict",
    "hand_energy_run",
    "ifp_index",
    "passivity_verdict",
    "port_sweep",
    "saturated_storage",
    "strict_certificate",
    "witness_below",
]

#: Tightness step of the IFP index (units of G: rad/s per N m), the brief's 1e-6.
DELTA = 1e-6


# --------------------------------------------------------- frequency sweep
#: The column's sweep: points of the log grid and its decades beyond the pole magnitudes.
SWEEP_POINTS, SWEEP_DECADES = 20000, 3.0


def port_sweep(sys: PortSystem, n_points: int = SWEEP_POINTS) -> FrequencySweep:
    """Re G(jω) of a port on a log grid 1e-3 × the slowest to 1e3 × the fastest pole.

    The one frequency sweep (:func:`~hsc_verify.analysis.lti.frequency_sweep`)
    on the column's grid, G evaluated on the port's own realization (not
    re-balanced: the column's reports keep their numbers); for a stable G its
    :attr:`~.lti.FrequencySweep.nu` is the IFP index (the ω → ∞ limit D included).

    Parameters
    ----------
    sys
        The port.
    n_points
        Points of the log grid.

    Returns
    -------
    FrequencySweep
    """
    return frequency_sweep(sys.lti, n_points, SWEEP_DECADES, balance=False)


def witness_below(sys: PortSystem, sw: FrequencySweep, level: float) -> tuple[float, float] | None:
    """A frequency ω with Re G(jω) < level (recomputed), or None.

    Parameters
    ----------
    sys
        The port.
    sw
        Its sweep (the candidates: the refined minimum, the grid's five
        smallest values, and three decades above the grid).
    level
        The level to get below, rad/s per N·m.

    Returns
    -------
    (ω rad/s, Re G(jω)) or None
    """
    cands = [sw.w_min, *sw.w[np.argsort(sw.h)[:5]]]
    hi = float(sw.w[-1])
    cands += [hi * 10**k for k in range(1, 4)]  # towards the omega -> inf limit
    for w in cands:
        r = float(sys.response(np.array([w])).real[0])
        if r < level:
            return float(w), r
    return None


# ------------------------------------------------------------------ verdict
@dataclass(frozen=True)
class PassivityResult:
    """The three-valued verdict of one port and everything that backs it.

    Attributes
    ----------
    port
        The port decided.
    verdict
        :class:`~hsc_verify.analysis.verdicts.PassivityVerdict`: ``passive``,
        ``not passive`` or ``inconclusive``.
    reason
        One sentence: what proves the verdict.
    index
        The IFP index ν* from the LMI (rad/s per N·m).
    index_lmi, at_zero, below, above
        The index LMI, the margin LMI at ν = 0, at ν* − δ and at ν* + δ.
    sweep
        The frequency sweep.
    witness
        (ω, Re G(jω)) with Re G < −δ, for ``not passive``.
    above_witness
        (ω, Re G(jω) − (ν* + δ)) < 0: G − (ν* + δ) is not passive.
    stable
        max Re λ(A) < 0.
    energy
        For road torque none: (|PB − C'|_max / |C|_max, λ_max(A'P + PA) / (|P| |A|))
        of the physical energy certificate (both ≤ rounding), else None.
    pbh
        PBH minimality margins (controllable, observable).
    delta
        The tightness step δ used, rad/s per N·m.
    general
        The general check of the same realization
        (:func:`~hsc_verify.analysis.lti_passivity.check_passivity`, without its
        indices): a decided verdict needs its agreement.
    """

    port: PortSystem
    verdict: PassivityVerdict
    reason: str
    index: float
    index_lmi: KYPCertificate
    at_zero: KYPCertificate
    below: KYPCertificate
    above: KYPCertificate
    sweep: FrequencySweep
    witness: tuple[float, float] | None
    above_witness: tuple[float, float] | None
    stable: bool
    energy: tuple[float, float] | None
    pbh: tuple[float, float]
    delta: float
    general: PassivityCheck | None = None

    @property
    def agree(self) -> bool:
        """LMI and sweep agree: same verdict and |ν* − ν_sweep| ≤ δ."""
        sweep_passive = self.sweep.nu >= -self.delta
        lmi_passive = self.index >= -self.delta
        return sweep_passive == lmi_passive and abs(self.index - self.sweep.nu) <= self.delta

    @property
    def tight(self) -> bool:
        """G − (ν* − δ) has a strict certificate and G − (ν* + δ) a witness frequency."""
        return self.below.strict and self.above_witness is not None


def energy_strict_certificate(sys: PortSystem, Z: ScaledLTI, P_energy: np.ndarray, nu: float
                              ) -> KYPCertificate | None:
    """Strict certificate for G − ν (ν < D) from an exact storage P_E plus a Lyapunov term.

    With P_E B = C' and A'P_E + P_E A ⪯ 0 exactly (the mechanical energy) and
    A'X + XA = −I, P = P_E + εX with ε = (D − ν)/|XB|² makes the Schur
    complement ⪯ −ε/2 I (scaled coordinates): the quadratic term is at most ε/2.

    Parameters
    ----------
    sys
        The port.
    Z
        Its scaled form (:func:`~hsc_verify.analysis.ports.scaled`).
    P_energy
        The exact storage in the port's own coordinates.
    nu
        The index to certify (below D).

    Returns
    -------
    KYPCertificate or None
        The re-checked certificate when it is strict, else None.
    """
    from scipy.linalg import solve_continuous_lyapunov

    R = Z.D + Z.D.T - 2.0 * nu * np.eye(Z.D.shape[0])
    if not np.all(np.linalg.eigvalsh(R) > 0):
        return None
    X = solve_continuous_lyapunov(Z.A.T, -np.eye(Z.A.shape[0]))
    XB = X @ Z.B
    eps = float(np.min(np.linalg.eigvalsh(R))) / max(float(np.linalg.norm(XB, 2)) ** 2, 1e-300)
    res = recheck(sys.lti, Z, Z.scale(P_energy) + eps * X, "energy", eps, nu_s=nu,
                  source=Source.ENERGY)
    return res if res.strict else None


def strict_certificate(sys: PortSystem, nu: float, Z: ScaledLTI | None = None,
                       energy_P: np.ndarray | None = None) -> KYPCertificate:
    """The best attempt at a strict certificate for G − ν (check ``.strict``).

    The strict margin LMI (:attr:`~hsc_verify.analysis.kyp.Problem.STRICT_MARGIN`)
    first; when its margin is below the solver's accuracy, the Riccati equation of
    the same inequality (:func:`~hsc_verify.analysis.kyp.riccati_certificate`),
    then an exact storage plus a Lyapunov term (:func:`energy_strict_certificate`,
    when ``energy_P`` is given).

    Parameters
    ----------
    sys
        The port.
    nu
        The index to certify.
    Z
        Its scaled form (computed when None).
    energy_P
        An exact storage (:func:`~hsc_verify.analysis.ports.energy_certificate`) or None.

    Returns
    -------
    KYPCertificate
        The first strict certificate found, else the margin LMI's result.
    """
    Z = Z or scaled(sys)
    res = solve_kyp(sys.lti, Z, Problem.STRICT_MARGIN, nu=nu)
    if res.strict:
        return res
    alt = riccati_certificate(sys.lti, Z, nu)
    if alt is None and energy_P is not None:
        alt = energy_strict_certificate(sys, Z, energy_P, nu)
    return res if alt is None else alt


def _index_bisection(sys: PortSystem, S: ScaledLTI, cap: float, guess: float | None = None,
                     energy_P: np.ndarray | None = None, tol: float = 1e-8) -> float:
    """The largest ν ≤ cap with a re-checked strict certificate for G − ν, by bisection.

    Below the index G − ν is strictly passive and the certificate exists;
    the predicate is the re-check itself (:func:`strict_certificate`, Schur
    complement beyond rounding), which resolves ν far better than the sign of
    the solver's margin t*. The bracket starts at ``guess`` ± 1e-5 (or just
    below the cap) and is widened by doubling. The result is a certified
    lower bound on the index (to ``tol``, rad/s per N·m).
    """
    def ok(nu: float) -> bool:
        return strict_certificate(sys, nu, S, energy_P).strict

    step = 1e-5
    hi = cap if guess is None else min(cap, guess + step)
    lo = (cap - step) if guess is None else min(guess, cap) - step
    for _ in range(80):
        if ok(lo):
            break
        hi, lo, step = lo, lo - 2 * step, 2 * step
    while hi < cap and ok(hi):
        lo, hi = hi, min(cap, hi + step)
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def ifp_index(sys: PortSystem, S: ScaledLTI | None = None, delta: float = DELTA,
              energy_P: np.ndarray | None = None
              ) -> tuple[float, KYPCertificate, KYPCertificate]:
    """The IFP index ν*, to within δ, with the strict certificate of G − (ν* − δ).

    No ν above ν_cap = λ_min(D + D')/2 can satisfy the LMI (its (2,2) block
    would be positive). For D = 0 the optimum of a passive port sits exactly
    at that limit, where the LMI is degenerate (its zero (2,2) entry forces
    PB = C') and Clarabel's maximisation stops short (or fails). So: when
    G − (ν_cap − δ) has a strict certificate (:func:`strict_certificate`),
    ν* = ν_cap; otherwise ν* is the largest ν with a re-checked strict
    certificate (a certified lower bound), found by bisection from the
    maximisation's optimum (:func:`_index_bisection`); tightness then asks for
    a certificate at ν* − δ and a witness at ν* + δ.

    Parameters
    ----------
    sys
        The port.
    S
        Its scaled form (computed when None).
    delta
        Tightness step, rad/s per N·m.
    energy_P
        An exact storage (:func:`~hsc_verify.analysis.ports.energy_certificate`) or None.

    Returns
    -------
    (ν*, the maximisation's result, the certificate attempt at ν* − δ)
    """
    S = S or scaled(sys)
    idx = solve_kyp(sys.lti, S, Problem.IFP, bounded=False)
    cap = float(np.min(np.linalg.eigvalsh(0.5 * (S.D + S.D.T))))
    below = strict_certificate(sys, cap - delta, S, energy_P)
    if below.strict:
        return cap, idx, below
    ok = solved(idx.status) and math.isfinite(idx.value)
    nu = _index_bisection(sys, S, cap, idx.value if ok else None, energy_P)
    return nu, idx, strict_certificate(sys, nu - delta, S, energy_P)


def passivity_verdict(sys: PortSystem, delta: float = DELTA,
                      energy_P: np.ndarray | None = None) -> PassivityResult:
    """Decide passivity of one port; every verdict carries its certificate or witness.

    ``passive``: ν* ≥ −δ with the strict certificate of G − (ν* − δ), the KYP
    LMI at ν = 0 feasible to :data:`NONSTRICT_RTOL` (re-checked λ_max L(P, 0)
    and λ_min P with numpy), and no ω in the sweep with Re G(jω) < −δ.
    ``not passive``: a witness ω with Re G(jω) < −δ (recomputed), and the LMI
    index < −δ. Either also needs the general check
    (:func:`~hsc_verify.analysis.lti_passivity.check_passivity`, the one
    for any python-control system) to give the same verdict; the verdict logic
    is thus the general one, tightened by the column's index-to-δ evidence.
    An unstable A whose unstable mode is observable at the port is ``not
    passive`` with that mode as the witness (the general check's); otherwise
    ``inconclusive`` (an unstable A with an unobservable mode, or evidence that
    disagrees), the general verdict named in the reason.

    Parameters
    ----------
    sys
        The port.
    delta
        Tightness step and decision margin, rad/s per N·m.
    energy_P
        An exact storage matrix (:func:`~hsc_verify.analysis.ports.energy_certificate`):
        re-checked, and used to build a strict certificate when the solver's margin is
        too small.

    Returns
    -------
    PassivityResult
        The verdict, its one-sentence reason, and every certificate and witness.
    """
    S = scaled(sys)
    stable = bool(np.max(np.linalg.eigvals(sys.A).real) < 0)
    sw = port_sweep(sys)
    nu, idx, below = ifp_index(sys, S, delta, energy_P)
    at0 = solve_kyp(sys.lti, S, Problem.STRICT_MARGIN)
    above = solve_kyp(sys.lti, S, Problem.STRICT_MARGIN, nu=nu + delta)
    wit = witness_below(sys, sw, -delta)
    above_w = witness_below(sys, sw, nu + delta)
    above_wit = None if above_w is None else (above_w[0], above_w[1] - (nu + delta))
    energy = None if energy_P is None else _energy_errors(sys, energy_P)
    pbh = pbh_margin(S.A, S.B, S.C)
    gen = check_passivity(sys.lti, indices=False)
    general = f"general check: {gen.verdict} ({gen.reason})"
    if not stable and (gen.verdict is PassivityVerdict.NOT_PASSIVE and gen.witness is not None
                       and gen.witness.kind == "unstable mode"):
        # an unstable mode that shows at the port: provably not passive (issue 13)
        verdict = PassivityVerdict.NOT_PASSIVE
        reason = f"A is not Hurwitz and its unstable mode is observable at the port; {general}"
    elif not stable:
        verdict = PassivityVerdict.INCONCLUSIVE
        reason = ("A is not Hurwitz: the sweep's index theory needs a stable realization; "
                  + general)
    elif (wit is not None and nu < -delta
          and gen.verdict is PassivityVerdict.NOT_PASSIVE):
        verdict = PassivityVerdict.NOT_PASSIVE
        reason = (f"witness ω = {wit[0]:.6g} rad/s with Re G(jω) = {wit[1]:.6g} < 0; "
                  f"LMI index ν* = {nu:.6g}")
    elif (nu >= -delta and below.strict and at0.ok_terms and wit is None
          and gen.verdict is PassivityVerdict.PASSIVE):
        verdict = PassivityVerdict.PASSIVE
        reason = (f"KYP LMI at ν = 0 feasible to {NONSTRICT_RTOL:g}·|L| (λ_max L(P,0) = "
                  f"{at0.lam_max_L:.2g}, λ_min P = {at0.lam_min_P:.3g}); strict certificate "
                  f"for G − ({nu - delta:.3g}) ({below.source}, Schur complement λ_max = "
                  f"{below.schur_max:.3g}); min Re G(jω) = {sw.h_min:.3g}")
    else:
        verdict = PassivityVerdict.INCONCLUSIVE
        reason = (f"ν* = {nu:.3g} (maximisation: {idx.status}), sweep ν = {sw.nu:.3g}, "
                  f"witness {'found' if wit else 'none'}, strict certificate at ν* − δ: "
                  f"{below.strict}, LMI at 0 within tolerance: {at0.ok_terms}; {general}")
    return PassivityResult(sys, verdict, reason, nu, idx, at0, below, above, sw, wit, above_wit,
                           stable, energy, pbh, delta, gen)


def _energy_errors(sys: PortSystem, P: np.ndarray) -> tuple[float, float]:
    """(|PB − C'|_max / |C|_max, λ_max(A'P + PA) / (|P| |A|)) of a storage P."""
    e1 = float(np.max(np.abs(P @ sys.B - sys.C.T)) / np.max(np.abs(sys.C)))
    Q = sys.A.T @ P + P @ sys.A
    # rounding scale of A'P + PA: |P| |A| (the damping itself may be far smaller)
    e2 = float(np.max(np.linalg.eigvalsh(0.5 * (Q + Q.T)))) / (
        float(np.linalg.norm(P, 2)) * float(np.linalg.norm(sys.A, 2)))
    return e1, e2


# ------------------------------------------------------- torque-limit runs
def hand_energy_run(params: PlantParams, z: Impedances, amplitude: float, omega: float,
                    duration: float, rtol: float = 1e-10, atol: float = 1e-12
                    ) -> dict[str, np.ndarray]:
    """Supplied energy at the hand port in the nonlinear simulator, from rest.

    The hand torque τ(t) = amplitude · sin(ω t) (N·m, rad/s) is applied through
    the simulator's own human channel with b_H = 0 and θ_H = θ_SW + τ/k_H, so
    that k_H (θ_H − θ_SW) − b_H ω_SW = τ exactly. The right-hand side is the
    production model :func:`hsc_verify.plant.nonlinear.casadi_rhs` (which applies
    ``plant.motor_torque_limit`` and the trail torque), integrated by CVODES
    (BDF) with W(t) = ∫ τ ω_SW dt (J) and t as two more states.

    Parameters
    ----------
    params
        Plant parameters (road torque, ``motor_torque_limit``, tyre model).
    z
        The impedances (the human's k_H carries the torque; b_H is set to 0).
    amplitude, omega
        Hand torque amplitude (N·m) and frequency (rad/s).
    duration
        Simulated time, s.
    rtol, atol
        CVODES tolerances.

    Returns
    -------
    dict
        ``t`` (s), ``W`` (J), ``tau_M`` (N·m, the automation's impedance torque
        after the limit), ``x`` (N, 9).
    """
    import casadi as ca

    from ..plant.nonlinear import casadi_rhs, cvodes_options

    zh = Impedances(z.k_H, 0.0, z.k_A, z.b_A)
    f = casadi_rhs(params, zh)
    s = ca.SX.sym("s", 11)  # 9 states, W, t
    tau = amplitude * ca.sin(omega * s[10])
    xd = f(s[:9], ca.vertcat(s[0] + tau / zh.k_H, 0.0, 0.0, 0.0))  # [th_H, th_A, tau_V, F_w]
    ode = {"x": s, "ode": ca.vertcat(xd, tau * s[1], 1.0)}
    n_out = max(200, int(duration * omega / (2 * math.pi) * 80))
    t = np.linspace(0.0, duration, n_out + 1)
    integ = ca.integrator("hand_energy", "cvodes", ode, 0.0, list(t[1:]),
                          cvodes_options(rtol, atol))
    traj = np.array(integ(x0=np.zeros(11))["xf"]).T
    traj = np.vstack([np.zeros((1, 11)), traj])
    x = traj[:, :9]
    n = params.belt_ratio
    tm = zh.k_A * (-n * x[:, 2]) - n * zh.b_A * x[:, 3]
    if params.motor_torque_limit is not None:
        tm = np.clip(tm, -params.motor_torque_limit, params.motor_torque_limit)
    return {"t": t, "W": traj[:, 9], "tau_M": tm, "x": x}


def saturated_storage(params: PlantParams, z: Impedances, x: np.ndarray) -> np.ndarray:
    """Column energy with the saturated spring's storage V(φ) = ∫₀^φ sat(k_A σ) dσ, J.

    For road torque none: E = ½J1ω_SW² + ½J2ω_S² + ½K_T(θ_SW − θ_S)² + V(nθ_S).

    Parameters
    ----------
    params
        Plant parameters (``motor_torque_limit`` L, N·m, or None).
    z
        The impedances (k_A).
    x
        Simulator states (N, ≥ 4), as returned by :func:`hand_energy_run`.

    Returns
    -------
    ndarray (N,)
        E(t), J.
    """
    n, kA = params.belt_ratio, z.k_A
    L = params.motor_torque_limit
    phi = n * x[:, 2]
    if L is None:
        V = 0.5 * kA * phi**2
    else:
        a = np.abs(phi)
        V = np.where(kA * a <= L, 0.5 * kA * phi**2, L * a - L * L / (2 * kA))
    return (0.5 * params.J1 * x[:, 1] ** 2 + 0.5 * params.J2 * x[:, 3] ** 2
            + 0.5 * params.K_T * (x[:, 0] - x[:, 2]) ** 2 + V)
