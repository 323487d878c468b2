"""Tests of :mod:`hsc_verify.sim.replay`: a recorded intent played back.

Oracles: drivers.md's statement that replaying the theta_H trace of a game
run, with the automation making the same moves, reproduces that run's plant
trajectory to rounding; linear interpolation checked between samples by
hand; every malformed file refused in one line naming the file and the row.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hsc_verify.config import ConfigError, load_config
from hsc_verify.sim import Setup, SteppedRun, run
from hsc_verify.sim.replay import ReplayDriver, ReplayTrace
from hsc_verify.solvers import ExactSolver


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def test_replaying_a_game_run_reproduces_its_trajectory(tmp_path: Path) -> None:
    s = Setup.build(load_config(), "neutral")
    ref = run(s, 0.3, 0.7, ExactSolver(), certify=False)
    spu = s.mpc.steps_per_update
    theta = ref.intents[::spu, 0]  # the human's intent over each update
    t = np.arange(theta.size) * s.mpc.dt
    lines = ["t,theta_H", *(f"{float(a)!r},{float(b)!r}" for a, b in zip(t, theta, strict=True))]
    f = _write(tmp_path / "trace.csv", "\n".join(lines) + "\n")
    sr = SteppedRun(s, ExactSolver(), weighted=s.weighted,
                    driver=ReplayDriver.from_file(f, s.mpc.dt, theta.size))
    sr.reset(0.3, 0.7)
    sr.advance(sr.n_steps)
    rep = sr.result()
    np.testing.assert_allclose(rep.x, ref.x, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(rep.intents[:, 0], ref.intents[:, 0])


def test_interpolates_linearly_between_samples(tmp_path: Path) -> None:
    tr = ReplayTrace.read(_write(tmp_path / "a.csv", "t,theta_H\n0,0\n1,0.5\n2,-0.5\n"))
    np.testing.assert_allclose(tr.at(np.array([0.0, 0.5, 1.25, 2.0])),
                               [0.0, 0.25, 0.25, -0.5])


def test_columns_are_found_by_name(tmp_path: Path) -> None:
    tr = ReplayTrace.read(_write(tmp_path / "b.csv", "theta_H, t\n0.1,0\n0.2,1\n"))
    np.testing.assert_allclose(tr.theta_H, [0.1, 0.2])


@pytest.mark.parametrize("text, match", [
    ("", "is empty"),
    ("time,theta\n0,0\n1,0\n", "row 1: the header"),
    ("t,theta_H\n0,0\n0,1\n", "row 3: t = 0 s is not after"),
    ("t,theta_H\n0,0\n1,nan\n", "row 3: a non-finite value"),
    ("t,theta_H\n0,0\n1,abc\n", "row 3: '1,abc' is not two numbers"),
    ("t,theta_H\n0,0\n", "at least two rows"),
])
def test_malformed_files_are_refused_in_one_line(tmp_path: Path, text: str, match: str) -> None:
    f = _write(tmp_path / "bad.csv", text)
    with pytest.raises(ConfigError, match=match) as exc:
        ReplayTrace.read(f)
    assert str(f) in str(exc.value) and "\n" not in str(exc.value)


def test_missing_file_and_a_trace_shorter_than_the_run(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no such file"):
        ReplayTrace.read(tmp_path / "none.csv")
    f = _write(tmp_path / "short.csv", "t,theta_H\n0,0\n1,0\n")
    with pytest.raises(ConfigError, match="shorter than the run"):
        ReplayDriver.from_file(f, 0.02, 450)


def test_mirror_symmetry(tmp_path: Path) -> None:
    """drivers.md: mirroring (y -> -y, w -> 1 - w, the recording's theta_H -> -theta_H)
    mirrors the run."""
    s = Setup.build(load_config(), "neutral")
    t = np.arange(451) * s.mpc.dt
    theta = 0.3 * np.sin(t)
    runs = []
    for sign, w_hr, w_ar in ((1.0, 0.2, 0.7), (-1.0, 0.8, 0.3)):
        f = _write(tmp_path / f"m{sign:+.0f}.csv", "t,theta_H\n" + "\n".join(
            f"{a!r},{sign * b!r}" for a, b in zip(t.tolist(), theta.tolist(), strict=True)))
        sr = SteppedRun(s, ExactSolver(), weighted=s.weighted,
                        driver=ReplayDriver.from_file(f, s.mpc.dt, 450))
        sr.reset(w_hr, w_ar)
        sr.advance(sr.n_steps)
        runs.append(sr.result())
    np.testing.assert_allclose(runs[1].y, -runs[0].y, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(runs[1].tau_T, -runs[0].tau_T, rtol=1e-9, atol=1e-10)
