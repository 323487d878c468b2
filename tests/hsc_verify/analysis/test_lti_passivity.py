"""Passivity of a general python-control system (issue 13 item 3;
:mod:`hsc_verify.analysis.lti_passivity`, with the KYP stack of :mod:`~hsc_verify.analysis.kyp`
and :mod:`~hsc_verify.analysis.storage`). The stability checks are in ``test_lti_stability.py``.

Oracles: python-control's own passivity tests (``control/tests/passivity_test.py`` of
python-control/python-control, re-entered as data: the systems and the expected
verdicts; the ``A*1e12`` edge case is from the file's older revision 01b5591, dropped
later); closed forms (Re G(jω) of low-order systems, residues);
python-control's own frequency evaluation ``sys(s)`` for every witness; and, where
cvxopt is installed, ``control.ispassive`` itself. Property tests: passive systems by
construction (port-Hamiltonian, storage x'Qx/2), and their negations.
"""

from __future__ import annotations

import control as ct
import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from hsc_verify.analysis import (
    PassivityVerdict,
    StabilityVerdict,
    check_passivity,
    check_stability,
    passivity_verdict,
)
from hsc_verify.analysis.kyp import kyp_lmi
from hsc_verify.analysis.lti import lti_arrays
from tests.hsc_verify.analysis.systems import SIZES, msd, random_matrices
from tests.tolerances import (
    EIGENPAIR_RTOL,
    GENERAL_INDEX_ATOL,
    KYP_ORIGINAL_RTOL,
    OBSERVABLE_CHECK_RTOL,
    PC_INDEX_STEP_CONTINUOUS,
    PC_INDEX_STEP_DISCRETE,
    WITNESS_RECOMPUTE_RTOL,
)

EPS = np.finfo(float).eps

# ------------------------------------------------- python-control's test systems
# control/tests/passivity_test.py: the matrices of test_ispassive_ctime/_dtime/_edge_cases
_A = np.array([[0.0, 1.0], [-2.0, -2.0]])
_B = np.array([[0.0], [1.0]])
_C = np.array([[-1.0, 2.0]])
_D = np.array([[1.5]])
_A_D = np.array([[-2.0, 0.0], [0.0, 0.0]])  # their A_d (a pole at 0)
_A_E = np.array([[-3.0, 0.0], [0.0, -2.0]])  # their module-level A
_TF_INDEX = ct.tf([1, 1, 5, 0.1], [1, 2, 3, 4])  # test_passivity_indices_*

PC_SYSTEMS = {  # name -> (system, python-control's expected ispassive)
    "ctime": (ct.ss(_A, _B, _C, _D), True),
    "ctime, D = -1.5": (ct.ss(_A, _B, _C, -_D), False),
    "dtime (bilinear, Ts = 1)": (ct.sample_system(ct.ss(_A, _B, _C, _D), 1, method="bilinear"),
                                 True),
    "edge: (A, B, C, 0)": (ct.ss(_A_E, _B, _C, 0 * _D), True),
    "edge: (A_d, B, C, D)": (ct.ss(_A_D, _B, _C, _D), True),
    "edge: (A*1e12, B, C, 0)": (ct.ss(_A_E * 1e12, _B, _C, 0 * _D), True),
    "edge: (A, 0, 0, D)": (ct.ss(_A_E, 0 * _B, 0 * _C, _D), True),
    "edge: (0, B, C, D)": (ct.ss(0 * _A_E, _B, _C, _D), True),
    "edge: (0, 0, 0, 0)": (ct.ss(0 * _A_E, 0 * _B, 0 * _C, 0 * _D), True),
    "tf 1/(s+2)": (ct.tf([1], [1, 2]), True),
    "tf 1/(s-2)": (ct.tf([1], [1, -2]), False),
}


def _G(sys, s: complex) -> np.ndarray:
    """python-control's own evaluation of sys at the complex point s (m × m)."""
    return np.atleast_2d(np.asarray(sys(s), dtype=complex))


def _hermitian_min(G: np.ndarray) -> float:
    return float(np.linalg.eigvalsh(0.5 * (G + G.conj().T))[0])


def _check_witness(sys, r) -> None:
    """A 'not passive' result's witness, re-verified independently of the code."""
    w = r.witness
    assert r.verdict is PassivityVerdict.NOT_PASSIVE and w is not None
    if w.kind == "unstable mode":
        A, C = lti_arrays(sys).A, lti_arrays(sys).C
        lam, v = w.mode.eigenvalue, w.mode.vector
        scale = max(1.0, float(np.linalg.norm(A, 2)))
        assert np.linalg.norm(A @ v - lam * v) <= EIGENPAIR_RTOL * scale
        assert (lam.real > 0) if not sys.isdtime(strict=True) else (abs(lam) > 1)
        assert np.linalg.norm(C @ v) > OBSERVABLE_CHECK_RTOL * np.linalg.norm(C, 2)
        return
    if not np.isfinite(w.point):  # the ω → ∞ limit: He D
        D = lti_arrays(sys).D
        assert w.value == pytest.approx(_hermitian_min(D.astype(complex)), rel=EIGENPAIR_RTOL)
        assert w.value < 0
        return
    G = _G(sys, w.point)
    h = _hermitian_min(G)
    assert h == pytest.approx(w.value, abs=WITNESS_RECOMPUTE_RTOL * np.abs(G).max())
    assert h < -w.threshold < 0
    if sys.isdtime(strict=True):
        assert abs(w.point) >= 1.0 - EPS  # on (e^{jθ} stored to eps) or outside the circle
    else:
        assert w.point.real >= 0.0  # in the closed right half plane


def _check_certificate(sys, r) -> None:
    """A 'passive' result's storage, re-checked by the test in original coordinates."""
    assert r.verdict is PassivityVerdict.PASSIVE and r.certificate.ok
    S = lti_arrays(sys)
    P = r.certificate.P
    L = kyp_lmi(S, P)
    nA, nB, nP = (float(np.linalg.norm(X, 2)) if X.size else 0.0 for X in (S.A, S.B, P))
    data = [float(np.linalg.norm(X, 2)) if X.size else 0.0 for X in (S.C, S.D + S.D.T)]
    if S.discrete:  # the sizes of the terms summed in L
        parts = [nA * nA * nP, nP, nA * nP * nB, nB * nB * nP, *data]
    else:
        parts = [2 * nA * nP, nP * nB, *data]
    size = max(*parts, 1e-300)
    assert np.max(np.linalg.eigvalsh(L)) <= KYP_ORIGINAL_RTOL * size
    if P.size:
        assert np.min(np.linalg.eigvalsh(P)) >= -KYP_ORIGINAL_RTOL * np.linalg.norm(P, 2)


@pytest.mark.parametrize("name", list(PC_SYSTEMS))
def test_python_control_passivity_systems(name: str) -> None:
    """python-control's test systems get python-control's verdicts, with proofs."""
    sys, expected = PC_SYSTEMS[name]
    r = check_passivity(sys)
    assert r.verdict == ("passive" if expected else "not passive"), r.reason
    if expected:
        _check_certificate(sys, r)
    else:
        _check_witness(sys, r)


def test_python_control_unstable_tf_witness_is_its_mode() -> None:
    """test_transfer_function: 1/(s − 2) is not passive; the witness is the pole s = 2."""
    r = check_passivity(ct.tf([1], [1, -2]))
    assert r.witness.kind == "unstable mode"
    assert r.witness.mode.eigenvalue == pytest.approx(2.0, abs=EIGENPAIR_RTOL * 2.0)
    assert r.index is None  # no ν repairs an unstable pole


@pytest.mark.parametrize(("dt", "step"), [(0.0, PC_INDEX_STEP_CONTINUOUS),
                                          (0.1, PC_INDEX_STEP_DISCRETE)])
def test_python_control_index_cases(dt: float, step: float) -> None:
    """test_passivity_indices_ctime/_dtime: G − ν and G in positive feedback with ρ are
    passive; one step further (1e-6 continuous, 1e-2 discrete) they are not."""
    G = _TF_INDEX if dt == 0 else ct.sample_system(_TF_INDEX, dt)  # zoh, as there
    r = check_passivity(G)
    nu, rho = r.index, r.output_index
    assert isinstance(nu, float) and isinstance(rho, float)
    assert check_passivity(ct.parallel(G, -nu)).verdict == "passive"
    assert check_passivity(ct.feedback(G, rho, sign=1)).verdict == "passive"
    for shifted in (ct.parallel(G, -nu - step), ct.feedback(G, rho + step, sign=1)):
        q = check_passivity(shifted)
        _check_witness(shifted, q)
    # both confirmed by the sweep: ν = G(0) = 0.1/4 (Re G is smallest at ω = 0; the zoh
    # keeps the DC gain), so G itself is passive
    assert nu == pytest.approx(0.025, abs=GENERAL_INDEX_ATOL)
    assert r.verdict == "passive"
    assert abs(r.ifp.value - r.ifp.sweep) <= r.ifp.width + EPS


def test_non_square_system_is_a_one_line_value_error() -> None:
    """test_system_dimension: two outputs, one input."""
    sys = ct.ss(_A, _B, np.array([[-1.0, 2.0], [0.0, 1.0]]), np.array([[1.5], [1.0]]))
    with pytest.raises(ValueError, match="square") as e:
        check_passivity(sys)
    assert "\n" not in str(e.value)
    # internal stability is a property of A alone: any shape is accepted
    assert check_stability(sys).verdict == "stable"


@pytest.mark.parametrize("name", list(PC_SYSTEMS))
def test_agrees_with_control_ispassive(name: str) -> None:
    """Where cvxopt is installed (GPL, optional), control.ispassive itself."""
    pytest.importorskip("cvxopt", reason="cvxopt is not installed (GPL; optional oracle)")
    sys, _ = PC_SYSTEMS[name]
    assert (check_passivity(sys).verdict == "passive") == bool(ct.ispassive(sys))


# ----------------------------------------------------------- closed forms
@pytest.mark.parametrize(("G", "nu", "rho"), [
    (ct.tf([1], [1, 1]), 0.0, 1.0),         # Re 1/(jω+1) = 1/(1+ω²) → 0; Re(jω + 1) = 1
    (ct.tf([1, 2], [1, 1]), 1.0, 0.5),      # Re = (2 + ω²)/(1 + ω²) ≥ 1; Re 1/G ≥ 1/2
    (ct.tf([1], [1, 0]), 0.0, 0.0),         # lossless integrator: Re G = Re 1/G = 0
    (ct.tf([0.1, 0], [1, -1], 0.1), 0.05, 0.0),  # dt z/(z−1): Re = dt/2 on the circle
    (ct.tf([0.05, 0.05], [1, -1], 0.1), 0.0, 0.0),  # Tustin integrator: lossless
])
def test_passive_systems_with_known_indices(G, nu: float, rho: float) -> None:
    r = check_passivity(G)
    _check_certificate(G, r)
    assert r.index == pytest.approx(nu, abs=GENERAL_INDEX_ATOL)
    assert r.output_index == pytest.approx(rho, abs=GENERAL_INDEX_ATOL)


def test_lossless_integrator_storage_is_exact() -> None:
    """1/s = (A, B, C) = (0, 1, 1): KYP forces P B = C', i.e. P = 1, and L(P) = 0."""
    r = check_passivity(ct.ss([[0.0]], [[1.0]], [[1.0]], [[0.0]]))
    assert r.certificate.P[0, 0] == pytest.approx(1.0, abs=KYP_ORIGINAL_RTOL)
    assert r.stability.verdict is StabilityVerdict.MARGINALLY_STABLE


@pytest.mark.parametrize(("G", "kind"), [
    (ct.tf([1], [1, 0, 0]), "frequency"),   # 1/s²: Re G(jω) = −1/ω² < 0
    (ct.tf([-1], [1, 0]), "near pole"),     # −1/s: Re G(jω) = 0, but G(ε) = −1/ε
    (ct.tf([1], [1, -1]), "unstable mode"),  # 1/(s − 1), minimal
    (ct.ss([], [], [], [[-1.0]]), "frequency"),  # G = −1
    (ct.tf([0.1], [1, -1], 0.1), "frequency"),   # dt/(z − 1): Re = −dt/2 on the circle
    (ct.tf([1], [1, 0, 1]), "frequency"),   # 1/(s² + 1): Re G < 0 above ω = 1
])
def test_not_passive_systems_have_verified_witnesses(G, kind: str) -> None:
    r = check_passivity(G)
    _check_witness(G, r)
    assert r.witness.kind == kind


def test_double_integrator_witness_matches_the_closed_form() -> None:
    G = ct.tf([1], [1, 0, 0])
    w = check_passivity(G).witness
    assert w.value == pytest.approx(-1.0 / w.omega**2, rel=WITNESS_RECOMPUTE_RTOL)


def test_uncontrollable_observable_unstable_mode_is_not_passive() -> None:
    """x' = x, y = x (u does not act): G = 0, but ∫uy can be made arbitrarily negative."""
    sys = ct.ss([[1.0]], [[0.0]], [[1.0]], [[0.0]])
    r = check_passivity(sys)
    _check_witness(sys, r)
    # unobservable instead (y = 0): V = 0 is a storage
    assert check_passivity(ct.ss([[1.0]], [[1.0]], [[0.0]], [[0.0]])).verdict == "passive"


def test_mimo_square_examples() -> None:
    a = 3.0
    diag = ct.ss(np.diag([-1.0, -2.0]), np.eye(2), np.eye(2), np.zeros((2, 2)))
    skew = np.array([[0.0, -a], [a, 0.0]])
    rot = ct.ss(-np.eye(2), np.eye(2), np.eye(2), skew)  # diag(1/(s+1)) + a rotation
    gyr = ct.ss(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((2, 0)),
                np.array([[1.0, 2.0], [-2.0, 1.0]]))
    for sys in (diag, rot, gyr):  # a skew part never changes the Hermitian part
        _check_certificate(sys, check_passivity(sys))
    assert check_passivity(rot).index == pytest.approx(0.0, abs=GENERAL_INDEX_ATOL)
    assert check_passivity(gyr).index == pytest.approx(1.0, abs=GENERAL_INDEX_ATOL)
    # a coupling that is not skew: He G = [[2Re g, 2], [2, 2Re g]] ⋡ 0; and the rotation
    # through the dynamics, (I + skew)/(s+1): He = 2 Re(g) I + 2j Im(g) skew ⋡ 0
    bad = ct.ss(-np.eye(2), np.eye(2), np.eye(2), np.array([[0.0, 2.0], [0.0, 0.0]]))
    dyn = ct.ss(-np.eye(2), np.eye(2), np.eye(2) + skew, np.zeros((2, 2)))
    for sys in (bad, dyn):
        _check_witness(sys, check_passivity(sys))
    # a MIMO transfer function (realized column by column): diag(1/(s+1), 1/s)
    tf = ct.tf([[[1], [0]], [[0], [1]]], [[[1, 1], [1]], [[1], [1, 0]]])
    _check_certificate(tf, check_passivity(tf))


def test_column_port_through_python_control() -> None:
    """The velocity-output mass-spring-damper, as a python-control system: passive."""
    G = msd(2.0, 0.7, 5.0, "velocity")
    sys = ct.ss(G.A, G.B, G.C, G.D)
    r = check_passivity(sys)
    _check_certificate(sys, r)
    assert r.index == pytest.approx(0.0, abs=GENERAL_INDEX_ATOL)


def test_type_and_value_errors_are_one_line() -> None:
    with pytest.raises(TypeError, match=r"StateSpace or control\.TransferFunction"):
        check_stability(np.eye(2))
    with pytest.raises(ValueError, match="non-finite") as e:
        check_passivity(ct.ss([[np.nan]], [[1.0]], [[1.0]], [[0.0]]))
    assert "\n" not in str(e.value)


def test_passivity_verdict_carries_the_general_check() -> None:
    """The column's decided verdict needs the general check's agreement (it is attached)."""
    r = passivity_verdict(msd(1.0, 0.5, 1.0, "velocity"))
    assert r.general is not None and r.general.verdict == r.verdict == "passive"


# --------------------------------------------------------------- properties
@given(SIZES.flatmap(lambda nm: random_matrices(*nm)), st.sampled_from(["c", "d", "c-lossless"]))
def test_port_hamiltonian_systems_are_passive_and_their_negations_not(mats, kind: str) -> None:
    """ẋ = (J − R)Qx + Gu, y = G'Qx + Du with Q ≻ 0, R ⪰ 0, D + D' ⪰ 0: x'Qx/2 is a storage
    (the bilinear map keeps passivity in discrete time). −G is not passive when G has
    dissipation (R ≻ 0): its witness frequency is re-verified with python-control."""
    M, K, Rm, Gm, Dm = mats
    assume(np.linalg.norm(Gm) > 1e-3)  # B = C = 0: G ≡ 0 and P = 0 is the storage
    n = Gm.shape[0]
    Q = M @ M.T + 0.1 * np.eye(n)
    R = np.zeros((n, n)) if kind == "c-lossless" else Rm @ Rm.T / 2 + 0.05 * np.eye(n)
    D = (Dm - Dm.T) + (0 if kind == "c-lossless" else Dm @ Dm.T / 4)
    sys = ct.ss((K - K.T - R) @ Q, Gm, Gm.T @ Q, D)
    if kind == "d":
        sys = ct.sample_system(sys, 0.5, method="bilinear")
    r = check_passivity(sys, indices=False)
    _check_certificate(sys, r)
    if kind != "c-lossless":
        neg = -sys
        q = check_passivity(neg, indices=False)
        _check_witness(neg, q)
        assert q.witness.kind == "frequency"
