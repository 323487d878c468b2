r"""The closed loop's two choices as enums: which plant is stepped, which game the
automation plays.

Both are :class:`~enum.StrEnum`\s whose value is the configuration's and the command
line's name (``--plant nonlinear``, ``estimation.automation_game = "belief"``),
so a name given at the boundary is taken with :meth:`PlantKind.of` /
:meth:`AutomationGame.of` and the loop branches on the members, never on text.
"""

from __future__ import annotations

from enum import Enum, StrEnum

__all__ = ["AutomationGame", "PlantKind"]


def _of(cls: type[Enum], value: object, what: str) -> Enum:
    if isinstance(value, cls):
        return value
    try:
        return cls(value)
    except ValueError:
        names = " or ".join(repr(m.value) for m in cls)  # type: ignore[attr-defined]
        raise ValueError(f"{what} = {value!r}: must be {names}") from None


class PlantKind(StrEnum):
    """The plant the closed loop steps (game.md, nonlinear_game.md)."""

    #: The linear model, exact zero-order hold: the path windows are known in advance.
    LINEAR = "linear"
    #: The nonlinear simulator (CVODES): X is integrated, the paths follow it.
    NONLINEAR = "nonlinear"

    @classmethod
    def of(cls, value: PlantKind | str) -> PlantKind:
        """The member of ``value`` (a member or its name).

        Raises
        ------
        ValueError
            An unknown name (one line).
        """
        return _of(cls, value, "plant")  # type: ignore[return-value]


class AutomationGame(StrEnum):
    """The game the automation's MPC plays (estimation.md)."""

    #: Complete information: the human's true weights.
    TRUE = "true"
    #: The automation's belief about the human's w_HR (the policy's decision).
    BELIEF = "belief"

    @classmethod
    def of(cls, value: AutomationGame | str) -> AutomationGame:
        """The member of ``value`` (a member or its name).

        Raises
        ------
        ValueError
            An unknown name (one line).
        """
        return _of(cls, value, "automation_game")  # type: ignore[return-value]
