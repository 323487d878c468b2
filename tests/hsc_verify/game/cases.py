"""Shared helpers of the game tests: default games, update data, random game cases.

Not a test module (no ``test_`` prefix); imported by the game and solver tests.
"""

from __future__ import annotations

from functools import cache

import numpy as np
from hypothesis import strategies as st

from hsc_verify.config import load_config
from hsc_verify.game.horizon import HorizonGame
from hsc_verify.game.potential import UpdateData
from hsc_verify.params import MODES, Impedances, MPCSettings, PlantParams, Weights
from hsc_verify.plant.linear import linear_plant
from hsc_verify.scenario.obstacle import Scenario, paths
from hsc_verify.testing import impedances, states, weights

__all__ = ["agrees_with_clarabel", "cost_eq3", "default_game", "game_cases", "natural_vec",
           "rel", "update_data", "with_bound"]


@cache
def default_game(mode: str, theta_max: float | None = 1.0) -> HorizonGame:
    cfg = load_config()
    z = Impedances.for_mode(cfg, mode)
    plant = linear_plant(PlantParams.from_config(cfg), z)
    return HorizonGame.build(plant, MPCSettings(theta_max=theta_max))


def with_bound(g: HorizonGame, theta_max: float | None) -> HorizonGame:
    return HorizonGame(g.Phi, g.G_H, g.G_A, g.block, theta_max, g.dt)


def update_data(g: HorizonGame, x0: np.ndarray, X0: float, scenario: bool, seed: int
                ) -> UpdateData:
    """Paths of the obstacle scenario at X0 + v_x k dt, or random references."""
    Np = g.n_predict
    if scenario:
        rR, rL = paths(Scenario(), X0 + np.arange(1, Np + 1) * g.dt * 20.0)
    else:
        rng = np.random.default_rng(seed)
        rR, rL = rng.normal(size=Np) * 3.0, rng.normal(size=Np) * 3.0
    return UpdateData(g.Phi @ x0, rR, rL)


def rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(b)))))


def natural_vec(M: np.ndarray, b: np.ndarray, x: np.ndarray, tm: float | None) -> np.ndarray:
    z = x - (M @ x - b)
    return x - (np.clip(z, -tm, tm) if tm is not None else z)


def agrees_with_clarabel(M: np.ndarray, b: np.ndarray, x: np.ndarray, xc: np.ndarray,
                         tm: float | None, rtol: float) -> bool:
    """|x - xc| within rtol relative, or within the distance Clarabel's own natural
    residual allows (error bound (1 + L)/mu |r(xc)|; interior-point solutions lose
    accuracy at nearly degenerate bounds)."""
    if tm is not None:
        xc = np.clip(xc, -tm, tm)
    err = float(np.linalg.norm(x - xc))
    ev = np.linalg.eigvalsh(M)
    bound = (1 + ev[-1]) / ev[0] * float(np.linalg.norm(natural_vec(M, b, xc, tm)))
    return err <= max(rtol * max(1.0, float(np.linalg.norm(x))), bound)


def cost_eq3(g: HorizonGame, w: Weights, i: int, U: np.ndarray, d: UpdateData) -> float:
    """game.md eq. 3 written out: sum over k of the path errors plus the effort of
    every prediction step (a held move counts N_p/N_c times)."""
    nc = g.n_control
    y = d.s + g.G_H @ U[:nc] + g.G_A @ U[nc:]
    Ui = U[i * nc:(i + 1) * nc]
    theta_per_step = np.repeat(Ui, g.block)
    return float(w.w_R * np.sum((y - d.r_R) ** 2) + w.w_L * np.sum((y - d.r_L) ** 2)
                 + w.w_theta * np.sum(theta_per_step**2))


@st.composite
def game_cases(draw: st.DrawFn, bounded: bool | None = None, scenario: bool | None = None):
    """(WeightedGame, UpdateData) over modes or random impedances, weights, states, bounds;
    the references are the scenario's mirror paths or (``scenario=False``) random."""
    if draw(st.booleans()):
        base = default_game(draw(st.sampled_from(MODES)))
    else:
        z = draw(impedances())
        base = HorizonGame.build(linear_plant(PlantParams(), z), MPCSettings())
    if bounded is None:
        bounded = draw(st.booleans())
    tm = draw(st.floats(0.05, 3.0)) if bounded else None
    g = with_bound(base, tm)
    w_H, w_A = draw(weights()), draw(weights())
    x0 = draw(states())
    if scenario is None:
        scenario = draw(st.booleans())
    d = update_data(g, x0, draw(st.floats(0.0, 200.0)), scenario,
                    draw(st.integers(0, 2**32 - 1)))
    return g.weighted(w_H, w_A), d
