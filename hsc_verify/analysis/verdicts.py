"""Typed verdicts of the analyses (layout.md §4.5): enum members whose values are the report text.

They are :class:`enum.StrEnum`\\ s, so a verdict *is* its text: it compares
equal to the old strings (``StabilityVerdict.STABLE == "stable"``), formats
as its value in f-strings and serialises to the same JSON.
"""

from __future__ import annotations

from enum import StrEnum

__all__ = ["PassivityVerdict", "StabilityVerdict"]


class StabilityVerdict(StrEnum):
    """Outcome of a discrete Lyapunov (Stein) certificate.

    Attributes
    ----------
    STABLE
        P ≻ 0 and A'PA − P ≺ 0, re-checked.
    MARGINALLY_STABLE
        Eigenvalues on the stability boundary (imaginary axis or unit circle),
        all semisimple, the rest stable: a bounded response
        (:func:`~hsc_verify.analysis.lti_stability.check_stability`).
    UNSTABLE
        P indefinite and A'PA − P ≺ 0, re-checked.
    INCONCLUSIVE
        Neither inequality pair holds beyond rounding.
    """

    STABLE = "stable"
    MARGINALLY_STABLE = "marginally stable"
    UNSTABLE = "unstable"
    INCONCLUSIVE = "inconclusive"


class PassivityVerdict(StrEnum):
    """Outcome of the passivity decision of one port.

    Attributes
    ----------
    PASSIVE
        KYP certificate at ν = 0 and a strict certificate just below the index.
    NOT_PASSIVE
        A witness frequency with Re G(jω) < −δ and a negative index.
    INCONCLUSIVE
        Neither proof was obtained.
    """

    PASSIVE = "passive"
    NOT_PASSIVE = "not passive"
    INCONCLUSIVE = "inconclusive"
