"""One run at a time: a solver object belongs to the thread whose run uses it.

A solver keeps state between the updates of a run (warm starts, C/GMRES's
continuation, cached factorisations), so one solver object shared by two
runs in two threads gives wrong runs without any error. Each run therefore
:meth:`ThreadClaim.claim`\\ s its solver when it starts and
:meth:`ThreadClaim.release`\\ s it when it ends; a claim by another thread while
a live thread holds it is refused with :class:`SolverInUse` (one line). The
same thread may claim again (a new run replaces its own unfinished one); a
claim left by a thread that has ended lapses.
"""

from __future__ import annotations

import threading

__all__ = ["SolverInUse", "ThreadClaim"]

#: Serialises claims (a claim is a few attribute reads: never contended for long).
_CLAIMS = threading.Lock()


class SolverInUse(RuntimeError):
    """A solver object was claimed by a second thread while a run in another one holds it."""


class ThreadClaim:
    """Mixin of the solver contracts: the claim of the module docstring."""

    #: The ident of the thread holding the claim (an int keeps solvers picklable).
    _claim: int | None = None

    def claim(self) -> None:
        """Make the calling thread this solver's user for a run.

        Raises
        ------
        SolverInUse
            Another live thread's run holds it.
        """
        me = threading.get_ident()
        with _CLAIMS:
            if self._claim is not None and self._claim != me:
                holder = next((t for t in threading.enumerate() if t.ident == self._claim), None)
                if holder is not None and holder.is_alive():
                    name = getattr(self, "name", type(self).__name__)
                    raise SolverInUse(
                        f"the {name} solver object is in use by a run in thread "
                        f"{holder.name!r}: a solver keeps state between updates, so give each "
                        "thread its own (make_solver)")
            self._claim = me

    def release(self) -> None:
        """End the calling thread's claim (a no-op when it holds none)."""
        with _CLAIMS:
            if self._claim == threading.get_ident():
                self._claim = None
