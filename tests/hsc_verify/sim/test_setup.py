"""The mode's model (:mod:`hsc_verify.sim.setup`): its bounded cache of weighted games."""

from __future__ import annotations

import numpy as np

from hsc_verify.config import load_config
from hsc_verify.sim import Setup, run
from hsc_verify.sim.setup import MAX_WEIGHTED_GAMES
from hsc_verify.solvers.exact import ExactSolver


def test_the_weighted_games_kept_are_the_most_recently_used() -> None:
    s = Setup.build(load_config(), "neutral")
    h = s.human(0.2)
    first = s.weighted(h, s.automation(0.0))
    ws = np.linspace(0.0, 1.0, MAX_WEIGHTED_GAMES + 40)
    for w in ws[1:MAX_WEIGHTED_GAMES]:
        s.weighted(h, s.automation(float(w)))
    assert s.weighted(h, s.automation(0.0)) is first  # used again: now the most recent
    for w in ws[MAX_WEIGHTED_GAMES:]:
        s.weighted(h, s.automation(float(w)))
    assert len(s._games) == MAX_WEIGHTED_GAMES
    assert s.weighted(h, s.automation(0.0)) is first  # still among the kept
    assert (h, s.automation(float(ws[1]))) not in s._games  # the least recently used: gone
    assert (h, s.automation(float(ws[-1]))) in s._games


def test_a_game_built_again_gives_the_same_run_to_the_last_digit() -> None:
    """Oracle: the run with the game cached against the run after it was dropped."""
    s = Setup.build(load_config(), "assistive")
    a = run(s, 0.3, 0.6, ExactSolver(), certify=True)
    s._games.clear()  # every game dropped: rebuilt, factorisations and all
    b = run(s, 0.3, 0.6, ExactSolver(), certify=True)
    assert np.array_equal(a.tau_T, b.tau_T) and np.array_equal(a.y, b.y)
    assert np.array_equal(a.gap, b.gap) and np.array_equal(a.kkt, b.kkt)
