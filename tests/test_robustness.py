"""Mutated example missions: each is either rejected with a one-line MissionError naming a field,
or it simulates to the end with the conservation law X + Z + Y = X(0) + arrivals intact (an
MRCP mission: its controller runs to mission-end), with no overflow or invalid value on the
way. The mutations are the ones that found the bugs this guards against: a value scaled far
from its own (a collect rate 1e6 times larger froze the root finder), replaced by a negative,
zero, huge, tiny, non-finite or mistyped one, or its key removed.

Then missions built from scratch with degenerate geometry (coincident, collinear or
grid-aligned targets, targets on the base, zero-length legs): MRCP ones run to their end under
both controllers, event- and time-driven (they found decisions 1e-15 apart without end and
time-driven alarms that never stopped); harvesting ones conserve data and, on curves, have a
finite IPA gradient that leaves J unchanged."""

from __future__ import annotations

import copy
import math
import signal
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, event, example, given, settings
from hypothesis import strategies as st

from models.mission import MissionError, mission_from_dict
from models.mrcp import run_mrcp
from models.simulate import simulate
from policies import make_policy
from policies.crh import ACTION_HORIZONS, ACTIVE_SETS, HEADING_SETS, REFINERS, SENSED_MODES, TREES, Crh
from policies.ipa import simulate_with_gradient

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
CASES = ("case-i", "case-iii", "chapter3-case1", "chapter3-case2", "mrcp-random")
REPLACEMENTS = (-1, 0, -0.5, 0.0, 1e-320, 1e-12, 1e6, 1e9, 1e12, 1e30, 1e308, math.nan, math.inf,
                "x", True, [], [1, 2, 3], {})
SCALES = (1e-9, 1e-3, 0.5, 2.0, 1e3, 1e6, 1e9)


def _scalars(data, path=()):
    """The key paths of every number, string and boolean in ``data``."""
    items = data.items() if isinstance(data, dict) else enumerate(data) if isinstance(data, list) else ()
    for key, value in items:
        if isinstance(value, (dict, list)):
            yield from _scalars(value, path + (key,))
        else:
            yield path + (key,)


def _parent(data, path):
    """The table or array that holds the value at key path ``path`` of ``data``."""
    for key in path[:-1]:
        data = data[key]
    return data


@st.composite
def mutated(draw):
    """An example mission with one or two of its values scaled by up to 1e9 either way, replaced
    or removed."""
    data = tomllib.loads((EXAMPLES / f"{draw(st.sampled_from(CASES))}.toml").read_text())
    for _ in range(draw(st.integers(1, 2))):
        path = draw(st.sampled_from(sorted(_scalars(data), key=repr)))
        parent = _parent(data, path)
        value, how = parent[path[-1]], draw(st.integers(0, 5))
        if how == 0 and isinstance(parent, dict):
            del parent[path[-1]]
        elif how <= 3 and isinstance(value, (int, float)) and not isinstance(value, bool):
            parent[path[-1]] = value * draw(st.sampled_from(SCALES))  # valid but extreme, mostly
        else:
            parent[path[-1]] = copy.deepcopy(draw(st.sampled_from(REPLACEMENTS)))  # no shared lists
    return data


def _mrcp_random_with(path: tuple, value: object) -> dict:
    """mrcp-random with the value at ``path`` replaced: the cases the property found."""
    data = tomllib.loads((EXAMPLES / "mrcp-random.toml").read_text())
    _parent(data, path)[path[-1]] = value
    return data


@pytest.mark.filterwarnings("error::RuntimeWarning")  # no overflow or invalid value on the way
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=mutated())
@example(data=_mrcp_random_with(("agents", 1, "speed"), 1e-320))  # d / V overflowed in H_k
@example(data=_mrcp_random_with(("targets", 8, "radius"), 1e308))  # r * r overflowed
@example(data=_mrcp_random_with(("beta",), 1e308))  # beta (t - D_i) overflowed
def test_a_mutated_mission_is_rejected_on_one_line_or_runs(data):
    try:
        mission = mission_from_dict(data)
    except MissionError as exc:
        assert exc.field and "\n" not in str(exc)
        event("rejected")
        return
    # the test's budget, not the model's limits: skip missions that run for minutes (a speed or
    # horizon scaled 1e3 flies the space thousands of times; thousands of random MRCP targets)
    (x0, x1), (y0, y1) = mission.space
    if mission.kind != "mrcp":
        assume(mission.horizon * max(a.speed for a in mission.agents) <= 200 * max(x1 - x0, y1 - y0))
    elif mission.arrivals is not None:
        span = min(t for t in (mission.arrivals.until, mission.horizon) if t is not None)
        assume(mission.arrivals.rate * span <= 50)
    event(f"runs: {mission.kind}")
    if mission.kind == "mrcp":
        summary = run_mrcp(mission, Crh(lookahead=2)).summary
        assert math.isfinite(summary["total_reward"]) and summary["total_reward"] >= 0.0
        assert 0 <= summary["collected"] <= summary["targets"]
        return
    summary = simulate(mission, seed=0, plot_samples=0).summary
    assert math.isfinite(summary["J"])
    assert summary["conservation_error"] < 1e-9


@st.composite
def degenerate_mrcp(draw):
    """A small MRCP mission whose targets may all coincide, lie on one line or on a coarse
    grid (ties everywhere) or sit on the base, with capture radii, late appearances, limited
    sensing and failures mixed in: the geometry that froze the controllers' clocks."""
    S = draw(st.sampled_from([1.0, 100.0]))
    coord = st.floats(0.0, S, allow_nan=False)
    M = draw(st.integers(1, 5))
    points = [[draw(coord), draw(coord)] for _ in range(M)]
    layout = draw(st.sampled_from(["random", "coincident", "collinear", "grid", "on-base"]))
    if layout == "coincident":
        points = [points[0]] * M
    elif layout == "collinear":
        points = [[x, points[0][1]] for x, _ in points]
    elif layout == "grid":
        points = [[round(4 * x / S) * S / 4, round(4 * y / S) * S / 4] for x, y in points]
    elif layout == "on-base":
        points[0] = [S / 2, S / 2]
    targets = []
    for p in points:
        t = {"position": p, "reward": draw(st.sampled_from([1.0, 10.0])),
             "deadline": draw(st.sampled_from([0.5 * S, 3.0 * S]))}
        if draw(st.booleans()):
            t["radius"] = draw(st.floats(0.0, 0.05 * S))
        if draw(st.integers(0, 3)) == 0:
            t["appears"] = draw(st.floats(0.0, 3.0 * S))
        targets.append(t)
    agents = []
    for _ in range(draw(st.integers(1, 2))):
        a = {"start": [S / 2, S / 2], "speed": draw(st.sampled_from([1.0, 2.5]))}
        if draw(st.integers(0, 2)) == 0:
            a["sensing"] = draw(st.floats(0.1 * S, 0.6 * S))
        if draw(st.integers(0, 4)) == 0:
            a["fails"] = draw(st.floats(0.0, 2.0 * S))
        agents.append(a)
    return {"kind": "mrcp", "space": [[0, S], [0, S]], "base": {"position": [S / 2, S / 2]},
            "targets": targets, "agents": agents}


@pytest.mark.filterwarnings("error::RuntimeWarning")
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=degenerate_mrcp(), policy=st.sampled_from(["crh", "crh-original"]),
       replan=st.sampled_from(["event", "time"]), tree=st.sampled_from(TREES),
       headings=st.sampled_from(HEADING_SETS), active=st.sampled_from(sorted(ACTIVE_SETS)),
       sensed=st.sampled_from(SENSED_MODES), action_horizon=st.sampled_from(ACTION_HORIZONS),
       refine=st.sampled_from(list(REFINERS)))
def test_a_degenerate_mission_runs_to_its_end_under_every_controller(data, policy, replan, tree,
                                                                     headings, active, sensed,
                                                                     action_horizon, refine):
    mission = mission_from_dict(data)
    S = mission.space[0][1]
    params = {"replan": "time", "period": 0.1 * S} if replan == "time" else {}
    params["sensed"] = sensed
    if policy == "crh":
        params.update(lookahead=2, tree=tree, headings=headings, active=active,
                      action_horizon=action_horizon, refine=refine)

    def too_long(*_):
        raise TimeoutError("the run did not end within 60 s")

    signal.signal(signal.SIGALRM, too_long)
    signal.alarm(60)  # a regression of these bugs is a run that never ends
    try:
        run = run_mrcp(mission, make_policy(policy, **params))
    finally:
        signal.alarm(0)
    s = run.summary
    lam = sum(t.reward for t in mission.targets)
    assert math.isfinite(s["total_reward"]) and -1e-12 <= s["total_reward"] <= lam * (1 + 1e-12)
    visited = [i for tour in s["tours"] for i in tour]
    assert len(visited) == len(set(visited)) == s["collected"] <= s["targets"]
    fails = any(a.fails is not None for a in mission.agents)
    limited = any(a.sensing is not None for a in mission.agents)
    if not fails and not limited:  # every target known once it appears, nobody stops: all of it
        assert s["complete"] and s["collected"] == len(mission.targets)


@st.composite
def random_harvesting(draw):
    """A harvesting mission built from scratch: 1-3 targets that may coincide or lie on a grid,
    every arrival kind, 1-2 agents on waypoints (zero-length legs included), ellipses through
    the base or Fourier curves from it, horizons from under a lap to several."""
    unit = st.floats(0.0, 1.0)
    base = [2.0 + 6.0 * draw(unit), 2.0 + 6.0 * draw(unit)]
    M = draw(st.integers(1, 3))
    points = [[0.5 + 9.0 * draw(unit), 0.5 + 9.0 * draw(unit)] for _ in range(M)]
    if draw(st.booleans()):
        points = [points[0]] * M if draw(st.booleans()) else [[round(x), round(y)] for x, y in points]
    arrivals = st.sampled_from([{"kind": "constant", "rate": 0.5}, {"kind": "poisson", "rate": 1.0, "size": 0.3},
                                {"kind": "piecewise-linear", "mean": 0.5, "period": 2.0, "spread": 0.4}])
    targets = [{"position": p, "range": draw(st.sampled_from([0.1, 0.5, 1.2])),
                "collect_rate": draw(st.sampled_from([1.0, 50.0])), "arrival": draw(arrivals)} for p in points]
    agents = []
    for _ in range(draw(st.integers(1, 2))):
        kind = draw(st.sampled_from(["waypoints", "ellipse", "fourier"]))
        if kind == "waypoints":
            way = [base] + [points[draw(st.integers(0, M - 1))] for _ in range(draw(st.integers(1, 3)))]
            motion = {"kind": "waypoints", "points": way + [way[-1]] * draw(st.integers(0, 1)), "loop": True}
        elif kind == "ellipse":
            a, b, phi = 0.3 + 2.7 * draw(unit), 0.05 + 2.9 * draw(unit), 6.28 * draw(unit)
            motion = {"kind": "ellipse", "center": [base[0] - a * math.cos(phi), base[1] - a * math.sin(phi)],
                      "axes": [a, b], "orientation": phi}
        else:
            h = draw(st.integers(1, 3))
            motion = {"kind": "fourier", "frequency": [1.0, draw(st.sampled_from([1.0, 2.0]))],
                      "a": [2.5 * draw(unit) for _ in range(h)], "b": [2.5 * draw(unit) for _ in range(h)],
                      "phase_x": [6.0 * draw(unit) - 3.0 for _ in range(h)],
                      "phase_y": [6.0 * draw(unit) - 3.0 for _ in range(h)]}
        agents.append({"speed": draw(st.sampled_from([0.5, 1.0, 2.0])), "deliver_rate": draw(st.sampled_from([5.0, 500.0])),
                       "motion": motion, "start": base})
    return {"kind": "harvesting", "horizon": draw(st.sampled_from([0.7, 5.0, 20.0])),
            "space": [[0.0, 10.0], [0.0, 10.0]], "q": 0.5,
            "base": {"position": base, "range": draw(st.sampled_from([0.2, 0.5]))}, "targets": targets, "agents": agents}


@pytest.mark.filterwarnings("error::RuntimeWarning")
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(data=random_harvesting(), seed=st.integers(0, 50))
def test_a_random_harvesting_mission_conserves_data_and_has_a_finite_gradient(data, seed):
    try:
        mission = mission_from_dict(data)
    except MissionError as exc:  # e.g. a curve leaving the space, assumption A5
        assert exc.field and "\n" not in str(exc)
        assume(False)
    event("curves" if any(a.motion.kind != "waypoints" for a in mission.agents) else "waypoints only")
    plain = simulate(mission, seed=seed, plot_samples=0).summary
    assert math.isfinite(plain["J"]) and plain["conservation_error"] < 1e-9
    if all(a.motion.kind == "waypoints" for a in mission.agents):
        return
    run, estimator = simulate_with_gradient(mission, seed=seed)
    assert run.summary["J"] == plain["J"]  # the estimator only listens
    assert np.all(np.isfinite(estimator.gradient()))
