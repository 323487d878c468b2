"""Tests of :mod:`hsc_verify.maps.conventions`: the interaction classes of the paper's §3.1.

Oracles: the definitions of conventions.md written out again here with the
weights w_L = 1 - w_R spelled out (both alternatives of each condition), the
stated precedence (undecided human, then uncooperative, undecided,
cooperative), the y -> -y mirror invariance of every condition, and the three
marked points of the paper's Figs 5-7.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hsc_verify.config import load_config
from hsc_verify.maps.conventions import (
    BOUNDARY_TOL,
    CLASSES,
    class_code,
    interaction_class,
    interaction_classes,
    thresholds,
)
from hsc_verify.testing import conventions, interaction_thresholds, weight_axes

DEFAULT = {"eps_undecided": 0.1, "eps_comp": 0.1, "eps_coop": 0.1}


def _conditions(w_HR: float, w_AR: float, eps_undecided: float, eps_comp: float,
                eps_coop: float) -> dict[str, bool]:
    """conventions.md, condition by condition (with the module's boundary slack)."""
    w_HL, w_AL = 1.0 - w_HR, 1.0 - w_AR
    t = BOUNDARY_TOL
    return {
        "undecided human": abs(w_HR - w_HL) <= eps_undecided + t,
        "uncooperative": abs(w_HR - w_AL) <= eps_comp + t or abs(w_HL - w_AR) <= eps_comp + t,
        "undecided": abs(w_AR - w_AL) <= eps_undecided + t,
        "cooperative": abs(w_HR - w_AR) <= eps_coop + t or abs(w_HL - w_AL) <= eps_coop + t,
    }


@pytest.mark.parametrize(("w_AR", "expected"), [(0.0, "uncooperative"), (0.5, "undecided"),
                                                 (1.0, "cooperative")])
def test_marked_points_of_figs_5_to_7(w_AR: float, expected: str) -> None:
    assert interaction_class(1.0, w_AR, **DEFAULT) == expected


def test_default_thresholds_come_from_the_config() -> None:
    cfg = load_config(sets=["map.eps_comp=0.2"])
    assert thresholds(cfg) == {"eps_undecided": 0.1, "eps_comp": 0.2, "eps_coop": 0.1}


@given(conventions(), interaction_thresholds())
def test_class_is_first_satisfied_condition_in_stated_order(w: tuple[float, float],
                                                            eps: dict) -> None:
    got = interaction_class(*w, **eps)
    assert got in CLASSES
    cond = _conditions(*w, **eps)
    order = ["undecided human", "uncooperative", "undecided", "cooperative"]
    first = next((c for c in order if cond[c]), "unclassified")
    assert got == first


@given(conventions(), interaction_thresholds())
def test_class_is_invariant_under_the_mirror(w: tuple[float, float], eps: dict) -> None:
    a, b = w
    assert interaction_class(a, b, **eps) == interaction_class(1.0 - a, 1.0 - b, **eps)


@given(conventions(), interaction_thresholds(0.3), st.floats(0.0, 0.3))
def test_wider_thresholds_never_unclassify(w: tuple[float, float], eps: dict,
                                           more: float) -> None:
    """Raising eps_comp or eps_coop keeps a classified point classified."""
    before = interaction_class(*w, **eps)
    wider = dict(eps, eps_comp=eps["eps_comp"] + more, eps_coop=eps["eps_coop"] + more)
    after = interaction_class(*w, **wider)
    if before != "unclassified":
        assert after != "unclassified"


@given(st.floats(0.0, 1.0), st.floats(0.0, 1.0), st.floats(0.0, 0.4))
def test_undecided_human_is_its_own_class(w_AR: float, d: float, eps: float) -> None:
    w_HR = 0.5 + d * eps / 2  # |w_HR - w_HL| = d * eps <= eps
    assert interaction_class(w_HR, w_AR, eps, 0.1, 0.1) == "undecided human"


def test_zero_thresholds_classify_exact_matches_only() -> None:
    z = {"eps_undecided": 0.0, "eps_comp": 0.0, "eps_coop": 0.0}
    assert interaction_class(0.8, 0.2, **z) == "uncooperative"
    assert interaction_class(0.8, 0.5, **z) == "undecided"
    assert interaction_class(0.8, 0.8, **z) == "cooperative"
    assert interaction_class(0.8, 0.7, **z) == "unclassified"
    assert interaction_class(0.5, 0.3, **z) == "undecided human"


def test_threshold_boundaries_count_as_inside() -> None:
    # |w_HR - w_AL| = 0.1 exactly in decimal, 0.09999999999999998 or 0.10000000000000009 in binary
    assert interaction_class(1.0, 0.1, **DEFAULT) == "uncooperative"
    assert interaction_class(0.9, 0.2, **DEFAULT) == "uncooperative"
    assert interaction_class(1.0, 0.9, **DEFAULT) == "cooperative"
    assert interaction_class(0.7, 0.45, **DEFAULT) == "undecided"
    assert interaction_class(0.55, 0.3, **DEFAULT) == "undecided human"


def test_precedence_on_overlaps() -> None:
    wide = {"eps_undecided": 0.1, "eps_comp": 0.3, "eps_coop": 0.3}
    # w_HR = 0.7, w_AR = 0.5: uncooperative (|0.7 - 0.5| = 0.2), undecided and cooperative all hold
    assert all(_conditions(0.7, 0.5, **wide)[c] for c in ("uncooperative", "undecided",
                                                          "cooperative"))
    assert interaction_class(0.7, 0.5, **wide) == "uncooperative"
    # undecided and cooperative hold, uncooperative does not
    assert interaction_class(0.9, 0.55, eps_undecided=0.1, eps_comp=0.1,
                             eps_coop=0.4) == "undecided"


@given(weight_axes(1, 5), weight_axes(1, 5), interaction_thresholds())
def test_grid_codes_match_the_scalar_function(a: np.ndarray, b: np.ndarray, eps: dict) -> None:
    codes = interaction_classes(a, b, **eps)
    assert codes.shape == (a.size, b.size) and codes.dtype == np.int8
    for i, x in enumerate(a):
        for j, y in enumerate(b):
            assert CLASSES[codes[i, j]] == interaction_class(x, y, **eps)
            assert class_code(interaction_class(x, y, **eps)) == codes[i, j]


@pytest.mark.parametrize("bad", [(-0.1, 0.5, 0.1, 0.1, 0.1), (0.5, 1.1, 0.1, 0.1, 0.1),
                                 (0.5, 0.5, -0.1, 0.1, 0.1), (0.5, 0.5, 0.1, float("nan"), 0.1),
                                 (float("inf"), 0.5, 0.1, 0.1, 0.1)])
def test_invalid_inputs_are_refused(bad: tuple[float, ...]) -> None:
    with pytest.raises(ValueError, match="must be finite"):
        interaction_class(*bad)
