"""The agents' nonlinear prediction over the horizon (nonlinear_game.md), in CasADi.

The model
---------
The right-hand side is the nonlinear simulator's own CasADi expression
(:func:`hsc_verify.plant.nonlinear.casadi_rhs`: Fiala tyres, atan2 slips,
cos delta, global kinematics, optional trail torque), called here on symbols;
nothing of the model is typed again. The prediction keeps the eight lateral
states: X does not enter any other equation, and the references are game.md's
(the paths at X0 + v_x k dt), so X is set to 0 and dropped. The disturbance
inputs (tau_V, F_w) are 0: no agent predicts the road.

The scheme: ETD2RK, an exponential integrator on the linear model
------------------------------------------------------------------
Write the model as x' = A x + B u + N(x, u), with (A, B) the hand-built
linear model of :mod:`hsc_verify.plant.linear` (its straight-driving
linearisation) and N = f - (A x + B u) the nonlinear remainder. On a step h
with u held, the exponential Runge-Kutta method of order 2 of Cox and
Matthews (2002, "ETD2RK") is::

    a       = Ad x_n + Bd u + Phi1 N(x_n, u)
    x_{n+1} = a + Phi2 (N(a, u) - N(x_n, u)),
    Ad = e^{hA},  Bd = h phi1(hA) B  (the exact ZOH),  Phi1 = h phi1(hA),  Phi2 = h phi2(hA),
    phi1(z) = (e^z - 1)/z,  phi2(z) = (e^z - 1 - z)/z^2,

with phi1, phi2 from one block matrix exponential (Van Loan). Properties:

- *A-stable*: the linear part is integrated exactly, so on x' = A x the
  scheme is e^{hA} (stability function e^z, |e^z| <= 1 for Re z <= 0); the
  stiff torsion mode (about -23 +- 426j rad/s, |lambda h| = 8.5 at h = 0.02 s)
  is exact at any step. The remainder is treated explicitly, which is sound
  because it is not stiff: it lives only in the rows where the model is
  nonlinear (the lateral velocity, yaw rate and y rows, and the shaft row
  with the trail torque; rows that are linear in (x, u) are set to exactly 0),
  and |dN/dx| h is about 0.1 at full tyre saturation.
- *The linear limit is the linear game*: Ad, Bd are the very matrices of
  :class:`~hsc_verify.game.horizon.HorizonGame` (``plant.discrete``), so with
  N = 0 the prediction is the linear game's to rounding, and the difference
  between the two games comes from N alone (the a^2 study of the cross-check).
- *Order 2*: measured against CVODES at rtol 1e-12 on the scenario's
  closed-loop trajectories (held equilibrium moves every 25th update; the
  cross-check report), the largest error of y over the 2 s horizon is 1.1e-6 m
  at mu = 1 and 3.7e-6 m at mu = 0.3 (agreement at w = 0.2), 3.2e-5 m at
  mu = 0.45 with the full offset, where the tyres saturate (the linear ZOH
  model's own error on the same cases: 1.2e-2, 4.1e-2 and 9.9e-2 m);
  ``substeps = 2`` divides it by 3.9 (order 2) in the agreement cases; with
  the full offset and large intent steps the ratio is erratic (about 3, 10
  and 5 from 1 to 2, 4, 8 substeps): N depends on delta, which carries the
  torsion mode (426 rad/s, omega dt = 8.5) each move's step excites, and the
  scheme interpolates N linearly across the step, so the error is
  pre-asymptotic there while it stays at 3e-5 m; see :func:`prediction_error`.

``substeps`` (config ``nlgame.substeps``) ETD2RK steps of h = mpc.dt /
substeps are taken per prediction step.

The horizon: N_p prediction steps of ``mpc.dt``, N_c moves per agent, each
held for N_p / N_c steps (move blocking, game.md); y_k after k = 1..N_p steps.
Units: U in rad, y in m, states as :data:`hsc_verify.plant.linear.STATES`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.linalg import expm

from ..params import Impedances, MPCSettings, PlantParams
from ..plant.linear import IY, NU, NX, LinearPlant

if TYPE_CHECKING:
    import casadi as ca

__all__ = ["NonlinearPrediction", "PredictionError", "phi_functions", "prediction_error"]

#: The two intents (theta_H, theta_A): the agents' only inputs.
_NI = 2


def phi_functions(A: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """(h phi1(hA), h phi2(hA)) from one block matrix exponential (Van Loan).

    exp([[hA, I, 0], [0, 0, I], [0, 0, 0]]) = [[e^{hA}, phi1(hA), phi2(hA)], ...].

    Parameters
    ----------
    A
        (n, n) continuous matrix, 1/s.
    h
        Step, s (> 0).
    """
    if not (np.isfinite(h) and h > 0):
        raise ValueError(f"h = {h}: must be a positive finite step (s)")
    n = A.shape[0]
    blk = np.zeros((3 * n, 3 * n))
    blk[:n, :n] = A * h
    blk[:n, n:2 * n] = np.eye(n)
    blk[n:2 * n, 2 * n:] = np.eye(n)
    E = expm(blk)
    return h * E[:n, n:2 * n], h * E[:n, 2 * n:]


@dataclass(frozen=True, eq=False)
class NonlinearPrediction:
    """The ETD2RK prediction of the nonlinear model over the agents' horizon.

    Attributes
    ----------
    params, impedances
        The plant parameters and the mode's impedances (the simulator's).
    A, B
        (NX, NX), (NX, 2): the linear part (the hand-built linear model, intent columns).
    Ad, Bd
        (NX, NX), (NX, 2): its exact ZOH at the substep h (``plant.discrete``).
    Phi1, Phi2
        (NX, n_nl): h phi1(hA), h phi2(hA), the columns of the nonlinear rows.
    rows
        Indices of the rows where the model is nonlinear in (x, u) (N is 0 elsewhere).
    dt
        Prediction step ``mpc.dt``, s.
    substeps
        ETD2RK steps per prediction step.
    n_predict, n_control, block
        N_p, N_c and N_p / N_c.
    theta_max
        The intent bound, rad (None: unbounded).
    """

    params: PlantParams
    impedances: Impedances
    A: np.ndarray
    B: np.ndarray
    Ad: np.ndarray
    Bd: np.ndarray
    Phi1: np.ndarray
    Phi2: np.ndarray
    rows: tuple[int, ...]
    dt: float
    substeps: int
    n_predict: int
    n_control: int
    block: int
    theta_max: float | None

    @classmethod
    def build(cls, plant: LinearPlant, mpc: MPCSettings, substeps: int = 1
              ) -> NonlinearPrediction:
        """The prediction of ``plant``'s nonlinear model at ``mpc.dt`` with ``substeps``.

        Parameters
        ----------
        plant
            The linear plant (its parameters and impedances define the nonlinear
            model too).
        mpc
            Horizon, moves, step and bound.
        substeps
            ETD2RK steps per mpc.dt (>= 1).
        """
        import casadi as ca

        from ..plant.nonlinear import casadi_rhs

        if int(substeps) != substeps or substeps < 1:
            raise ValueError(f"substeps = {substeps}: must be an integer >= 1")
        substeps = int(substeps)
        h = mpc.dt / substeps
        dp = plant.discrete(h)  # substeps = 1: the horizon game's very Ad, Bd
        A, B = plant.A, plant.B[:, :_NI]
        f = casadi_rhs(plant.params, plant.impedances)
        x, u = ca.SX.sym("x", NX), ca.SX.sym("u", _NI)
        xdot = f(ca.vertcat(x, 0.0), ca.vertcat(u, ca.SX.zeros(NU - _NI)))[:NX]
        xu = ca.vertcat(x, u)
        rows = tuple(i for i in range(NX) if not ca.is_linear(xdot[i], xu))
        P1, P2 = phi_functions(A, h)
        return cls(plant.params, plant.impedances, A, B, dp.Ad, dp.Bd[:, :_NI],
                   P1[:, rows], P2[:, rows], rows, float(mpc.dt), substeps, mpc.n_predict,
                   mpc.n_control, mpc.block, mpc.theta_max)

    # ------------------------------------------------------------ symbolic
    @cached_property
    def remainder(self) -> ca.Function:
        """N(x (NX,), u (2,)) -> (len(rows),): f - (A x + B u) on the nonlinear rows."""
        import casadi as ca

        from ..plant.nonlinear import casadi_rhs

        f = casadi_rhs(self.params, self.impedances)
        x, u = ca.SX.sym("x", NX), ca.SX.sym("u", _NI)
        xdot = f(ca.vertcat(x, 0.0), ca.vertcat(u, ca.SX.zeros(NU - _NI)))[:NX]
        lin = ca.mtimes(ca.DM(self.A), x) + ca.mtimes(ca.DM(self.B), u)
        N = ca.vertcat(*[xdot[i] - lin[i] for i in self.rows])
        return ca.Function("hsc_nl_remainder", [x, u], [N], ["x", "u"], ["N"])

    def step_sx(self, x: Any, u: Any) -> Any:
        """One ETD2RK step of h = dt / substeps from x (NX) with u (2) held (symbolic)."""
        import casadi as ca

        N = self.remainder
        Ad, Bd = ca.DM(self.Ad), ca.DM(self.Bd)
        P1, P2 = ca.DM(self.Phi1), ca.DM(self.Phi2)
        N0 = N(x, u)
        a = ca.mtimes(Ad, x) + ca.mtimes(Bd, u) + ca.mtimes(P1, N0)
        return a + ca.mtimes(P2, N(a, u) - N0)

    def horizon_sx(self, x0: Any, U: Any) -> Any:
        """States after prediction steps 1..N_p, symbolic (N_p, NX), from x0 and U = [U_H; U_A]."""
        import casadi as ca

        nc, blk = self.n_control, self.block
        x, out = x0, []
        for k in range(self.n_predict):
            j = k // blk
            u = ca.vertcat(U[j], U[nc + j])
            for _ in range(self.substeps):
                x = self.step_sx(x, u)
            out.append(x.T)
        return ca.vertcat(*out)

    @cached_property
    def trajectory_fn(self) -> ca.Function:
        """Function (x0 (NX,), U (2 N_c,)) -> states (N_p, NX) after each prediction step."""
        import casadi as ca

        x0, U = ca.SX.sym("x0", NX), ca.SX.sym("U", 2 * self.n_control)
        return ca.Function("hsc_nl_trajectory", [x0, U], [self.horizon_sx(x0, U)],
                           ["x0", "U"], ["X"])

    # ------------------------------------------------------------- numeric
    def trajectory(self, x0: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Predicted states (N_p, NX) after steps 1..N_p from x0 (NX,) with moves U (2 N_c,) rad."""
        return np.array(self.trajectory_fn(np.asarray(x0, float).reshape(NX),
                                           np.asarray(U, float).ravel()))

    def held_inputs(self, U: np.ndarray) -> np.ndarray:
        """The (N_p, NU) plant inputs of the moves U held per block (tau_V = F_w = 0)."""
        nc = self.n_control
        u = np.zeros((self.n_predict, NU))
        u[:, 0] = np.repeat(np.asarray(U, float)[:nc], self.block)
        u[:, 1] = np.repeat(np.asarray(U, float)[nc:2 * nc], self.block)
        return u


@dataclass(frozen=True)
class PredictionError:
    """The prediction against CVODES on a set of (state, moves) cases.

    Attributes
    ----------
    y_error
        (K,) max over the horizon of |y_pred - y_cvodes|, m.
    state_error
        (K,) max over the horizon and the states of |x_pred - x_cvodes|, scaled
        per state by max(1, max |x_cvodes|) (dimensionless).
    y_error_linear
        (K,) the same for the linear ZOH prediction (the linear game's model), m.
    y_peak
        (K,) max |y_cvodes| over the horizon, m.
    rtol
        CVODES relative tolerance of the reference.
    """

    y_error: np.ndarray
    state_error: np.ndarray
    y_error_linear: np.ndarray
    y_peak: np.ndarray
    rtol: float


def prediction_error(pred: NonlinearPrediction, x0s: np.ndarray, Us: np.ndarray,
                     rtol: float = 1e-12, atol: float = 1e-14) -> PredictionError:
    """Compare the prediction with CVODES (tight tolerance) from states x0s with moves Us.

    Parameters
    ----------
    pred
        The prediction.
    x0s
        (K, NX) or (K, NX + 1) initial states (a ninth entry X is ignored by
        the lateral dynamics and kept for CVODES), units of :data:`STATES`.
    Us
        (K, 2 N_c) the moves held over the horizon, rad.
    rtol, atol
        CVODES tolerances of the reference integration.

    Returns
    -------
    PredictionError
    """
    from ..plant.discrete import DiscretePlant
    from ..plant.nonlinear import simulate_cvodes

    x0s = np.atleast_2d(np.asarray(x0s, float))
    Us = np.atleast_2d(np.asarray(Us, float))
    if x0s.shape[0] != Us.shape[0]:
        raise ValueError(f"x0s ({x0s.shape[0]} rows) and Us ({Us.shape[0]} rows) must match")
    Np, dt = pred.n_predict, pred.dt
    t = np.arange(Np + 1) * dt
    lin = DiscretePlant.from_continuous(pred.A, pred.B, dt)
    ye, se, yl, yp = (np.empty(x0s.shape[0]) for _ in range(4))
    for k, (x0, U) in enumerate(zip(x0s, Us, strict=True)):
        x9 = np.zeros(NX + 1)
        x9[:min(x0.size, NX + 1)] = x0[:NX + 1]
        ref = simulate_cvodes(pred.params, pred.impedances, t, pred.held_inputs(U), x9,
                              rtol=rtol, atol=atol)[1:, :NX]
        X = pred.trajectory(x9[:NX], U)
        scale = np.maximum(1.0, np.abs(ref).max(axis=0))
        ye[k] = np.abs(X[:, IY] - ref[:, IY]).max()
        se[k] = (np.abs(X - ref) / scale).max()
        u = pred.held_inputs(U)[:, :_NI]
        x, ylin = x9[:NX].copy(), np.empty(Np)
        for i in range(Np):
            x = lin.Ad @ x + lin.Bd @ u[i]
            ylin[i] = x[IY]
        yl[k] = np.abs(ylin - ref[:, IY]).max()
        yp[k] = np.abs(ref[:, IY]).max()
    return PredictionError(ye, se, yl, yp, float(rtol))
