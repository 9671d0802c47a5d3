"""The policy registry: register_policy, and plug-ins from installed packages' entry points
(group ``edmas.policies``), as ``edmas simulate --policy`` finds them (docs/policies.md)."""

from __future__ import annotations

import json
from importlib.metadata import EntryPoint
from pathlib import Path

import pytest

import policies
from analysis.cli import main
from policies.crh import Crh

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "mrcp-random.toml"


class StayHome:
    """Every agent goes to the base at t = 0 and stays there: nothing is collected."""

    def __init__(self) -> None:
        self.replans = 0

    def attach(self, system, sim) -> None:
        self.replans = 1
        for j in range(system.mission.N):
            system.go_home(j)


class Farthest(StayHome):
    """Another policy (another qualified name)."""


class Wander(StayHome):
    """Every agent flies east at t = 0 and nothing is ever decided again."""

    def attach(self, system, sim) -> None:
        self.replans = 1
        for j in range(system.mission.N):
            system.set_heading(j, 0.0)


def test_a_run_left_with_agents_flying_and_no_event_says_so(tmp_path, capsys, plugins):
    # open-ended: the agents fly on for ever past their last collection, and the run ends when
    # no event is left, not at a mission-end; it used to end silently
    plugins()
    policies.register_policy("wander", Wander)
    assert main(["simulate", str(EXAMPLE), "--policy", "wander", "--out", str(tmp_path / "w")]) == 0
    line = capsys.readouterr().out
    summary = json.loads((tmp_path / "w" / "summary.json").read_text())
    assert summary["ended_by"] == "no event left" and summary["in_flight"] == [0, 1]
    assert not summary["complete"] and "no mission-end" in line and "agents 0, 1 still flying" in line
    policies.register_policy("stay-home", StayHome)  # parked with targets left: no flight
    assert main(["simulate", str(EXAMPLE), "--policy", "stay-home", "--out", str(tmp_path / "s")]) == 0
    summary = json.loads((tmp_path / "s" / "summary.json").read_text())
    assert summary["ended_by"] == "no event left" and summary["in_flight"] == []
    line = capsys.readouterr().out
    assert "no mission-end" in line and "flying" not in line
    assert main(["simulate", str(EXAMPLE), "--policy", "crh", "--out", str(tmp_path / "c")]) == 0
    summary = json.loads((tmp_path / "c" / "summary.json").read_text())
    assert summary["ended_by"] == "mission-end" and summary["in_flight"] == [] and summary["complete"]
    assert "no mission-end" not in capsys.readouterr().out


@pytest.fixture
def plugins(monkeypatch):
    """Installed entry points replaced by the given (name, value) pairs; a fresh registry."""
    monkeypatch.setattr(policies, "POLICIES", {})

    def install(*pairs: tuple[str, str]) -> None:
        found = [EntryPoint(name, value, policies.ENTRY_POINTS) for name, value in pairs]
        monkeypatch.setattr(policies, "entry_points",
                            lambda group: found if group == policies.ENTRY_POINTS else [])
    return install


def test_registering_again_replaces_but_a_taken_name_is_refused(plugins):
    plugins()
    policies.register_policy("stay-home", StayHome)

    class StayHome2(StayHome):  # a re-run notebook cell: a new class, the same qualified name
        pass

    StayHome2.__qualname__ = StayHome.__qualname__
    policies.register_policy("stay-home", StayHome2)
    assert policies.POLICIES["stay-home"] is StayHome2
    policies.register_policy("crh", Crh)  # the built-in's own factory: nothing changes
    for name in ("stay-home", "crh"):
        with pytest.raises(ValueError, match=f"^name: policy '{name}' is already registered"):
            policies.register_policy(name, Farthest)
    with pytest.raises(TypeError, match="^factory: must be callable, got str"):
        policies.register_policy("home", "test_policies:StayHome")
    assert {"crh", "crh-original", "stay-home"} <= set(policies.policy_names())


def test_an_unknown_name_lists_the_known_ones(plugins):
    plugins(("stay-home", "test_policies:StayHome"))
    with pytest.raises(policies.UnknownPolicyError) as info:
        policies.make_policy("stay_home")
    assert str(info.value) == ("policy: unknown 'stay_home' (did you mean 'stay-home'?); known: "
                               "crh, crh-original, stay-home")
    assert isinstance(info.value, KeyError) and isinstance(info.value, ValueError)


def test_a_broken_plugin_stops_only_the_runs_that_name_it(plugins, tmp_path):
    plugins(("broken", "mypol.missing:Nope"), ("stay-home", "test_policies:StayHome"))
    assert policies.policy_names() == ["broken", "crh", "crh-original", "stay-home"]
    assert isinstance(policies.make_policy("crh", lookahead=2), Crh)
    assert isinstance(policies.make_policy("stay-home"), StayHome)
    with pytest.raises(ValueError, match=r"^policy: 'broken' \(mypol.missing:Nope\) cannot be "
                                         r"loaded: No module named 'mypol'$"):
        policies.make_policy("broken")
    out = tmp_path / "home"
    assert main(["simulate", str(EXAMPLE), "--out", str(out), "--policy", "stay-home"]) == 0


def test_an_entry_point_policy_runs_from_the_command_line(plugins, tmp_path):
    plugins(("stay-home", "test_policies:StayHome"))
    out = tmp_path / "home"
    assert main(["simulate", str(EXAMPLE), "--out", str(out), "--policy", "stay-home"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["policy"] == "stay-home" and summary["replans"] == 1
    assert summary["collected"] == 0 and summary["total_reward"] == 0.0


@pytest.mark.parametrize("pairs, args, message", [
    ([("broken", "no_such_module_here:Policy")], ["--policy", "broken"],
     "--policy: 'broken' (no_such_module_here:Policy) cannot be loaded: No module named"),
    ([("stay-home", "test_policies:StayHome")], ["--policy", "stay-home", "--lookahead", "2"],
     "--policy stay-home: "),
])
def test_a_bad_plugin_is_a_one_line_error(plugins, tmp_path, capsys, pairs, args, message):
    plugins(*pairs)
    out = tmp_path / "never"
    assert main(["simulate", str(EXAMPLE), "--out", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not out.exists()
