"""The one registry of the equilibrium solvers: every solver by prediction model and name.

Each :class:`SolverEntry` names a solver class, in the manner of qpsolvers'
registry (``available_solvers``): the class's module is imported only when the
solver is built or its declarations are read (:attr:`SolverEntry.cls`), so
that the command line can list the names (:func:`solver_names`) without
loading a model. A name is unique per prediction model; ``ibr`` and
``cgmres`` exist for both (IBR with Clarabel best responses or with IPOPT's,
C/GMRES on the potential QP or on CasADi's residual). The command line, the
API and the explorer read their solver choices from :func:`solver_names`;
:func:`make_solver` builds a solver from a configuration, and the declared
capabilities (``exact``, ``warm_start``, ``bounds``, ``accept``) are the
class's own (:mod:`hsc_verify.solvers.base`).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import TYPE_CHECKING

from ..config import ConfigError
from ..params import Prediction
from .status import ACCEPT_DEFAULT, Status

if TYPE_CHECKING:
    from ..config import Config
    from .base import AbstractNashSolver

__all__ = ["SOLVERS", "SolverEntry", "make_solver", "paper_accept", "solver_class",
           "solver_names"]


@dataclass(frozen=True)
class SolverEntry:
    """One registered solver.

    Attributes
    ----------
    name
        The solver's name (its class's ``name``).
    prediction
        The prediction model of the game it solves (its class's ``prediction``).
    target
        ``"module:Class"``, the module relative to :mod:`hsc_verify.solvers`.
    offered
        Offered as a choice by the command line, the API and the explorer
        (False for the stacked solve of the unbounded game only: the
        scenario's game is bounded).
    """

    name: str
    prediction: Prediction
    target: str
    offered: bool = True

    @property
    def cls(self) -> type[AbstractNashSolver]:
        """The solver class (its module imported on first use)."""
        module, _, attr = self.target.partition(":")
        return getattr(importlib.import_module(f".{module}", __package__), attr)


_L, _N = Prediction.LINEAR, Prediction.NONLINEAR

#: Every solver, in the order the command line lists them.
SOLVERS: tuple[SolverEntry, ...] = (
    SolverEntry("exact", _L, "exact:ExactSolver"),
    SolverEntry("ibr", _L, "ibr:IBRSolver"),
    SolverEntry("cgmres", _L, "cgmres:CGMRESSolver"),
    SolverEntry("clarabel", _L, "clarabel_qp:ClarabelSolver"),
    SolverEntry("daqp", _L, "daqp_qp:DAQPSolver"),
    SolverEntry("cgmres", _N, "nl_cgmres:NLCGMRESSolver"),
    SolverEntry("newton", _N, "nl_newton:NLNewtonSolver"),
    SolverEntry("ibr", _N, "nl_ibr:NLIBRSolver"),
    SolverEntry("stacked", _L, "exact:StackedSolver", offered=False),
)


def solver_names(prediction: Prediction | None = None) -> tuple[str, ...]:
    """The offered solvers' names, each once, in the command line's order.

    Parameters
    ----------
    prediction
        Only the solvers of this prediction model (None: of either).

    Returns
    -------
    tuple of str
        ``("exact", "ibr", "cgmres", "clarabel", "daqp", "newton")`` for
        None (``simulate --solver``), ``("cgmres", "newton", "ibr")`` for
        :attr:`Prediction.NONLINEAR` (``friction --solver``).
    """
    names = (e.name for e in SOLVERS
             if e.offered and (prediction is None or e.prediction is prediction))
    return tuple(dict.fromkeys(names))


def _entry(name: str, prediction: Prediction) -> SolverEntry | None:
    return next((e for e in SOLVERS if e.name == name and e.prediction is prediction), None)


def solver_class(name: str, prediction: Prediction) -> type[AbstractNashSolver]:
    """The class of solver ``name`` for the prediction model ``prediction``.

    Raises
    ------
    ConfigError
        For a solver of the other prediction model (one line naming ``--solver``).
    ValueError
        For an unknown name.
    """
    entry = _entry(name, prediction)
    if entry is not None:
        return entry.cls
    if prediction is Prediction.NONLINEAR:
        raise ConfigError("--solver", name, "solves the linear game's QP only; with "
                          "mpc.prediction = nonlinear use ibr, newton or cgmres")
    if _entry(name, Prediction.NONLINEAR) is not None:
        raise ConfigError("--solver", name, "solves the nonlinear game only: it needs "
                          "mpc.prediction = nonlinear")
    raise ValueError(f"solver = {name!r}: must be exact, clarabel, daqp, ibr, cgmres "
                     "or stacked")


def make_solver(name: str, cfg: Config) -> AbstractNashSolver:
    """A new solver by name for ``cfg``'s prediction model, its settings taken from ``cfg``.

    Parameters
    ----------
    name
        A name of :data:`SOLVERS` for ``mpc.prediction``: exact, clarabel,
        daqp, ibr, cgmres or stacked (linear), ibr, newton or cgmres (nonlinear,
        ``ibr`` is then the IPOPT reference).
    cfg
        A validated configuration (``ibr.*``, ``cgmres.*``, ``nlgame.*``).

    Raises
    ------
    ConfigError, ValueError
        As :func:`solver_class`.
    """
    return solver_class(name, Prediction(cfg["mpc.prediction"])).from_config(cfg)


def paper_accept(name: str, cfg: Config | None = None) -> frozenset[Status]:
    """The statuses a closed loop must accept to run solver ``name`` as the paper does.

    The solver's declared ``accept``: the paper's IBR is a fixed number of
    sweeps (``ibr.max_iter``, 5), which ends at :attr:`Status.MAX_ITER`
    whenever the step tolerance is not met, so the linear game's ``ibr``
    declares :data:`~hsc_verify.solvers.status.ACCEPT_ITERATION_LIMIT`; every
    other solver (IBR-IPOPT included: it runs to convergence) declares
    :data:`~hsc_verify.solvers.status.ACCEPT_DEFAULT` (an iteration limit
    there is a failure), as does an unknown name.

    Parameters
    ----------
    name
        A solver's name.
    cfg
        The configuration, for ``mpc.prediction`` (None: linear).
    """
    prediction = Prediction.LINEAR if cfg is None else Prediction(cfg["mpc.prediction"])
    entry = _entry(name, prediction)
    return ACCEPT_DEFAULT if entry is None else entry.cls.accept
