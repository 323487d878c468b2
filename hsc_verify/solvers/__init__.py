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
from .clarabel_qp import ClarabelSolver as ClarabelSolver
from .clarabel_qp import ClarabelStats as ClarabelStats
from .daqp_qp import DAQPSolver as DAQPSolver
from .daqp_qp import DAQPStats as DAQPStats
from .exact import ExactSolver as ExactSolver
from .exact import ExactStats as ExactStats
from .exact import StackedSolver as StackedSolver
from .ibr import IBRSolver as IBRSolver
from .ibr import IBRStats as IBRStats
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
    "SOLVERS",
    "AbstractNashSolver",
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
    "NashResult",
    "SolverError",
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


def make_solver(name: str, cfg: Config) -> AbstractNashSolver:
    """A new solver by name, its settings taken from ``cfg``.

    Parameters
    ----------
    name
        A key of :data:`SOLVERS`: exact, clarabel, daqp, ibr, cgmres or stacked.
    cfg
        A validated configuration (``ibr.*``, ``cgmres.*``).

    Raises
    ------
    ValueError
        For an unknown name.
    """
    cls = SOLVERS.get(name)
    if cls is None:
        raise ValueError(f"solver = {name!r}: must be exact, clarabel, daqp, ibr, cgmres "
                         "or stacked")
    return cls.from_config(cfg)


def paper_accept(name: str) -> frozenset[Status]:
    """The statuses a closed loop must accept to run solver ``name`` as the paper does.

    The paper's IBR is a fixed number of sweeps (``ibr.max_iter``, 5), which
    ends at :attr:`Status.MAX_ITER` whenever the step tolerance is not met:
    for ``"ibr"`` this is :data:`ACCEPT_ITERATION_LIMIT`; every other solver
    gets :data:`ACCEPT_DEFAULT` (an iteration limit there is a failure).

    Parameters
    ----------
    name
        A key of :data:`SOLVERS`.
    """
    return ACCEPT_ITERATION_LIMIT if name == "ibr" else ACCEPT_DEFAULT
