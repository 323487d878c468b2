"""The steering column's ports as one-port LTI systems, reduced and scaled.

Ports (one input, one output, power-conjugate: input × output is the power
delivered to the column, W):

``hand``
    The human's hand. The human impedance (k_H, b_H) is **replaced by the
    torque input** τ_hand (N·m) applied at the wheel — the hand is a torque
    source and the human's own impedance is out of the loop; the arm inertia
    J_H stays lumped with the wheel (model.md's J1 = J_SW + J_H); the
    automation's impedance (of the mode) and the vehicle stay attached.
    Output: wheel rate ω_SW (rad/s).
``motor``
    The automation's motor. The automation impedance (k_A, b_A) is replaced
    by the motor torque τ_M (N·m, acting as n τ_M on the shaft); the human's
    impedance and the vehicle stay attached. Output: motor rate
    ω_M = n ω_S (rad/s). It does not depend on the mode (the human's
    impedance is the same in every mode).
``motor_added``
    An extra motor torque τ_M on top of the automation's impedance law (both
    impedances attached; e.g. a feed-forward or ripple torque). Output ω_M.

The vehicle's ψ and y never feed back into the column, and without the
``trail`` road torque neither do v_y and r: those states are unobservable
from the port's output. They are dropped structurally (exactly: the kept
states evolve without them) and the reduced realization is checked minimal
by the PBH test (:func:`pbh_margin`; ``control.minreal`` needs slycot, which
is not installed). :func:`scaled` balances a port and rescales its time for
the LMIs of :mod:`hsc_verify.analysis.kyp` (its one scaling); :func:`energy_certificate` is
the column's mechanical energy, an exact storage without the road torque.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..params import Impedances, PlantParams
from ..plant.linear import NX, STATES, linear_plant
from .kyp import ScaledLTI, Scaling, scale_system
from .lti import LTIArrays

__all__ = [
    "PORTS",
    "PortSystem",
    "energy_certificate",
    "pbh_margin",
    "port_system",
    "reduce_structural",
    "scaled",
]

#: The port names, see the module docstring.
PORTS: tuple[str, ...] = ("hand", "motor", "motor_added")


@dataclass(frozen=True)
class PortSystem:
    """A one-port LTI system (SISO), in the plant's units.

    Attributes
    ----------
    name
        ``hand``, ``motor`` or ``motor_added`` (plus the mode, road torque).
    A, B, C, D
        The (reduced) realization: u N·m → y rad/s.
    states
        Names of the kept states.
    dropped
        Names of the dropped (unobservable) states.
    full
        The NX-state (A, B, C) before the reduction.
    """

    name: str
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    states: tuple[str, ...]
    dropped: tuple[str, ...] = ()
    full: tuple[np.ndarray, np.ndarray, np.ndarray] | None = field(default=None, repr=False)

    @property
    def n(self) -> int:
        """Number of kept states."""
        return self.A.shape[0]

    @property
    def lti(self) -> LTIArrays:
        """The realization as a continuous-time :class:`~.lti.LTIArrays`."""
        return LTIArrays(self.A, self.B, self.C, self.D, 0.0)

    def response(self, w: np.ndarray) -> np.ndarray:
        """G(jω) at the frequencies w (rad/s), complex (len(w),)."""
        w = np.atleast_1d(np.asarray(w, float))
        return self.lti.response(1j * w)[:, 0, 0]


def reduce_structural(A: np.ndarray, B: np.ndarray, C: np.ndarray,
                      names: tuple[str, ...] = STATES) -> tuple[np.ndarray, ...]:
    """Keep the states that can influence the output (exact, structural).

    Starting from the states in C, add every state j with A[i, j] ≠ 0 for a
    kept i until nothing changes; the kept states then evolve without the
    dropped ones, so the transfer function is unchanged exactly.

    Parameters
    ----------
    A, B, C
        The realization (n × n, n × m, p × n).
    names
        State names (unused by the reduction; the plant's by default).

    Returns
    -------
    (A_r, B_r, C_r, kept indices, dropped indices)
    """
    keep = set(np.flatnonzero(np.any(C != 0, axis=0)).tolist())
    while True:
        new = set(keep)
        for i in keep:
            new.update(np.flatnonzero(A[i] != 0).tolist())
        if new == keep:
            break
        keep = new
    k = np.array(sorted(keep))
    d = np.array(sorted(set(range(A.shape[0])) - keep), dtype=int)
    return A[np.ix_(k, k)], B[k], C[:, k], k, d


def port_system(params: PlantParams, z: Impedances, port: str) -> PortSystem:
    """The linear model of one port with the vehicle attached (see the module docstring).

    Parameters
    ----------
    params
        Plant parameters; ``road_torque = trail`` couples the vehicle back.
    z
        The impedances (the mode's automation impedance z_A, the human's z_H).
    port
        ``hand``, ``motor`` or ``motor_added``.

    Returns
    -------
    PortSystem
        The structurally reduced port, u N·m → y rad/s, D = 0.
    """
    if port not in PORTS:
        raise ValueError(f"port = {port!r}: must be one of {', '.join(PORTS)}")
    pl = linear_plant(params, z)
    A = pl.A.copy()
    n, J1, J2 = params.belt_ratio, params.J1, params.J2
    iw, iS, ws = STATES.index("theta_SW"), STATES.index("theta_S"), STATES.index("omega_S")
    wsw = STATES.index("omega_SW")
    B = np.zeros((NX, 1))
    C = np.zeros((1, NX))
    if port == "hand":
        # remove k_H (theta_H - theta_SW) - b_H omega_SW from the wheel row (theta_H = 0)
        A[wsw, iw] += z.k_H / J1
        A[wsw, wsw] += z.b_H / J1
        B[wsw, 0] = 1.0 / J1
        C[0, wsw] = 1.0
    else:
        if port == "motor":
            # remove n k_A (theta_A - n theta_S) - n^2 b_A omega_S from the shaft row
            A[ws, iS] += n * n * z.k_A / J2
            A[ws, ws] += n * n * z.b_A / J2
        B[ws, 0] = n / J2  # J2 omega_S' = ... + n tau_M
        C[0, ws] = n  # omega_M = n omega_S
    Ar, Br, Cr, k, d = reduce_structural(A, B, C)
    return PortSystem(port, Ar, Br, Cr, np.zeros((1, 1)), tuple(STATES[i] for i in k),
                      tuple(STATES[i] for i in d), (A, B, C))


def energy_certificate(params: PlantParams, z: Impedances, port: str) -> np.ndarray | None:
    """The column's mechanical energy as a KYP matrix (road torque ``none`` only).

    x'Px = J1 ω_SW² + J2 ω_S² + K_T (θ_SW − θ_S)² + k_H,att θ_SW² + n² k_A,att θ_S²
    (twice the energy), on the states (θ_SW, ω_SW, θ_S, ω_S), with the
    springs of the impedances attached at the port. It satisfies PB = C'
    and A'P + PA = −2 diag(0, b_H,att, 0, n² b_A,att) exactly: d/dt(x'Px)/2 =
    u y − dissipation. None with the trail road torque (not conservative).

    Parameters
    ----------
    params
        Plant parameters.
    z
        The impedances; the port's own impedance is removed (see :func:`port_system`).
    port
        ``hand``, ``motor`` or ``motor_added``.

    Returns
    -------
    ndarray (4, 4) or None
        P in the units of (θ_SW, ω_SW, θ_S, ω_S) (twice the energy, J per state²).
    """
    if params.road_torque != "none":
        return None
    n = params.belt_ratio
    kH = 0.0 if port == "hand" else z.k_H
    kA = 0.0 if port == "motor" else z.k_A
    P = np.zeros((4, 4))
    e = np.array([1.0, 0.0, -1.0, 0.0])
    P += params.K_T * np.outer(e, e)
    P[0, 0] += kH
    P[2, 2] += n * n * kA
    P[1, 1] += params.J1
    P[3, 3] += params.J2
    return P


def pbh_margin(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> tuple[float, float]:
    """min over eigenvalues of σ_min([λI − A, B]) and σ_min([λI − A; C]), normalised.

    Each is divided by the largest singular value of its matrix: 0 means an
    uncontrollable / unobservable mode; well above rounding (1e-12) means minimal.

    Parameters
    ----------
    A, B, C
        The realization.

    Returns
    -------
    (controllability margin, observability margin)
        Both dimensionless, in [0, 1].
    """
    n = A.shape[0]
    ctr = obs = np.inf
    for lam in np.linalg.eigvals(A):
        Mc = np.hstack([lam * np.eye(n) - A, B])
        Mo = np.vstack([lam * np.eye(n) - A, C])
        sc = np.linalg.svd(Mc, compute_uv=False)
        so = np.linalg.svd(Mo, compute_uv=False)
        ctr = min(ctr, sc[-1] / sc[0])
        obs = min(obs, so[-1] / so[0])
    return float(ctr), float(obs)


def scaled(sys: PortSystem) -> ScaledLTI:
    """The port in the LMIs' scaled coordinates: A balanced, time by ω0, G unscaled.

    The torsion-bar mode (~426 rad/s) makes the angle and rate states differ
    by that factor; balancing A equalises them. Time is scaled by
    ω0 = sqrt(max|λ| · min|λ|), the geometric mean of the torsion mode and the
    slowest pole, which puts the pole magnitudes symmetrically around 1
    (scaling by the torsion mode alone left the slow modes at ~1e-3 and the
    interior-point solver failing on some parameter sets). The one scaling of
    :func:`~hsc_verify.analysis.kyp.scale_system` with :attr:`~.kyp.Scaling.STATE`.

    Parameters
    ----------
    sys
        The port.

    Returns
    -------
    ScaledLTI
        The balanced, time-scaled realization with its T = diag(t) and ω0 (rad/s).
    """
    return scale_system(sys.lti, Scaling.STATE)
