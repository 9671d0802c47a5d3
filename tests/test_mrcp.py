"""The MRCP model (thesis Chapter 2): discount (2.1), mission files of kind "mrcp", events."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from models.mission import MissionError, dump_toml, load_mission, mission_from_dict, validate
from models.mrcp import KINDS, MrcpView, run_mrcp
from models.mrcp_spec import MIN_SENSING, MrcpMissionSpec, discount
from policies import make_policy
from policies.crh import Crh


def test_discount_is_linear_then_exponential():
    # Figure 2.1's curves: D = 200, alpha = 0.2, beta = 0.1 / 0.01, and alpha = 1
    assert discount(0.0, 0.2, 200.0, 0.1) == 1.0
    assert discount(100.0, 0.2, 200.0, 0.1) == pytest.approx(0.9)
    assert discount(200.0, 0.2, 200.0, 0.1) == pytest.approx(0.8)
    assert discount(210.0, 0.2, 200.0, 0.1) == pytest.approx(0.8 * math.exp(-1.0))
    assert discount(210.0, 0.2, 200.0, 0.01) == pytest.approx(0.8 * math.exp(-0.1))
    assert discount(250.0, 1.0, 200.0, 0.1) == 0.0
    t = np.linspace(0, 600, 1001)
    phi = discount(t, 0.3, 200.0, 0.05)
    assert np.all(np.diff(phi) <= 0) and np.all((phi >= 0) & (phi <= 1))
    assert discount(200.0 + 1e-9, 0.3, 200.0, 0.05) == pytest.approx(0.7)  # continuous at D


BASIC = {"kind": "mrcp", "space": [[0, 100], [0, 100]], "base": {"position": [50, 50]},
         "targets": [{"position": [10, 10], "reward": 10, "deadline": 300},
                     {"position": [90, 20], "reward": 5, "deadline": 200, "alpha": 0.5,
                      "radius": 1, "appears": 30}],
         "agents": [{"start": [50, 50]}]}


def edit(path: str, value):
    import copy

    data = copy.deepcopy(BASIC)
    where = data
    keys = path.split(".")
    for key in keys[:-1]:
        where = where[int(key)] if key.isdigit() else where[key]
    where[keys[-1]] = value
    return data


@pytest.mark.parametrize("path, value, field, text", [
    ("targets.0.reward", -1, "targets[0].reward", "positive"),
    ("targets.0.alpha", 2, "targets[0].alpha", "[0, 1]"),
    ("targets.0.position", [200, 0], "targets[0].position", "outside"),
    ("targets.0.dedline", 3, "targets[0].dedline", "did you mean 'deadline'"),
    ("agents.0.speed", 0, "agents[0].speed", "positive"),
    ("agents.0.sensing", "far", "agents[0].sensing", "number"),
    ("beta", -0.1, "beta", ">= 0"),
    ("arrivals", {"rate": 0.1, "reward": [1, 2], "deadline": [10, 20]}, "arrivals.until",
     "required"),
    ("arrivals", {"rate": 0.1, "reward": [3, 2], "deadline": [10, 20], "until": 5},
     "arrivals.reward", "lo <= hi"),
    ("q", 0.5, "q", "unknown key"),
    ("targets", 3.5, "targets", "must be an array"),
    ("agents.0.speed", 1e308, "agents[0].speed", "lost to rounding"),
    ("targets.0.deadline", 1e-320, "targets[0].deadline", "travel cost (2.18) divides by it"),
    ("arrivals", {"rate": 0.02, "reward": [1, 2], "deadline": [10, 20], "until": 1e30},
     "arrivals.rate", "2e+28 targets on average"),
])
def test_bad_mrcp_missions_name_the_field(path, value, field, text):
    with pytest.raises(MissionError) as info:
        mission_from_dict(edit(path, value))
    assert info.value.field == field and text in info.value.problem
    assert "\n" not in str(info.value)


def test_mrcp_mission_round_trips_through_toml(tmp_path):
    spec = mission_from_dict(edit("arrivals", {"rate": 0.05, "reward": [1, 3],
                                               "deadline": [50, 80], "until": 100}))
    assert isinstance(spec, MrcpMissionSpec) and spec.horizon is None
    file = tmp_path / "m.toml"
    file.write_text(dump_toml(spec))
    back = load_mission(file)
    assert back == type(spec)(**{**spec.__dict__, "name": "m"})
    assert validate(spec) == spec


def test_one_agent_collects_and_goes_home_with_exact_times():
    spec = mission_from_dict(BASIC)
    run = run_mrcp(spec, Crh(lookahead=2))
    events = run.events
    assert set(events["kind"]) <= set(KINDS)
    arrived = events[events["kind"] == "arrived"]
    assert arrived["time"].tolist() == [30.0] and arrived["exogenous"].all()
    s = run.summary
    assert s["collected"] == 2 and s["complete"]
    assert events["kind"].iloc[-1] == "mission-end"
    # reward = sum lambda_i phi_i(tau_i) at the collection times in the trace
    got = events[events["kind"] == "collected"]
    expected = 0.0
    for _, row in got.iterrows():
        i, t = int(row["target"]), row["time"]
        target = spec.targets[i]
        expected += target.reward * discount(t - target.appears, target.alpha, target.deadline, 0.0)
    assert s["total_reward"] == pytest.approx(float(expected))
    # straight legs at speed 1: the mission time is the length of the flown path
    path = run.paths[0]
    assert s["mission_time"] == pytest.approx(np.hypot(*np.diff(path[:, 1:], axis=0).T).sum())


def test_deadline_ends_the_mission_and_failure_stops_an_agent():
    data = edit("horizon", 40.0)
    data["agents"].append({"start": [10, 90], "fails": 5.0})
    run = run_mrcp(mission_from_dict(data), Crh())
    kinds = run.events["kind"].tolist()
    assert kinds[-1] == "mission-end" and run.summary["mission_time"] == 40.0
    failed = run.events[run.events["kind"] == "agent-failed"]
    assert failed["time"].tolist() == [5.0] and failed["exogenous"].all()
    assert run.summary["tours"][1] == []


@pytest.mark.parametrize("replan", ["event", "time"])
def test_the_mission_ends_when_its_last_agent_fails(replan):
    # open-ended, targets left: the time-driven controller's alarms used to run it forever
    data = edit("agents.0.fails", 3.0)
    params = {"replan": "time", "period": 0.5} if replan == "time" else {}
    controller = Crh(**params)
    run = run_mrcp(mission_from_dict(data), controller)
    assert run.events["kind"].tolist()[-1] == "mission-end" and run.summary["mission_time"] == 3.0
    assert not run.summary["complete"] and run.summary["collected"] < 2 and controller.replans < 10


@pytest.mark.parametrize("policy", ["crh", "crh-original"])
@pytest.mark.parametrize("replan", ["event", "time"])
def test_a_target_appearing_where_the_agent_has_searched_is_still_found(policy, replan):
    # the agent has sensed the whole space by t = 5, when the target appears out of its range:
    # it used to go home and wait there for good (the time-driven controllers re-solving for
    # ever, until that was fixed); the cells sensed before 5 are searched again
    data = {"kind": "mrcp", "space": [[0, 1], [0, 1]], "base": {"position": [0.5, 0.5]},
            "targets": [{"position": [0.59, 0.05], "reward": 1.0, "deadline": 3.0},
                        {"position": [0.95, 0.95], "reward": 10.0, "deadline": 3.0, "appears": 5.0}],
            "agents": [{"start": [0.5, 0.5], "speed": 1.6, "sensing": 0.41}]}
    params = {"replan": "time", "period": 0.05} if replan == "time" else {}
    run = run_mrcp(mission_from_dict(data), make_policy(policy, **params))
    assert run.summary["tours"] == [[0, 1]] and run.summary["complete"]
    sensed = run.events[(run.events["kind"] == "sensed") & (run.events["target"] == 1)]
    assert len(sensed) == 1 and sensed["time"].iloc[0] > 5.0
    assert run.summary["events_total"] < 500


@pytest.mark.parametrize("lookahead", [1, 2, 3])
def test_a_point_target_is_collected_at_its_point_whichever_way_the_agent_came(lookahead):
    # targets 1 and 2 are exactly 3 from target 0 and either order is worth the same: the
    # tie is the controller's rule to break. The capture radius used to be raised to 1e-9 of
    # the space, leaving the agent that far short of target 0 on the side it came from, so
    # coming from below it went to 2 first and from the left to 1
    def run(start):
        data = {"kind": "mrcp", "space": [[0, 10], [0, 10]], "base": {"position": start},
                "targets": [{"position": [5.0, 5.0], "reward": 1.0, "deadline": 100.0},
                            {"position": [5.0, 8.0], "reward": 1.0, "deadline": 100.0},
                            {"position": [8.0, 5.0], "reward": 1.0, "deadline": 100.0}],
                "agents": [{"start": start}]}
        return run_mrcp(mission_from_dict(data), make_policy("crh", lookahead=lookahead))

    below, left = run([5.0, 0.0]), run([0.0, 5.0])
    assert below.summary["tours"] == left.summary["tours"]
    assert below.summary["tours"][0][0] == 0
    for r in (below, left):
        assert any((x, y) == (5.0, 5.0) for _, x, y in r.paths[0])  # the leg after it starts on it


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10**6), targets=st.integers(1, 6), agents=st.integers(1, 2),
       lookahead=st.integers(1, 2), grid=st.booleans())
def test_every_point_target_is_collected_at_its_point(seed, targets, agents, lookahead, grid):
    # the leg after a collection starts on the target itself, whatever the geometry (integer
    # grids make exact distance ties); nothing is collected twice
    rng = np.random.default_rng(seed)
    xy = rng.integers(0, 10, (targets, 2)).astype(float) if grid else rng.uniform(0, 10, (targets, 2))
    data = {"kind": "mrcp", "space": [[0, 10], [0, 10]], "base": {"position": [5, 5]},
            "targets": [{"position": p.tolist(), "reward": 1.0, "deadline": 1000.0} for p in xy],
            "agents": [{"start": [5, 5]}] * agents}
    run = run_mrcp(mission_from_dict(data), make_policy("crh", lookahead=lookahead))
    collected = run.events[run.events["kind"] == "collected"]
    assert sorted(collected["target"]) == list(range(targets))
    for time, i, j in zip(collected["time"], collected["target"], collected["agent"]):
        assert any(t == time and (x, y) == tuple(xy[i]) for t, x, y in run.paths[j]), (i, j, time)


@pytest.mark.parametrize("x, y, appears", [(10, 30, 100), (50, 90, 300), (90, 10, 500), (10, 90, 500)])
def test_a_late_target_in_a_searched_cell_is_collected_before_the_horizon(x, y, appears):
    # positions where the agent, having sensed the target's cell before it appeared, went
    # home at the end of its sweep and the run went on to T with the target never sensed
    data = {"kind": "mrcp", "space": [[0, 100], [0, 100]], "horizon": 3000, "base": {"position": [50, 50]},
            "targets": [{"position": [x, y], "reward": 10, "deadline": 1000, "appears": appears}],
            "agents": [{"start": [50, 50], "sensing": 20}]}
    run = run_mrcp(mission_from_dict(data), Crh())
    assert run.summary["collected"] == 1 and run.summary["complete"]
    assert run.summary["mission_time"] < 3000


@pytest.mark.parametrize("fails, longer", [(None, False), (100.0, True)])
def test_an_agent_of_unlimited_range_spares_the_second_sweep_while_it_works(fails, longer):
    # it knows every target as it appears, so the limited-range agent need not search again
    # (it did, 761 -> 1174 time units); once it has failed before the target appears, it must
    data = {"kind": "mrcp", "space": [[0, 100], [0, 100]], "base": {"position": [50, 50]},
            "targets": [{"position": [10, 10], "reward": 10, "deadline": 1000, "appears": 500}],
            "agents": [{"start": [50, 50], "sensing": 20}, {"start": [50, 50]}]}
    if fails is not None:
        data["agents"][1]["fails"] = fails
    run = run_mrcp(mission_from_dict(data), Crh())
    assert run.summary["collected"] == 1 and run.summary["complete"]
    assert (run.summary["mission_time"] > 1000) == longer


@settings(max_examples=30, deadline=None)
@given(x=st.floats(0, 100), y=st.floats(0, 100), appears=st.floats(0, 800), sensing=st.floats(10, 40),
       speed=st.floats(0.5, 2))
def test_a_limited_range_agent_finds_every_target_whenever_it_appears(x, y, appears, sensing, speed):
    # the search does not end while a cell sensed before the last appearance is left
    data = {"kind": "mrcp", "space": [[0, 100], [0, 100]], "horizon": 1e5, "base": {"position": [50, 50]},
            "targets": [{"position": [x, y], "reward": 10, "deadline": 1e4, "appears": appears},
                        {"position": [95, 5], "reward": 10, "deadline": 1e4}],
            "agents": [{"start": [50, 50], "sensing": sensing, "speed": speed}]}
    run = run_mrcp(mission_from_dict(data), Crh())
    assert run.summary["collected"] == 2 and run.summary["complete"]


def test_coincident_targets_of_different_radii_are_all_collected():
    # reaching the largest circle set the horizon alarm a rounding before the collection; the
    # next H_k (2.12), ~1e-17, did not advance the clock and the decisions repeated (Zeno)
    at = [0.5794170465580705, 0.11095312521856071]
    data = {"kind": "mrcp", "space": [[0, 1], [0, 1]], "base": {"position": [0.5, 0.5]},
            "targets": [{"position": at, "reward": 1.0, "deadline": 1.0},
                        {"position": at, "reward": 1.0, "deadline": 3.0, "radius": 0.0463218983082269},
                        {"position": at, "reward": 7.0, "deadline": 1.0, "radius": 0.024751145241242386}],
            "agents": [{"start": [0.5, 0.5]}]}
    run = run_mrcp(mission_from_dict(data), Crh())
    assert run.summary["complete"] and sorted(run.summary["tours"][0]) == [0, 1, 2]
    assert run.summary["events_total"] < 20


def test_limited_sensing_emits_sensed_events_and_finds_everything():
    data = edit("agents.0.sensing", 15.0)
    run = run_mrcp(mission_from_dict(data), Crh())
    sensed = run.events[run.events["kind"] == "sensed"]
    assert set(sensed["target"]) == {0, 1}
    assert run.summary["collected"] == 2 and run.summary["complete"]
    first = run.events[run.events["target"] == 0]
    assert first["kind"].tolist()[:2] == ["sensed", "collected"]


def test_random_arrivals_are_exogenous_and_reproducible():
    data = edit("arrivals", {"rate": 0.05, "reward": [1, 3], "deadline": [50, 80],
                             "until": 200})
    spec = mission_from_dict(data)
    a = run_mrcp(spec, Crh(), seed=3)
    b = run_mrcp(spec, Crh(), seed=3)
    c = run_mrcp(spec, Crh(), seed=4)
    assert a.events.equals(b.events) and a.summary["tours"] == b.summary["tours"]
    assert not a.events.equals(c.events)
    arrivals = a.events[a.events["kind"] == "arrived"]
    assert len(arrivals) > 1 and arrivals["exogenous"].all()
    assert a.summary["collected"] == a.summary["targets"]


def _limited(targets, sensing):
    return mission_from_dict({"kind": "mrcp", "space": [[0, 100], [0, 100]],
                              "base": {"position": [50, 50]}, "targets": targets,
                              "agents": [{"start": [50, 50], "sensing": sensing}]})


def test_the_smallest_sensing_range_still_senses_the_whole_space():
    # at MIN_SENSING an agent at a grid cell's centre senses all of it, so the search ends;
    # under it none could (it searched for ever), and the range is refused
    R = MIN_SENSING * 100.0
    run = run_mrcp(_limited([{"position": [3, 97], "reward": 1, "deadline": 1e4}], R * (1 + 1e-9)), Crh())
    assert run.summary["complete"] and run.summary["collected"] == 1
    with pytest.raises(MissionError, match=r"^agents\[0\]\.sensing: .* finer than the grid"):
        _limited([{"position": [3, 97], "reward": 1, "deadline": 1e4}], R * (1 - 1e-9))


def test_with_sensed_wait_a_sensed_target_waits_for_the_decision_due():
    # target 0 is in range at t = 0; target 1 comes within range at t = 2 on the way to it
    mission = _limited([{"position": [50, 65], "reward": 1, "deadline": 500},
                        {"position": [62, 68], "reward": 1, "deadline": 500}], 20.0)
    times = {}
    for mode in ("replan", "wait"):
        policy = Crh(sensed=mode)
        run = run_mrcp(mission, policy)
        sensed = run.events.loc[run.events["kind"] == "sensed", "time"].tolist()
        assert sensed == [pytest.approx(2.0)] and run.summary["complete"], mode
        times[mode] = [d.time for d in policy.decisions]
    assert any(abs(t - 2.0) < 1e-9 for t in times["replan"])
    assert not any(abs(t - 2.0) < 1e-9 for t in times["wait"])
    assert len(times["wait"]) < len(times["replan"])


def test_with_sensed_wait_a_target_sensed_on_the_way_home_is_still_collected():
    # the space is all sensed at t = 0 and target 0 collected at t = 56.6; the agent heads home
    # with no decision due when target 1, appeared out of range, is sensed: that decides
    mission = _limited([{"position": [10, 10], "reward": 1, "deadline": 500},
                        {"position": [95, 95], "reward": 1, "deadline": 500, "appears": 60}], 90.0)
    for name in ("crh", "crh-original"):
        for mode in ("replan", "wait"):
            run = run_mrcp(mission, make_policy(name, sensed=mode))
            assert run.summary["tours"] == [[0, 1]] and run.summary["complete"], (name, mode)
            assert "sensed" in set(run.events["kind"]), (name, mode)



class Scripted:
    """A policy that subscribes to ``kinds`` (if given) and flies agent 0 at ``heading``; it
    keeps the kinds of the events it hears."""

    def __init__(self, kinds: set[str] | None = None, heading: float = 0.0) -> None:
        self.kinds, self.heading, self.heard, self.replans = kinds, heading, [], 0

    def attach(self, system, sim) -> None:
        if self.kinds is not None:
            sim.bus.subscribe(self, kinds=self.kinds)
        system.set_heading(0, self.heading)

    def on_event(self, event, view) -> None:
        self.heard.append(event.kind)


def test_a_subscription_to_a_kind_the_model_does_not_publish_is_refused():
    spec = mission_from_dict(BASIC)
    with pytest.raises(ValueError, match="^kinds: unknown event kind 'colected'; known: "
                                         + ", ".join(KINDS) + "$"):
        run_mrcp(spec, Scripted(kinds={"collected", "colected"}))
    policy = Scripted(kinds={"collected"}, heading=-0.75 * math.pi)  # to the target at (10, 10)
    run_mrcp(spec, policy)
    assert policy.heard == ["collected"]


@pytest.mark.parametrize("u", [math.nan, math.inf, -math.inf])
def test_a_heading_that_is_not_finite_is_refused(u):
    with pytest.raises(ValueError, match=f"^heading: must be finite, got {u}$"):
        run_mrcp(mission_from_dict(BASIC), Scripted(heading=u))


class Watcher(Scripted):
    """Scripted, and keeps what the view shows at each event it hears: (time, kind, target
    rows of targets() that are not NaN, expecting())."""

    def on_event(self, event, view) -> None:
        super().on_event(event, view)
        shown = np.flatnonzero(np.isfinite(view.targets()["reward"])).tolist()
        self.heard[-1] = (event.time, event.kind, shown, view.expecting())

    def attach(self, system, sim) -> None:
        super().attach(system, sim)
        view = MrcpView(system)
        self.first = (np.flatnonzero(np.isfinite(view.targets()["reward"])).tolist(), view.expecting())


def test_the_view_shows_only_targets_the_controller_knows():
    # BASIC's target 1 appears at t = 30: before that the view has no data of it, and none
    # either of a target that appeared out of a limited-range agent's reach until it is sensed
    policy = Watcher(kinds={"arrived", "sensed", "collected"}, heading=-0.75 * math.pi)
    run_mrcp(mission_from_dict(BASIC), policy)
    assert policy.first == ([0], True)  # target 1 still to appear: expecting, but not shown
    assert (30.0, "arrived", [0, 1], False) in policy.heard
    limited = edit("agents", [{"start": [50, 50], "sensing": 5}])
    policy = Watcher(kinds={"arrived", "sensed"}, heading=-0.75 * math.pi)
    run_mrcp(mission_from_dict(limited), policy)
    arrived = [h for h in policy.heard if h[1] == "arrived"]
    assert arrived and all(1 not in h[2] for h in arrived)  # appeared, not sensed: hidden
    assert [h[2] for h in policy.heard if h[1] == "sensed"][0] == [0]


def test_expecting_does_not_tell_whether_the_next_random_arrival_comes_in_time():
    # a rate so low that the first draw is after `until`: expecting() still says True until
    # then (it used to read the drawn time and say False at once)
    data = edit("arrivals", {"rate": 1e-9, "reward": [1, 2], "deadline": [10, 20], "until": 100})
    data["targets"] = data["targets"][:1]
    policy = Watcher(kinds={"collected"}, heading=-0.75 * math.pi)
    run_mrcp(mission_from_dict(data), policy)
    assert policy.first[1] is True
    (collected,) = policy.heard
    assert collected[0] < 100 and collected[3] is True
    data["arrivals"]["rate"] = 0.0  # no arrival can come
    policy = Watcher(kinds={"collected"}, heading=-0.75 * math.pi)
    run_mrcp(mission_from_dict(data), policy)
    assert policy.first[1] is False


@pytest.mark.parametrize("command, message", [
    (lambda s: s.set_alarm(s.now - 1.0, "horizon"), r"^alarm time: must be a finite time >= now \(0\), got -1\.0$"),
    (lambda s: s.set_alarm(math.inf, "horizon"), r"^alarm time: must be a finite time >= now \(0\), got inf$"),
    (lambda s: s.set_alarm("5", "horizon"), r"^alarm time: must be a finite time >= now \(0\), got '5'$"),
    (lambda s: s.set_heading(7, 0.0), r"^agent: must be an index in 0\.\.0, got 7$"),
    (lambda s: s.go_home(-1), r"^agent: must be an index in 0\.\.0, got -1$"),
])
def test_commands_with_a_bad_time_or_agent_are_refused(command, message):
    # an alarm in the past used to be moved forward to just after now, so a policy that set
    # one at every alarm re-fired at once, forever
    class Commanding(Scripted):
        def attach(self, system, sim) -> None:
            command(system)

    with pytest.raises(ValueError, match=message):
        run_mrcp(mission_from_dict(BASIC), Commanding())


def test_a_policy_without_the_protocol_is_refused_before_the_run():
    class Uncounted:
        def attach(self, system, sim) -> None:
            sim.bus.subscribe(self)
            system.set_heading(0, 0.0)

        def on_event(self, event, view) -> None:
            raise AssertionError("the run started")

    spec = mission_from_dict(BASIC)
    with pytest.raises(TypeError, match="^policy: Uncounted has no replans attribute"):
        run_mrcp(spec, Uncounted())
    with pytest.raises(TypeError, match=r"^policy: object has no attach\(system, sim\) method"):
        run_mrcp(spec, object())
