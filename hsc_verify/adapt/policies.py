"""The automation's intent-adaptation policies of adaptation.md: fixed, rule, ddpg.

A policy is an object with ``decide(k, info) -> w_AR`` and ``reset()``;
:func:`hsc_verify.sim.engine.run` calls ``decide`` every ``adapt.hold_steps``
plant steps (k = 200, 400, ...) with ``info`` = {"x": state after step k,
"X": position, "tau_T": tau_T over the previous window, "w_AR": the weight in
force, "w_hr": the human's w_R, "setup": the mode's Setup}. The new weight is
used from the game update at that same step. No policy here reads ``w_hr``.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from ..config import Config, ConfigError, models_dir

__all__ = [
    "DEFAULT_CHECKPOINT",
    "DDPGPolicy",
    "FixedPolicy",
    "RulePolicy",
    "default_checkpoint",
    "make_policy",
    "rule_weight",
]

#: Directory name of the committed default checkpoint, under ``models/``.
DEFAULT_CHECKPOINT = "ddpg_default"


def default_checkpoint() -> Path:
    """``models/ddpg_default``: the checkpoint trained with the default settings and seed."""
    return models_dir() / DEFAULT_CHECKPOINT


class FixedPolicy:
    """The paper's non-adaptive case: w_AR never changes."""

    name = "fixed"

    def reset(self) -> None:
        """Nothing to reset."""

    def decide(self, k: int, info: dict[str, Any]) -> float:
        """Keep the weight in force."""
        return float(info["w_AR"])


def rule_weight(tau_bar: float) -> float:
    """The paper's eq. 11: w_AR = 1 - floor(3 tau_bar)/6 for tau_bar < 2 N m, else 0.

    Six equal bands of width 1/3 N m on [0, 2): [0, 1/3) -> 1, [1/3, 2/3) ->
    5/6, ..., [5/3, 2) -> 1/6; tau_bar >= 2 N m -> 0.

    Parameters
    ----------
    tau_bar
        Mean of abs(tau_T) over the previous window, N m (>= 0).
    """
    if not tau_bar >= 0.0:  # NaN fails too
        raise ValueError(f"tau_bar = {tau_bar}: must be a non-negative number")
    if tau_bar >= 2.0:
        return 0.0
    return 1.0 - math.floor(3.0 * tau_bar) / 6.0


class RulePolicy:
    """The paper's rule (eq. 11) on the mean abs(tau_T) of the previous window.

    It can only move the automation toward the left path as the torque grows;
    adaptation.md keeps it as the paper defines it.
    """

    name = "rule"

    def reset(self) -> None:
        """Nothing to reset."""

    def decide(self, k: int, info: dict[str, Any]) -> float:
        tau = np.asarray(info["tau_T"], dtype=float)
        return rule_weight(float(np.mean(np.abs(tau))))


class DDPGPolicy:
    """The learned deterministic actor: observation -> w_AR in [0, 1].

    The observation is built exactly as in :class:`hsc_verify.adapt.env.AdaptationEnv`
    (the checkpoint's :class:`~hsc_verify.adapt.env.ObservationScaling`), from what
    the automation measures; the human's weights are not used.

    Parameters
    ----------
    actor
        The actor network (float32, evaluation mode).
    scaling
        The observation scaling the actor was trained with.
    sidecar
        The checkpoint's JSON sidecar (settings, versions...).
    source
        Where it was loaded from.
    """

    name = "ddpg"

    def __init__(self, actor: Any, scaling: Any, sidecar: dict[str, Any] | None = None,
                 source: str | None = None) -> None:
        self.actor = actor
        self.scaling = scaling
        self.sidecar = sidecar or {}
        self.source = source
        self.decisions: list[tuple[int, float]] = []

    @classmethod
    def load(cls, checkpoint: str | os.PathLike[str] | None = None) -> DDPGPolicy:
        """Load a checkpoint directory (default :func:`default_checkpoint`).

        Raises
        ------
        ConfigError
            (a :class:`~hsc_verify.adapt.checkpoint.CheckpointError`) for a missing,
            pickled, truncated or corrupted checkpoint.
        """
        from .ddpg import load_actor

        path = default_checkpoint() if checkpoint is None else Path(checkpoint)
        actor, scaling, side = load_actor(path)
        return cls(actor, scaling, side, str(path))

    def reset(self) -> None:
        """Forget the recorded decisions."""
        self.decisions = []

    def observation(self, info: dict[str, Any]) -> np.ndarray:
        """The actor's input for one decision's ``info``."""
        s = info["setup"]
        return self.scaling.observe(info["x"], float(info["X"]), info["tau_T"],
                                    float(info["w_AR"]), s.impedances, s.scenario.obstacle_x)

    def decide(self, k: int, info: dict[str, Any]) -> float:
        import torch

        obs = self.observation(info)
        with torch.no_grad():
            w = float(self.actor(torch.from_numpy(obs[None]))[0, 0])
        w = min(1.0, max(0.0, w))
        self.decisions.append((k, w))
        return w


def make_policy(name: str, cfg: Config, checkpoint: str | os.PathLike[str] | None = None
                ) -> FixedPolicy | RulePolicy | DDPGPolicy:
    """The policy named ``fixed``, ``rule`` or ``ddpg``.

    Parameters
    ----------
    name
        Policy name (``adapt.policy`` values).
    cfg
        Configuration (``adapt.hold_steps`` must be the checkpoint's for ddpg).
    checkpoint
        DDPG checkpoint directory; default ``models/ddpg_default``.

    Raises
    ------
    ConfigError
        For an unknown name, a refused checkpoint, or a checkpoint trained
        with another decision period.
    """
    if name == "fixed":
        return FixedPolicy()
    if name == "rule":
        return RulePolicy()
    if name == "ddpg":
        pol = DDPGPolicy.load(checkpoint)
        hold = pol.sidecar.get("settings", {}).get("hold_steps")
        if hold is not None and hold != cfg["adapt.hold_steps"]:
            raise ConfigError("adapt.hold_steps", cfg["adapt.hold_steps"],
                              f"the checkpoint {pol.source} decides every {hold} plant steps")
        return pol
    raise ConfigError("--policy", name, "must be one of 'fixed', 'rule', 'ddpg'")
