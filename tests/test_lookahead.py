"""The exact MRCP optimum (policies.mrcp_optimum), the 2-opt-refined reward-to-go (thesis
5.1.1) and the look-ahead experiments: figure-2.13, table-2.3, event-vs-time-crh."""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from analysis.experiments import get
from analysis.experiments_lookahead import reward_mission, table_2_3_missions
from models.mrcp import MrcpSystem, MrcpView, run_mrcp
from policies.crh import Crh, CrhParams, Planner
from policies.crh_terms import or_opt_path, two_opt_or_opt_path, two_opt_path
from policies.mrcp_optimum import optimal_order, optimal_team, order_reward


@st.composite
def instances(draw, low: int = 5, high: int = 7):
    """One agent and ``low``..``high`` targets with mixed rewards, deadlines, linear declines
    and an exponential tail, so that arrival time and reward trade off (the case where one
    earliest-arrival label per state would not be exact)."""
    m = draw(st.integers(low, high))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    return (rng.uniform(0, 100, 2), rng.uniform(0, 100, (m, 2)), rng.uniform(1, 10, m),
            rng.uniform(30, 400, m), rng.uniform(0.2, 1.0, m), float(rng.uniform(0, 0.05)))


@settings(max_examples=12, deadline=None)
@given(instances())
def test_exact_optimum_equals_brute_force_over_permutations(instance):
    x, Y, lam, D, alpha, beta = instance
    best = optimal_order(x, Y, lam, D, alpha, beta)
    brute = max(order_reward(x, Y, lam, D, alpha, beta, p)
                for p in itertools.permutations(range(len(Y))))
    assert best.reward == pytest.approx(brute, rel=1e-12)
    assert sorted(best.order) == list(range(len(Y)))
    assert order_reward(x, Y, lam, D, alpha, beta, best.order) == pytest.approx(best.reward)


@settings(max_examples=12, deadline=None)
@given(instances(2, 4), st.integers(0, 2**32 - 1))
def test_team_optimum_equals_brute_force_over_assignments_and_orders(instance, seed):
    """Two agents with different starts and speeds: the best over every split of the targets
    and every order of each part, by enumeration."""
    x, Y, lam, D, alpha, beta = instance
    rng = np.random.default_rng(seed)
    starts, V = np.vstack([x, rng.uniform(0, 100, 2)]), np.array([1.0, rng.uniform(0.5, 2.0)])
    m = len(Y)
    brute = -np.inf
    for assign in itertools.product(range(2), repeat=m):
        parts = [[i for i in range(m) if assign[i] == a] for a in range(2)]
        brute = max(brute, sum(
            max(order_reward(starts[a], Y, lam, D, alpha, beta, p, V[a])
                for p in itertools.permutations(parts[a])) for a in range(2)))
    best = optimal_team(starts, Y, lam, D, alpha, beta, V)
    assert best.reward == pytest.approx(brute, rel=1e-12)
    assert sorted(i for order in best.orders for i in order) == list(range(m))
    assert sum(order_reward(starts[a], Y, lam, D, alpha, beta, best.orders[a], V[a])
               for a in range(2)) == pytest.approx(best.reward)


def test_some_states_keep_several_pareto_labels_and_the_optimum_is_exact():
    """Urgent target A and a cheap target B near the start: at the state ({A, B, C}, C), B-A-C
    arrives earlier but A-B-C has more reward, so neither label dominates and the search keeps
    both (more labels than states); the result still equals brute force."""
    x = np.array([0.0, 0.0])
    Y = np.array([[0.0, 10.0], [3.0, 0.0], [10.0, 10.0], [100.0, 100.0]])
    lam, D = np.array([50.0, 1.0, 1.0, 1.0]), np.array([15.0, 1000.0, 1000.0, 1000.0])
    best = optimal_order(x, Y, lam, D, 1.0, 0.0)
    m = len(Y)
    assert best.labels > m * 2 ** (m - 1)
    brute = max(order_reward(x, Y, lam, D, 1.0, 0.0, p) for p in itertools.permutations(range(m)))
    assert best.reward == pytest.approx(brute, rel=1e-12)
    assert best.order[0] == 0  # the urgent target first


@settings(max_examples=6, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 3))
def test_lookahead_reward_never_exceeds_the_exact_optimum(seed, depth):
    rng = np.random.default_rng(seed)
    Y = rng.uniform(0, 300, (6, 2))
    lam = rng.uniform(2, 12, 6)
    mission = reward_mission(Y, lam, 800.0, 1, "check")
    got = run_mrcp(mission, Crh(lookahead=depth)).summary["total_reward"]
    best = optimal_order(np.array(mission.base), Y, lam, 800.0).reward
    assert got <= best * (1 + 1e-7)  # the model's capture radius is 1e-9 of the space


def path_cost(C, o):
    return float(C[o[:-1], o[1:]].sum())


@settings(max_examples=30, deadline=None)
@given(st.integers(2, 9), st.integers(0, 2**32 - 1))
def test_two_opt_path_is_a_local_optimum_never_worse_than_its_start(L, seed):
    """Asymmetric costs: the result keeps the first node, is a permutation, costs no more than
    the start, and no single segment reversal lowers it (checked by brute force)."""
    rng = np.random.default_rng(seed)
    C = rng.uniform(0, 10, (L, L))
    start = np.concatenate(([0], rng.permutation(np.arange(1, L))))
    o = two_opt_path(C, start)
    assert o[0] == 0 and sorted(o.tolist()) == list(range(L))
    assert path_cost(C, o) <= path_cost(C, start) + 1e-12
    for i, j in itertools.combinations(range(L), 2):
        if j >= i + 2:
            q = o.copy()
            q[i + 1:j + 1] = q[i + 1:j + 1][::-1]
            assert path_cost(C, q) >= path_cost(C, o) - 1e-9


def or_opt_moves(o, longest=3):
    """Every Or-opt move of the open path o, by brute force: a run of 1..longest nodes after
    the first, forward or reversed, put after another node of the rest."""
    L = len(o)
    for s in range(1, longest + 1):
        for i in range(1, L - s + 1):
            rest = np.delete(o, np.arange(i, i + s))
            for run in (o[i:i + s], o[i:i + s][::-1]):
                for at in range(len(rest)):
                    yield np.concatenate((rest[:at + 1], run, rest[at + 1:]))


@settings(max_examples=30, deadline=None)
@given(st.integers(2, 9), st.integers(0, 2**32 - 1))
def test_or_opt_path_is_a_local_optimum_never_worse_than_its_start(L, seed):
    """Asymmetric costs: Or-opt keeps the first node, returns a permutation no costlier than its
    start, and no move of a run of up to 3 nodes lowers it (brute force); the alternation with
    2-opt is a local optimum of both."""
    rng = np.random.default_rng(seed)
    C = rng.uniform(0, 10, (L, L))
    start = np.concatenate(([0], rng.permutation(np.arange(1, L))))
    for refine in (or_opt_path, two_opt_or_opt_path):
        o = refine(C, start)
        assert o[0] == 0 and sorted(o.tolist()) == list(range(L))
        assert path_cost(C, o) <= path_cost(C, start) + 1e-12
        assert min((path_cost(C, q) for q in or_opt_moves(o)), default=np.inf) >= path_cost(C, o) - 1e-9
    assert np.array_equal(two_opt_path(C, o), o)


def test_refined_reward_to_go_tours_cost_no_more_than_the_greedy_ones():
    """On a 25-target mission, every tour the 2-opt and the 2-opt + Or-opt planners score has
    a travel cost at most the greedy tour's (same first target, same members)."""
    Y = np.random.default_rng(11).uniform(0, 300, (25, 2))
    mission = reward_mission(Y, np.full(25, 5.0), 300.0, 2, "check")
    view = MrcpView(MrcpSystem(mission, 0))
    greedy = Planner(CrhParams())
    refined = [Planner(CrhParams(refine=mode)) for mode in ("2opt", "2opt-oropt")]
    for planner in (greedy, *refined):
        planner.load(view)
    rng = np.random.default_rng(3)
    for _ in range(20):
        members = rng.random(25) < 0.6
        first = int(rng.choice(np.flatnonzero(members)))
        g = greedy.tour(first, members)[0]
        for planner in refined:
            r = planner.tour(first, members)[0]
            assert r[0] == g[0] == first and sorted(r) == sorted(g)
            assert path_cost(planner.cost, r) <= path_cost(greedy.cost, g) + 1e-9


@pytest.mark.parametrize("refine", ["2opt", "2opt-oropt"])
def test_refine_is_checked_and_runs_end_to_end(refine):
    with pytest.raises(ValueError, match="refine"):
        CrhParams(refine="3opt")
    mission = table_2_3_missions("clustered", 1)[0]
    s = run_mrcp(mission, Crh(lookahead=1, refine=refine)).summary
    assert s["collected"] == 20 and s["complete"]


def test_time_driven_crh_makes_more_decisions_than_event_driven():
    """On the same mission a short period re-solves many more times than the event-driven
    controller, whose decisions come only at events (Section 2.4.3)."""
    mission = table_2_3_missions("uniform", 1)[0]
    event = run_mrcp(mission, Crh(lookahead=1)).summary
    timed = run_mrcp(mission, Crh(lookahead=1, replan="time", period=5.0)).summary
    assert timed["replans"] > 3 * event["replans"]
    assert timed["collected"] == event["collected"] == 20


@pytest.mark.parametrize("name, columns", [
    ("figure-2.13", {"instance", "lookahead", "reward", "optimal", "gap_pct", "is_optimal",
                     "decisions"}),
    ("table-2.3", {"layout", "mission", "reward_gamma_0", "reward_gamma_0.3",
                   "mission_time_gamma_0", "mission_time_gamma_0.3", "change_pct",
                   "thesis_reward_gamma_0", "thesis_reward_gamma_0.3"}),
    ("event-vs-time-crh", {"mission", "mode", "period", "decisions", "total_reward"}),
])
def test_quick_experiments_produce_their_columns(tmp_path, name, columns):
    out = get(name).fn(tmp_path, True)
    assert columns <= set(out.table.columns)
    assert all((tmp_path / f).is_file() for f in out.figures)
    if name == "figure-2.13":  # the thesis's one instance is per depth, beside our means, not per row
        assert not any(c.startswith("thesis_") for c in out.table.columns)
        depths = pd.read_csv(tmp_path / "figure-2.13-depths.csv")
        assert depths["lookahead"].tolist() == [1, 2, 3] and depths["thesis_reward"].tolist()[2] == 92.5253
        assert depths["thesis_gap_pct"].iloc[0] == pytest.approx(100 * (92.7436 - 92.6683) / 92.7436)
        assert (out.table["reward"] <= out.table["optimal"] * (1 + 1e-7)).all()
        assert np.allclose(out.table["visit_tree_reward"], out.table["optimal"], rtol=1e-7)
    if name == "event-vs-time-crh":
        event = out.table[out.table["mode"] == "event"]["decisions"].iloc[0]
        timed = out.table[out.table["mode"].str.startswith("time")]
        assert len(timed) == 2 and (timed["decisions"] >= event).all()
        assert "event h=H" in set(out.table["mode"])
    if name == "table-2.3":  # the page's comparison with the thesis is computed from the table
        ours = out.table[out.table["layout"] == "clustered"]
        change = 100.0 * (ours["reward_gamma_0.3"].mean() / ours["reward_gamma_0"].mean() - 1.0)
        better = int((ours["reward_gamma_0.3"] > ours["reward_gamma_0"]).sum())
        assert f"mean reward by\n{change:+.1f}% and raises it on {better} of 1 missions" in out.markdown
        assert out.notes == [f"gamma = 0.3 changes the clustered missions' mean reward by {change:+.1f}% here, "
                             "the thesis's by +52.4%; the page says why they differ."]
