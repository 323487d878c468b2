"""Tests of :mod:`hsc_verify.cli`: ``hsc-verify simulate`` and its exit statuses.

Oracles: interface.md (the keys and types of the JSON, nothing else on stdout,
one-line errors, exit statuses 2 and 3) and the shared reference cases run
through the real console script. Configuration refusals through the command
line are in ``test_config.py``.
"""

from __future__ import annotations

import contextlib
import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from hsc_verify import api
from hsc_verify import cli as cli_module
from hsc_verify.solvers.base import AbstractQPSolver
from hsc_verify.solvers.status import NashResult, Status
from tests import reference
from tests.processes import spawned

#: interface.md, "The JSON of simulate --json".
REQUIRED_KEYS = (
    "mode", "w_hr", "w_ar", "solver", "plant", "y_at_obstacle", "min_clearance",
    "collision", "max_abs_tau_t", "rms_tau_t", "mean_J_H", "mean_J_A", "mean_J_coop",
    "mean_J_comp", "max_kkt_residual", "max_nash_gap",
)
NUMBER_KEYS = tuple(k for k in REQUIRED_KEYS
                    if k not in ("mode", "solver", "plant", "collision"))

CASES = reference.cases()
#: Two reference cases through the real console script: a collision and a clear pass.
CLI_CASES = [c for c in CASES if reference.parse_args(c) in
             (("neutral", 1.0, 0.0), ("active_safety", 0.2, 0.8))]


def check_json_object(text: str) -> dict:
    """stdout is exactly one JSON object with the interface's keys and types."""
    assert text.endswith("\n") and text.count("\n") == 1, repr(text[:200])
    obj = json.loads(text)
    assert isinstance(obj, dict)
    missing = [k for k in REQUIRED_KEYS if k not in obj]
    assert not missing, missing
    assert isinstance(obj["collision"], bool)
    for k in NUMBER_KEYS:
        v = obj[k]
        assert isinstance(v, int | float) and not isinstance(v, bool), (k, v)
        assert np.isfinite(v), (k, v)
    for k in ("mode", "solver", "plant"):
        assert isinstance(obj[k], str)
    return obj


@pytest.mark.skipif(not CLI_CASES, reason=reference.SKIP_REASON)
def test_simulate_json_through_console_script(cli: Path) -> None:
    with contextlib.ExitStack() as stack:
        procs = [(stack.enter_context(spawned([cli, "simulate", *c["args"], "--json"],
                                              stdout=subprocess.PIPE, stderr=subprocess.PIPE)),
                  c) for c in CLI_CASES]
        results = [(p.communicate(timeout=300), p.returncode, case) for p, case in procs]
    for (out, err), returncode, case in results:
        assert returncode == 0, err
        assert "Traceback" not in err
        obj = check_json_object(out)
        mode, w_hr, w_ar = reference.parse_args(case)
        assert (obj["mode"], obj["w_hr"], obj["w_ar"]) == (mode, w_hr, w_ar)
        assert (obj["solver"], obj["plant"]) == ("exact", "linear")
        bad = reference.mismatches(obj, case["expected"], reference.tolerance())
        assert not bad, "; ".join(bad)
        assert obj["max_nash_gap"] <= 1e-6 * max(1.0, abs(obj["mean_J_H"]),
                                                  abs(obj["mean_J_A"]))


def _main(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    try:
        status = cli_module.main(argv)
    except SystemExit as exc:
        status = exc.code if isinstance(exc.code, int) else 1
    out, err = capsys.readouterr()
    return status, out, err


@pytest.mark.skipif(not CASES, reason=reference.SKIP_REASON)
@pytest.mark.parametrize("case", CASES[-3:], ids=[reference.case_id(c) for c in CASES[-3:]])
def test_simulate_json_in_process_matches_reference(case: dict,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    status, out, err = _main(["simulate", *case["args"], "--json"], capsys)
    assert status == 0, err
    obj = check_json_object(out)
    bad = reference.mismatches(obj, case["expected"], reference.tolerance())
    assert not bad, "; ".join(bad)


def test_simulate_defaults_from_config(capsys: pytest.CaptureFixture[str]) -> None:
    """Without --w-hr/--w-ar the weights come from the configuration (human 0.2/0.8,
    automation w_R = 0.8); --set changes them."""
    status, out, _ = _main(["simulate", "--mode", "neutral", "--json"], capsys)
    assert status == 0
    obj = check_json_object(out)
    assert obj["w_hr"] == 0.2 and obj["w_ar"] == 0.8
    status, out, _ = _main(["simulate", "--mode", "neutral", "--json", "--set",
                            "automation.w_R=0.3", "--set", "human.w_R=0.6"], capsys)
    assert status == 0
    obj2 = check_json_object(out)
    assert obj2["w_hr"] == 0.6 and obj2["w_ar"] == 0.3
    assert obj2["mean_J_H"] != obj["mean_J_H"]


def test_simulate_clarabel_solver_and_set_override(capsys: pytest.CaptureFixture[str]) -> None:
    args = ["simulate", "--mode", "assistive", "--w-hr", "1", "--w-ar", "0", "--json"]
    s1, out1, _ = _main([*args, "--solver", "clarabel"], capsys)
    s2, out2, _ = _main(args, capsys)
    assert s1 == s2 == 0
    a, b = check_json_object(out1), check_json_object(out2)
    assert a["solver"] == "clarabel"
    assert a["mean_J_H"] == pytest.approx(b["mean_J_H"], rel=1e-6)
    s3, out3, _ = _main([*args, "--set", "plant.v_x=15"], capsys)
    assert s3 == 0
    assert check_json_object(out3)["y_at_obstacle"] != b["y_at_obstacle"]


def test_simulate_human_readable_output(capsys: pytest.CaptureFixture[str]) -> None:
    status, out, err = _main(["simulate", "--mode", "neutral", "--w-hr", "1", "--w-ar", "1",
                              "--quiet"], capsys)
    assert status == 0, err
    lines = out.strip().splitlines()
    keys = {ln.split(":", 1)[0].strip() for ln in lines}
    assert set(REQUIRED_KEYS) <= keys
    with pytest.raises(json.JSONDecodeError):
        json.loads(out)


class _FailAt3(AbstractQPSolver):
    name = "fake"
    exact = True
    warm_start = True

    def __init__(self) -> None:
        self.j = 0

    def reset(self) -> None:
        self.j = 0

    def solve_rhs(self, wg, b) -> NashResult:
        self.j += 1
        if self.j == 4:
            return NashResult(np.full(2 * wg.game.n_control, np.nan), Status.SOLVED)
        return NashResult(np.zeros(2 * wg.game.n_control), Status.SOLVED)


def test_solver_failure_is_one_line_and_exit_3(monkeypatch: pytest.MonkeyPatch,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    """interface: a solver failure is one line on stderr and exit status 3."""
    # _simulate builds its solver with hsc_verify.api's make_solver
    monkeypatch.setattr(api, "make_solver", lambda name, cfg: _FailAt3())
    status, out, err = _main(["simulate", "--mode", "neutral", "--json"], capsys)
    assert status == 3
    assert out == ""
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "at update 3" in err and "fake" in err and "non-finite" in err


def test_help_exits_zero(capsys: pytest.CaptureFixture[str]) -> None:
    status, out, _ = _main(["simulate", "--help"], capsys)
    assert status == 0
    for opt in ("--mode", "--w-hr", "--w-ar", "--solver", "--plant", "--policy", "--json",
                "--config", "--set"):
        assert opt in out


# ------------------------------------------------------------ estimation and policies
EST = ["--set", "estimation.enabled=true"]
FIG10 = ["simulate", "--mode", "assistive", "--w-hr", "0.2", "--w-ar", "0.8", "--json"]


def test_simulate_with_estimation_is_seeded(capsys: pytest.CaptureFixture[str]) -> None:
    """estimation.md: the sensors are seeded; --seed overrides sensors.seed."""
    runs = {}
    for seed in ("3", "3", "4"):
        status, out, err = _main([*FIG10, *EST, "--seed", seed], capsys)
        assert status == 0, err
        runs.setdefault(seed, []).append(check_json_object(out))
    a, b = runs["3"]
    c = runs["4"][0]
    assert a == b and a["estimation"] is True and a["sensor_seed"] == 3
    assert a["automation_game"] == "true" and a["sensor_noise"] is True
    assert a["mean_nees"] != c["mean_nees"]
    for k in ("mean_nees", "mean_nis_state", "max_abs_y_error"):
        assert np.isfinite(a[k]) and a[k] > 0
    _, out, _ = _main([*FIG10, *EST, "--set", "sensors.seed=3"], capsys)
    assert check_json_object(out) == a


def test_simulate_estimation_disabled_ignores_the_seed(capsys: pytest.CaptureFixture[str]
                                                      ) -> None:
    _, plain, _ = _main(FIG10, capsys)
    _, seeded, _ = _main([*FIG10, "--seed", "9"], capsys)
    assert plain == seeded and "mean_nees" not in json.loads(plain)


@pytest.mark.parametrize("policy", ["bisection", "clairvoyant", "infer"])
def test_simulate_new_policies(policy: str, capsys: pytest.CaptureFixture[str]) -> None:
    status, out, err = _main([*FIG10, "--policy", policy, *EST,
                              "--set", "estimation.automation_game=belief"], capsys)
    assert status == 0, err
    obj = check_json_object(out)
    assert obj["policy"] == policy and obj["automation_game"] == "belief"
    if policy == "clairvoyant":
        assert obj["policy_label"] == "clairvoyant reference (reads w_HR; not deployable)"
        assert obj["final_w_AR"] == 0.2
    else:
        assert "policy_label" not in obj
    # in the belief game every deployable policy runs with the intent filter
    assert ("w_hr_estimate" in obj) == (policy != "clairvoyant")


def test_simulate_refuses_a_bad_seed(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as e:
        cli_module.main([*FIG10, "--seed", "-1"])
    assert e.value.code == 2
    assert "--seed" in capsys.readouterr().err


#: A console script whose command returns 7 and whose interpreter shut-down then hangs
#: (a non-daemon thread that never ends: as a library's pool thread can).
_HUNG_SHUTDOWN = """
import sys, threading
from hsc_verify import cli
cli.main = lambda argv=None: 7
threading.Thread(target=threading.Event().wait).start()
print("returned", flush=True)
sys.exit(cli.console_main())
"""


@pytest.mark.parametrize("signame", ["SIGTERM", "SIGINT"])
def test_a_stop_during_a_hung_shutdown_ends_the_process_with_the_commands_status(
        signame: str) -> None:
    """After the command returned, a stop signal ends the process at once with its status,
    no traceback (the stop signals were once ignored there: only SIGKILL ended it)."""
    import signal
    import sys
    import time

    with spawned([sys.executable, "-c", _HUNG_SHUTDOWN], stdout=subprocess.PIPE,
                 stderr=subprocess.PIPE) as proc:
        assert proc.stdout.readline().strip() == "returned"
        time.sleep(0.5)  # in the shut-down, waiting for the thread
        assert proc.poll() is None
        proc.send_signal(getattr(signal, signame))
        _, err = proc.communicate(timeout=20)
    assert proc.returncode == 7, err
    assert "Traceback" not in err and "Exception ignored" not in err, err
