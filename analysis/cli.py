"""The ``edmas`` command: ``simulate``, ``run``, ``optimize``, ``reproduce`` and ``list`` (see
``docs/cli.md``).

Bad input of any kind ends with one line ``edmas: error: <field>: <problem>`` on stderr, exit
status 2 and nothing written: every input is validated and the mission loaded before any output
folder exists, and ``simulate`` / ``optimize`` / ``reproduce`` write into a hidden staging folder
beside the destination that is moved into place only once everything succeeded (an output that
cannot be written is an ``--out`` error, and SIGINT, SIGTERM and SIGHUP remove the staging folder
too). Heavy modules (pandas, the simulator, matplotlib) are imported by the commands that need
them, so ``edmas list`` is instant.
"""

from __future__ import annotations

import argparse
import dataclasses
import errno
import functools
import hashlib
import json
import math
import os
import re
import shutil
import signal
import sys
import threading
import uuid
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, NoReturn

from des.errors import SimulationError
from models.spec import MAX_HARMONICS, MAX_HEADINGS, MAX_SEQUENCE_ELLIPSES, TPBVP_STEPS

METRICS = ("J", "J1", "J2", "J3", "J4", "Jf")
"""The objective terms recorded per replication by ``edmas run``."""
MAX_REPLICATIONS = 10**6
"""``edmas run --replications`` at most: the seeds and rows of a batch are held in memory."""
MRCP_METRICS = ("total_reward", "mission_time", "collected", "targets", "replans")
"""What ``edmas run`` records per replication of an MRCP mission (summary.json's names)."""

ENGINES = ("event", "time")
IPA_FORMS = ("exact", "thesis")
SWEEPS = ("adjoint", "forward")  # policies.ipa.SWEEPS, without importing the IPA modules
FAMILIES = ("ellipse", "fourier", "ellipses", "headings")
AIMS = ("centroid", "farthest")
REFINERS = ("none", "2opt", "2opt-oropt")
ACTIVE_SETS = ("lemma", "exact")
TREES = ("hops", "visits")
HEADING_SETS = ("active", "all")
SENSED_MODES = ("replan", "wait")
ACTION_HORIZONS = ("mit", "planning")
"""Copies of the library's choices (policies.optimize, policies.crh), so that building the
parser imports no simulation code; tests/test_cli.py checks that they agree."""


class UsageError(Exception):
    """Bad user input; its str is ``<field>: <problem>`` on one line."""


class Terminated(BaseException):
    """SIGTERM or SIGHUP, raised in the main thread as SIGINT raises KeyboardInterrupt, so that
    the same cleanup runs (their default action kills the process and leaves the staging folder
    behind)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


class StdoutError(Exception):
    """Standard output cannot be written (a closed pipe, a full disk); raised by :func:`_say`."""

    def __init__(self, exc: OSError) -> None:
        super().__init__(exc.strerror or str(exc))
        self.reader_gone = isinstance(exc, BrokenPipeError)


SIGPIPE_STATUS = 128 + int(getattr(signal, "SIGPIPE", 13))  # 13 on every POSIX system
"""The exit status when standard output's reader has gone."""

TERMINATING = tuple(getattr(signal, name) for name in ("SIGTERM", "SIGHUP") if hasattr(signal, name))
"""The signals that raise :class:`Terminated` while a command runs (no SIGHUP on Windows)."""


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors raise :class:`UsageError` instead of printing usage. A
    misspelt flag is named even when a required one is missing too (``--ou DIR`` for ``--out``:
    argparse would only say that ``--out`` is required). Help and version text go through
    :func:`_say`."""

    _given: Sequence[str] = ()

    def parse_known_args(self, args: Sequence[str] | None = None,
                         namespace: argparse.Namespace | None = None) -> Any:
        self._given = list(sys.argv[1:] if args is None else args)
        return super().parse_known_args(args, namespace)

    def error(self, message: str) -> NoReturn:
        if message.startswith("the following arguments are required"):
            flags = [a.partition("=")[0] for a in self._given if a.startswith("--") and a != "--"]
            for flag in flags:
                if flag not in self._option_string_actions:
                    raise UsageError(f"{flag}: unrecognized argument")
        raise UsageError(_rephrase(message))

    def _print_message(self, message: str, file: Any = None) -> None:
        # argparse drops a failed write (--help into a closed pipe: exit 0, the text lost)
        if message and file is sys.stdout:
            _say(message, end="")
        else:
            super()._print_message(message, file)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``edmas`` command line ``argv`` (default ``sys.argv[1:]``); return the exit status:
    0 success, 1 some replications failed (``run``), 2 bad input (or standard output cannot be
    written), 128 + N stopped by signal N (130 SIGINT, 143 SIGTERM, 129 SIGHUP, 141 when standard
    output's reader has gone, as a tool killed by SIGPIPE: ``edmas list | head -1``)."""
    try:
        status = _command(argv)
        _say(end="")  # anything still buffered is flushed here, not at exit
        return status
    except StdoutError as exc:
        if exc.reader_gone:
            return SIGPIPE_STATUS
        print(f"edmas: error: standard output: {exc}", file=sys.stderr)
        return 2


def _command(argv: Sequence[str] | None) -> int:
    """Parse ``argv`` and run its command; bad input, a run that cannot go on and the stop
    signals become one stderr line and their exit status."""
    args = None
    try:
        with _signals_raise():
            args = build_parser().parse_args(argv)
            return args.handler(args)
    except UsageError as exc:
        print(f"edmas: error: {_one_line(str(exc))}", file=sys.stderr)
        return 2
    except SimulationError as exc:  # the mission passed validation but its run cannot go on
        print(f"edmas: error: the run cannot go on: {_one_line(str(exc))} (check the mission's "
              f"speeds and rates)", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, Terminated) as exc:
        return _interrupted(exc, args)
    except SystemExit as exc:  # --help and --version
        return exc.code if isinstance(exc.code, int) else 0
    except Exception as exc:
        stop = _stop_behind(exc)
        if stop is None:
            raise
        return _interrupted(stop, args)


def _stop_behind(exc: BaseException) -> KeyboardInterrupt | Terminated | None:
    """The stop signal whose unwinding ``exc`` was raised in, if any: a library's cleanup can fail
    while a signal's exception passes through it (a file closed under a writer), and the stop,
    not that failure, is what happened."""
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, (KeyboardInterrupt, Terminated)):
            return exc
        seen.add(id(exc))
        exc = exc.__context__
    return None


def _interrupted(exc: KeyboardInterrupt | Terminated, args: argparse.Namespace | None) -> int:
    """The stop signal's one line (with the resume hint for a started ``run``) and 128 + N."""
    signum = exc.signum if isinstance(exc, Terminated) else signal.SIGINT
    started = getattr(args, "command", None) == "run" and _has_rows(Path(args.out) / "runs.csv")
    resume = " (rerun the same `edmas run` to resume)" if started else ""
    print(f"edmas: interrupted by {signal.Signals(signum).name}{resume}", file=sys.stderr)
    return 128 + signum


def _has_rows(runs: Path) -> bool:
    """Whether ``runs`` (a batch's runs.csv) holds a finished row beyond its header."""
    try:
        with runs.open() as fh:
            return fh.readline() != "" and fh.readline().endswith("\n")
    except OSError:
        return False


def _say(text: str = "", end: str = "\n") -> None:
    """Write ``text + end`` on standard output and flush it (``_say(end="")`` only flushes), so
    that a closed pipe, a full disk or a closed descriptor is met here, as :class:`StdoutError`,
    and not in the flush at exit (a traceback). After such an error standard output is the null
    device, whose flush at exit cannot fail."""
    message = text + end
    try:
        if sys.stdout is None:  # started with descriptor 1 closed
            if message:
                raise OSError(errno.EBADF, os.strerror(errno.EBADF))
            return
        sys.stdout.write(message)
        sys.stdout.flush()
    except OSError as exc:
        if sys.stdout is not None:
            null = os.open(os.devnull, os.O_WRONLY)
            os.dup2(null, sys.stdout.fileno())
            os.close(null)
        raise StdoutError(exc) from None


@contextmanager
def _signals_raise() -> Iterator[None]:
    """While the block runs, the :data:`TERMINATING` signals raise :class:`Terminated`; the
    previous handlers are restored after (``main`` may be called from a program or a test).
    Handlers can only be set in the main thread; elsewhere the block runs as it is."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> NoReturn:
        raise Terminated(signum)

    previous = {signum: signal.signal(signum, handler) for signum in TERMINATING}
    try:
        yield
    finally:
        for signum, before in previous.items():
            signal.signal(signum, before if before is not None else signal.SIG_DFL)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``edmas`` and its subcommands."""
    from analysis import edmas_version

    parser = _Parser(prog="edmas", allow_abbrev=False,
                     description="Event-driven simulation of multi-agent missions.")
    parser.add_argument("--version", action="version", version=f"edmas {edmas_version()}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    sim = commands.add_parser("simulate", allow_abbrev=False, help="simulate one mission once",
                              description="Simulate a mission once and write events.csv, "
                              "summary.json, trajectories.png and queues.png into --out.")
    _mission_args(sim)
    sim.add_argument("--seed", type=_nonnegative_int, metavar="N",
                     help="seed (default: the mission's seed, else 0)")
    ipa = sim.add_argument_group("IPA gradient (harvesting and collection missions, event engine)")
    ipa.add_argument("--gradient", action="store_true",
                     help="add dJ/dTheta (IPA, thesis Section 4.3) to summary.json, per agent")
    ipa.add_argument("--ipa", choices=IPA_FORMS,
                     help="exact ds/dTheta (default) or the thesis's form (A.31), rho held fixed")
    ipa.add_argument("--sweep", choices=SWEEPS,
                     help="carry the derivatives backwards (adjoint, the default: the same gradient, "
                     "cheaper) or forwards (X', Z', Y' along the path)")
    _crh_args(sim)
    sim.set_defaults(handler=_simulate)

    run = commands.add_parser("run", allow_abbrev=False, help="seeded replications of a mission",
                              description="Run replications k = 0..N-1 with seed BASE + k and "
                              "write one row per replication to --out/runs.csv (resumable).")
    _mission_args(run)
    run.add_argument("--replications", required=True, metavar="N",
                     type=_bounded(_int, lambda n: 1 <= n <= MAX_REPLICATIONS,
                                   f"an integer in 1..{MAX_REPLICATIONS}"),
                     help=f"number of replications, at most {MAX_REPLICATIONS}")
    run.add_argument("--jobs", type=_positive_int, metavar="K",
                     help="local worker processes; 1 runs serially (default: number of CPUs)")
    run.add_argument("--scheduler", metavar="ADDRESS",
                     help="run the replications on the Dask cluster whose scheduler is at ADDRESS "
                     "(e.g. tcp://10.0.0.5:8786; needs edmas[dask]) instead of local processes")
    run.add_argument("--seed", type=_nonnegative_int, metavar="BASE",
                     help="seed of replication 0 (default: the mission's seed, else 0)")
    _crh_args(run)
    run.set_defaults(handler=_run)

    opt = commands.add_parser("optimize", allow_abbrev=False,
                              help="optimize the agents' trajectories by IPA gradient descent",
                              description="Gradient descent (thesis (4.38)) on the ellipse, "
                              "Fourier or heading parameters of every agent's trajectory; writes "
                              "optimized.toml, history.csv, summary.json and figures into --out.")
    opt.add_argument("mission", type=_mission_file, metavar="MISSION.toml", help="mission file")
    opt.add_argument("--out", type=_out_folder, required=True, metavar="DIR", help="output folder")
    opt.add_argument("--family", choices=FAMILIES, required=True,
                     help="trajectory family: ellipse (4.72), fourier (4.77), ellipses: "
                     "E ellipses per agent in sequence through the base (Section 4.3), or headings: "
                     "the thesis's TPBVP, one heading per agent and time step at full speed (Section "
                     "4.2), started from the path each agent flies in MISSION.toml")
    opt.add_argument("--ellipses", type=_ellipses_count, metavar="E|auto",
                     help="ellipses per agent of --family ellipses (default 1); auto: the search "
                     "of Section 4.3, per agent: E_j + 1 in turn until no agent's is better than E_j")
    opt.add_argument("--aim", choices=AIMS,
                     help="built start curves reach toward the centroid of the agent's targets or "
                     "the farthest of them (default: centroid; farthest for --family ellipses)")
    opt.add_argument("--harmonics", type=_harmonics, metavar="N",
                     help="harmonics of a built Fourier start curve (default 2; --family fourier)")
    opt.add_argument("--steps", type=_steps, metavar="K",
                     help=f"time steps of T, one heading each, of --family headings (default: as many as "
                     f"an agent already flies, else {TPBVP_STEPS}, the thesis's Case I)")
    opt.add_argument("--iterations", type=_positive_int, default=50, metavar="N",
                     help="maximum number of iterations (default 50)")
    opt.add_argument("--step", type=_positive_float, default=0.05, metavar="F",
                     help="first move as a fraction of the space size (default 0.05)")
    opt.add_argument("--tol", type=_nonnegative_float, default=1e-3, metavar="X",
                     help="stop when the best J improved by less than X (relative) over the "
                     "last 10 iterations (default 1e-3; 0: never)")
    opt.add_argument("--reject", action="store_true",
                     help="step control (deterministic inflow): after an iterate that does not lower "
                     "the best J, restart from the best with half the step; an improving one doubles it back")
    opt.add_argument("--ipa", choices=IPA_FORMS, default="exact",
                     help="exact ds/dTheta (default) or the thesis's form (A.31)")
    opt.add_argument("--sweep", choices=SWEEPS, default="adjoint",
                     help="the IPA estimator's direction: adjoint (default) or forward")
    opt.add_argument("--seed", type=_nonnegative_int, metavar="S",
                     help="base seed; iteration l uses S + l with random inflow (default: the "
                     "mission's seed, else 0)")
    opt.set_defaults(handler=_optimize)

    rep = commands.add_parser("reproduce", allow_abbrev=False, help="run registered experiments",
                              description="Run the registered experiments (all by default) and "
                              "write their tables, figures and report.md into --out.")
    rep.add_argument("names", nargs="*", metavar="NAME", help="experiments to run (see edmas list)")
    rep.add_argument("--out", type=_out_folder, default=Path("results"), metavar="DIR",
                     help="output folder (default: results)")
    rep.add_argument("--quick", action="store_true", help="smaller runs, for a fast check")
    rep.add_argument("--scheduler", metavar="ADDRESS",
                     help="send the experiments' replications (table-2.2's missions) to the Dask "
                     "cluster whose scheduler is at ADDRESS (needs edmas[dask])")
    rep.set_defaults(handler=_reproduce)

    lst = commands.add_parser("list", allow_abbrev=False, help="list the registered experiments")
    lst.set_defaults(handler=_list)
    return parser


def _mission_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("mission", type=_mission_file, metavar="MISSION.toml", help="mission file")
    parser.add_argument("--out", type=_out_folder, required=True, metavar="DIR", help="output folder")
    parser.add_argument("--engine", choices=ENGINES, default="event",
                        help="event-driven (default) or time-driven reference engine")
    parser.add_argument("--dt", type=_positive_float, metavar="X",
                        help="time step of --engine time (required there)")


def _crh_args(parser: argparse.ArgumentParser) -> None:
    """The MRCP controller's options (:data:`CRH_OPTIONS`), shared by simulate and run."""
    crh = parser.add_argument_group("MRCP controller (missions of kind mrcp only)")
    crh.add_argument("--policy", metavar="NAME",
                     help="controller by name: crh (default), the new CRH of thesis Section "
                     "2.4, or crh-original, the original CRH of Section 2.3")
    crh.add_argument("--lookahead", type=_positive_int, metavar="K",
                     help="look-ahead steps K of Algorithm 2 (default 1)")
    crh.add_argument("--gamma", type=_unit_float, metavar="G",
                     help="sparsity weight gamma of (2.17), in [0, 1] (default 0)")
    crh.add_argument("--delta", type=_half_float, metavar="D",
                     help="cooperation level Delta of (2.11), in [0, 0.5) (default 0)")
    crh.add_argument("--replan", choices=("event", "time"),
                     help="re-solve at events (default) or every --period time units")
    crh.add_argument("--period", type=_positive_float, metavar="P",
                     help="re-solve period of --replan time (required there)")
    crh.add_argument("--refine", choices=REFINERS,
                     help="reward-to-go tours: greedy (none, default), improved by 2-opt "
                     "(thesis 5.1.1), or by 2-opt and Or-opt alternated (2opt-oropt)")
    crh.add_argument("--active", choices=ACTIVE_SETS,
                     help="active target sets: by Lemma 2.1 (lemma, default, as the thesis) or "
                     "exactly by their definition (2.19)")
    crh.add_argument("--tree", choices=TREES,
                     help="look-ahead levels: hops of H_k (default, Algorithm 2) or visits, each "
                     "running to the next collection")
    crh.add_argument("--headings", choices=HEADING_SETS,
                     help="heading set V_k: the active targets (default, (2.33)) or all open "
                     "targets")
    crh.add_argument("--sensed", choices=SENSED_MODES,
                     help="a newly sensed target triggers a decision (replan, default) or waits "
                     "for the next one due (wait)")
    crh.add_argument("--action-horizon", dest="action_horizon", choices=ACTION_HORIZONS,
                     help="h_k: to the first multiple-immediate-target event (mit, default, "
                     "(2.24)) or H_k itself (planning)")
    crh.add_argument("--policy-arg", dest="policy_arg", action="append", type=_policy_arg,
                     metavar="KEY=VALUE",
                     help="a further keyword argument of the policy's factory (repeatable; "
                     "VALUE is read as a TOML value, else as text), e.g. a plug-in's own option")


# --- commands -----------------------------------------------------------------------------------


CRH_OPTIONS = ("policy", "lookahead", "gamma", "delta", "replan", "period", "refine", "active",
               "tree", "headings", "sensed", "action_horizon")


def _simulate(args: argparse.Namespace) -> int:
    mission = _load_mission(args.mission)
    if mission.kind == "mrcp":
        return _simulate_mrcp(args, mission)
    _no_crh_options(args)
    engine, dt = _engine(args, mission)
    for option in ("ipa", "sweep"):
        if getattr(args, option) is not None and not args.gradient:
            raise UsageError(f"--{option}: only applies with --gradient")
    if args.gradient and engine != "event":
        raise UsageError("--gradient: needs the event engine (IPA follows the event sequence); "
                         "drop --engine time")
    seed = _seed(args.seed, mission)
    _check_out(args.out)
    from analysis.report import write_simulation
    from models.mission import MissionError
    from models.simulate import simulate

    with _staged(args.out) as tmp:
        try:
            if args.gradient:
                from models.simulate import PLOT_SAMPLES
                from policies.ipa import simulate_with_gradient

                form = args.ipa or "exact"
                sweep = args.sweep or "adjoint"
                _forward_sweep_fits(sweep, mission)
                result, estimator = simulate_with_gradient(
                    mission, seed=seed, exact=form == "exact", plot_samples=PLOT_SAMPLES, sweep=sweep)
                result.summary["gradient"] = estimator.by_agent()
                result.summary["ipa"] = form
                result.summary["sweep"] = sweep
            else:
                result = simulate(mission, engine=engine, dt=dt, seed=seed)
        except MissionError as exc:
            raise UsageError(str(exc)) from None
        write_simulation(result, tmp)
    s = result.summary
    _say(f"{args.out}: J={s['J']:.6g} (J1={s['J1']:.6g}, J2={s['J2']:.6g}), "
         f"{len(result.events)} events, {s['wall_time_s']:.3f} s")
    return 0


def _mrcp_controller(args: argparse.Namespace, mission: Any) -> tuple[str, dict[str, Any], Any]:
    """The controller of an MRCP mission's ``simulate`` or ``run``: its name, the options given
    and one instance (built here, so that a bad option is a :class:`UsageError` before any
    run)."""
    if args.engine != "event" or args.dt is not None:
        flag = "--engine" if args.engine != "event" else "--dt"
        raise UsageError(f"{flag}: mrcp missions run on the event engine, with no time step (a "
                         "time-driven controller is --replan time --period P)")
    if args.period is not None:  # how --period goes with --replan is the controller's to check
        _check_period(args.period, mission)
    from policies import make_policy, policy_names

    if args.policy == "":
        raise UsageError("--policy: must not be empty (default: crh)")
    name = args.policy or "crh"
    known = policy_names()  # imports nothing: a broken plug-in fails only when named
    if name not in known:
        raise UsageError(f"--policy: unknown policy {name!r}; known: {', '.join(known)}")
    params = {key: getattr(args, key) for key in CRH_OPTIONS[1:] if getattr(args, key) is not None}
    for key, value in args.policy_arg or ():
        if key in CRH_OPTIONS:
            raise UsageError(f"--policy-arg: {key} has its own flag --{_flag(key)}")
        if key in params:
            raise UsageError(f"--policy-arg: {key} given twice")
        params[key] = value
    try:
        policy = make_policy(name, **params)
    except ValueError as exc:  # "lookahead: does not apply to the original CRH", a broken plug-in
        raise UsageError(_policy_problem(name, exc)) from None
    except TypeError as exc:  # a plug-in's factory that does not take an option
        given = ", ".join(f"--{_flag(key)}" if key in CRH_OPTIONS else f"--policy-arg {key}"
                          for key in params) or "none"
        raise UsageError(f"--policy {name}: {exc} (options given: {given})") from None
    except (Exception, SystemExit) as exc:  # noqa: BLE001 -- a plug-in's factory failing its way
        raise UsageError(f"--policy {name}: its factory failed: {_failure(exc)}") from None
    return name, params, policy


def _settings(policy: Any, params: dict[str, Any]) -> dict[str, Any]:
    """What a resume compares of a controller: its whole parameter set if it keeps one as a
    dataclass in ``params`` (the CRH: ``--lookahead 1`` spelt out is the default controller),
    else the options given (a plug-in's defaults are its own)."""
    settings = getattr(policy, "params", None)
    if dataclasses.is_dataclass(settings) and not isinstance(settings, type):
        return dataclasses.asdict(settings)
    return params


def _policy_problem(name: str, exc: ValueError) -> str:
    """A policy's ``field: problem`` as the flag that set the field: ``--lookahead``, ``--policy-arg
    KEY`` for the others, ``--policy`` for its name; else the policy's own words."""
    field, colon, problem = str(exc).partition(":")
    if colon and field in CRH_OPTIONS:
        return f"--{_flag(field)}:{problem}"
    if colon and field.isidentifier():
        return f"--policy-arg {field}:{problem}"
    return f"--policy {name}: {exc}"


def _failure(exc: BaseException) -> str:
    from analysis.runner import describe_failure

    return describe_failure(exc)


def _no_crh_options(args: argparse.Namespace) -> None:
    """Refuse the MRCP controller's options for a mission of another kind."""
    for option in (*CRH_OPTIONS, "policy_arg"):
        if getattr(args, option) is not None:
            raise UsageError(f"--{_flag(option)}: only applies to missions of kind mrcp")


def _simulate_mrcp(args: argparse.Namespace, mission: Any) -> int:
    """``simulate`` for an MRCP mission: the controller named by ``--policy`` with its options;
    writes events.csv, summary.json and trajectories.png."""
    if args.gradient or args.ipa is not None or args.sweep is not None:
        raise UsageError("--gradient: applies to harvesting and collection missions, not mrcp")
    name, params, policy = _mrcp_controller(args, mission)
    seed = _seed(args.seed, mission)
    _check_out(args.out)
    from analysis.plots_mrcp import plot_mrcp_trajectories
    from analysis.report import write_frame_csv, write_json
    from models.mrcp import run_mrcp

    with _staged(args.out) as tmp:
        try:
            result = run_mrcp(mission, policy, seed=seed)
        except SimulationError:
            raise
        except (Exception, SystemExit) as exc:  # noqa: BLE001 -- a policy failing mid-run
            raise UsageError(f"--policy {name}: the run failed: {_failure(exc)}") from None
        summary = {**result.summary, "policy": name, "params": params}
        write_frame_csv(result.events, tmp / "events.csv")
        write_json(summary, tmp / "summary.json")
        plot_mrcp_trajectories([(result, mission.name or "mission")], tmp / "trajectories.png",
                               columns=1)
    s = result.summary
    stalled = ("" if s["ended_by"] == "mission-end" else
               f"; no mission-end: no event was left at {s['mission_time']:.6g}"
               + (f", agents {', '.join(map(str, s['in_flight']))} still flying" if s["in_flight"] else ""))
    _say(f"{args.out}: total reward {s['total_reward']:.6g}, {s['collected']} of {s['targets']} "
         f"targets, mission time {s['mission_time']:.6g}, {s['replans']} decisions, "
         f"{s['wall_time_s']:.3f} s{stalled}")
    return 0


JOBS_PER_CPU = 4
"""``--jobs`` is at most this many worker processes per CPU (each is a Python process with
numpy, pandas and the mission: about 75 MB)."""


def _run(args: argparse.Namespace) -> int:
    if args.scheduler is not None and args.jobs is not None:
        raise UsageError("--jobs: does not apply with --scheduler (the cluster's workers run the "
                         "replications)")
    cpus = os.cpu_count() or 1
    if args.jobs is not None and args.jobs > JOBS_PER_CPU * cpus:
        raise UsageError(f"--jobs: at most {JOBS_PER_CPU * cpus} on this machine's {cpus} CPUs "
                         f"({JOBS_PER_CPU} a CPU: more workers only add memory; a cluster is "
                         "--scheduler)")
    mission = _load_mission(args.mission)
    config: dict[str, Any] = {
        "mission_sha256": hashlib.sha256(repr(mission).encode()).hexdigest()}
    if mission.kind == "mrcp":
        from analysis.provenance import modules_digest, policy_modules, policy_source_digest
        from policies import policy_factory

        name, params, policy = _mrcp_controller(args, mission)
        metrics = MRCP_METRICS
        config.update(kind="mrcp", policy=name, params=_settings(policy, params),
                      policy_source_sha256=policy_source_digest(policy))
        # the factory itself, not its name: a worker process knows only the built-in and
        # installed policies, not those registered in this one
        modules = policy_modules(policy)
        fn = functools.partial(mrcp_replication_metrics, mission=mission,
                               factory=policy_factory(name), params=params,
                               policy_code=None if modules is None else (modules, modules_digest(modules)))
    else:
        _no_crh_options(args)
        engine, dt = _engine(args, mission)
        metrics = METRICS
        config.update(engine=engine, dt=dt)
        fn = functools.partial(replication_metrics, mission=mission, engine=engine, dt=dt)
    base = _seed(args.seed, mission)
    _check_out(args.out)
    from analysis.runner import RunnerError, load_finished, run_replications

    seeds = [base + k for k in range(args.replications)]
    out_csv = args.out / "runs.csv"
    try:
        load_finished(out_csv, seeds, metrics, config)
    except RunnerError as exc:
        raise UsageError(str(exc)) from None
    with _executor(args.scheduler) as executor:
        try:
            args.out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise _out_error(args.out, exc) from None
        try:
            rows = run_replications(fn, seeds, out_csv, metrics,
                                    jobs=args.jobs or os.cpu_count() or 1, executor=executor,
                                    config=config, progress=None)
        except OSError as exc:  # writing runs.csv; the rows so far are kept for a resume
            if not _about_output(exc, args.out):
                raise
            raise _out_error(args.out, exc) from None
        except RunnerError as exc:  # a worker running other code
            raise UsageError(str(exc)) from None
    failed = int((rows["error"] != "").sum())
    ok = rows.loc[rows["error"] == "", metrics[0]]
    sem = f"{ok.std(ddof=1) / math.sqrt(len(ok)):.3g}" if len(ok) > 1 else "n/a with one"
    mean = f"; {metrics[0]} mean {ok.mean():.6g} (standard error {sem})" if len(ok) else ""
    _say(f"{out_csv}: {len(ok)} of {len(rows)} replications succeeded{mean}")
    if failed:
        print(f"edmas: {failed} of {len(rows)} replications failed; see the error column of "
              f"{out_csv}", file=sys.stderr)
        return 1
    return 0


@contextmanager
def _executor(scheduler: str | None) -> Iterator[Any]:
    """The Dask executor of ``--scheduler`` while the block runs (None without it); a malformed
    address (checked before connecting, see :func:`analysis.runner.check_scheduler_address`)
    or one that does not answer is a :class:`UsageError`."""
    if scheduler is None:
        yield None
        return
    from analysis.runner import RunnerError, dask_executor

    try:
        with dask_executor(scheduler) as executor:
            yield executor
    except RunnerError as exc:
        raise UsageError(f"--scheduler: {exc}") from None


def replication_metrics(seed: int, *, mission: Any, engine: str,
                        dt: float | None) -> dict[str, float]:
    """One replication of ``edmas run``: simulate ``mission`` with ``seed``, return the
    :data:`METRICS`. Module-level so that worker processes can unpickle it. No plot samples are
    kept: they are not needed and never change the dynamics."""
    from models.simulate import simulate

    summary = simulate(mission, engine=engine, dt=dt, seed=seed, plot_samples=0).summary
    return {m: summary[m] for m in METRICS}


def mrcp_replication_metrics(seed: int, *, mission: Any, factory: Callable[..., Any],
                             params: dict[str, Any], policy_code: tuple[tuple[str, ...], str] | None = None
                             ) -> dict[str, float | int]:
    """One replication of ``edmas run`` on an MRCP mission: a fresh controller (policies keep
    state) from ``factory`` with ``params``, run with ``seed``; returns the
    :data:`MRCP_METRICS`. ``policy_code``: the submitter's (module names, digest) of the
    policy's code (:func:`analysis.provenance.policy_modules`); raises
    :class:`analysis.runner.WorkerCodeError` if those modules here give another digest."""
    from analysis.provenance import modules_digest
    from analysis.runner import WorkerCodeError
    from models.mrcp import run_mrcp

    policy = factory(**params)
    if policy_code is not None and modules_digest(policy_code[0]) != policy_code[1]:
        raise WorkerCodeError(f"a worker runs other code of policy {type(policy).__name__} than this "
                              "process (its sources differ: restart the workers after changing it)")
    summary = run_mrcp(mission, policy, seed=seed).summary
    return {m: summary[m] for m in MRCP_METRICS}


def _optimize(args: argparse.Namespace) -> int:
    """``optimize``: start curves of ``--family``, gradient descent, then one final run of the
    best mission (its seed: the base seed, written into optimized.toml so that ``simulate``
    replays it)."""
    import time

    mission = _load_mission(args.mission)
    if mission.kind == "mrcp":
        raise UsageError("kind: optimize applies to harvesting and collection missions, not mrcp")
    if args.harmonics is not None and args.family != "fourier":
        raise UsageError("--harmonics: only applies to --family fourier")
    if args.ellipses is not None and args.family != "ellipses":
        raise UsageError("--ellipses: only applies to --family ellipses")
    if args.steps is not None and args.family != "headings":
        raise UsageError("--steps: only applies to --family headings")
    if args.aim is not None and args.family == "headings":
        raise UsageError("--aim: a headings start follows the agents' own paths, it has no aim")
    seed = _seed(args.seed, mission)
    from models.mission import MissionError
    from policies.optimize import (DEFAULT_AIM, MAX_STEP, is_stochastic, optimize, search_ellipses,
                                   starting_mission)

    if args.step > MAX_STEP:
        raise UsageError(f"--step: at most {MAX_STEP:g} (a first move of {MAX_STEP:g} times the "
                         f"space's size), got {args.step!r}")

    if args.reject and is_stochastic(mission):
        raise UsageError("--reject: applies to deterministic inflow only (with this mission's "
                         "random inflow one sample path's J is noise, so nothing is rejected)")

    search = args.ellipses == "auto"
    count = 1 if search or args.ellipses is None else args.ellipses
    try:
        start = starting_mission(mission, args.family, args.harmonics or 2, ellipses=count, aim=args.aim,
                                 steps=args.steps)
    except MissionError as exc:
        raise UsageError(str(exc)) from None
    except ValueError as exc:  # the steps' legs too short for the mission
        raise UsageError(f"--{exc}") from None
    _forward_sweep_fits(args.sweep, start)
    _check_out(args.out)
    from analysis.plots import plot_convergence, plot_queues, plot_trajectories
    from analysis.report import write_frame_csv, write_json
    from models.mission import dump_toml
    from models.simulate import simulate

    def progress(row: dict) -> None:
        trial = f"ellipses {_counts(row['ellipses'])}, " if "ellipses" in row else ""
        print(f"edmas: {trial}iteration {row['iteration']}/{args.iterations - 1}: J={row['J']:.6g} "
              f"|grad|={row['grad_norm']:.3g} step={row['step']:.3g}", file=sys.stderr)

    started = time.perf_counter()
    with _staged(args.out) as tmp:
        options = dict(iterations=args.iterations, step=args.step, tol=args.tol, seed=seed, reject=args.reject,
                       exact=args.ipa == "exact", sweep=args.sweep, progress=progress)
        tried: list = []
        if search:
            try:
                tried, best_index = search_ellipses(mission, aim=args.aim, **options)
            except MissionError as exc:
                raise UsageError(str(exc)) from None
            count, found = tried[best_index]
        else:
            found = optimize(start, **options)
        best = dataclasses.replace(found.mission, seed=seed)
        (tmp / "optimized.toml").write_text(dump_toml(best), encoding="utf-8")
        write_frame_csv(found.history, tmp / "history.csv")
        result = simulate(best, seed=seed)
        wall = time.perf_counter() - started
        result.summary["optimize"] = {
            "family": args.family, "iterations": len(found.history),
            "best_iteration": found.best_iteration, "stopped": found.stopped,
            "J_start": found.J_start, "J_best": found.J_best, "ipa": args.ipa, "sweep": args.sweep,
            "wall_time_s": wall}
        if args.family == "headings":
            result.summary["optimize"]["steps"] = [len(a.motion.headings) for a in best.agents]
        else:
            result.summary["optimize"]["aim"] = args.aim or DEFAULT_AIM[args.family]
        if args.family == "ellipses":
            result.summary["optimize"]["ellipses"] = list(count) if search else count
            result.summary["optimize"]["search"] = [
                {"ellipses": list(e), "J_best": r.J_best, "iterations": len(r.history)} for e, r in tried]
        write_json(result.summary, tmp / "summary.json")
        plot_trajectories(result, tmp / "trajectories.png")
        plot_queues(result, tmp / "queues.png")
        plot_convergence(found.history, tmp / "convergence.png",
                         f"{mission.name or 'mission'}: {args.family} trajectories")
    s = result.summary
    trials = f"; ellipses {_counts(count)}, the best of {len(tried)} counts tried" if search else ""
    _say(f"{args.out}: J {found.J_start:.6g} -> {s['J']:.6g} (J1={s['J1']:.6g}, J2={s['J2']:.6g}), "
         f"{len(found.history)} iterations (stopped: {found.stopped}), best at "
         f"{found.best_iteration}{trials}, {wall:.1f} s")
    return 0


def _forward_sweep_fits(sweep: str, mission: Any) -> None:
    """Refuse ``--sweep forward`` over more parameters than it can carry (policies.ipa)."""
    if sweep != "forward":
        return
    from policies.ipa import check_forward_sweep
    from policies.trajectories import theta_of

    try:
        check_forward_sweep(theta_of(mission).size)
    except ValueError as exc:
        raise UsageError(f"--{exc}") from None


def _counts(ellipses: Sequence[int]) -> str:
    """An ellipse count vector as the progress lines print it: ``2,1``."""
    return ",".join(map(str, ellipses))


def _reproduce(args: argparse.Namespace) -> int:
    from analysis import experiments

    known = [e.name for e in experiments.experiments()]
    names = list(dict.fromkeys(args.names)) or known
    unknown = [n for n in names if n not in known]
    if unknown:
        raise UsageError(f"{unknown[0] or repr('')}: unknown experiment; known: {', '.join(known)}")
    try:
        for name in names:
            experiments.get(name).check_inputs()
    except experiments.ExperimentError as exc:
        raise UsageError(str(exc)) from None
    _check_out(args.out)
    from analysis.report import write_report
    from analysis.runner import RunnerError, using

    entries = []
    with _executor(args.scheduler) as executor, _staged(args.out) as tmp, using(executor):
        for name in names:
            experiment = experiments.get(name)
            print(f"edmas: {name}: {experiment.title}", file=sys.stderr)
            try:
                output = experiments.run_experiment(experiment, tmp, args.quick)
            except experiments.ExperimentError as exc:
                raise UsageError(str(exc)) from None
            except RunnerError as exc:  # a cluster's worker running other code
                raise UsageError(f"{name}: {exc}") from None
            print(f"edmas: {name}: done in {output.wall_time_s:.1f} s", file=sys.stderr)
            entries.append((experiment, output))
        command = " ".join(["edmas reproduce", *args.names, *(["--quick"] if args.quick else [])])
        write_report(tmp, entries, command)
    _say(str(args.out / "report.md"))
    return 0


def _list(args: argparse.Namespace) -> int:
    from analysis import experiments

    registered = experiments.experiments()
    width = max((len(e.name) for e in registered), default=0)
    for e in registered:
        _say(f"{e.name:<{width}}  {e.title}")
    return 0


# --- validation ---------------------------------------------------------------------------------


def _load_mission(path: Path) -> Any:
    """Load and validate a mission file; any problem (missing or unreadable file, TOML syntax,
    invalid value) becomes a :class:`UsageError` naming the file or field."""
    from models.mission import MissionError, load_mission

    try:
        return load_mission(path)
    except MissionError as exc:
        raise UsageError(str(exc)) from None


def _engine(args: argparse.Namespace, mission: Any) -> tuple[str, float | None]:
    """``--engine`` and ``--dt``, checked together: the time engine needs a step no longer than
    the mission's horizon, at most :data:`des.timestep.MAX_STEPS` of them over it; the event
    engine takes none."""
    from des.timestep import steps

    if args.engine == "time" and args.dt is None:
        raise UsageError("--dt: required with --engine time (a time step > 0)")
    if args.engine == "event" and args.dt is not None:
        raise UsageError("--dt: only applies to --engine time")
    if args.engine == "time":
        try:
            steps(mission.horizon, args.dt)
        except ValueError as exc:  # "dt: ... longer than ..." or "dt: ... more than 1e+07"
            raise UsageError(f"--{exc}") from None
    return args.engine, args.dt


def _check_period(period: float, mission: Any) -> None:
    """Refuse a ``--period`` shorter than the MRCP model's :func:`models.mrcp.shortest_alarm`
    (``set_alarm`` raises any earlier alarm to it, so such a period would re-solve at that pace
    until the mission ends: in effect never), or longer than :func:`models.mrcp.longest_period`
    (the agents' coordinates would overflow)."""
    from models.mrcp import MAX_PERIOD_FLIGHT, MIN_ALARM, longest_period, shortest_alarm

    shortest, longest = shortest_alarm(mission), longest_period(mission)
    if period < shortest:
        raise UsageError(f"--period: {period!r} is shorter than the shortest action horizon "
                         f"{shortest:.3g} (the fastest agent flying {MIN_ALARM:g} of the space)")
    if period > longest:
        raise UsageError(f"--period: {period!r} is longer than {longest:.3g}, the time the fastest "
                         f"agent takes to fly {MAX_PERIOD_FLIGHT:.0e} times the space")


def _seed(given: int | None, mission: Any) -> int:
    if given is not None:
        return given
    return mission.seed if mission.seed is not None else 0


def _check_out(out: Path) -> None:
    """Refuse an output path that cannot become a writable folder, before writing anything.
    The permission check is only a fast early answer (root passes it everywhere, /proc
    included): the writes themselves are checked by :func:`_staged` and ``_run``."""
    try:  # a folder without search permission, a name too long: stat itself fails
        if out.is_symlink() and not out.exists():
            raise UsageError(f"--out: cannot write {out} (a symbolic link to nothing)")
        if out.exists() and not out.is_dir():
            raise UsageError(f"--out: {out} exists and is not a folder")
        ancestor = out
        while not ancestor.exists():
            ancestor = ancestor.parent
    except OSError as exc:
        raise _out_error(out, exc) from None
    if not ancestor.is_dir():
        raise UsageError(f"--out: {ancestor} is not a folder")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise UsageError(f"--out: cannot write {out} ({ancestor} is not writable)")


@contextmanager
def _staged(dest: Path) -> Iterator[Path]:
    """Yield a fresh hidden folder: beside ``dest`` if it is new (renamed to it on success),
    else inside it (on the same file system even if ``dest`` is a mount point, so that moving is
    renaming), whose files then replace the same-named ones of ``dest``, all or none (a folder
    in the way of a file is found before any is moved). On failure it is removed with any
    parent folders created for it, so a failed command leaves nothing behind. An OSError
    creating the folder, writing into it (see :func:`_about_output`) or moving it is the
    ``--out`` UsageError."""
    created = [p for p in (dest.parent, *dest.parent.parents) if not p.exists()]
    tag = uuid.uuid4().hex[:8]
    tmp = dest / f".staging.{tag}.tmp" if dest.is_dir() else dest.parent / f".{dest.name}.{tag}.tmp"
    try:
        dest.parent.mkdir(parents=True, exist_ok=True)
        tmp.mkdir()
    except OSError as exc:
        _remove_empty(created)
        raise _out_error(dest, exc) from None
    try:
        yield tmp
        if tmp.parent == dest:
            items = list(tmp.iterdir())
            blocked = next((dest / i.name for i in items if (dest / i.name).is_dir()), None)
            if blocked is not None:
                raise UsageError(f"--out: cannot write {blocked} (a folder is in its way); "
                                 f"nothing in {dest} was changed")
            for item in items:
                os.replace(item, dest / item.name)
            tmp.rmdir()
        else:
            os.replace(tmp, dest)
    except BaseException as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        _remove_empty(created)
        if isinstance(exc, OSError) and _about_output(exc, tmp, dest):
            raise _out_error(dest, exc) from None
        raise


def _remove_empty(folders: Sequence[Path]) -> None:
    """Remove ``folders`` (deepest first) up to the first that is not empty or not there."""
    for folder in folders:
        try:
            folder.rmdir()
        except OSError:
            break


STORAGE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG})
"""Errors of the device written to (full, over quota, file too large): a failed ``write`` names
no file, and reading the inputs cannot give them, so they are about the outputs."""


def _about_output(exc: OSError, *folders: Path) -> bool:
    """Whether ``exc`` is about writing the outputs into ``folders``: it names a path inside one
    of them, or it is a :data:`STORAGE_ERRNOS` error. Any other OSError (a mission or example
    file, a Dask connection) is not the output's fault and must not be reported as ``--out``."""
    if exc.errno in STORAGE_ERRNOS:
        return True
    roots = [os.path.abspath(folder) for folder in folders]
    named = [os.path.abspath(f) for f in (exc.filename, exc.filename2) if isinstance(f, (str, os.PathLike))]
    return any(os.path.commonpath([root, path]) == root for root in roots for path in named)


def _out_error(out: Path, exc: OSError) -> UsageError:
    """The one-line ``--out`` error of an output that cannot be written."""
    return UsageError(f"--out: cannot write {out} ({exc.strerror or exc})")


# --- argument types and messages ----------------------------------------------------------------


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None


def _finite(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return value


def _bounded(parse: Callable[[str], Any], ok: Callable[[Any], bool], requirement: str) -> Callable[[str], Any]:
    """An argparse type: ``parse`` the text, then refuse values failing ``ok`` with
    "must be <requirement>"."""
    def check(text: str) -> Any:
        value = parse(text)
        if not ok(value):
            raise argparse.ArgumentTypeError(f"must be {requirement}, got {text!r}")
        return value
    return check


_positive_int = _bounded(_int, lambda v: v >= 1, "an integer >= 1")
_nonnegative_int = _bounded(_int, lambda v: v >= 0, "an integer >= 0")
_positive_float = _bounded(_finite, lambda v: v > 0, "a finite number > 0")
_nonnegative_float = _bounded(_finite, lambda v: v >= 0, "a finite number >= 0")
_unit_float = _bounded(_finite, lambda v: 0.0 <= v <= 1.0, "in [0, 1]")
_half_float = _bounded(_finite, lambda v: 0.0 <= v < 0.5, "in [0, 0.5)")
_harmonics = _bounded(_int, lambda v: 1 <= v <= MAX_HARMONICS, f"an integer in 1..{MAX_HARMONICS}")
_steps = _bounded(_int, lambda v: 1 <= v <= MAX_HEADINGS, f"an integer in 1..{MAX_HEADINGS}")


def _mission_file(text: str) -> Path:
    """``MISSION.toml``: a path, not empty (``Path("")`` would be the current folder)."""
    if not text:
        raise argparse.ArgumentTypeError("must not be empty")
    return Path(text)


def _out_folder(text: str) -> Path:
    """``--out``: a folder path, neither empty (it would mean the current folder, unasked) nor
    the filesystem root (it has no parent to stage beside)."""
    if not text:
        raise argparse.ArgumentTypeError("must not be empty")
    path = Path(text)
    try:
        resolved = path.resolve()
    except (RuntimeError, OSError) as exc:  # a symlink loop (RuntimeError before Python 3.13)
        raise argparse.ArgumentTypeError(f"cannot write {text!r} ({exc})") from None
    if resolved.parent == resolved:
        raise argparse.ArgumentTypeError(f"must not be the filesystem root, got {text!r}")
    return path


def _policy_arg(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` of ``--policy-arg``: an identifier, and VALUE as TOML reads it (``5``,
    ``0.5``, ``true``, ``"a"``, ``[1, 2]``), else the text itself; the records are JSON, so a
    TOML date stays text and an inf or nan anywhere in VALUE is refused."""
    import tomllib

    key, equals, value = text.partition("=")
    key = key.strip()
    if not equals or not key.isidentifier():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE with KEY a name, got {text!r}")
    try:
        parsed = tomllib.loads(f"v = {value}")["v"]
        json.dumps(parsed, allow_nan=False)
    except (tomllib.TOMLDecodeError, TypeError):  # not TOML, or a date JSON cannot hold
        return key, value
    except ValueError:  # inf or nan
        raise argparse.ArgumentTypeError(f"{key}: numbers must be finite (the records are JSON), "
                                         f"got {value!r}") from None
    return key, parsed


def _ellipses_count(text: str) -> int | str:
    """``--ellipses``: an integer in 1..MAX_SEQUENCE_ELLIPSES or ``auto``."""
    if text == "auto":
        return text
    if not re.fullmatch(r"[0-9]+", text) or not 1 <= int(text) <= MAX_SEQUENCE_ELLIPSES:
        raise argparse.ArgumentTypeError(f"must be an integer in 1..{MAX_SEQUENCE_ELLIPSES} or auto, "
                                         f"got {text!r}")
    return int(text)


def _rephrase(message: str) -> str:
    """argparse's error messages in the ``<field>: <problem>`` form."""
    if m := re.fullmatch(r"the following arguments are required: (.+)", message):
        return f"{m[1]}: required"
    if m := re.fullmatch(r"unrecognized arguments: (\S+).*", message):
        return f"{m[1]}: unrecognized argument"
    if m := re.fullmatch(r"argument (\S+?)(?:/\S+)?: (.+)", message):
        return f"{m[1]}: {m[2]}"
    return message


def _flag(option: str) -> str:
    """The command-line spelling of a parameter name (``action_horizon``: ``action-horizon``)."""
    return option.replace("_", "-")


def _one_line(text: str) -> str:
    return " ".join(text.split())


if __name__ == "__main__":
    sys.exit(main())
