"""Fuzzing of the configuration and the command line (issue 13).

The property: any input — whole configuration dictionaries and ``simulate``
argument lists, with numbers from the full float range, strings and wrong
types — ends in exactly one of

* a refusal: one line on stderr (a :class:`~hsc_verify.config.ConfigError`
  naming its key), exit status 2, nothing on stdout;
* a solver failure: one line, exit status 3;
* a run that is certified, or says in one stderr line that it is not (exit 0,
  or 4 with ``--strict``);

never a traceback, never a numpy warning. Runs are shortened to 1 s of the
scenario unless the example sets the duration itself, so that a few hundred
examples fit the default suite; the ``slow`` profile runs twelve times more (2400 each).
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import warnings
from typing import Any

import numpy as np
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from hsc_verify import cli
from hsc_verify.config import SCHEMA, ConfigError, load_config
from hsc_verify.params import MODES
from hsc_verify.sim import Setup, run
from hsc_verify.solvers import make_solver
from hsc_verify.solvers.status import SolverError

KEYS = sorted(SCHEMA)
DEFAULTS = load_config().values
#: Examples per fuzz test: eight times the profile's (25 by default and in CI -> 200).
N_EXAMPLES = 8 * settings().max_examples
FUZZ = settings(max_examples=N_EXAMPLES, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
#: Keys whose near-default values make a run costly (a long horizon, a DDPG load, a fine grid).
_SLOW_KEYS = {"mpc.n_predict", "mpc.n_control", "adapt.policy", "estimation.n_hypotheses"}

_WILD = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.text(max_size=8),
    st.booleans(),
    st.none(),
    st.lists(st.floats(), max_size=3),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
)


@st.composite
def _near_default(draw: st.DrawFn, key: str, decades: float = 6.0) -> Any:
    """A value of the default's type, scaled over +-``decades`` orders of magnitude."""
    d = DEFAULTS[key]
    if isinstance(d, bool):
        return draw(st.booleans())
    if isinstance(d, int):
        return draw(st.integers(min_value=-3, max_value=max(4, 3 * d)))
    if isinstance(d, float):
        base = d if d != 0.0 else 1.0
        f = 10.0 ** draw(st.floats(-decades, decades))
        return base * f * draw(st.sampled_from([1.0, 1.0, 1.0, -1.0]))
    if isinstance(d, tuple):
        f = 10.0 ** draw(st.floats(-3, 3))
        return [d[0] * f, d[1] * f]
    if isinstance(d, str):
        return draw(st.one_of(st.just(d), st.text(max_size=6)))
    return draw(st.one_of(st.none(), st.floats(1e-6, 1e6)))  # None default ('none' keys)


def _value(key: str) -> st.SearchStrategy[Any]:
    # wild values, far and near scalings of the default (the near ones mostly run)
    return st.one_of(_WILD, _near_default(key), _near_default(key, 0.5), _near_default(key, 0.5))


@st.composite
def _config_dict(draw: st.DrawFn) -> dict[str, Any]:
    keys = draw(st.lists(st.sampled_from(KEYS), max_size=4, unique=True))
    return {k: draw(_value(k)) for k in keys}


def _short(d: dict[str, Any]) -> dict[str, Any]:
    """The example, with a 1 s scenario unless it sets the duration or the step itself."""
    if "scenario.duration" in d or "mpc.dt" in d:
        return d
    return {**d, "scenario.duration": 1.0}


def _one_line(text: str) -> bool:
    return text.count("\n") == 1 and text.endswith("\n") and "Traceback" not in text


# ------------------------------------------------------------- configuration dicts
@FUZZ
@given(_config_dict(), st.sampled_from(MODES))
def test_any_configuration_is_refused_in_one_line_or_runs_certified_or_says_so(
        d: dict[str, Any], mode: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # no silent overflow or NaN
        try:
            cfg = load_config(overrides=_short(d))
            setup = Setup.build(cfg, mode)
        except ConfigError as exc:
            msg = str(exc)
            assert "\n" not in msg and msg.startswith(f"{exc.key} = "), msg
            event("refused")
            return
        if _SLOW_KEYS & set(d) and setup.mpc.n_predict * setup.n_steps > 2_000_000:
            event("valid, costly: not run")
            return  # valid but costly: the CLI test below covers the path
        try:
            r = run(setup, 0.2, 0.8, make_solver("exact", cfg))
        except SolverError as exc:
            assert "\n" not in str(exc)
            event("solver failure")
            return
    m = r.metrics
    event(f"run, certified = {m['certified']}")
    assert m["certified"] in (True, False)
    assert np.all(np.isfinite(r.x)), "a finite run with non-finite states"
    if m["certified"] is False:
        assert m["uncertified_updates"] >= 1 and 0 <= m["worst_update"] < len(r.t_update)


# ------------------------------------------------------------------ command line
def _number_text(draw: st.DrawFn) -> str:
    v = draw(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(0, 1)))
    return draw(st.sampled_from([repr(v), f"{v:g}", str(v)]))


@st.composite
def _argv(draw: st.DrawFn) -> list[str]:
    argv = ["simulate", "--json"]
    if draw(st.booleans()):
        argv += ["--mode", draw(st.one_of(st.sampled_from(MODES), st.text(max_size=6)))]
    for flag in ("--w-hr", "--w-ar"):
        if draw(st.booleans()):
            argv += [flag, draw(st.one_of(st.builds(str, st.floats(0, 1)),
                                          st.text(max_size=6), st.just(_number_text(draw))))]
    if draw(st.booleans()):
        argv += ["--solver",
                 draw(st.sampled_from(["exact", "ibr", "cgmres", "clarabel", "daqp", "x"]))]
    if draw(st.booleans()):
        argv += ["--policy", draw(st.sampled_from(["fixed", "rule", "bisection", "nope"]))]
    if draw(st.booleans()):
        argv.append("--strict")
    sets = draw(_config_dict())
    for k, v in _short(sets).items():
        if isinstance(v, float):
            text = repr(v) if math.isfinite(v) else draw(st.sampled_from(["nan", "inf", "-inf"]))
        elif isinstance(v, bool):
            text = "true" if v else "false"
        elif v is None:
            text = "none"
        elif isinstance(v, (list, dict)):
            text = json.dumps(v)
        else:
            text = str(v)
        argv += ["--set", f"{draw(st.sampled_from([k, k, k + 'x']))}={text}"]
    return argv


def _main(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = cli.main(argv)
        except SystemExit as exc:  # argparse: one line, exit 2
            rc = int(exc.code) if isinstance(exc.code, int) else 1
    return rc, out.getvalue(), err.getvalue()


@FUZZ
@given(_argv())
def test_any_simulate_command_line_ends_in_one_line_or_a_run_that_says_if_certified(
        argv: list[str]) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        rc, out, err = _main(argv)
    assert "Traceback" not in err
    event(f"exit {rc}")
    if rc in (2, 3):
        assert _one_line(err) and out == "", (rc, err)
        return
    assert rc in (0, 4), (rc, err)
    obj = json.loads(out)  # exactly one JSON object
    lines = err.splitlines()
    if obj["passed_obstacle"] is False:  # the run ends before the obstacle is passed
        assert lines and lines[0].startswith("hsc-verify: warning: the vehicle does not pass "
                                             "the whole obstacle"), err
        assert obj["collision"] is None and obj["y_at_obstacle"] is None
        lines = lines[1:]
    else:
        assert isinstance(obj["collision"], bool), obj["collision"]
    if obj["certified"] is False:
        assert len(lines) == 1 and lines[0].startswith("hsc-verify: uncertified run: "), err
        assert rc == (4 if "--strict" in argv else 0)
    else:
        assert obj["certified"] is True and rc == 0 and lines == [], (rc, err)


# ------------------------------------------------------------- the issue's inputs
ISSUE_INPUTS = [
    ["simulate", "--set", "plant.K_T=1e300"],
    ["simulate", "--set", "modes.neutral=1e300"],
    ["simulate", "--set", "human.k=1e300"],
    ["simulate", "--set", "plant.v_x=1e-300"],
    ["simulate", "--set", "scenario.duration=1e300"],
    ["simulate", "--set", "mpc.dt=1e-9", "--set", "mpc.sim_dt=1e-9"],
    ["map", "--grid", "100000", "--out", "never.nc"],
    ["benchmark", "--repeat", "0"],
    ["simulate", "--set", "scenario.offset=1e300"],
    ["simulate", "--solver", "cgmres", "--set", "cgmres.fd_step=1e300"],
]


def test_the_issues_inputs_are_refused_in_one_line_with_exit_2() -> None:
    for argv in ISSUE_INPUTS:
        rc, out, err = _main(argv)
        assert rc == 2 and out == "" and _one_line(err), (argv, rc, err)
