r"""The closed loop's two choices as enums: which plant is stepped, which game the
automation plays.

Both are :class:`~enum.StrEnum`\s whose value is the configuration's and the command
line's name (``--plant nonlinear``, ``estimation.automation_game = "belief"``),
so a name given at the boundary is taken with :meth:`PlantKind.of` /
:meth:`AutomationGame.of` and the loop branches on the members, never on text.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Self

__all__ = ["AutomationGame", "PlantKind"]


class _Named(StrEnum):
    """A choice whose members are named in the configuration; :meth:`of` takes a name."""

    @classmethod
    def of(cls, value: object) -> Self:
        """The member of ``value`` (a member or its name).

        Raises
        ------
        ValueError
            An unknown name (one line, naming the choice and its names).
        """
        if isinstance(value, cls):
            return value
        try:
            return cls(value)
        except ValueError:
            names = " or ".join(repr(m.value) for m in cls)
            raise ValueError(f"{cls._what()} = {value!r}: must be {names}") from None

    @classmethod
    def _what(cls) -> str:
        raise NotImplementedError


class PlantKind(_Named):
    """The plant the closed loop steps (game.md, nonlinear_game.md)."""

    #: The linear model, exact zero-order hold: the path windows are known in advance.
    LINEAR = "linear"
    #: The nonlinear simulator (CVODES): X is integrated, the paths follow it.
    NONLINEAR = "nonlinear"

    @classmethod
    def _what(cls) -> str:
        return "plant"


class AutomationGame(_Named):
    """The game the automation's MPC plays (estimation.md)."""

    #: Complete information: the human's true weights.
    TRUE = "true"
    #: The automation's belief about the human's w_HR (the policy's decision).
    BELIEF = "belief"

    @classmethod
    def _what(cls) -> str:
        return "automation_game"
