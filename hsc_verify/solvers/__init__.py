"""The equilibrium solvers of the horizon game and their registry (layout §4.2).

Every solver is an :class:`~hsc_verify.solvers.base.AbstractNashSolver` with
declared capabilities; :mod:`~hsc_verify.solvers.registry` lists them all
(:data:`SOLVERS`, :func:`solver_names`) and :func:`make_solver` builds one
from a configuration. The names below are imported on first use (PEP 562),
so that reading the registry's names loads no solver.
"""

from __future__ import annotations

import importlib
from typing import Any

#: Every public name and the module (relative to this package) it comes from.
_LAZY: dict[str, str] = {
    **{n: "base" for n in ("AbstractNashSolver", "AbstractNonlinearNashSolver",
                           "AbstractQPSolver")},
    **{n: "cgmres" for n in ("CGMRESSolver", "CGMRESStats")},
    "SolverInUse": "claim",
    **{n: "clarabel_qp" for n in ("ClarabelSolver", "ClarabelStats")},
    **{n: "daqp_qp" for n in ("DAQPSolver", "DAQPStats")},
    **{n: "exact" for n in ("ExactSolver", "ExactStats", "StackedSolver")},
    **{n: "ibr" for n in ("IBRSolver", "IBRStats")},
    **{n: "nl_cgmres" for n in ("NLCGMRESSolver", "NLCGMRESStats")},
    **{n: "nl_ibr" for n in ("NLIBRSolver", "NLIBRStats")},
    **{n: "nl_newton" for n in ("NLNewtonSolver", "NLNewtonStats")},
    "RecordingSolver": "recording",
    **{n: "registry" for n in ("SOLVERS", "SolverEntry", "make_solver", "paper_accept",
                               "solver_class", "solver_names")},
    **{n: "status" for n in ("ACCEPT_DEFAULT", "ACCEPT_ITERATION_LIMIT", "NLSolverStats",
                             "NashResult", "SolverError", "SolverStats", "Status")},
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f".{module}", __name__), name)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))

