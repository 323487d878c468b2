"""The window replay: the game as the likelihood model of the human's weight.

estimation.md, "Intent inference": from the estimated state at a window's
start, replay the window's game updates with the human's weights set to each
hypothesis h = w_HR (w_HL = 1 - h, the human's w_theta known), propagate the
plant's ZOH model over each update's held moves, and predict the torque
sensor's trace. All hypotheses are replayed at once: their potential QPs share
the Hessian M (q_H = w_HR + w_HL = 1 and the same w_theta) and differ only in
the right-hand side, b_h = coef(h) A sigma'G - G'Phi x_h with coef affine in h,
so each update is one batched, verified solve (:class:`~hsc_verify.estimate.batch.BatchBoxQP`).

The arithmetic is the closed-loop engine's (``b = coefA * SG[j] - GtPhi @ x``,
the first moves U_H[0] and U_A[0] held for ``steps_per_update`` plant steps
with the ZOH block matrices, tau_T = K_T (theta_SW - theta_S)), so with exact
data the true hypothesis reproduces a closed-loop window to rounding.

Units: angles rad, tau_T N m, SG m (the path shape projected on G, times 1).
Arrays are time-major: the predicted trace of a window of n updates has
n * steps_per_update samples, those after each plant step.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..game.horizon import HorizonGame
from ..numerics.boxqp import BoxQP
from ..params import Weights
from ..plant.discrete import DiscretePlant
from ..plant.linear import NX, STATES, LinearPlant
from .batch import BatchBoxQP

__all__ = ["WindowModel", "WindowReplay", "start_state"]

_ITH_SW, _ITH_S = STATES.index("theta_SW"), STATES.index("theta_S")


def start_state(x_hat: np.ndarray, tau_T: float, K_T: float) -> np.ndarray:
    """The window's start state: x_hat (8,) with its twist taken from the torque sensor.

    theta_SW = theta_S + tau_T / K_T: the torque sensor measures the twist
    theta_SW - theta_S about 20 times better than two encoders
    (estimation.md), and with the angles' own noise the likelihood is
    overconfident.
    """
    x = np.array(x_hat, dtype=float).reshape(NX)
    x[_ITH_SW] = x[_ITH_S] + float(tau_T) / float(K_T)
    return x


@dataclass(frozen=True)
class WindowReplay:
    """What the replay of one window predicts for each of H hypotheses.

    Attributes
    ----------
    tau_T
        (H, n * steps_per_update) predicted torque-sensor trace, N m.
    moves
        (H, n, 2) applied moves [theta_H, theta_A] of each update, rad.
    x_end
        (H, 8) plant state after the window.
    """

    tau_T: np.ndarray
    moves: np.ndarray
    x_end: np.ndarray


@dataclass(frozen=True, eq=False)
class WindowModel:
    """The game and plant of one mode, as a likelihood model over w_HR.

    Parameters
    ----------
    game
        The horizon game (prediction model at ``mpc.dt``).
    plant
        The plant's ZOH model at the plant step ``mpc.sim_dt``.
    steps_per_update
        Plant steps per game update (``mpc.dt / mpc.sim_dt``).
    K_T
        Torsion-bar stiffness, N m/rad.
    offset
        Path offset A (``scenario.offset``), m.
    w_theta_H, w_theta_A
        The agents' effort weights (known: the mode is known).

    Notes
    -----
    The Hessian uses q_H = q_A = 1 (weights of the convention w_L = 1 - w_R,
    where w_R + w_L can round to 1 +- 1 ulp; the effect is at the rounding
    level). Automation weights with another q are refused.
    """

    game: HorizonGame
    plant: DiscretePlant
    steps_per_update: int
    K_T: float
    offset: float
    w_theta_H: float = 1.0
    w_theta_A: float = 1.0
    qp: BoxQP = field(init=False, repr=False)
    batch: BatchBoxQP = field(init=False, repr=False)
    _step: np.ndarray = field(init=False, repr=False)
    _gtphi: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        spu = int(self.steps_per_update)
        if spu < 1:
            raise ValueError(f"steps_per_update = {spu}: must be >= 1")
        wg = self.game.weighted(Weights(0.0, 1.0, self.w_theta_H),
                                Weights(0.0, 1.0, self.w_theta_A))
        qp = BoxQP(wg.M, self.game.theta_max)
        P, Q = self.plant.held(spu)
        Q = Q[:, :, :2]  # inputs [theta_H, theta_A]; tau_V = 0
        c = np.zeros(NX)
        c[_ITH_SW], c[_ITH_S] = self.K_T, -self.K_T
        Tp, Tq = np.einsum("i,kij->kj", c, P), np.einsum("i,kij->kj", c, Q)
        Pn, Qn = P[-1], Q[-1]
        GtPhiT = self.game.GtPhi.T
        m = GtPhiT.shape[1]
        # rows [x, theta_H, theta_A, a, 1] -> columns [tau_T samples, x after the
        # update, b of the next update, 1]; the rows a (the human's coef A) and 1
        # get the next update's path terms per window (_steps)
        step = np.zeros((NX + 4, spu + NX + m + 1))
        step[:NX, :spu], step[NX:NX + 2, :spu] = Tp.T, Tq.T
        step[:NX, spu:spu + NX], step[NX:NX + 2, spu:spu + NX] = Pn.T, Qn.T
        step[:NX, spu + NX:spu + NX + m] = -(Pn.T @ GtPhiT)
        step[NX:NX + 2, spu + NX:spu + NX + m] = -(Qn.T @ GtPhiT)
        step[NX + 3, -1] = 1.0
        gtphi = np.zeros((NX + 4, m + 1))  # the same map to the first update's b
        gtphi[:NX, :m] = -GtPhiT
        gtphi[NX + 3, m] = 1.0
        for name, value in (("steps_per_update", spu), ("qp", qp), ("batch", BatchBoxQP(qp)),
                            ("_step", step), ("_gtphi", gtphi)):
            object.__setattr__(self, name, value)

    @classmethod
    def build(cls, game: HorizonGame, plant: LinearPlant, sim_dt: float,
              steps_per_update: int, offset: float, w_theta_H: float = 1.0,
              w_theta_A: float = 1.0) -> WindowModel:
        """The model of one mode from its linear plant (ZOH at ``sim_dt``, s)."""
        return cls(game, plant.discrete(sim_dt), steps_per_update, plant.params.K_T,
                   float(offset), float(w_theta_H), float(w_theta_A))

    @classmethod
    def from_setup(cls, setup: Any) -> WindowModel:
        """From a closed-loop ``Setup`` (anything with ``game``, ``plant``, ``mpc``,
        ``scenario`` and ``cfg`` like :class:`hsc_verify.sim.engine.Setup`)."""
        return cls.build(setup.game, setup.plant, setup.mpc.sim_dt,
                         setup.mpc.steps_per_update, setup.scenario.offset,
                         setup.cfg["human.w_theta"], setup.cfg["automation.w_theta"])

    @property
    def n_control(self) -> int:
        """Moves per agent N_c."""
        return self.game.n_control

    def path_terms(self, sigma: np.ndarray) -> np.ndarray:
        """SG = sigma' G (n, 2 N_c) of path shapes sigma (n, N_p) (the engine's ``_SG``)."""
        return np.asarray(sigma, dtype=float) @ self.game.G

    def coefficients(self, h: np.ndarray, w_A: Weights) -> np.ndarray:
        """(H, 2 N_c) coef of b = coef A SG - G'Phi x for hypotheses h and the automation."""
        if abs(w_A.q - 1.0) > 4e-16 or w_A.w_theta != self.w_theta_A:
            raise ValueError(f"automation weights {w_A}: need w_R + w_L = 1 and "
                             f"w_theta = {self.w_theta_A} (the model's Hessian)")
        h = np.asarray(h, dtype=float)
        if h.ndim != 1 or not np.all((h >= 0.0) & (h <= 1.0)):
            raise ValueError("hypotheses must be a 1-D array of w_HR in [0, 1]")
        nc = self.n_control
        wL = 1.0 - h
        coef = np.empty((h.size, 2 * nc))
        coef[:, :nc] = ((wL - h) / (h + wL))[:, None]  # = WeightedGame.coef, human part
        coef[:, nc:] = (w_A.w_L - w_A.w_R) / w_A.q
        return coef

    def replay(self, x0: np.ndarray, SG: np.ndarray, w_A: Weights, h: np.ndarray,
               u_A: np.ndarray | None = None, working: np.ndarray | None = None
               ) -> WindowReplay:
        """Replay a window of n updates for every hypothesis in h.

        Parameters
        ----------
        x0
            (8,) plant state at the window's start (see :func:`start_state`).
        SG
            (n, 2 N_c) path terms sigma_j' G of the window's updates.
        w_A
            The automation's weights in force during the window.
        h
            (H,) hypotheses of w_HR.
        u_A
            ``None`` (complete information, ``automation_game = "true"``: the
            automation's move is that of each hypothesis' equilibrium) or the
            (n,) moves theta_A it applied (``"belief"``), rad.
        working
            (H, 2 N_c) working-set guesses of the first update (default: the
            bounds violated by the unbounded solution); later updates start
            from the previous update's optimal sets.

        Returns
        -------
        WindowReplay
            The predicted tau_T traces, applied moves and final states.
        """
        tau, moves, X, _, _ = self._run(x0, SG, w_A, h, u_A, working)
        return WindowReplay(tau, moves, X)

    def _run(self, x0: np.ndarray, SG: np.ndarray, w_A: Weights, h: np.ndarray,
             u_A: np.ndarray | None, working: np.ndarray | None,
             meas: np.ndarray | None = None, cap: np.ndarray | None = None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The replay loop, written once: the traces, or with ``meas`` the residuals.

        With ``meas`` ((n * steps_per_update,), N m) the rows' residuals are
        kept instead of their traces; with ``cap`` ((H,), N^2 m^2) too, a row
        is retired as soon as its running sum of squared residuals exceeds its
        cap (the sum only grows). Returns (tau or residuals (H, n spu), moves
        (H, n, 2), final states (H, 8), sums of squared residuals (H,): the
        whole window's for complete rows, at least the cap for retired ones,
        completed (H,) bool); retired rows' traces, moves and states are NaN
        from their retirement on.
        """
        SG = np.atleast_2d(np.asarray(SG, dtype=float))
        n, nc, spu = SG.shape[0], self.n_control, self.steps_per_update
        coefA = self.coefficients(h, w_A) * self.offset
        H, m = coefA.shape
        if u_A is not None:
            u_A = np.asarray(u_A, dtype=float).reshape(n)
        # b_j = coef A SG_j - G'Phi x = a uH_j + vA_j - G'Phi x: rank two in the rows
        # (a = the human's coef A per row, the automation's is the same in all)
        uH = np.zeros((n + 1, m + 1))
        vA = np.zeros((n + 1, m + 1))
        uH[:n, :nc] = SG[:, :nc]
        vA[:n, nc:m] = coefA[0, nc:] * SG[:, nc:]
        vA[:, m] = 1.0
        steps = np.repeat(self._step[None], n, axis=0)
        steps[:, NX + 2, spu + NX:] = uH[1:]
        steps[:, NX + 3, spu + NX:] = vA[1:]
        xu = np.empty((H, NX + 4))  # [x, theta_H, theta_A, a, 1] of each row
        xu[:, :NX] = np.asarray(x0, dtype=float).reshape(1, NX)
        xu[:, NX:NX + 2] = 0.0
        xu[:, NX + 2] = coefA[:, 0]
        xu[:, NX + 3] = 1.0
        first = self._gtphi.copy()
        first[NX + 2], first[NX + 3] = uH[0], vA[0]
        Ba = xu @ first
        out = np.full((H, n * spu), np.nan)
        moves = np.full((H, n, 2), np.nan)
        x_end = np.full((H, NX), np.nan)
        run = np.zeros(H) if cap is not None else None
        partial = np.full(H, np.nan)  # the sums of the rows retired, at retirement
        live: np.ndarray | None = None  # None: every row, in order
        W = working
        for j in range(n):
            U, W = self.batch.solve_augmented(Ba, W)
            xu[:, NX] = U[:, 0]
            xu[:, NX + 1] = U[:, nc] if u_A is None else u_A[j]
            Y = xu @ steps[j]
            t = Y[:, :spu]
            cols = slice(j * spu, (j + 1) * spu)
            if meas is not None:
                t -= meas[cols]
            if live is None:
                out[:, cols] = t
                if meas is None:
                    moves[:, j] = xu[:, NX:NX + 2]
            else:
                out[live, cols] = t
            xu[:, :NX] = Y[:, spu:spu + NX]
            if j + 1 == n:
                break
            Ba = Y[:, spu + NX:]
            if run is not None and cap is not None:
                run += np.einsum("ij,ij->i", t, t)
                keep = run <= cap
                if not keep.all():
                    rows = np.arange(H) if live is None else live
                    partial[rows[~keep]] = run[~keep]
                    live = rows[keep]
                    xu, W, Ba = xu[keep], W[keep], Ba[keep]
                    run, cap = run[keep], cap[keep]
                    if live.size == 0:
                        break
        done = np.ones(H, dtype=bool)
        if live is not None:
            done[:] = False
            done[live] = True
        x_end[done] = xu[:, :NX]
        ssr = np.full(H, np.nan)
        if meas is not None:
            ssr[done] = np.einsum("ij,ij->i", out[done], out[done])
            ssr[~done] = partial[~done]
        return out, moves, x_end, ssr, done

    def sums(self, x0: np.ndarray, SG: np.ndarray, tau_meas: np.ndarray, w_A: Weights,
             h: np.ndarray, u_A: np.ndarray | None = None, cap: np.ndarray | None = None
             ) -> tuple[np.ndarray, np.ndarray]:
        """Sums of squared residuals of the window's replay for every hypothesis in h.

        Parameters
        ----------
        tau_meas
            (n * steps_per_update,) measured tau_T after each plant step, N m.
        cap
            (H,) optional retirement thresholds, N^2 m^2: a row whose running
            sum exceeds its cap is not replayed further (the sum only grows),
            and its sum is then only a bound, at least the cap. The caller
            chooses caps beyond which a row's exact value cannot matter.
        x0, SG, w_A, h, u_A
            As for :meth:`replay`.

        Returns
        -------
        ssr, complete
            (H,) sums of squared residuals, N^2 m^2 (partial sums for retired
            rows), and (H,) bool, True for the rows replayed to the end.
        """
        SG = np.atleast_2d(np.asarray(SG, dtype=float))
        tau_meas = np.asarray(tau_meas, dtype=float).reshape(-1)
        if tau_meas.size != SG.shape[0] * self.steps_per_update:
            raise ValueError(f"tau_meas has {tau_meas.size} samples: the window's "
                             f"{SG.shape[0]} updates give {SG.shape[0] * self.steps_per_update}")
        if cap is not None:
            cap = np.asarray(cap, dtype=float).reshape(-1)
        _, _, _, ssr, done = self._run(x0, SG, w_A, h, u_A, None, tau_meas, cap)
        return ssr, done

    def loglik(self, x0: np.ndarray, SG: np.ndarray, tau_meas: np.ndarray, w_A: Weights,
               h: np.ndarray, sigma_tau: float, u_A: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
        """log p(window | h) = -sum_k (tau_pred,k(h) - tau_meas,k)^2 / (2 sigma_tau^2).

        Parameters
        ----------
        sigma_tau
            Nominal torque-sensor noise, N m.
        x0, SG, tau_meas, w_A, h, u_A
            As for :meth:`sums` (every hypothesis replayed to the end).

        Returns
        -------
        loglik, ssr
            (H,) log-likelihoods (nats) and sums of squared residuals (N^2 m^2).
        """
        ssr, _ = self.sums(x0, SG, tau_meas, w_A, h, u_A)
        return -ssr / (2.0 * sigma_tau**2), ssr
