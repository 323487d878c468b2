"""The public API of :mod:`hsc_verify` (``__all__``) and :func:`hsc_verify.simulate`.

Oracles: the engine itself (``simulate`` by names equals ``run`` with the
objects it names, bit for bit); the doctest of the package docstring.
"""

from __future__ import annotations

import doctest

import numpy as np
import pytest

import hsc_verify as hv
from hsc_verify.adapt.policies import RulePolicy
from hsc_verify.solvers import ACCEPT_ITERATION_LIMIT
from hsc_verify.solvers.ibr import IBRSolver

#: Names issue 9 promises to keep stable.
PROMISED = ("load_config", "Setup", "run", "simulate", "make_policy", "make_solver",
            "compute_map", "closed_loop", "lyapunov_certificate", "passivity_verdict",
            "StabilityVerdict", "PassivityVerdict")


def test_every_exported_name_resolves() -> None:
    assert set(PROMISED) <= set(hv.__all__)
    assert len(set(hv.__all__)) == len(hv.__all__)
    for name in hv.__all__:
        assert getattr(hv, name) is not None, name
    assert set(hv.__all__) <= set(dir(hv))


def test_unknown_attribute_is_an_attribute_error() -> None:
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = hv.nope  # type: ignore[attr-defined]


def test_package_docstring_example_runs() -> None:
    res = doctest.testmod(hv, verbose=False)
    assert res.attempted >= 3 and res.failed == 0


def test_simulate_by_names_equals_the_engine_run(cfg) -> None:
    r = hv.simulate(cfg, "neutral", 0.2, 0.8, solver="ibr", policy="rule")
    setup = hv.Setup.build(cfg, "neutral")
    ref = hv.run(setup, 0.2, 0.8, IBRSolver.from_config(cfg), "linear", True, RulePolicy(),
                 accept=ACCEPT_ITERATION_LIMIT)
    np.testing.assert_array_equal(r.x, ref.x)
    np.testing.assert_array_equal(r.w_AR, ref.w_AR)
    assert r.metrics == ref.metrics


def test_simulate_fixed_policy_is_no_policy(cfg) -> None:
    a = hv.simulate(cfg, "assistive", 0.3, 0.6, policy="fixed")
    b = hv.simulate(cfg, "assistive", 0.3, 0.6)
    np.testing.assert_array_equal(a.x, b.x)


def test_bad_names_are_refused_in_one_line(cfg) -> None:
    with pytest.raises(hv.ConfigError, match="must be one of"):
        hv.make_policy("telepathy", cfg)
    with pytest.raises((ValueError, hv.ConfigError)) as e:
        hv.make_solver("magic", cfg)
    assert "\n" not in str(e.value)
