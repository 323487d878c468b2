"""The game with nonlinear prediction (nonlinear_game.md): residual, costs, best responses.

Each agent's cost is game.md's eq. 3 on the nonlinear prediction y(U; x0) of
:mod:`hsc_verify.game.nl_prediction` (same horizon, move blocking, bound
theta_max and references r_L = A sigma(X0 + v_x k dt), r_R = -r_L, or each
agent's own perceived paths, conflicts.md)::

    J_i(U) = w_iR |y(U) - r_R,i|^2 + w_iL |y(U) - r_L,i|^2 + w_itheta (N_p/N_c) |U_i|^2
           = q_i |y(U) - rbar_i|^2 + w_itheta (N_p/N_c) |U_i|^2 + const_i,

with q_i = w_iR + w_iL and rbar_i = (w_iR r_R,i + w_iL r_L,i) / q_i.

The joint residual (halved, as :meth:`~hsc_verify.game.potential.WeightedGame.residual`)::

    F(U) = 1/2 [grad_{U_H} J_H / q_H ; grad_{U_A} J_A / q_A]
         = [S_H'(y - rbar_H) + eps_H U_H ; S_A'(y - rbar_A) + eps_A U_A],
    S_i = dy/dU_i,  eps_i = (N_p/N_c) w_itheta / q_i,

which with the linear prediction is exactly M U - b. An agent with q_i = 0
has the best response U_i = 0 and its rows of F are U_i (as the linear game's
identity rows). The nonlinear game is no longer a potential game (y is not
affine in U, so r_i'y mixes the agents' moves): its Jacobian dF/dU is not
symmetric, and an equilibrium is *local*: each U_i a local minimiser of J_i
given the other's moves, i.e. a zero of the natural residual
U - proj(U - F(U)) (the box's KKT conditions) whose Nash gap against local
best responses is zero.

Derivatives are CasADi's algorithmic differentiation on the symbolic
prediction: F by reverse mode, Jacobian-vector products ``jvp`` by forward
over reverse, the full Jacobian (Newton) by CasADi's sparse Jacobian. Best
responses are IPOPT solves (``casadi.nlpsol("ipopt")``) of J_i / q_i in U_i
with the box as variable bounds, warm-started at the given U_i.

Certificate (:class:`NLCertificate`): the joint natural residual
|U - proj(U - F(U))|_inf (rad) and the *local* Nash gap
max_i [J_i(U) - J_i(BR_i(U), U_-i)] with IPOPT best responses from U.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property, partial
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from ..params import Weights
from ..plant.linear import IY, NX
from ..settings import Settings
from .nl_prediction import NonlinearPrediction

if TYPE_CHECKING:
    import casadi as ca

    from ..params import MPCSettings
    from ..plant.linear import LinearPlant
    from .horizon import HorizonGame

__all__ = ["BestResponse", "NLCertificate", "NLGameSettings", "NLUpdateData",
           "NonlinearGame", "NonlinearWeightedGame"]


@dataclass(frozen=True)
class NLGameSettings(Settings, prefix="nlgame."):
    """IPOPT numerics of the best responses (the ``nlgame.ipopt_*`` keys) and the substeps.

    Attributes
    ----------
    substeps
        ETD2RK steps per mpc.dt (``nlgame.substeps``).
    ipopt_tol
        IPOPT's convergence tolerance (``tol``) of every best response.
    ipopt_max_iter
        IPOPT's iteration limit per best response.
    ipopt_hessian
        ``"limited-memory"`` (L-BFGS: measured 2-3x faster per best response
        here, to the same tolerance) or ``"exact"`` (CasADi's Hessian).
    compiled
        Evaluate the residual F and its Jacobian-vector products with C code
        generated from the same CasADi functions, compiled once and cached on
        disk (:mod:`hsc_verify.numerics.compiled`: the same numbers bit for
        bit, about 3x faster a call; the first use of a model and horizon pays
        the compilation, about 90 s at N_p = 100). False: CasADi's virtual
        machine.
    """

    substeps: int = 1
    ipopt_tol: float = 1e-10
    ipopt_max_iter: int = 500
    ipopt_hessian: str = "limited-memory"
    compiled: bool = False


@dataclass(frozen=True)
class NLUpdateData:
    """Data of one update of the nonlinear game: the state and each agent's paths.

    Attributes
    ----------
    x0
        (NX,) lateral state at the update.
    r_R, r_L
        (2, N_p) the right and left paths of the human (row 0) and the
        automation (row 1) at the prediction points, m.
    """

    x0: np.ndarray
    r_R: np.ndarray
    r_L: np.ndarray

    @classmethod
    def from_paths(cls, x0: np.ndarray, r_L: np.ndarray) -> NLUpdateData:
        """The data for the left path r_L, (N_p,) shared or (2, N_p) per agent; r_R = -r_L."""
        r_L = np.asarray(r_L, float)
        r_L = np.broadcast_to(r_L, (2, r_L.shape[-1])).copy()
        return cls(np.asarray(x0, float).reshape(NX).copy(), -r_L, r_L)


@dataclass(frozen=True)
class BestResponse:
    """One IPOPT best response: the moves (N_c,) rad, its cost J_i/q_i part and IPOPT's record."""

    U: np.ndarray
    status: str
    iterations: int
    success: bool
    seconds: float


@dataclass(frozen=True)
class NLCertificate:
    """What anyone can check about a candidate local equilibrium of the nonlinear game.

    Attributes
    ----------
    kkt_residual
        |U - proj(U - F(U))|_inf, rad (F the halved joint residual).
    nash_gap
        max_i [J_i(U) - J_i(BR_i(U), U_-i)], IPOPT best responses from U.
    gaps
        (gap_H, gap_A).
    costs
        (J_H, J_A) at U.
    br_status
        IPOPT's return status of each best response ("" for an inactive agent).
    """

    kkt_residual: float
    nash_gap: float
    gaps: tuple[float, float]
    costs: tuple[float, float]
    br_status: tuple[str, str] = ("", "")
    #: The gap is against local best responses (nonlinear_game.md).
    local: ClassVar[bool] = True

    def is_nash(self, rtol: float = 1e-6) -> bool:
        """True when the gap is within rtol * max(1, |J|) (a local equilibrium)."""
        return self.nash_gap <= rtol * max(1.0, *map(abs, self.costs))


class NonlinearGame:
    """The weight-independent part of the nonlinear game of one mode: CasADi functions.

    Built once per :class:`~hsc_verify.sim.setup.Setup` (and kept there); the
    functions are built on first use (F and its products in about 0.3 s; the
    Jacobian of Newton in about 2 s; each IPOPT best response in about 1 s).

    Parameters
    ----------
    prediction
        The ETD2RK prediction.
    linear
        The linear horizon game of the same mode (its G_H, G_A give C/GMRES's
        diagonal scaling; not used in any residual).
    settings
        IPOPT numerics of the best responses.
    """

    def __init__(self, prediction: NonlinearPrediction, linear: HorizonGame,
                 settings: NLGameSettings | None = None) -> None:
        self.prediction = prediction
        self.linear = linear
        self.settings = settings or NLGameSettings()
        self.n_control = prediction.n_control
        self.n_predict = prediction.n_predict
        self.block = prediction.block
        self.theta_max = prediction.theta_max
        self._br: dict[tuple[int, bool], Any] = {}
        #: What the compilation did (:class:`~hsc_verify.numerics.compiled.CompileRecord`
        #: per function) once the compiled evaluators are built; empty otherwise.
        self.compile_records: list[Any] = []

    @classmethod
    def build(cls, linear_plant: LinearPlant, mpc: MPCSettings, linear: HorizonGame,
              settings: NLGameSettings | None = None) -> NonlinearGame:
        """The game of ``linear_plant``'s nonlinear model at ``mpc`` (see the class).

        Parameters
        ----------
        linear_plant
            The mode's linear plant (its parameters and impedances are the
            nonlinear model's too).
        mpc
            Horizon, moves, step dt (s) and bound theta_max (rad).
        linear
            The mode's linear horizon game.
        settings
            Substeps and IPOPT numerics (default :class:`NLGameSettings`).
        """
        settings = settings or NLGameSettings()
        pred = NonlinearPrediction.build(linear_plant, mpc, settings.substeps)
        return cls(pred, linear, settings)

    def weighted(self, w_H: Weights, w_A: Weights) -> NonlinearWeightedGame:
        """The game of one weight pair."""
        return NonlinearWeightedGame(self, w_H, w_A)

    # ------------------------------------------------------------ symbols
    @cached_property
    def _sym(self) -> dict[str, Any]:
        import casadi as ca

        nc, Np = self.n_control, self.n_predict
        x0, U = ca.SX.sym("x0", NX), ca.SX.sym("U", 2 * nc)
        rbar, eps, act = ca.SX.sym("rbar", Np, 2), ca.SX.sym("eps", 2), ca.SX.sym("act", 2)
        y = self.prediction.horizon_sx(x0, U)[:, IY]
        F = []
        for i in range(2):
            Ui = U[i * nc:(i + 1) * nc]
            Ji = 0.5 * ca.sumsqr(y - rbar[:, i]) + 0.5 * eps[i] * ca.sumsqr(Ui)
            F.append(act[i] * ca.gradient(Ji, Ui) + (1 - act[i]) * Ui)
        return {"x0": x0, "U": U, "rbar": rbar, "eps": eps, "act": act, "y": y,
                "F": ca.vertcat(*F)}

    @cached_property
    def y_fn(self) -> ca.Function:
        """(x0 (NX,), U (2 N_c,)) -> y (N_p,): the predicted lateral positions, m."""
        import casadi as ca

        s = self._sym
        return ca.Function("hsc_nl_y", [s["x0"], s["U"]], [s["y"]], ["x0", "U"], ["y"])

    @cached_property
    def F_fn(self) -> ca.Function:
        """(U, x0, rbar (N_p, 2), eps (2,), act (2,)) -> F (2 N_c,), the halved joint residual."""
        import casadi as ca

        s = self._sym
        return ca.Function("hsc_nl_F", [s["U"], s["x0"], s["rbar"], s["eps"], s["act"]],
                           [s["F"]], ["U", "x0", "rbar", "eps", "act"], ["F"])

    @cached_property
    def jvp_fn(self) -> ca.Function:
        """(U, x0, rbar, eps, act, v) -> (dF/dU) v: forward over reverse AD."""
        import casadi as ca

        s = self._sym
        v = ca.SX.sym("v", 2 * self.n_control)
        return ca.Function("hsc_nl_jvp", [s["U"], s["x0"], s["rbar"], s["eps"], s["act"], v],
                           [ca.jtimes(s["F"], s["U"], v)],
                           ["U", "x0", "rbar", "eps", "act", "v"], ["Jv"])

    def compile_functions(self) -> list[Any]:
        """Compile F and its products now (``nlgame.compiled``); the records of what was done.

        Called on first use of :attr:`F_eval` or :attr:`jvp_eval` otherwise;
        a second call returns the same records.
        """
        if not self.settings.compiled:
            raise ValueError("nlgame.compiled is false: nothing to compile")
        self._evaluators  # noqa: B018 (builds and caches them)
        return self.compile_records

    @cached_property
    def _evaluators(self) -> tuple[Any, Any]:
        """(F, jvp) as callables of flat arrays with ``bind``: compiled or on the VM."""
        if self.settings.compiled:
            from ..numerics.compiled import compile_functions

            fns, self.compile_records = compile_functions([self.F_fn, self.jvp_fn])
            return fns[0], fns[1]
        return _VMFunction(self.F_fn), _VMFunction(self.jvp_fn)

    @property
    def F_eval(self) -> Callable[..., np.ndarray]:
        """:attr:`F_fn` returning a flat array: compiled (``nlgame.compiled``) or the VM."""
        return self._evaluators[0]

    @property
    def jvp_eval(self) -> Callable[..., np.ndarray]:
        """:attr:`jvp_fn` returning a flat array: compiled (``nlgame.compiled``) or the VM."""
        return self._evaluators[1]

    def jvp_at(self, U: np.ndarray, *args: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
        """v -> (dF/dU)(U) v at fixed U and data ``args`` (x0, rbar, eps, act)."""
        return self._evaluators[1].bind(U, *args)  # compiled: U and the data converted once

    @cached_property
    def jac_fn(self) -> ca.Function:
        """(U, x0, rbar, eps, act) -> dF/dU (2 N_c, 2 N_c), CasADi's sparse Jacobian."""
        return self.F_fn.factory("hsc_nl_J", ["U", "x0", "rbar", "eps", "act"], ["jac:F:U"])

    def best_response_solver(self, i: int, warm: bool = True) -> Any:
        """Agent i's IPOPT problem min_{U_i} |y - rbar_i|^2 + eps_i |U_i|^2 (built once).

        Its parameter is p = [U_j (N_c); x0 (NX); rbar_i (N_p); eps_i]. ``warm``:
        IPOPT's warm start (``warm_start_init_point``, barrier parameter from
        1e-6), for a start near the answer with multiplier estimates; else
        IPOPT's cold start (the default barrier schedule from mu = 0.1).
        Both keep the iterates inside the box (``bound_relax_factor = 0``: a
        relaxed bound would let a best response gain a spurious Nash gap of
        multiplier x 1e-8 per active component).
        """
        key = (i, bool(warm))
        if key not in self._br:
            import casadi as ca

            nc, Np = self.n_control, self.n_predict
            Ui, Uj = ca.SX.sym("Ui", nc), ca.SX.sym("Uj", nc)
            x0, rb, eps = ca.SX.sym("x0", NX), ca.SX.sym("rbar", Np), ca.SX.sym("eps")
            U = ca.vertcat(Ui, Uj) if i == 0 else ca.vertcat(Uj, Ui)
            y = self.y_fn(x0, U)
            f = ca.sumsqr(y - rb) + eps * ca.sumsqr(Ui)
            st = self.settings
            opts = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False,
                    "ipopt.tol": st.ipopt_tol, "ipopt.max_iter": st.ipopt_max_iter,
                    "ipopt.acceptable_iter": 0,  # no "acceptable" early exit
                    "ipopt.bound_relax_factor": 0.0,  # iterates inside the box itself
                    "ipopt.hessian_approximation": st.ipopt_hessian}
            if warm:
                opts.update({"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-6,
                             "ipopt.warm_start_bound_push": 1e-9,
                             "ipopt.warm_start_mult_bound_push": 1e-9})
            self._br[key] = ca.nlpsol(f"hsc_nl_br{i}_{'warm' if warm else 'cold'}", "ipopt",
                                      {"x": Ui, "p": ca.vertcat(Uj, x0, rb, eps), "f": f}, opts)
        return self._br[key]


class _VMFunction:
    """A CasADi function on its virtual machine, called as a compiled one is
    (:class:`~hsc_verify.numerics.compiled.CompiledFunction`): flat arrays out, ``bind``."""

    def __init__(self, fn: ca.Function) -> None:
        self.fn = fn

    def __call__(self, *args: Any) -> np.ndarray:
        return np.asarray(self.fn(*args)).ravel()

    def bind(self, *leading: Any) -> Callable[..., np.ndarray]:
        """The function of its remaining arguments, the first ``len(leading)`` fixed."""
        return partial(self, *leading)


class NonlinearWeightedGame:
    """The nonlinear game of one weight pair: residual, costs, best responses, certificate.

    Parameters
    ----------
    game
        The mode's :class:`NonlinearGame`.
    w_H, w_A
        The two agents' weights.

    Attributes
    ----------
    active
        (q_H > 0, q_A > 0).
    eps
        (2,) eps_i = (N_p/N_c) w_itheta / q_i (0 for an inactive agent).
    M
        (2 N_c, 2 N_c) the linear game's joint matrix at these weights
        (:class:`~hsc_verify.game.potential.WeightedGame`): the Jacobian of F
        at straight driving with linear tyres, C/GMRES's preconditioner.
    Mdiag
        (2 N_c,) its diagonal (C/GMRES's Jacobi scaling).
    """

    def __init__(self, game: NonlinearGame, w_H: Weights, w_A: Weights) -> None:
        self.game, self.w_H, self.w_A = game, w_H, w_A
        blk = game.block
        ws = (w_H, w_A)
        self.active = (w_H.q > 0, w_A.q > 0)
        self.eps = np.array([blk * w.w_theta / w.q if a else 0.0
                             for w, a in zip(ws, self.active, strict=True)])
        self._act = np.array(self.active, float)
        self.M = game.linear.weighted(w_H, w_A).M
        self.Mdiag = np.diag(self.M).copy()
        tm = game.theta_max
        self.theta_max = None if tm is None else float(tm)

    @property
    def n_control(self) -> int:
        return self.game.n_control

    # ---------------------------------------------------------------- data
    def rbar(self, d: NLUpdateData) -> np.ndarray:
        """(N_p, 2) each agent's weighted-mean reference, m (0 for an inactive agent)."""
        out = np.zeros((self.game.n_predict, 2))
        for i, w in enumerate((self.w_H, self.w_A)):
            if self.active[i]:
                out[:, i] = (w.w_R * d.r_R[i] + w.w_L * d.r_L[i]) / w.q
        return out

    def args(self, d: NLUpdateData) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The data arguments (x0, rbar, eps, act) of the CasADi functions for update d."""
        return d.x0, self.rbar(d), self.eps, self._act

    # ------------------------------------------------------------ residual
    def residual(self, U: np.ndarray, d: NLUpdateData, args: tuple | None = None) -> np.ndarray:
        """F(U) (2 N_c,): the halved joint residual (module docstring)."""
        a = self.args(d) if args is None else args
        return self.game.F_eval(U, *a)

    def jvp(self, U: np.ndarray, d: NLUpdateData, v: np.ndarray,
            args: tuple | None = None) -> np.ndarray:
        """(dF/dU)(U) v by CasADi's forward-over-reverse AD."""
        a = self.args(d) if args is None else args
        return self.game.jvp_eval(U, *a, v)

    def jacobian(self, U: np.ndarray, d: NLUpdateData, args: tuple | None = None) -> np.ndarray:
        """dF/dU (2 N_c, 2 N_c) at U (dense)."""
        a = self.args(d) if args is None else args
        return np.array(self.game.jac_fn(U, *a))

    def project(self, U: np.ndarray) -> np.ndarray:
        """U clipped to the box |U| <= theta_max (a copy)."""
        tm = self.theta_max
        return np.array(U, float) if tm is None else np.clip(U, -tm, tm)

    def natural_residual(self, U: np.ndarray, d: NLUpdateData,
                         F: np.ndarray | None = None) -> float:
        """|U - proj(U - F(U))|_inf, rad: zero exactly at a KKT point of both agents' problems."""
        F = self.residual(U, d) if F is None else F
        return float(np.max(np.abs(U - self.project(U - F))))

    # --------------------------------------------------------------- costs
    def predict(self, U: np.ndarray, d: NLUpdateData) -> np.ndarray:
        """Predicted lateral positions y_1..y_Np (m)."""
        return np.asarray(self.game.y_fn(d.x0, U)).ravel()

    def costs(self, U: np.ndarray, d: NLUpdateData, y: np.ndarray | None = None
              ) -> tuple[float, float]:
        """(J_H, J_A) of eq. 3 at U on the nonlinear prediction (``y`` if already known)."""
        y = self.predict(U, d) if y is None else y
        nc, blk = self.n_control, self.game.block
        out = []
        for i, w in enumerate((self.w_H, self.w_A)):
            eR, eL = y - d.r_R[i], y - d.r_L[i]
            Ui = U[i * nc:(i + 1) * nc]
            out.append(float(w.w_R * (eR @ eR) + w.w_L * (eL @ eL)
                             + w.w_theta * blk * (Ui @ Ui)))
        return out[0], out[1]

    # ------------------------------------------------------ best responses
    def best_response(self, i: int, U: np.ndarray, d: NLUpdateData,
                      rbar: np.ndarray | None = None) -> BestResponse:
        """Agent i's IPOPT best response to the other's moves in U, started at U_i.

        First IPOPT's warm start from U_i with the bound multipliers of U_i's
        own KKT conditions as estimate (-grad f_i = -2 F_i on the components at
        a bound, 0 elsewhere); if that does not converge, IPOPT's cold start
        from U_i. The record's time and iterations are both attempts'.
        """
        nc = self.n_control
        if not self.active[i]:
            return BestResponse(np.zeros(nc), "", 0, True, 0.0)
        j = 1 - i
        rb = self.rbar(d) if rbar is None else rbar
        si = slice(i * nc, (i + 1) * nc)
        p = np.concatenate([U[j * nc:(j + 1) * nc], d.x0, rb[:, i], self.eps[i:i + 1]])
        tm = math.inf if self.theta_max is None else self.theta_max
        Ui0 = np.asarray(U[si], float)
        t0 = time.perf_counter()
        lam = np.zeros(nc)
        if self.theta_max is not None:
            Fi = self.residual(U, d, (d.x0, rb, self.eps, self._act))[si]
            at = np.abs(Ui0) >= tm * (1.0 - 1e-6)
            lam[at] = -2.0 * Fi[at]
        its, status, Ui, ok = 0, "", Ui0, False
        for warm in (True, False):
            solver = self.game.best_response_solver(i, warm)
            kw = {"x0": Ui0, "p": p, "lbx": -tm, "ubx": tm}
            if warm:
                kw["lam_x0"] = lam
            sol = solver(**kw)
            st = solver.stats()
            its += int(st.get("iter_count", 0))
            status = str(st.get("return_status", ""))
            Ui = np.asarray(sol["x"]).ravel()
            ok = bool(st.get("success", False)) and bool(np.isfinite(Ui).all())
            if ok:
                break
        return BestResponse(Ui, status, its, ok, time.perf_counter() - t0)

    def certificate(self, U: np.ndarray, d: NLUpdateData) -> NLCertificate:
        """Natural residual and local Nash gap (IPOPT best responses from U) of a candidate."""
        U = np.asarray(U, float)
        kkt = self.natural_residual(U, d)
        J = self.costs(U, d)
        rb = self.rbar(d)
        nc = self.n_control
        gaps, status = [0.0, 0.0], ["", ""]
        for i in range(2):
            if not self.active[i]:
                continue
            br = self.best_response(i, U, d, rb)
            status[i] = br.status
            V = U.copy()
            V[i * nc:(i + 1) * nc] = br.U
            gaps[i] = max(0.0, J[i] - self.costs(V, d)[i]) if br.success else math.inf
        return NLCertificate(kkt, max(gaps), (gaps[0], gaps[1]), J, (status[0], status[1]))
