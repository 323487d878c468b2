"""The equilibrium solvers of the horizon game and their registry (layout §4.2).

Every solver is an :class:`~hsc_verify.solvers.base.AbstractNashSolver`;
:data:`SOLVERS` maps each ``--solver`` name to its class, in the manner of
qpsolvers' registry, and :func:`make_solver` builds one from a configuration.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .base import AbstractNashSolver as AbstractNashSolver
from .cgmres import CGMRESSolver as CGMRESSolver
from .cgmres import CGMRESStats as CGMRESStats
from .claim import SolverInUse as SolverInUse
from .clarabel_qp import ClarabelSolver as ClarabelSolver
from .clarabel_qp import ClarabelStats as ClarabelStats
from .daqp_qp import DAQPSolver as DAQPSolver
from .daqp_qp import DAQPStats as DAQPStats
from .exact import ExactSolver as ExactSolver
from .exact import ExactStats as ExactStats
from .exact import StackedSolver as StackedSolver
from .ibr import IBRSolver as IBRSolver
from .ibr import IBRStats as IBRStats
from .nl_base import AbstractNonlinearNashSolver as AbstractNonlinearNashSolver
from .nl_base import NLSolverStats as NLSolverStats
from .nl_cgmres import NLCGMRESSolver as NLCGMRESSolver
from .nl_cgmres import NLCGMRESStats as NLCGMRESStats
from .nl_ibr import NLIBRSolver as NLIBRSolver
from .nl_ibr import NLIBRStats as NLIBRStats
from .nl_newton import NLNewtonSolver as NLNewtonSolver
from .nl_newton import NLNewtonStats as NLNewtonStats
from .status import ACCEPT_DEFAULT as ACCEPT_DEFAULT
from .status import ACCEPT_ITERATION_LIMIT as ACCEPT_ITERATION_LIMIT
from .status import NashResult as NashResult
from .status import SolverError as SolverError
from .status import SolverStats as SolverStats
from .status import Status as Status

if TYPE_CHECKING:
    from ..config import Config

__all__ = [
    "ACCEPT_DEFAULT",
    "ACCEPT_ITERATION_LIMIT",
    "NL_SOLVERS",
    "SOLVERS",
    "AbstractNashSolver",
    "AbstractNonlinearNashSolver",
    "CGMRESSolver",
    "CGMRESStats",
    "ClarabelSolver",
    "ClarabelStats",
    "DAQPSolver",
    "DAQPStats",
    "ExactSolver",
    "ExactStats",
    "IBRSolver",
    "IBRStats",
    "NLCGMRESSolver",
    "NLCGMRESStats",
    "NLIBRSolver",
    "NLIBRStats",
    "NLNewtonSolver",
    "NLNewtonStats",
    "NLSolverStats",
    "NashResult",
    "SolverError",
    "SolverInUse",
    "SolverStats",
    "StackedSolver",
    "Status",
    "make_solver",
    "paper_accept",
]

#: Solver classes by name (the CLI's ``--solver`` choices and ``stacked``).
SOLVERS: dict[str, type[AbstractNashSolver]] = {
    "exact": ExactSolver,
    "clarabel": ClarabelSolver,
    "daqp": DAQPSolver,
    "ibr": IBRSolver,
    "cgmres": CGMRESSolver,
    "stacked": StackedSolver,
}


#: Solvers of the nonlinear game (``mpc.prediction = nonlinear``, nonlinear_game.md):
#: IBR with IPOPT best responses to convergence (the reference), semismooth
#: Newton, C/GMRES with CasADi Jacobian-vector products.
NL_SOLVERS: dict[str, type[AbstractNonlinearNashSolver]] = {
    "ibr": NLIBRSolver,
    "newton": NLNewtonSolver,
    "cgmres": NLCGMRESSolver,
}


def make_solver(name: str, cfg: Config) -> AbstractNashSolver | AbstractNonlinearNashSolver:
    """A new solver by name, its settings taken from ``cfg``.

    With ``mpc.prediction = nonlinear`` the name is a key of :data:`NL_SOLVERS`
    (``ibr`` is then the IPOPT reference), else of :data:`SOLVERS`.

    Parameters
    ----------
    name
        A key of :data:`SOLVERS`: exact, clarabel, daqp, ibr, cgmres or stacked
        (linear prediction), or of :data:`NL_SOLVERS`: ibr, newton, cgmres.
    cfg
        A validated configuration (``ibr.*``, ``cgmres.*``, ``nlgame.*``).

    Raises
    ------
    ConfigError
        For a solver of the other prediction model (one line naming ``--solver``).
    ValueError
        For an unknown name.
    """
    from ..config import ConfigError

    if cfg["mpc.prediction"] == "nonlinear":
        ncls = NL_SOLVERS.get(name)
        if ncls is None:
            raise ConfigError("--solver", name, "solves the linear game's QP only; with "
                              "mpc.prediction = nonlinear use ibr, newton or cgmres")
        return ncls.from_config(cfg)
    if name in NL_SOLVERS and name not in SOLVERS:
        raise ConfigError("--solver", name, "solves the nonlinear game only: it needs "
                          "mpc.prediction = nonlinear")
    cls = SOLVERS.get(name)
    if cls is None:
        raise ValueError(f"solver = {name!r}: must be exact, clarabel, daqp, ibr, cgmres "
                         "or stacked")
    return cls.from_config(cfg)


def paper_accept(name: str, cfg: Config | None = None) -> frozenset[Status]:
    """The statuses a closed loop must accept to run solver ``name`` as the paper does.

    The paper's IBR is a fixed number of sweeps (``ibr.max_iter``, 5), which
    ends at :attr:`Status.MAX_ITER` whenever the step tolerance is not met:
    for ``"ibr"`` this is :data:`ACCEPT_ITERATION_LIMIT`; every other solver
    gets :data:`ACCEPT_DEFAULT` (an iteration limit there is a failure).

    Parameters
    ----------
    name
        A key of :data:`SOLVERS`.
    cfg
        The configuration: with ``mpc.prediction = nonlinear`` every solver,
        IBR-IPOPT included (it runs to convergence), gets :data:`ACCEPT_DEFAULT`.
    """
    if cfg is not None and cfg["mpc.prediction"] == "nonlinear":
        return ACCEPT_DEFAULT
    return ACCEPT_ITERATION_LIMIT if name == "ibr" else ACCEPT_DEFAULT
