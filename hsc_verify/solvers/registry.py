"""The one registry of the equilibrium solvers: every solver by prediction model and name.

Each :class:`SolverEntry` names a solver class, in the manner of qpsolvers'
``available_solvers``; its module is imported only when the solver is built
or its declarations (:mod:`hsc_verify.solvers.base`) are read, so that the
command line lists the names without loading a model. A name is unique per
prediction model (``ibr`` and ``cgmres`` exist for both). The command line,
the API and the explorer read their choices from :func:`solver_names`.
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
    """One registered solver: its class's ``name`` and ``prediction``, the class as
    ``"module:Class"`` (relative to :mod:`hsc_verify.solvers`), and whether the
    command line, the API and the explorer offer it (not the stacked solve of
    the unbounded game only: the scenario's game is bounded)."""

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

    Only those of ``prediction`` (None: of either): ``("exact", "ibr", "cgmres",
    "clarabel", "daqp", "newton")`` for None (``simulate --solver``),
    ``("cgmres", "newton", "ibr")`` for nonlinear (``friction --solver``).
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
    """A new solver ``name`` of ``cfg``'s ``mpc.prediction``, its settings from ``cfg``.

    With nonlinear prediction ``ibr`` is the IPOPT reference. Raises as
    :func:`solver_class`.
    """
    return solver_class(name, Prediction(cfg["mpc.prediction"])).from_config(cfg)


def paper_accept(name: str, cfg: Config | None = None) -> frozenset[Status]:
    """The statuses a closed loop must accept to run solver ``name`` as the paper does.

    The solver's declared ``accept`` for ``cfg``'s prediction (None: linear):
    the paper's IBR is a fixed number of sweeps (``ibr.max_iter``, 5), which
    ends at :attr:`Status.MAX_ITER` whenever the step tolerance is not met, so
    the linear game's ``ibr`` declares
    :data:`~hsc_verify.solvers.status.ACCEPT_ITERATION_LIMIT`; every other
    solver (IBR-IPOPT runs to convergence), and an unknown name, gets
    :data:`~hsc_verify.solvers.status.ACCEPT_DEFAULT`.
    """
    prediction = Prediction.LINEAR if cfg is None else Prediction(cfg["mpc.prediction"])
    entry = _entry(name, prediction)
    return ACCEPT_DEFAULT if entry is None else entry.cls.accept
