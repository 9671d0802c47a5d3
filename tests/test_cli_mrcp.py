"""``edmas simulate`` and ``edmas run`` on MRCP missions (the CRH options) and ``edmas list``."""

from __future__ import annotations

import json
import math
from dataclasses import asdict
from pathlib import Path

import pandas as pd
import pytest

from analysis.cli import main
from models.mission import load_mission
from models.mrcp import run_mrcp
from policies.crh import Crh, CrhParams

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "mrcp-random.toml"


def test_simulate_mrcp_writes_the_summary(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", str(EXAMPLE), "--out", str(out), "--lookahead", "2",
                 "--gamma", "0.3", "--delta", "0.1"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    for key in ("total_reward", "mission_time", "collected", "tours", "replans"):
        assert key in summary
    assert summary["collected"] == sum(len(t) for t in summary["tours"])
    assert summary["params"] == {"lookahead": 2, "gamma": 0.3, "delta": 0.1}
    assert (out / "events.csv").is_file() and (out / "trajectories.png").is_file()


def test_exact_active_sets_from_the_command_line(tmp_path, capsys):
    out = tmp_path / "exact"
    assert main(["simulate", str(EXAMPLE), "--out", str(out), "--active", "exact"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["params"] == {"active": "exact"}
    assert summary["complete"] and summary["collected"] == summary["targets"]
    assert main(["simulate", str(EXAMPLE), "--out", str(tmp_path / "o"), "--policy", "crh-original",
                 "--active", "exact"]) == 2
    assert "--active: does not apply to the original CRH" in capsys.readouterr().err


def test_visit_tree_from_the_command_line(tmp_path, capsys):
    out = tmp_path / "visits"
    assert main(["simulate", str(EXAMPLE), "--out", str(out), "--tree", "visits",
                 "--headings", "all"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["params"] == {"tree": "visits", "headings": "all"}
    assert summary["complete"] and summary["collected"] == summary["targets"]
    assert main(["simulate", str(EXAMPLE), "--out", str(tmp_path / "o"), "--policy", "crh-original",
                 "--tree", "visits"]) == 2
    assert "--tree: does not apply to the original CRH" in capsys.readouterr().err


@pytest.mark.parametrize("policy", ["crh", "crh-original"])
def test_sensed_wait_from_the_command_line(tmp_path, policy):
    out = tmp_path / "wait"
    assert main(["simulate", str(EXAMPLE), "--out", str(out), "--policy", policy,
                 "--sensed", "wait"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["params"] == {"sensed": "wait"} and summary["complete"]


def test_action_horizon_planning_from_the_command_line(tmp_path, capsys):
    counts = {}
    for horizon in ("mit", "planning"):
        out = tmp_path / horizon
        assert main(["simulate", str(EXAMPLE), "--out", str(out), "--action-horizon", horizon]) == 0
        summary = json.loads((out / "summary.json").read_text())
        assert summary["params"] == {"action_horizon": horizon} and summary["complete"]
        counts[horizon] = summary["event_counts"].get("multiple-immediate-target", 0)
    assert counts["mit"] > 0 and counts["planning"] == 0
    assert main(["simulate", str(EXAMPLE), "--out", str(tmp_path / "o"), "--policy", "crh-original",
                 "--action-horizon", "planning"]) == 2
    assert "--action-horizon: does not apply to the original CRH" in capsys.readouterr().err


def test_time_driven_crh_from_the_command_line(tmp_path):
    out = tmp_path / "t"
    assert main(["simulate", str(EXAMPLE), "--out", str(out), "--replan", "time",
                 "--period", "2"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["event_counts"]["multiple-immediate-target"] == 0


def test_a_period_so_long_that_the_agents_overflow_is_refused(tmp_path, capsys):
    """A --period of 1e300: held on its heading that long, an agent's coordinates overflowed
    and the run spun on NaN event times for ever. The CLI and the controller refuse it; a
    period just under the bound runs."""
    from models.mission import load_mission
    from models.mrcp import MAX_PERIOD_FLIGHT, run_mrcp

    mission = load_mission(EXAMPLE)
    (x0, x1), (y0, y1) = mission.space
    longest = MAX_PERIOD_FLIGHT * max(x1 - x0, y1 - y0) / max(a.speed for a in mission.agents)
    assert main(["simulate", str(EXAMPLE), "--out", str(tmp_path / "never"), "--replan", "time",
                 "--period", "1e300"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("edmas: error: --period: 1e+300 is longer than")
    assert f"{longest:.3g}" in err and list(tmp_path.iterdir()) == []
    with pytest.raises(ValueError, match=r"^period: at most"):
        run_mrcp(mission, Crh(replan="time", period=longest * 1.01))
    run = run_mrcp(mission, Crh(replan="time", period=longest * 0.99))
    assert math.isfinite(run.summary["mission_time"]) and run.summary["collected"] == run.summary["targets"]


def test_a_period_under_the_shortest_alarm_is_refused(tmp_path, capsys):
    """A --period below the shortest alarm the model sets (the fastest agent flying MIN_ALARM of
    the space) used to re-solve at that pace for ever; it is refused, naming the minimum."""
    from models.mission import load_mission
    from models.mrcp import MIN_ALARM

    mission = load_mission(EXAMPLE)
    (x0, x1), (y0, y1) = mission.space
    shortest = MIN_ALARM * max(x1 - x0, y1 - y0) / max(a.speed for a in mission.agents)  # by hand
    for period in ("1e-300", repr(shortest * 0.99)):
        assert main(["simulate", str(EXAMPLE), "--out", str(tmp_path / "never"), "--replan", "time",
                     "--period", period]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith(f"edmas: error: --period: {period} is shorter")
        assert f"{shortest:.3g}" in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("args, message", [
    (["--replan", "time"], "--period: required"),
    (["--period", "2"], "--period: only applies"),
    (["--policy", "crh-nonexistent"], "--policy: unknown policy 'crh-nonexistent'"),
    (["--gamma", "2"], "--gamma: must be in [0, 1]"),
    (["--delta", "0.5"], "--delta: must be in [0, 0.5)"),
    (["--lookahead", "0"], "--lookahead: must be an integer >= 1"),
    (["--tree", "leaves"], "--tree: invalid choice: 'leaves'"),
    (["--sensed", "later"], "--sensed: invalid choice: 'later'"),
    (["--engine", "time", "--dt", "1"], "--engine: mrcp missions run on the event engine"),
    (["--dt", "1"], "--dt: mrcp missions run on the event engine"),
])
@pytest.mark.parametrize("command", [["simulate"], ["run", "--replications", "2"]])
def test_bad_crh_options_exit_2_and_write_nothing(tmp_path, capsys, command, args, message):
    out = tmp_path / "never"
    assert main([*command, str(EXAMPLE), "--out", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not out.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("command", [["simulate"], ["run", "--replications", "2"]])
def test_crh_options_are_refused_for_harvesting(tmp_path, capsys, command):
    case = EXAMPLE.parent / "case-i.toml"
    assert main([*command, str(case), "--out", str(tmp_path / "x"), "--lookahead", "2"]) == 2
    assert "--lookahead: only applies to missions of kind mrcp" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_run_replicates_an_mrcp_mission_with_its_controller(tmp_path, capsys):
    """Each row is the run of a fresh controller with seed BASE + k (the random arrivals
    differ), the controller is recorded with the rows, and a resume with other options is
    refused."""
    out = tmp_path / "runs"
    args = ["run", str(EXAMPLE), "--out", str(out), "--replications", "3", "--jobs", "1",
            "--seed", "10", "--lookahead", "2"]
    assert main(args) == 0
    rows = pd.read_csv(out / "runs.csv")
    mission = load_mission(EXAMPLE)
    for seed, row in zip((10, 11, 12), rows.itertuples()):
        summary = run_mrcp(mission, Crh(lookahead=2), seed=seed).summary
        assert row.seed == seed and row.total_reward == summary["total_reward"]
        assert (row.collected, row.targets, row.replans) == (
            summary["collected"], summary["targets"], summary["replans"])
    assert rows["targets"].nunique() > 1  # the arrivals come from the seed
    config = json.loads((out / "runs.json").read_text())
    assert (config["policy"], config["params"]) == ("crh", asdict(CrhParams(lookahead=2)))
    assert "total_reward mean" in capsys.readouterr().out
    assert main(args[:-1] + ["3"]) == 2
    assert "another configuration" in capsys.readouterr().err
    before = (out / "runs.csv").read_text()
    assert main([*args, "--gamma", "0", "--policy", "crh"]) == 0  # defaults spelt out: the same
    assert (out / "runs.csv").read_text() == before


def test_table_2_1_is_registered(capsys):
    assert main(["list"]) == 0
    assert "table-2.1" in capsys.readouterr().out


def test_policy_args_reach_the_factory_as_toml_values(tmp_path, monkeypatch, capsys):
    """--policy-arg passes a plug-in's own options (a number, a list, a string, plain text) to
    its factory and into summary.json; a CRH option keeps its own flag, and --period reaches a
    plug-in without --replan time (how the two go together is the CRH's rule)."""
    import policies

    given = {}

    def factory(**params):
        given.update(params)
        return Crh(lookahead=params.get("lookahead", 1))

    monkeypatch.setitem(policies.POLICIES, "kwargs-probe", factory)
    out = tmp_path / "probe"
    assert main(["simulate", str(EXAMPLE), "--out", str(out), "--policy", "kwargs-probe",
                 "--lookahead", "2", "--period", "4", "--policy-arg", "every=5", "--policy-arg", "w=[1, 2.5]",
                 "--policy-arg", 'tag="a b"', "--policy-arg", "mode=fast"]) == 0
    expected = {"lookahead": 2, "period": 4.0, "every": 5, "w": [1, 2.5], "tag": "a b", "mode": "fast"}
    assert given == expected
    assert json.loads((out / "summary.json").read_text())["params"] == expected
    for arg, message in (("lookahead=3", "--policy-arg: lookahead has its own flag --lookahead"),
                         ("every", "--policy-arg: expected KEY=VALUE")):
        assert main(["simulate", str(EXAMPLE), "--out", str(tmp_path / "x"), "--policy",
                     "kwargs-probe", "--policy-arg", arg]) == 2
        assert message in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("args, message", [
    (["--gamma", "0.5", "--policy-arg", "neighbours=x"],
     "--policy-arg neighbours: must be an integer >= 1, got 'x'"),
    (["--policy-arg", "b=1"], "--policy-arg b: must be an integer >= 2, got 1"),
    (["--policy", "crh-original", "--policy-arg", "grid=1.5"],
     "--policy-arg grid: must be an integer >= 1, got 1.5"),
    (["--policy", "crh-original", "--policy-arg", "threshold=1e300"],
     "threshold: at most the time the fastest agent takes to cross the space, 66.6667"),
    (["--policy-arg", "w=[1, inf]"], "--policy-arg: w: numbers must be finite"),
    (["--policy-arg", "w=1", "--policy-arg", "w=2"], "--policy-arg: w given twice"),
    (["--policy", ""], "--policy: must not be empty"),
])
def test_bad_policy_args_are_one_line_naming_the_flag(tmp_path, capsys, args, message):
    out = tmp_path / "never"
    assert main(["simulate", str(EXAMPLE), "--out", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert list(tmp_path.iterdir()) == []


class _FailsAtFirstCollection(Crh):
    """A policy whose own code raises mid-run (as a user's plug-in may)."""

    def on_event(self, event, view):
        if event.kind == "collected":
            raise RuntimeError("plug-in bug")  # the line the error names
        super().on_event(event, view)


class _AlarmInThePast(Crh):
    """A policy that passes edmas a bad value: the error is raised in edmas's code."""

    def on_event(self, event, view):
        if event.kind == "collected":
            self.system.set_alarm(view.time - 1.0, "horizon")  # the caller's line the error names
        super().on_event(event, view)


def _factory_that_fails(**params):
    raise RuntimeError("cannot build")


def _factory_that_exits(**params):
    raise SystemExit(7)  # a plug-in's own exit would end edmas with status 7 and no line


@pytest.mark.parametrize("factory, message", [
    (_FailsAtFirstCollection, r"--policy probe: the run failed: RuntimeError: plug-in bug "
                              r"\(at test_cli_mrcp\.py:\d+ in on_event\)"),
    (_AlarmInThePast, r"--policy probe: the run failed: ValueError: alarm time: must be a finite "
                      r"time >= now \([\d.]+\), got [\d.]+ \(at mrcp\.py:\d+ in set_alarm, called "
                      r"from test_cli_mrcp\.py:\d+ in on_event\)"),
    (_factory_that_fails, r"--policy probe: its factory failed: RuntimeError: cannot build "
                          r"\(at test_cli_mrcp\.py:\d+ in _factory_that_fails\)"),
    (_factory_that_exits, r"--policy probe: its factory failed: SystemExit: 7 "
                          r"\(at test_cli_mrcp\.py:\d+ in _factory_that_exits\)"),
])
def test_a_failing_policy_is_one_line_naming_its_code(tmp_path, capsys, monkeypatch, factory,
                                                      message):
    """The error names the policy's own line, not SimPy's (which re-raises a copy); an error
    raised in edmas's code names the policy's line that called it as well."""
    import re

    import policies

    monkeypatch.setitem(policies.POLICIES, "probe", factory)
    out = tmp_path / "never"
    assert main(["simulate", str(EXAMPLE), "--out", str(out), "--policy", "probe"]) == 2
    err = capsys.readouterr().err
    assert re.fullmatch(f"edmas: error: {message}\n", err), err
    assert list(tmp_path.iterdir()) == []


def refused_after_editing(tmp_path, capsys, monkeypatch, modules: dict[str, str], policy: str,
                          edited: str) -> None:
    """Write plug-in ``modules`` (name -> source) into ``tmp_path``, register the class
    ``policy`` ("module:Class") as "edited", run a batch of one replication, resume it to two
    with the code unchanged, then append a comment to module ``edited`` and ask for three: the
    resume must be refused on the policy's source digest, keeping the two rows."""
    import importlib
    import sys

    import policies

    for name, source in modules.items():
        (tmp_path / f"{name}.py").write_text(source)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(policies, "POLICIES", dict(policies.POLICIES))  # this test's registration only
    module, cls = policy.split(":")
    policies.register_policy("edited", getattr(importlib.import_module(module), cls))
    args = ["run", str(EXAMPLE), "--policy", "edited", "--replications", "1", "--jobs", "1",
            "--out", str(tmp_path / "runs")]
    assert main(args) == 0
    assert main(args[:5] + ["2", *args[6:]]) == 0  # unchanged code: resumed
    path = tmp_path / f"{edited}.py"
    path.write_text(path.read_text() + "\n# edited\n")
    assert main(args[:5] + ["3", *args[6:]]) == 2
    assert "differs in policy_source_sha256" in capsys.readouterr().err
    assert len(pd.read_csv(tmp_path / "runs" / "runs.csv")) == 2
    for name in modules:
        monkeypatch.delitem(sys.modules, name)


def test_a_resume_refuses_rows_of_an_edited_policy(tmp_path, capsys, monkeypatch):
    """The batch records the policy's source file digest: after the plug-in's code changes, the
    old rows are not mixed with new ones (its name and options alone are the same)."""
    refused_after_editing(tmp_path, capsys, monkeypatch,
                          {"edited_policy": "from policies.crh import Crh\n\n\nclass Edited(Crh):\n    pass\n"},
                          "edited_policy:Edited", "edited_policy")


def test_a_resume_refuses_rows_after_the_policy_s_base_class_changed(tmp_path, capsys, monkeypatch):
    """The digest covers the files of the policy's base classes too: a plug-in extending a
    class of another module is refused after that module changes (it used to resume)."""
    refused_after_editing(tmp_path, capsys, monkeypatch, {
        "base_policy": "from policies.crh import Crh\n\n\nclass Base(Crh):\n    pass\n",
        "derived_policy": "from base_policy import Base\n\n\nclass Derived(Base):\n    pass\n",
    }, "derived_policy:Derived", "base_policy")


def test_a_resume_refuses_rows_after_a_helper_the_policy_imports_changed(tmp_path, capsys, monkeypatch):
    """The digest covers the modules of the plug-in's own code that it reaches through its
    globals: a helper function imported by name from a sibling module (it used to resume)."""
    refused_after_editing(tmp_path, capsys, monkeypatch, {
        "helper_terms": "def weight(x):\n    return x\n",
        "helped_policy": ("from helper_terms import weight\nfrom policies.crh import Crh\n\n\n"
                          "class Helped(Crh):\n    scale = staticmethod(weight)\n"),
    }, "helped_policy:Helped", "helper_terms")


def write_package(root, monkeypatch, files: dict[str, str]) -> None:
    """Write ``files`` (path -> source) under ``root``, put it on sys.path and forget the
    modules and packages they define, so that importing them reads these files."""
    import sys

    for name, source in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(source)
        parts = name.removesuffix(".py").removesuffix("/__init__").split("/")
        for k in range(1, len(parts) + 1):
            monkeypatch.delitem(sys.modules, ".".join(parts[:k]), raising=False)
    monkeypatch.syspath_prepend(str(root))


def test_a_worker_that_imported_an_older_policy_stops_the_batch(tmp_path, monkeypatch):
    """A long-lived worker keeps the policy module it imported before the file was edited (a
    Dask worker from an earlier batch): its rows would be the old policy's, so the batch stops.
    A worker started after the edit is accepted."""
    import concurrent.futures as cf
    import functools
    import multiprocessing

    from analysis import provenance
    from analysis.cli import MRCP_METRICS, mrcp_replication_metrics
    from analysis.provenance import modules_digest, policy_modules
    from analysis.runner import RunnerError, run_replications
    from models.mission import mission_from_dict

    monkeypatch.setattr(provenance, "_first_read", {})  # what other tests of this process read and edited is not this one's
    source = "from policies.crh import Crh\n\n\nclass Stale(Crh):\n    pass\n"
    write_package(tmp_path / "code", monkeypatch, {"stale_policy.py": source})
    monkeypatch.setenv("PYTHONPATH", str(tmp_path / "code"))  # for the spawned workers
    import stale_policy

    names = policy_modules(stale_policy.Stale())
    assert "stale_policy" in names and "policies.crh" in names
    mission = mission_from_dict({"kind": "mrcp", "space": [[0, 10], [0, 10]], "base": {"position": [5, 5]},
                                 "targets": [{"position": [2, 3], "reward": 1, "deadline": 50},
                                             {"position": [8, 7], "reward": 2, "deadline": 50}],
                                 "agents": [{"start": [5, 5]}]})
    spawn = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(1, mp_context=spawn) as pool:
        before = pool.submit(modules_digest, names).result()  # the worker imports and reads them now
        (tmp_path / "code" / "stale_policy.py").write_text(source + "\n# edited\n")
        after = modules_digest(names)  # this process reads the file first now
        assert after != before
        replication = functools.partial(mrcp_replication_metrics, mission=mission, factory=stale_policy.Stale,
                                        params={}, policy_code=(names, after))
        with pytest.raises(RunnerError, match="other code of policy Stale than this process"):
            run_replications(replication, [1, 2], tmp_path / "runs.csv", MRCP_METRICS, executor=pool, progress=False)
    with cf.ProcessPoolExecutor(1, mp_context=spawn) as fresh:
        rows = run_replications(replication, [1, 2], tmp_path / "runs.csv", MRCP_METRICS, executor=fresh,
                                progress=False)
    assert list(rows["error"]) == ["", ""]


def test_the_workers_policy_digest_names_modules_not_paths(tmp_path):
    """The same plug-in in two folders (a checkout here, an installation on a worker) gives the
    same digest: it hashes module names and contents; the resume digest of runs.json hashes files."""
    import subprocess
    import sys

    probe = ("import sys; sys.path.insert(0, sys.argv[1]); import plug; "
             "from analysis.provenance import modules_digest, policy_modules; "
             "print(modules_digest(policy_modules(plug.Mine())))")
    digests = []
    for folder in ("aaa", "zzz/deeper"):
        (tmp_path / folder).mkdir(parents=True)
        (tmp_path / folder / "plug.py").write_text("from policies.crh import Crh\n\n\nclass Mine(Crh):\n    pass\n")
        digests.append(subprocess.run([sys.executable, "-c", probe, str(tmp_path / folder)], check=True,
                                      capture_output=True, text=True).stdout)
    assert digests[0] == digests[1] and len(digests[0].strip()) == 64


def test_a_module_is_hashed_as_first_read(tmp_path, monkeypatch):
    """A helper shared by two policies and edited between their batches is hashed as the
    process first read it, so the second policy's batch on a long-lived worker is refused too."""
    from analysis import provenance

    monkeypatch.setattr(provenance, "_first_read", {})  # what other tests of this process read and edited is not this one's
    write_package(tmp_path, monkeypatch, {"shared_helper.py": "COST = 1\n"})
    import shared_helper  # noqa: F401

    first = provenance.modules_digest(("shared_helper",))
    (tmp_path / "shared_helper.py").write_text("COST = 2\n")
    assert provenance.modules_digest(("shared_helper",)) == first
    assert (tmp_path / "shared_helper.py").resolve() in provenance.changed_since_read()


def test_the_digest_hashes_the_policy_s_own_code_and_no_installed_package(tmp_path, monkeypatch):
    """From a folder of code (not an installation), every module of that folder the policy
    reaches is hashed, transitively, and no installed package (numpy, simpy); a module of the
    folder it does not reach is not. (The base class Crh's own files are hashed too.)"""
    from analysis.provenance import policy_source_files

    write_package(tmp_path, monkeypatch, {
        "mypkg/__init__.py": "",
        "mypkg/policy.py": ("import numpy\nimport simpy\nfrom mypkg import terms\nfrom policies.crh import Crh\n\n\n"
                            "class Mine(Crh):\n    pass\n"),
        "mypkg/terms.py": "from flat_helper import cost\n",
        "flat_helper.py": "def cost():\n    return 1\n",
        "unused.py": "",
    })
    import importlib

    import mypkg.policy
    importlib.import_module("unused")  # imported, but not reached from the policy

    files = policy_source_files(mypkg.policy.Mine())
    root = tmp_path.resolve()
    assert {f.relative_to(root).as_posix() for f in files if f.is_relative_to(root)} == {
        "mypkg/policy.py", "mypkg/terms.py", "flat_helper.py"}
    import numpy
    import simpy
    installed = [Path(m.__file__).resolve().parent for m in (numpy, simpy)]
    assert not [f for f in files if any(f.is_relative_to(d) for d in installed)]


def test_the_digest_reaches_through_a_namespace_package_and_odd_modules(tmp_path, monkeypatch):
    """A package without __init__.py has no file, but its modules are the policy's code (the
    walk used to stop there); a sys.modules entry that is no module, and a lazily loaded
    module, neither crash the walk nor get loaded by it."""
    import importlib.util
    import sys
    import types

    from analysis.provenance import policy_source_files

    write_package(tmp_path, monkeypatch, {
        "nspkg/policy.py": ("import nspkg.helpers\nimport not_a_module\n"
                            "from policies.crh import Crh\n\n\nclass Mine(Crh):\n    pass\n"),
        "nspkg/helpers.py": "def f():\n    return 1\n",
        "lazy_src.py": "LOADED.append(1)\n",
    })
    spec = importlib.util.spec_from_file_location("lazy_dep", tmp_path / "lazy_src.py",
                                                  loader=importlib.util.LazyLoader(
                                                      importlib.machinery.SourceFileLoader("lazy_dep", str(tmp_path / "lazy_src.py"))))
    lazy = importlib.util.module_from_spec(spec)
    lazy.__dict__["LOADED"] = loaded = []
    spec.loader.exec_module(lazy)
    monkeypatch.setitem(sys.modules, "lazy_dep", lazy)
    monkeypatch.setitem(sys.modules, "not_a_module", types.SimpleNamespace())  # no __name__
    import nspkg.policy
    nspkg.policy.lazy_dep = lazy  # a global, as `import lazy_dep` would bind (which loads it)

    files = policy_source_files(nspkg.policy.Mine())
    root = tmp_path.resolve()
    assert {f.relative_to(root).as_posix() for f in files if f.is_relative_to(root)} == {
        "nspkg/policy.py", "nspkg/helpers.py", "lazy_src.py"}  # the lazy one's file is read
    assert loaded == []  # but the module is not loaded by the walk


def test_in_an_installation_folder_only_the_policy_s_own_package_is_hashed(tmp_path, monkeypatch):
    """Code imported from site-packages is hashed within its own top-level package only: a
    sibling installed module it reaches (another distribution) is not the plug-in's code."""
    import analysis.provenance as provenance

    write_package(tmp_path, monkeypatch, {
        "installed_pkg/__init__.py": "",
        "installed_pkg/policy.py": ("from installed_pkg.terms import weight\nfrom other_dist import helper\n"
                                    "from policies.crh import Crh\n\n\nclass Mine(Crh):\n    pass\n"),
        "installed_pkg/terms.py": "def weight():\n    return 1\n",
        "other_dist.py": "def helper():\n    return 2\n",
    })
    monkeypatch.setattr(provenance, "_installation_dirs", lambda: frozenset({tmp_path.resolve()}))
    import installed_pkg.policy

    files = provenance.policy_source_files(installed_pkg.policy.Mine())
    root = tmp_path.resolve()
    assert [f.relative_to(root).as_posix() for f in files if f.is_relative_to(root)] == [
        "installed_pkg/policy.py", "installed_pkg/terms.py"]


def test_a_policy_without_a_source_file_has_no_digest(monkeypatch):
    # a class of a script read from '<stdin>' (python - < script.py): inspect names the
    # source '<stdin>', which is no file; reading it crashed edmas run
    import linecache
    import sys
    import types

    from analysis.provenance import policy_source_digest

    source = "class Typed:\n    pass\n"
    module = types.ModuleType("typed_in")
    module.__file__ = "<stdin>"
    exec(compile(source, "<stdin>", "exec"), module.__dict__)
    module.Typed.__module__ = "typed_in"
    monkeypatch.setitem(sys.modules, "typed_in", module)
    monkeypatch.setitem(linecache.cache, "<stdin>", (len(source), None, source.splitlines(True), "<stdin>"))
    assert policy_source_digest(module.Typed()) is None


SCRIPT = """\
import policies
from analysis.cli import main
from policies.crh import Crh


class Mine(Crh):
    pass


if __name__ == "__main__":
    policies.register_policy("mine", Mine)
    raise SystemExit(main(["run", {mission!r}, "--policy", "mine", "--replications", "2",
                           "--jobs", "2", "--out", {out!r}]))
"""


def test_a_policy_registered_in_python_runs_in_worker_processes(tmp_path):
    """Spawned workers know only the built-in and installed policies: the batch sends them the
    registered factory itself (every row failed with 'unknown policy' when it sent the name)."""
    import os
    import subprocess
    import sys

    script = tmp_path / "mine.py"
    script.write_text(SCRIPT.format(mission=str(EXAMPLE), out=str(tmp_path / "runs")))
    root = Path(__file__).resolve().parents[1]
    run = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True,
                         text=True, timeout=300, env={**os.environ, "PYTHONPATH": str(root)})
    assert run.returncode == 0, run.stderr
    rows = pd.read_csv(tmp_path / "runs" / "runs.csv", keep_default_na=False)
    assert list(rows["error"]) == ["", ""] and (rows["collected"] > 0).all()
