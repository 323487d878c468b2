"""The weighted potential QP of game.md, its update data and certificates.

A :class:`WeightedGame` is the potential QP of one pair of weight sets, the
per-update data entering only through the right-hand side; a
:class:`Certificate` is what anyone can check about a candidate equilibrium.

Units: U in rad (intent moves), y in m, costs in m^2 (+ rad^2 effort).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..numerics.boxqp import BoxQP
from ..params import Weights

if TYPE_CHECKING:
    from .horizon import HorizonGame

__all__ = ["Certificate", "UpdateData", "WeightedGame"]


@dataclass(frozen=True)
class UpdateData:
    """Data of one game update: free response s = Phi x0 and the two paths (m)."""

    s: np.ndarray
    r_R: np.ndarray
    r_L: np.ndarray


@dataclass(frozen=True)
class Certificate:
    """What anyone can check about a candidate equilibrium.

    Attributes
    ----------
    kkt_residual
        Natural residual |U - proj(U - F(U))|_inf of the joint stationarity
        system F (the gradients of J_i / q_i), rad.
    nash_gap
        max_i [J_i(U) - min_V J_i(V, U_-i)] with exact best responses.
    gaps
        (gap_H, gap_A).
    costs
        (J_H, J_A) at the candidate.
    """

    kkt_residual: float
    nash_gap: float
    gaps: tuple[float, float]
    costs: tuple[float, float]

    def is_nash(self, rtol: float = 1e-6) -> bool:
        """True when the gap is within rtol * max(1, |J|)."""
        return self.nash_gap <= rtol * max(1.0, *map(abs, self.costs))


@dataclass(eq=False)
class WeightedGame:
    """The potential QP  min 1/2 U'MU - b'U,  |U| <= theta_max  of one weight pair.

    Dividing J_i by q_i = w_iR + w_iL makes the stacked stationarity matrix
    M = G'G + diag(eps_H I, eps_A I), eps_i = block w_itheta / q_i, symmetric
    positive definite. An agent with q_i = 0 has U_i = 0 (identity rows).
    """

    game: HorizonGame
    w_H: Weights
    w_A: Weights
    M: np.ndarray = field(init=False)
    active: tuple[bool, bool] = field(init=False)
    coef: np.ndarray = field(init=False, repr=False)
    GtPhi: np.ndarray = field(init=False, repr=False)
    _qp: BoxQP = field(init=False, repr=False)
    _br: tuple[BoxQP | None, BoxQP | None] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        g, nc = self.game, self.game.n_control
        self.active = (self.w_H.q > 0, self.w_A.q > 0)
        Gs = (g.G_H, g.G_A)
        ws = (self.w_H, self.w_A)
        M = np.zeros((2 * nc, 2 * nc))
        for i in range(2):
            si = slice(i * nc, (i + 1) * nc)
            if not self.active[i]:
                M[si, si] = np.eye(nc)
                continue
            eps = g.block * ws[i].w_theta / ws[i].q
            for j in range(2):
                if self.active[j]:
                    sj = slice(j * nc, (j + 1) * nc)
                    M[si, sj] = Gs[i].T @ Gs[j]
            M[si, si] += eps * np.eye(nc)
        self.M = M
        # b = coef * [sigma' G_H, sigma' G_A] - GtPhi x  (paths r_L = -r_R = A sigma)
        self.coef = np.concatenate([
            np.full(nc, (w.w_L - w.w_R) / w.q if act else 0.0)
            for w, act in zip(ws, self.active, strict=True)])
        self.GtPhi = g.GtPhi * np.repeat(np.array(self.active, float), nc)[:, None]
        tm = g.theta_max
        self._qp = BoxQP(M, tm)
        self._br = tuple(
            BoxQP(Gs[i].T @ Gs[i] + g.block * ws[i].w_theta / ws[i].q * np.eye(nc), tm)
            if self.active[i] else None for i in range(2))

    @property
    def qp(self) -> BoxQP:
        """The potential QP (its Hessian and bounds)."""
        return self._qp

    # ------------------------------------------------------------- data
    def rbar(self, d: UpdateData) -> tuple[np.ndarray, np.ndarray]:
        """Each agent's weighted-mean reference (m)."""
        out = []
        for w in (self.w_H, self.w_A):
            q = w.q
            out.append((w.w_R * d.r_R + w.w_L * d.r_L) / q if q > 0 else np.zeros_like(d.s))
        return out[0], out[1]

    def rhs(self, d: UpdateData) -> np.ndarray:
        """b of the potential QP: [G_H'(rbar_H - s); G_A'(rbar_A - s)] (zero if inactive)."""
        rH, rA = self.rbar(d)
        nc = self.game.n_control
        b = np.zeros(2 * nc)
        if self.active[0]:
            b[:nc] = self.game.G_H.T @ (rH - d.s)
        if self.active[1]:
            b[nc:] = self.game.G_A.T @ (rA - d.s)
        return b

    def rhs_sigma(self, sG: np.ndarray, x: np.ndarray, offset: float) -> np.ndarray:
        """b from the path shape projected on G (sG = sigma' G, (2 N_c,)) and the state."""
        return self.coef * offset * sG - self.GtPhi @ x

    def residual(self, U: np.ndarray, d: UpdateData) -> np.ndarray:
        """F(U) = M U - b: the gradients of J_H/q_H and J_A/q_A, halved."""
        return self.M @ U - self.rhs(d)

    # ------------------------------------------------------------ costs
    def predict(self, U: np.ndarray, d: UpdateData) -> np.ndarray:
        """Predicted lateral positions y_1..y_Np (m)."""
        return d.s + self.game.G @ U

    def costs(self, U: np.ndarray, d: UpdateData) -> tuple[float, float]:
        """(J_H, J_A) of eq. 3 at the joint move sequence U."""
        y = self.predict(U, d)
        eR = float(np.dot(y - d.r_R, y - d.r_R))
        eL = float(np.dot(y - d.r_L, y - d.r_L))
        nc = self.game.n_control
        out = []
        for i, w in enumerate((self.w_H, self.w_A)):
            Ui = U[i * nc:(i + 1) * nc]
            out.append(w.w_R * eR + w.w_L * eL + w.w_theta * self.game.block * float(Ui @ Ui))
        return out[0], out[1]

    # ------------------------------------------------------ best response
    def best_response(self, i: int, U: np.ndarray, d: UpdateData) -> np.ndarray:
        """Agent i's exact best response to the other's moves in U (box QP)."""
        g, nc = self.game, self.game.n_control
        if not self.active[i]:
            return np.zeros(nc)
        j = 1 - i
        Gi, Gj = (g.G_H, g.G_A)[i], (g.G_H, g.G_A)[j]
        Uj = U[j * nc:(j + 1) * nc]
        rb = self.rbar(d)[i]
        rhs = Gi.T @ (rb - d.s - Gj @ Uj)
        qp = self._br[i]
        assert qp is not None
        return qp.solve(rhs, warm=U[i * nc:(i + 1) * nc]).x

    def certificate(self, U: np.ndarray, d: UpdateData) -> Certificate:
        """KKT natural residual and Nash gap of a candidate U."""
        b = self.rhs(d)
        kkt = self._qp.natural_residual(U, b)
        J = self.costs(U, d)
        nc = self.game.n_control
        gaps = []
        for i in range(2):
            V = U.copy()
            V[i * nc:(i + 1) * nc] = self.best_response(i, U, d)
            gaps.append(max(0.0, J[i] - self.costs(V, d)[i]))
        return Certificate(kkt, max(gaps), (gaps[0], gaps[1]), J)

    # ------------------------------------------------------------ batches
    def costs_batch(self, U: np.ndarray, S: np.ndarray, R: np.ndarray) -> np.ndarray:
        """(J_H, J_A) for K updates: U (K, 2N_c), free responses S (K, N_p), r_L = R.

        R is the left path r_L = -r_R, (K, N_p), shared by both agents, or
        (K, 2, N_p): each agent's own left path as it perceives it
        (conflicts.md), agent i's cost measured against ``R[:, i]``.
        """
        Y = S + U @ self.game.G.T
        nc, blk = self.game.n_control, self.game.block
        out = np.empty((U.shape[0], 2))
        per_agent = R.ndim == 3
        if not per_agent:
            eR = np.einsum("ij,ij->i", Y + R, Y + R)
            eL = np.einsum("ij,ij->i", Y - R, Y - R)
        for i, w in enumerate((self.w_H, self.w_A)):
            if per_agent:
                Ri = R[:, i]
                eR = np.einsum("ij,ij->i", Y + Ri, Y + Ri)
                eL = np.einsum("ij,ij->i", Y - Ri, Y - Ri)
            Ui = U[:, i * nc:(i + 1) * nc]
            out[:, i] = w.w_R * eR + w.w_L * eL + w.w_theta * blk * np.einsum("ij,ij->i", Ui, Ui)
        return out

    def certify_batch(self, U: np.ndarray, S: np.ndarray, R: np.ndarray, B: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Costs, KKT natural residuals and Nash gaps of K candidates at once.

        Parameters
        ----------
        U
            Candidates (K, 2 N_c), rad.
        S, R
            Free responses Phi x0, (K, N_p), and the left path r_L = -r_R,
            (K, N_p) or per agent (K, 2, N_p) (see :meth:`costs_batch`), m.
        B
            The potential QP's right-hand sides (K, 2 N_c).

        The best responses are exact: each agent's own box QP, solved in
        batches per guessed working set and verified by its KKT conditions
        (rows that fail the guess are solved by the full active-set method).
        """
        g, nc, tm = self.game, self.game.n_control, self.game.theta_max
        J = self.costs_batch(U, S, R)
        Z = U - (U @ self.M.T - B)
        if tm is not None:
            Z = np.clip(Z, -tm, tm)
        kkt = np.abs(U - Z).max(axis=1)
        gaps = np.zeros((U.shape[0], 2))
        Gs = (g.G_H, g.G_A)
        for i in range(2):
            if not self.active[i]:
                continue
            si = slice(i * nc, (i + 1) * nc)
            sj = slice((1 - i) * nc, (2 - i) * nc)
            rhs = B[:, si] - U[:, sj] @ (Gs[1 - i].T @ Gs[i])
            Ui = U[:, si]
            W = (np.sign(Ui) * (np.abs(Ui) >= tm * (1 - 1e-9))).astype(np.int8) if tm \
                else np.zeros_like(Ui, dtype=np.int8)
            qp = self._br[i]
            assert qp is not None
            V = U.copy()
            V[:, si] = qp.solve_many(rhs, W)
            gaps[:, i] = np.maximum(0.0, J[:, i] - self.costs_batch(V, S, R)[:, i])
        return J, kkt, gaps.max(axis=1)
