"""The ``hsc-verify`` command line (interface.md).

Every refusal (bad configuration, bad argument, an output path that cannot be
written) is one line on stderr and exit status 2, before any computation; a
solver failure or an I/O error while writing is one line and exit status 3;
``crosscheck`` exits 1 when a check fails. A run that is not certified (some
update's Nash gap or KKT residual above the stated tolerance) says so in one
line on stderr, and ``simulate --strict`` then exits 4. SIGINT (Ctrl-C, also
when inherited as ignored), SIGTERM and SIGHUP stop a command the same way,
with its clean-up, exit status 130, 143 and 129 (:mod:`hsc_verify.util.signals`).
No error line is longer than :data:`MAX_ERROR_LINE` characters.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

from .config import MAX_GRID, Config, ConfigError, load_config, parse_set
from .params import MODES

__all__ = ["COMMANDS", "MAX_ERROR_LINE", "OUTPUTS", "POLICIES", "main"]

#: The longest error line the command prints, characters (a longer one is cut
#: in the middle, saying how long it was).
MAX_ERROR_LINE = 400

#: Output options checked before any computation: command -> ((attribute,
#: option, kind), ...), kind "dir" (created) or "file" (its directory created;
#: never a device, FIFO, socket or directory).
OUTPUTS: dict[str, tuple[tuple[str, str, str], ...]] = {
    "simulate": (("plot", "--plot", "file"), ("csv", "--csv", "file")),
    "map": (("out", "--out", "file"),),
    "benchmark": (("out", "--out", "file"),),
    **{name: (("out", "--out", "dir"),) for name in (
        "crosscheck", "reproduce", "stability", "passivity", "estimation", "conflicts",
        "friction", "train", "evaluate", "population")},
}

#: The policies of ``simulate --policy`` (:data:`hsc_verify.adapt.policies.POLICY_NAMES`,
#: repeated here so that building the parser imports nothing heavy; a test
#: checks they agree).
POLICIES: tuple[str, ...] = ("fixed", "rule", "ddpg", "bisection", "infer", "clairvoyant",
                             "switch", "robust")

#: The report commands: name -> "module:function" (relative to the package),
#: each called as ``function(cfg, args)`` and imported only when used.
COMMANDS: dict[str, str] = {
    "map": "reports.maps:map_command",
    "reproduce": "reports.reproduce:reproduce_command",
    "stability": "reports.stability:stability_command",
    "passivity": "reports.passivity:passivity_command",
    "evaluate": "reports.evaluate:evaluate_command",
    "estimation": "reports.estimation:estimation_command",
    "conflicts": "reports.conflicts:conflicts_command",
    "friction": "reports.friction:friction_command",
    "population": "reports.population:population_command",
    "explore": "explore.server:explore_command",
}


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit 2
        _error_line(f"{self.prog}: error: {message}")
        raise SystemExit(2)


def _error_line(text: str) -> None:
    """Write one error line on stderr: newlines folded, at most MAX_ERROR_LINE characters."""
    text = " ".join(str(text).split())
    if len(text) > MAX_ERROR_LINE:
        text = (f"{text[:MAX_ERROR_LINE - 120]} … [{len(text)} characters] … "
                f"{text[-60:]}")
    sys.stderr.write(text + "\n")
    sys.stderr.flush()


def _shown(text: str) -> str:
    return text if len(text) <= 60 else f"{text[:40]}… ({len(text)} characters)"


def _parse_number(name: str, text: str, kind: type) -> Any:
    """``kind(text)`` for ASCII text only (Python also reads '٣' or '０.５'; --set does not).

    A refusal is one line: long values are shown cut; an integer of more
    digits than Python converts (4300) is out of every range here.
    """
    what = "a number" if kind is float else "an integer"
    if not text.isascii():
        raise argparse.ArgumentTypeError(f"{name} = {_shown(repr(text))}: must be {what} "
                                         "in ASCII digits")
    if kind is int and len(text.strip()) > 30 and text.strip().lstrip("+-").isdigit():
        raise argparse.ArgumentTypeError(f"{name} = {_shown(text)}: an integer of "
                                         f"{len(text.strip().lstrip('+-'))} digits is out of range")
    try:
        return kind(text)
    except (ValueError, OverflowError):
        raise argparse.ArgumentTypeError(f"{name} = {_shown(repr(text))}: must be {what}") from None


def _number(name: str, kind: type = int, lo: float = -math.inf, hi: float = math.inf,
            rule: str | None = None):
    """The parser of option ``name``: a ``kind`` in [lo, hi], refused as ``rule`` outside
    (default: "must be >= lo", or "must lie in [lo, hi]" with both ends)."""
    if rule is None:
        rule = f"must be >= {lo:g}" if hi == math.inf else f"must lie in [{lo:g}, {hi:g}]"

    def parse(text: str) -> Any:
        v = _parse_number(name, text, kind)
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{name} = {_shown(text)}: {rule}")
        return v

    return parse


def _seed(name: str):
    return _number(name, int, 0, 2**32 - 1, "must lie in [0, 2^32)")


def _solver_choices(command: str) -> tuple[str, ...]:
    """The ``--solver`` choices of ``command`` from the solver registry (``simulate``:
    every offered solver, ``friction``: the nonlinear game's)."""
    from .params import Prediction
    from .solvers.registry import solver_names

    return solver_names() if command == "simulate" else solver_names(Prediction.NONLINEAR)


def _command(sub: Any, name: str, help: str, out_dir: bool = False) -> argparse.ArgumentParser:
    """The sub-command ``name`` with the common options (and ``--out DIR``, required)."""
    p = sub.add_parser(name, help=help)
    p.add_argument("--config", metavar="FILE",
                   help="TOML file (or preset name, e.g. paper_literal) loaded over the defaults")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="override one key, e.g. --set plant.v_x=15 (repeatable)")
    p.add_argument("--quiet", action="store_true", help="no progress output on stderr")
    if out_dir:
        p.add_argument("--out", required=True, metavar="DIR")
    return p


def _parallel(p: argparse.ArgumentParser, backend: str | None = None, jobs: int | None = None,
              scheduler: bool = True, aliases: tuple[str, ...] = ()) -> None:
    """The options of a command that runs in parallel: backend, Dask scheduler, workers."""
    p.add_argument("--backend", choices=("loky", "dask", "sequential"), default=backend)
    if scheduler:
        p.add_argument("--scheduler", metavar="ADDRESS", help="Dask scheduler for --backend dask")
    p.add_argument("--jobs", *aliases, dest="jobs", type=_number("--jobs"), default=jobs,
                   help="workers (-1: all cores)")


def _simulate_args(sub: Any) -> None:
    s = _command(sub, "simulate", "one closed-loop run")
    s.add_argument("--mode", choices=MODES, default="neutral")
    s.add_argument("--w-hr", type=_number("--w-hr", float, 0.0, 1.0), default=None,
                   help="human weight on the right path (w_HL = 1 - w_HR); default from config")
    s.add_argument("--w-ar", type=_number("--w-ar", float, 0.0, 1.0), default=None,
                   help="automation (initial) weight on the right path; default from config")
    s.add_argument("--solver", choices=_solver_choices("simulate"), default="exact")
    s.add_argument("--plant", choices=("linear", "nonlinear"), default="linear")
    s.add_argument("--policy", choices=POLICIES, default=None,
                   help="intent-adaptation policy (default: adapt.policy); clairvoyant is the "
                   "reference that reads w_HR (not deployable)")
    s.add_argument("--checkpoint", metavar="DIR",
                   help="DDPG checkpoint for --policy ddpg (default: models/ddpg_default)")
    s.add_argument("--seed", type=_seed("--seed"), default=None,
                   help="sensor-noise seed (overrides sensors.seed; with estimation.enabled)")
    s.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    s.add_argument("--series", action="store_true",
                   help="with --json: add the run's time histories at every plant step "
                   "(\"series\": t, X, y, tau_T, theta_H, theta_A, r_L, r_R; per update "
                   "t_update, w_AR, J_H, J_A, nash_gap, kkt)")
    s.add_argument("--csv", metavar="FILE",
                   help="write the run's per-step time histories as CSV (units in the header)")
    s.add_argument("--plot", metavar="FILE", help="write a PNG of the run")
    s.add_argument("--strict", action="store_true",
                   help="exit 4 when the run is not certified (a Nash gap or KKT residual "
                   "above the stated tolerance at some update)")


def _crosscheck_args(sub: Any) -> None:
    c = _command(sub, "crosscheck", "model and solver cross-check report", out_dir=True)
    c.add_argument("--fast", action="store_true",
                   help="fewer closed-loop runs (for smoke tests)")


def _map_args(sub: Any) -> None:
    mp = _command(sub, "map", "convention map (NetCDF data set + figures)")
    mp.add_argument("--mode", default="all", choices=(*MODES, "all"))
    mp.add_argument("--grid", type=_number("--grid", lo=2, hi=MAX_GRID), default=None,
                    help=f"points per weight axis (map.grid, 2..{MAX_GRID})")
    mp.add_argument("--out", required=True, metavar="FILE.nc")
    _parallel(mp, backend="loky", jobs=-1)
    mp.add_argument("--no-mirror", action="store_true",
                    help="run every grid point instead of using the mirror symmetry y -> -y")
    mp.add_argument("--values", action="store_true",
                    help="also draw the paper-style surfaces of V = -J (<stem>_V.png)")


def _reproduce_args(sub: Any) -> None:
    rp = _command(sub, "reproduce", "the paper's figures and tables with a claims report",
                  out_dir=True)
    rp.add_argument("--grid", type=_number("--grid", lo=2, hi=MAX_GRID), default=None,
                    help=f"map grid (map.grid, 2..{MAX_GRID})")


def _analysis_args(sub: Any) -> None:
    _command(sub, "stability", "closed-loop spectral radius with Lyapunov certificates",
             out_dir=True)
    _command(sub, "passivity", "KYP passivity of the column ports", out_dir=True)


def _estimation_args(sub: Any) -> None:
    es = _command(sub, "estimation", "state observer and intent filter: gains, "
                  "NEES/NIS Monte Carlo, calibration", out_dir=True)
    es.add_argument("--seeds", type=_number("--seeds", lo=1), default=None,
                    help="Monte Carlo seeds per mode (default 50)")
    es.add_argument("--calibration-runs", type=_number("--calibration-runs", lo=1),
                    default=None, help="infer-policy runs per mode (default 30)")
    _parallel(es, scheduler=False)


def _conflicts_args(sub: Any) -> None:
    cf = _command(sub, "conflicts", "conflict study: perception, timing and road "
                  "disturbances x modes x policies (NetCDF, figures, report)", out_dir=True)
    cf.add_argument("--forms", metavar="LIST", help="comma-separated conflict forms "
                    "(default: all nine of conflicts.md)")
    cf.add_argument("--severities", metavar="LIST",
                    help="comma-separated severity indices 0..3 (0: no conflict; default all)")
    cf.add_argument("--modes", metavar="LIST", help="comma-separated modes (default all)")
    cf.add_argument("--policies", metavar="LIST",
                    help="comma-separated policies (default fixed,rule,ddpg,infer)")
    cf.add_argument("--checkpoint", metavar="DIR",
                    help="DDPG checkpoint (default: models/ddpg_default)")
    _parallel(cf, aliases=("--n-jobs",))


def _friction_args(sub: Any) -> None:
    fr = _command(sub, "friction", "friction study: mu x speed x mode, linear vs "
                  "nonlinear prediction on the nonlinear plant (NetCDF, figures, report)",
                  out_dir=True)
    fr.add_argument("--mus", metavar="LIST", help="comma-separated plant.mu values "
                    "(default 1,0.6,0.4,0.3,0.2,0.15,0.1)")
    fr.add_argument("--speeds", metavar="LIST", help="comma-separated plant.v_x values, m/s "
                    "(default 20,30)")
    fr.add_argument("--modes", metavar="LIST", help="comma-separated modes (default all)")
    fr.add_argument("--predictions", metavar="LIST",
                    help="comma-separated prediction models (default linear,nonlinear)")
    fr.add_argument("--solver", choices=_solver_choices("friction"), default=None,
                    help="solver of the nonlinear game (default cgmres)")
    fr.add_argument("--gap-every", dest="gap_every", type=_number("--gap-every", lo=1),
                    default=None, help="certify the nonlinear game's Nash gap every n-th "
                    "update (default 10)")
    _parallel(fr)


def _population_args(sub: Any) -> None:
    po = _command(sub, "population", "population study: every policy and the hindsight "
                  "switch on N drivers of a split (NetCDF, figures, report)", out_dir=True)
    po.add_argument("--population", metavar="NAME",
                    help="models/populations/NAME.toml or a TOML path (default: default)")
    po.add_argument("--split", choices=("train", "validation", "test"), default=None,
                    help="the drivers' split (default test)")
    po.add_argument("--n", type=_number("--n", lo=1, hi=100_000), default=None,
                    help="drivers (default 30)")
    po.add_argument("--policies", metavar="LIST", help="comma-separated policies "
                    "(default fixed,rule,bisection,infer,robust,ddpg,clairvoyant); an item "
                    "may set keys for its policy alone: robust@adapt.robust_fallback=hold"
                    "[;KEY=VALUE...]")
    po.add_argument("--checkpoint", metavar="DIR",
                    help="DDPG checkpoint (default: models/ddpg_default)")
    _parallel(po)


def _train_args(sub: Any) -> None:
    tr = _command(sub, "train", "DDPG training of the intent-adaptation policy "
                  "(resumes when DIR holds a training)")
    tr.add_argument("--out", required=True, metavar="DIR",
                    help="checkpoint directory (created; resumed if it holds train_state/)")
    tr.add_argument("--episodes", type=_number("--episodes", lo=1), default=None,
                    help="total training episodes (default: adapt.episodes)")
    tr.add_argument("--seed", type=_seed("--seed"), default=None,
                    help="training seed (default: adapt.seed)")
    tr.add_argument("--population", metavar="NAME", default=None,
                    help="train over this population of drivers (models/populations/NAME.toml "
                         "or a TOML path): episodes from its train split, validation on its "
                         "validation split against the hindsight switch; the keys of "
                         "hsc_verify.adapt.train.POPULATION_PRESET not given with --set take "
                         "the preset's values")


def _evaluate_args(sub: Any) -> None:
    ev = _command(sub, "evaluate", "the Figs 9/10 evaluation of a DDPG checkpoint")
    ev.add_argument("--checkpoint", metavar="DIR", default=None,
                    help="checkpoint directory (default: models/ddpg_default)")
    ev.add_argument("--out", required=True, metavar="DIR")
    ev.add_argument("--seeds", type=_seed("--seeds"), default=None,
                    help="sensor-noise seeds per case of the noise-on set (default 16; 0: none)")
    ev.add_argument("--modes", metavar="LIST", help="standard set: comma-separated modes")
    ev.add_argument("--humans", metavar="LIST", help="standard set: comma-separated w_HR")
    ev.add_argument("--no-paper", action="store_true", help="skip the paper's Figs 9/10 part")
    _parallel(ev)


def _explore_args(sub: Any) -> None:
    ex = _command(sub, "explore", "a local web page to click through convention maps "
                  "and runs (GET /api/simulate returns the JSON of simulate --json)")
    ex.add_argument("--host", default="127.0.0.1",
                    help="address to listen on (default loopback; another one is served "
                    "with a warning)")
    ex.add_argument("--port", type=_number("--port", lo=0, hi=65535), default=8765,
                    help="TCP port (0: pick a free one; the URL is printed)")
    ex.add_argument("--no-browser", action="store_true", help="do not open a browser")
    ex.add_argument("--jobs", type=_number("--jobs"), default=-1,
                    help="worker processes (-1: all cores; 0: in the server's process)")


def _benchmark_args(sub: Any) -> None:
    b = _command(sub, "benchmark", "timings per update and per run (JSON)")
    b.add_argument("--repeat", type=_number("--repeat", lo=1, hi=1000), default=7,
                   help="runs per timing (median), 1..1000")
    b.add_argument("--out", metavar="FILE", help="also write the JSON here")
    b.add_argument("--no-compile", action="store_true",
                   help="leave out the compiled nonlinear C/GMRES (nlgame.compiled; its "
                        "first run on a machine compiles for about 90 s, then cached)")


def build_parser() -> argparse.ArgumentParser:
    """The parser: one builder per sub-command, in the order ``--help`` lists them."""
    ap = _Parser(prog="hsc-verify", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for add in (_simulate_args, _crosscheck_args, _map_args, _reproduce_args, _analysis_args,
                _estimation_args, _conflicts_args, _friction_args, _population_args, _train_args,
                _evaluate_args, _explore_args, _benchmark_args):
        add(sub)
    return ap


def _load(args: argparse.Namespace) -> Config:
    return load_config(args.config, args.sets)


def _simulate(args: argparse.Namespace, cfg: Config) -> int:
    from .api import simulate_json
    from .sim import Setup
    from .solvers import Status, paper_accept

    setup = Setup.build(cfg, args.mode)
    progress = None if (args.quiet or args.json or not sys.stderr.isatty()) else _bar()
    out, r = simulate_json(cfg, args.mode, args.w_hr, args.w_ar, args.solver, args.plant,
                           args.policy, args.checkpoint, args.seed, setup=setup,
                           progress=progress)
    if args.plot:
        from .reports.plots import plot_run

        plot_run(setup, r, args.plot, title=f"{args.mode}, w_HR={out['w_hr']:g}, "
                 f"w_AR={out['w_ar']:g}, {args.solver}, {args.plant} plant")
    if out.get("passed_obstacle") is False:  # honest metrics: unknown, not "no collision"
        sc = setup.scenario
        half = 0.5 * (sc.obstacle_length + sc.ego_length)
        _error_line(f"hsc-verify: warning: the vehicle does not pass the whole obstacle in this "
                    f"run (X from {r.X[0]:.4g} to {r.X[-1]:.4g} m; obstacle alongside for X in "
                    f"[{sc.obstacle_x - half:.4g}, {sc.obstacle_x + half:.4g}] m): "
                    f"y_at_obstacle is null and collision is "
                    f"{'true (seen)' if out.get('collision') else 'null (unknown)'}")
    uncertified = out.get("certified") is False
    if uncertified:  # certified or say so: one line naming the worst update
        tol = out["certify_tolerance"]
        sys.stderr.write(
            f"hsc-verify: uncertified run: {out['uncertified_updates']} of {len(r.t_update)} "
            f"updates exceed the tolerance (Nash gap <= {tol['nash_gap_rtol']:g} max(1, |J|), "
            f"KKT residual <= {tol['kkt_atol']:g} rad); worst update {out['worst_update']} "
            f"(t = {out['worst_update_t']:.2f} s): Nash gap {out['worst_nash_gap']:.3g}, "
            f"KKT residual {out['worst_kkt_residual']:.3g}\n")
    if args.series or args.csv:
        from .sim.series import run_series, series_csv

        series = run_series(setup, r)
        if args.series:
            out["series"] = series
        if args.csv:
            from .util.atomic import atomic_write_text

            atomic_write_text(args.csv, series_csv(series))
    if args.json:
        sys.stdout.write(json.dumps(out) + "\n")
    else:
        for k, v in out.items():
            print(f"{k:>18}: {v}")
        if Status.MAX_ITER in paper_accept(args.solver, cfg):
            print(f"{'note':>18}: {args.solver} ran the paper's procedure, "
                  f"{cfg['ibr.max_iter']} sweeps per update; updates that stop at that "
                  "limit before ibr.tol are accepted (see max_nash_gap)")
    return 4 if (uncertified and args.strict) else 0


def _train(args: argparse.Namespace, cfg: Config) -> int:
    from .adapt.train import train
    from .reports.plots import plot_learning_curve

    population = None
    if args.population is not None:
        from .adapt.train import POPULATION_PRESET
        from .scenario.population import Population

        population = Population.load(args.population)
        given = {parse_set(item)[0] for item in (args.sets or [])}
        cfg = cfg.with_values({k: v for k, v in POPULATION_PRESET.items() if k not in given})
    r = train(cfg, args.out, episodes=args.episodes, seed=args.seed, quiet=args.quiet,
              plot=plot_learning_curve, population=population)
    ev = r.final_eval or {}
    what = f"resumed at episode {r.resumed_from}, " if r.resumed_from else ""
    print(f"trained {r.episodes_done} episodes ({what}{r.session_s:.1f} s this session, "
          f"{r.elapsed_s:.1f} s of training in all) into {args.out}; validation: mean return "
          f"{ev.get('mean_return', float('nan')):.4f}, {ev.get('collisions', '?')} collisions"
          + (f", ∫|τ_T| / {'hindsight switch' if population else 'clairvoyant'}'s: geometric"
             f" mean {ev['geomean_ratio']:.4f}, max {ev['max_ratio']:.4f}"
             if "geomean_ratio" in ev else "")
          + (f", {ev['avoidable_collisions']} avoidable" if "avoidable_collisions" in ev
             else ""))
    return 0


def _bar():
    from tqdm import tqdm

    state: dict[str, Any] = {}

    def progress(i: int, n: int) -> None:
        if "bar" not in state:
            state["bar"] = tqdm(total=n, unit="update", file=sys.stderr, leave=False)
        state["bar"].update(i - state["bar"].n)
        if i >= n:
            state["bar"].close()

    return progress


def _check_outputs(args: argparse.Namespace, made: list[Path]) -> None:
    """Every output path of the command, checked (and its directory made) before any work.

    ``made`` receives the directories this call created (the outermost of each
    path), so that a command refused later, before any output, can remove them.
    """
    import os

    from .util.outpaths import check_output_dir, check_output_file

    for attr, option, kind in OUTPUTS.get(args.command, ()):
        path = getattr(args, attr, None)
        if path is None:
            continue
        directory = Path(path) if kind == "dir" else Path(path).parent
        outermost = None
        for part in (directory, *directory.parents):
            if os.path.lexists(part):  # (Path.exists raises on a name too long)
                break
            outermost = part
        (check_output_dir if kind == "dir" else check_output_file)(path, option)
        if outermost is not None:
            made.append(outermost)


def _remove_empty(made: Sequence[Path]) -> None:
    """Remove the directories :func:`_check_outputs` made, if nothing was written in them."""
    for top in made:
        for d in sorted((p for p in (top, *top.rglob("*")) if p.is_dir()),
                        key=lambda p: len(p.parts), reverse=True):
            try:
                d.rmdir()
            except OSError:  # not empty (or gone): leave it
                pass


def _safe_streams() -> None:
    """Never fail on a character the terminal's encoding lacks (``PYTHONIOENCODING=ascii``,
    a C locale): readable ASCII stand-ins (:mod:`hsc_verify.util.plaintext`)."""
    from .util.plaintext import make_safe

    for stream in (sys.stdout, sys.stderr):
        try:
            make_safe(stream)
        except (ValueError, OSError):  # pragma: no cover - a closed or odd stream
            pass


def _writable_matplotlib_dirs() -> None:
    """Give matplotlib a private temporary directory (``MPLCONFIGDIR``) when its config
    or cache directory cannot be written (a read-only home or ``XDG_CACHE_HOME``), so
    that it does not warn in two lines on stderr; the directory is removed at exit."""
    import os

    if os.environ.get("MPLCONFIGDIR"):
        return
    home = Path.home()
    for var, default in (("XDG_CONFIG_HOME", home / ".config"), ("XDG_CACHE_HOME",
                                                                  home / ".cache")):
        target = Path(os.environ.get(var) or default) / "matplotlib"
        existing = target
        while not os.path.lexists(existing) and existing.parent != existing:
            existing = existing.parent
        if not (existing.is_dir() and os.access(existing, os.W_OK | os.X_OK)):
            break
    else:
        return
    import atexit
    import shutil
    import tempfile

    tmp = tempfile.mkdtemp(prefix="hsc-verify-matplotlib-")
    os.environ["MPLCONFIGDIR"] = tmp
    atexit.register(shutil.rmtree, tmp, ignore_errors=True)


#: The warning filter given to child processes (:func:`_quiet_resource_tracker`).
_TRACKER_FILTER = "ignore:resource_tracker:UserWarning"


def _quiet_resource_tracker() -> None:
    """Keep loky's resource tracker (a child process sharing stderr) from writing
    ``resource_tracker: ...: FileNotFoundError`` warnings after the command's last line.

    When a sweep is stopped (Ctrl-C, SIGTERM) joblib may exit before it has told
    the tracker that a memmapping folder it registered (and never created, our
    tasks' arguments are small) is gone; the tracker then warns that it cannot
    delete it (joblib/joblib#1091). The filter reaches the tracker through the
    environment it inherits; a filter the user set in ``PYTHONWARNINGS`` is kept.
    """
    import os

    current = os.environ.get("PYTHONWARNINGS", "")
    if _TRACKER_FILTER not in current.split(","):
        os.environ["PYTHONWARNINGS"] = ",".join(f for f in (current, _TRACKER_FILTER) if f)


def _stop_in_chain(exc: BaseException) -> KeyboardInterrupt | None:
    """The Ctrl-C or SIGTERM that ``exc`` was raised while handling, if any (a library's
    clean-up that fails when a stop interrupts it, e.g. a pool's shutdown)."""
    seen: set[int] = set()
    e: BaseException | None = exc
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return e
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return None


def console_main() -> int:
    """The console script: :func:`main`, then a stop signal during the interpreter's
    shut-down ends the process at once with the command's exit status.

    The command's work and its clean-up are done when :func:`main` returns; what
    is left (atexit handlers, joining library threads such as a process pool's
    manager) must neither turn a late SIGTERM into a traceback nor hang a
    process that can then only be killed with SIGKILL.
    """
    import os
    import signal

    status = 1
    try:
        status = main()
        return status
    finally:
        def _exit_now(signum: int, frame: object) -> None:
            for stream in (sys.stdout, sys.stderr):
                try:
                    stream.flush()
                except (OSError, ValueError):
                    pass
            os._exit(status)

        for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            if signal.getsignal(signum) is not signal.SIG_IGN or signum == signal.SIGINT:
                signal.signal(signum, _exit_now)


def main(argv: Sequence[str] | None = None) -> int:
    """The command line (module docstring); returns the exit status."""
    from .util.outpaths import OutputPathError, describe_os_error
    from .util.signals import exit_status, handle_stop_signals

    _safe_streams()
    _quiet_resource_tracker()
    _writable_matplotlib_dirs()
    handle_stop_signals()  # before parsing: a stop during the imports is clean too
    try:
        args = build_parser().parse_args(argv)
    except KeyboardInterrupt as exc:
        return exit_status(exc)
    from .util.blas import set_blas_threads

    # every product here is small (40 x 40): BLAS threads only add synchronisation
    set_blas_threads(1)
    made: list[Path] = []
    try:
        cfg = _load(args)
        _check_outputs(args, made)
        return _dispatch(args, cfg)
    except (ConfigError, OutputPathError) as exc:
        _remove_empty(made)  # refused: leave no trace of the run
        _error_line(f"hsc-verify: error: {exc}")
        return 2
    except KeyboardInterrupt as exc:
        _error_line("hsc-verify: interrupted" if exit_status(exc) == 130 else
                    f"hsc-verify: stopped by {exc}")
        return exit_status(exc)
    except OSError as exc:  # writing an output failed at run time: full disk, I/O error
        _error_line(f"hsc-verify: error: {describe_os_error(exc)}")
        return 3
    except MemoryError:
        _error_line("hsc-verify: error: out of memory")
        return 3
    except Exception as exc:  # solver failures and the like: one line, no traceback
        from .solvers.status import SolverError

        stop = _stop_in_chain(exc)
        if stop is not None:  # a clean-up that failed because a stop interrupted it
            _error_line("hsc-verify: interrupted" if exit_status(stop) == 130 else
                        f"hsc-verify: stopped by {stop}")
            return exit_status(stop)
        if isinstance(exc, SolverError):
            _error_line(f"hsc-verify: error: {exc}")
            return 3
        raise


def _dispatch(args: argparse.Namespace, cfg: Config) -> int:
    if args.command == "simulate":
        return _simulate(args, cfg)
    if args.command == "train":
        return _train(args, cfg)
    if args.command == "crosscheck":
        from .reports.crosscheck import run_crosscheck

        return run_crosscheck(cfg, args.out, fast=args.fast, quiet=args.quiet)
    if args.command == "benchmark":
        from .reports.benchmark import run_benchmark

        return run_benchmark(cfg, repeat=args.repeat, out=args.out,
                             compiled=not args.no_compile)
    # the rest: the report module's command, imported on demand
    module, func = COMMANDS[args.command].split(":")
    command = getattr(importlib.import_module(f".{module}", __package__), func)
    return command(cfg, args)


if __name__ == "__main__":
    sys.exit(console_main())
