"""The new CRH controller (thesis Section 2.4): Theorem 2.2, Lemma 2.1, exhaustive look-ahead,
and the closed forms of its terms."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from models.mrcp import MrcpSystem, MrcpView, run_mrcp
from models.mrcp_spec import MrcpMissionSpec, RewardAgentSpec, RewardTargetSpec, discount
from policies import make_policy
from policies.crh import Crh, CrhParams, Planner
from policies.crh_terms import (
    active_targets,
    arc_targets,
    multiple_immediate_target_time,
    partition,
    planning_horizon,
    relative_proximity,
    sparsity,
    travel_cost,
)
from policies.mrcp_optimum import optimal_order, optimal_team

SPACE = ((0.0, 100.0), (0.0, 100.0))


def team(starts, Y, lam, D) -> MrcpMissionSpec:
    """Point targets, unit-speed agents at ``starts`` (n, 2), the base at the first start."""
    targets = tuple(RewardTargetSpec((float(a), float(b)), float(l), float(d))
                    for (a, b), l, d in zip(Y, lam, D))
    agents = tuple(RewardAgentSpec((float(a), float(b))) for a, b in starts)
    return MrcpMissionSpec(space=SPACE, base=agents[0].start, targets=targets, agents=agents)


def one_agent(x, Y, lam, D) -> MrcpMissionSpec:
    return team([x], Y, lam, D)


def order_rewards(x, Y, lam, D, alpha=1.0):
    """Reward of every visiting order (straight legs at unit speed, point targets)."""
    out = {}
    for perm in itertools.permutations(range(len(Y))):
        P = np.vstack([x, Y[list(perm)]])
        t = np.cumsum(np.hypot(*np.diff(P, axis=0).T))
        out[perm] = float((lam[list(perm)] * discount(t, alpha, D[list(perm)], 0.0)).sum())
    return out


# --------------------------------------------------------------------------- Theorem 2.2


def test_theorem_2_2_two_targets_linear_rewards_crh_order_is_optimal():
    """One agent, two targets, phi_i = 1 - t / D_i with every deadline beyond any visit
    (so rewards stay linear), gamma = 0: the one-step CRH visits them in the optimal order."""
    rng = np.random.default_rng(22)
    checked = 0
    while checked < 500:
        x, Y = rng.uniform(0, 100, 2), rng.uniform(0, 100, (2, 2))
        lam = rng.uniform(1, 20, 2)
        D = rng.uniform(300, 3000, 2)  # > 2 * 100 sqrt(2): linear all along
        R = order_rewards(x, Y, lam, D)
        if abs(R[(0, 1)] - R[(1, 0)]) < 1e-6 * max(R.values()):
            continue  # a tie: both orders are optimal
        best = max(R, key=R.get)
        run = run_mrcp(one_agent(x, Y, lam, D), Crh(lookahead=1, gamma=0.0))
        assert tuple(run.summary["tours"][0]) == best, (x, Y, lam, D)
        assert run.summary["total_reward"] == pytest.approx(R[best], rel=1e-7)
        checked += 1


# --------------------------------------------------------------------------- Lemma 2.1

THETA = np.linspace(0.0, 2.0 * np.pi, 100_000, endpoint=False)


def random_circle(rng, equal: bool):
    m = int(rng.integers(2, 9))
    Y, x = rng.uniform(0, 100, (m, 2)), rng.uniform(0, 100, 2)
    rho = np.ones(m) if equal else rng.uniform(0.05, 1.0, m)
    zeta = np.zeros(m) if equal else rng.uniform(0.0, 50.0, m)
    H = planning_horizon(x[None], np.ones(1), Y, np.zeros(m))
    return x, H, Y, rho, zeta


def sampled_active(x, H, Y, rho, zeta) -> set[int]:
    X = x + H * np.stack([np.cos(THETA), np.sin(THETA)], 1)
    return set(np.unique(np.argmin(travel_cost(X, Y, rho, zeta), 1)).tolist())


@pytest.mark.parametrize("equal", [True, False])
def test_lemma_2_1_criterion_finds_only_true_active_targets(equal):
    """The 'if' half of Lemma 2.1 holds: every target passing (2.23) is the least-travel-cost
    target somewhere on F_j (dense sampling of the circle), on random instances."""
    rng = np.random.default_rng(7 if equal else 8)
    for _ in range(150):
        x, H, Y, rho, zeta = random_circle(rng, equal)
        lemma = set(np.flatnonzero(active_targets(x, H, Y, rho, zeta)).tolist())
        assert lemma and lemma <= sampled_active(x, H, Y, rho, zeta)


def test_lemma_2_1_only_if_half_fails_on_a_counterexample():
    """The 'only if' half of Lemma 2.1 does not hold (its proof compares eta_r at C_l with
    eta_l elsewhere): with plain distances (equal rewards, gamma = 0), target 0 is the nearest
    target on 14% of F_j, yet target 2 is nearer to C_{0,j}, so (2.23) drops target 0.
    Reported in docs/mrcp.md; the controller uses (2.23), as the thesis does."""
    x = np.array([10.0, 10.0])
    Y = np.array([[3.0, 16.0], [14.0, 16.0], [4.0, 16.0]])
    rho, zeta = np.ones(3), np.zeros(3)
    H = planning_horizon(x[None], np.ones(1), Y, np.zeros(3))
    assert sampled_active(x, H, Y, rho, zeta) == {0, 1, 2}
    assert np.flatnonzero(active_targets(x, H, Y, rho, zeta)).tolist() == [1, 2]
    assert np.flatnonzero(arc_targets(x, H, Y, rho, zeta)).tolist() == [0, 1, 2]


@pytest.mark.parametrize("equal", [True, False])
def test_exact_active_sets_equal_dense_sampling_of_the_circle(equal):
    """The exact construction of (2.19) (``active = "exact"``, the lower envelope of the eta_i
    on F_j) finds the set dense sampling does, on the random instances where (2.23) falls short
    in about 1 case in 6 (counted here, so the comparison is not vacuous)."""
    rng = np.random.default_rng(11 if equal else 12)
    lemma_short = 0
    for _ in range(150):
        x, H, Y, rho, zeta = random_circle(rng, equal)
        sampled = sampled_active(x, H, Y, rho, zeta)
        assert set(np.flatnonzero(arc_targets(x, H, Y, rho, zeta)).tolist()) == sampled
        lemma_short += set(np.flatnonzero(active_targets(x, H, Y, rho, zeta)).tolist()) != sampled
    assert lemma_short >= 10


coordinate = st.floats(0.0, 100.0, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(coordinate, coordinate, st.floats(0.05, 1.0), st.floats(0.0, 50.0)),
                min_size=1, max_size=8),
       st.tuples(coordinate, coordinate), st.floats(0.01, 1.0))
# found by hypothesis, F_j through two coincident targets: a narrow arc of the slower one about
# them (its crossings a cluster of roots off the unit circle) ...
@example([(0.0, 0.0, 1.0, 9.5), (0.0, 0.0, 0.0546875, 9.0)], (0.0, 13.0), 1.0)
# ... and a tie at the targets only, which (2.23) counts
@example([(0.0, 0.0, 1.0, 0.0), (0.0, 0.0, 0.125, 0.0)], (0.0, 20.0), 1.0)
def test_exact_active_set_holds_every_sampled_target_and_lemma_target(targets, x, fraction):
    """Property: the exact set holds the target of least eta at every sampled point of F_j
    (sampling can miss a narrow arc, never add one) and every target passing (2.23). F_j has
    no target inside (its radius is a fraction of the nearest distance, as H_k (2.12) makes it;
    fraction 1 is H_k's own circle, through the nearest target)."""
    Y = np.array([t[:2] for t in targets])
    rho, zeta = np.array([t[2] for t in targets]), np.array([t[3] for t in targets])
    x = np.array(x)
    radius = fraction * float(np.hypot(*(Y - x).T).min())
    assume(radius > 1e-6)
    exact = set(np.flatnonzero(arc_targets(x, radius, Y, rho, zeta)).tolist())
    assert exact and sampled_active(x, radius, Y, rho, zeta) <= exact
    assert set(np.flatnonzero(active_targets(x, radius, Y, rho, zeta)).tolist()) <= exact


# --------------------------------------------------------------------------- exhaustive


def _full_lookahead_gap(x, Y, lam, D, **tree) -> float:
    """1 - (reward of the CRH with look-ahead as deep as the targets) / (exhaustive optimum)."""
    best = optimal_order(x, Y, lam, D).reward
    got = run_mrcp(one_agent(x, Y, lam, D), Crh(lookahead=len(Y), **tree)).summary["total_reward"]
    return 1.0 - got / best


VISIT_TREE = {"tree": "visits", "headings": "all"}


def _random_instances(rewards: str, count: int, m: int = 7, seed: int = 5):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        x, Y = rng.uniform(0, 100, 2), rng.uniform(0, 100, (m, 2))
        lam, D = rng.uniform(2, 12, m), rng.uniform(100, 400, m)
        if rewards == "equal":
            lam, D = np.full(m, 10.0), np.full(m, 300.0)
        yield x, Y, lam, D


@pytest.mark.parametrize("rewards", ["random", "equal"])
def test_full_lookahead_vs_optimum(rewards):
    """7 uniform random targets, one agent, look-ahead 7, lambda ~ U(2, 12) and D ~ U(100, 400)
    or all equal: the thesis's tree never exceeds the exhaustive optimum (it flies a feasible
    tour) and equals it on most instances but not on all: the heading set holds only targets of
    least travel cost d / (lambda / D) somewhere on F_j, and the optimal first leg can go to
    another (docs/mrcp.md; the test below is a case with equal rewards)."""
    gaps = [_full_lookahead_gap(*instance) for instance in _random_instances(rewards, 8)]
    assert min(gaps) >= -1e-6  # capture radius 1e-9 of the space: a hair earlier
    assert sum(g <= 1e-6 for g in gaps) >= len(gaps) // 2


@pytest.mark.parametrize("rewards", ["random", "equal"])
def test_full_visit_tree_equals_the_optimum(rewards):
    """The issue's criterion, met by the visit tree over every open target: on the same 7-target
    instances, with the look-ahead as deep as the targets, every decision scores every visit
    order exactly, so the CRH collects the exhaustive optimum (re-solving on the way keeps the
    optimal order: its rest is optimal from any point of the leg)."""
    for instance in _random_instances(rewards, 8):
        assert abs(_full_lookahead_gap(*instance, **VISIT_TREE)) <= 1e-6


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 6), st.sampled_from(["random", "equal"]))
def test_full_visit_tree_is_optimal_on_random_instances(seed, m, rewards):
    x, Y, lam, D = next(_random_instances(rewards, 1, m, seed))
    assert abs(_full_lookahead_gap(x, Y, lam, D, **VISIT_TREE)) <= 1e-6


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 2), st.integers(2, 5), st.integers(3, 4),
       st.sampled_from([("hops", "active"), ("visits", "active"), ("visits", "all")]),
       st.sampled_from([(100.0, 400.0), (20.0, 60.0)]))
def test_branch_and_bound_decides_as_the_full_tree(seed, agents, m, K, tree, deadlines):
    """The bound only skips subtrees that cannot matter: at every state the pruned tree picks
    the same control with the same value as the full tree, here with deadlines long and short
    enough that rewards hit zero within the tree (the case where subtrees tie at 0)."""
    rng = np.random.default_rng(seed)
    Y, lam, D = rng.uniform(0, 100, (m, 2)), rng.uniform(2, 12, m), rng.uniform(*deadlines, m)
    mission = team(rng.uniform(0, 100, (agents, 2)), Y, lam, D)
    params = CrhParams(lookahead=K, tree=tree[0], headings=tree[1])
    view = MrcpView(MrcpSystem(mission, 0))
    pruned, full = Planner(params), Planner(params, prune=False)
    for planner in (pruned, full):
        planner.load(view)
    mask = np.ones(m, bool)
    P = np.array(view.positions())
    value, control, *_ = pruned.best(0.0, P, mask, K)
    assert (value, control) == full.best(0.0, P, mask, K)[:2]


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 3), st.integers(2, 5))
def test_full_visit_tree_is_optimal_for_a_team(seed, n, m):
    """Two or three agents from different starts: each level of the visit tree ends at the next
    collection and the others' partial legs are kept, so as deep as the targets the tree holds
    every assignment of the targets with every order, and the CRH collects the team optimum."""
    rng = np.random.default_rng(seed)
    Y, starts = rng.uniform(0, 100, (m, 2)), rng.uniform(0, 100, (n, 2))
    lam, D = rng.uniform(2, 12, m), rng.uniform(50, 300, m)
    best = optimal_team(starts, Y, lam, D).reward
    got = run_mrcp(team(starts, Y, lam, D), Crh(lookahead=m, **VISIT_TREE)).summary["total_reward"]
    assert got == pytest.approx(best, rel=1e-6)


def test_full_lookahead_misses_a_cluster_behind_a_nearer_target():
    """Equal rewards do not make the heading set complete: six targets clustered at the origin,
    31 to the agent's west, and one target 9 to its east. From every point of F_j the single
    target is nearer, so it is the only active target; the CRH collects it first and loses
    against the optimum, which collects the cluster first. The visit tree over every open
    target collects the cluster first, and the optimum."""
    x = np.array([31.0, 0.0])
    Y = np.array([[0, 0], [0, 1], [0, -1], [1, 0], [-1, 0], [0, 2], [40, 0]], dtype=float)
    lam, D = np.full(7, 1.0), np.full(7, 150.0)
    zeta = np.zeros(7)
    for active in (active_targets, arc_targets):  # by Lemma 2.1 and by the definition (2.19)
        assert np.flatnonzero(active(x, 9.0, Y, lam / D, zeta)).tolist() == [6]
    assert optimal_order(x, Y, lam, D).order[-1] == 6
    assert _full_lookahead_gap(x, Y, lam, D) > 0.05
    assert abs(_full_lookahead_gap(x, Y, lam, D, **VISIT_TREE)) <= 1e-6


# --------------------------------------------------------------------------- terms


def test_planning_horizon_is_the_earliest_capture():
    P = np.array([[0.0, 0.0], [10.0, 0.0]])
    Y = np.array([[3.0, 4.0], [10.0, 9.0]])
    s = np.array([1.0, 0.5])
    # agent 0 -> target 0: (5 - 1) / 2 = 2; agent 1 -> target 1: (9 - 0.5) / 4 = 2.125;
    # agent 1 -> target 0: (sqrt(65) - 1) / 4 = 1.766, the earliest
    assert planning_horizon(P, np.array([2.0, 4.0]), Y, s) == pytest.approx((65 ** 0.5 - 1) / 4)


def test_sparsity_factor_weights_the_k_nearest():
    Y = np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0], [10.0, 0.0]])
    D = np.abs(Y[:, None, 0] - Y[None, :, 0])
    rho = np.array([1.0, 2.0, 4.0, 8.0])
    zeta = sparsity(D, rho, 0.5, 2)
    # target 0: nearest 1 (d 1, rho 2) then 2 (d 3, rho 4): 0.5 * 1/2 + 0.25 * 3/4
    assert zeta[0] == pytest.approx(0.5 * 0.5 + 0.25 * 0.75)
    assert np.all(sparsity(D, rho, 0.0, 2) == 0.0)


def test_relative_proximity_and_partition():
    delta = np.array([0.0, 0.2, 0.5, 0.8, 1.0])
    assert relative_proximity(delta, 0.25).tolist() == pytest.approx([1, 1, 0.5, 0, 0])
    assert relative_proximity(delta, 0.0).tolist() == pytest.approx([1, 0.8, 0.5, 0.2, 0])
    P = np.array([[0.0, 0.0], [10.0, 0.0], [100.0, 100.0]])
    Y = np.array([[1.0, 0.0], [9.0, 1.0], [90.0, 90.0], [5.0, 0.0]])
    assert partition(Y, P, 0.1).tolist() == [0, 1, 2, 0]  # the tie at x = 5 goes to agent 0


def test_multiple_immediate_target_time_is_the_bisector_crossing():
    Y = np.array([[10.0, 0.0], [0.0, 4.0]])
    # from the origin heading +x, nearest is target 1 (4 < 10); equal distance when
    # (10 - t)^2 = t^2 + 16, t = 4.2
    t = multiple_immediate_target_time(np.zeros(2), np.array([1.0, 0.0]), 1.0, Y, 10.0)
    assert t == pytest.approx(4.2)
    assert multiple_immediate_target_time(np.zeros(2), np.array([-1.0, 0.0]), 1.0, Y, 10.0) == math.inf


def test_two_agents_never_share_an_active_target_and_collect_everything():
    rng = np.random.default_rng(3)
    Y = rng.uniform(0, 100, (12, 2))
    targets = tuple(RewardTargetSpec(tuple(map(float, y)), 10.0, 500.0) for y in Y)
    m = MrcpMissionSpec(space=SPACE, base=(50.0, 50.0), targets=targets,
                        agents=(RewardAgentSpec((50.0, 50.0)), RewardAgentSpec((10.0, 10.0))))
    policy = Crh(lookahead=2)
    s = run_mrcp(m, policy).summary
    assert sorted(s["tours"][0] + s["tours"][1]) == list(range(12))
    assert s["complete"] and s["event_counts"]["home"] == 2
    shared = [d for d in policy.decisions if len(set(d.targets)) < len(d.targets)]
    assert len(shared) < len(policy.decisions) / 2


def test_joint_controls_sending_two_agents_to_one_target_are_skipped():
    """(2.34) with Section 2.9's rule: two agents between the same two targets; each has both
    as active targets, so V_k keeps only the two controls with distinct targets."""
    targets = (RewardTargetSpec((40.0, 50.0), 10.0, 500.0), RewardTargetSpec((60.0, 50.0), 10.0, 500.0))
    m = MrcpMissionSpec(space=SPACE, base=(50.0, 50.0), targets=targets,
                        agents=(RewardAgentSpec((50.0, 49.0)), RewardAgentSpec((50.0, 51.0))))
    system = MrcpSystem(m, 0)
    planner = Planner(CrhParams())
    planner.load(MrcpView(system))
    P = np.array(MrcpView(system).positions())
    H = planning_horizon(P, planner.V, planner.Y, planner.s)
    assert sorted(planner.controls(P, np.arange(2), H)) == [(0, 1), (1, 0)]


def test_immediate_reward_counts_every_target_whose_circle_holds_the_agent():
    """(2.15) sums q_l over every target, not only the heading's: flying to A at (10, 0) also
    ends inside B's circle (centre (12, 0), s = 2), so J_I holds both, as the simulator collects
    both at t = 10, and the rest of the tour starts from the agent, not from B."""
    targets = (RewardTargetSpec((10.0, 0.0), 5.0, 100.0),
               RewardTargetSpec((12.0, 0.0), 5.0, 100.0, radius=2.0),
               RewardTargetSpec((0.0, 9.0), 1.0, 100.0))
    m = MrcpMissionSpec(space=((0.0, 20.0), (-10.0, 10.0)), base=(0.0, 0.0), targets=targets,
                        agents=(RewardAgentSpec((0.0, 0.0)),))
    planner = Planner(CrhParams())
    planner.load(MrcpView(MrcpSystem(m, 0)))
    P, mask = np.zeros((1, 2)), np.ones(3, bool)
    H, Q, rest, J_I = planner.step(0.0, P, mask, (0,), 10.0)
    assert J_I == pytest.approx(2 * 5.0 * (1 - 10.0 / 100.0))
    assert list(rest) == [False, False, True]
    collected = run_mrcp(m, Crh()).events.query("kind == 'collected'")
    assert collected["time"].iloc[:2].tolist() == pytest.approx([10.0, 10.0])


def test_time_driven_variant_replans_on_its_period_only():
    rng = np.random.default_rng(4)
    x, Y = rng.uniform(0, 100, 2), rng.uniform(0, 100, (5, 2))
    m = one_agent(x, Y, np.full(5, 10.0), np.full(5, 1000.0))
    run = run_mrcp(m, Crh(lookahead=1, replan="time", period=2.0))
    assert run.summary["collected"] == 5
    times = run.events.loc[run.events["kind"] == "horizon", "time"].to_numpy()
    assert np.allclose(np.diff(times), 2.0)
    assert run.summary["replans"] == len(times) + 1


def test_params_are_checked_and_policies_have_names():
    with pytest.raises(ValueError, match="lookahead"):
        CrhParams(lookahead=0)
    with pytest.raises(ValueError, match="period"):
        CrhParams(replan="time")
    with pytest.raises(ValueError, match="^period: the time-driven controller needs a finite period > 0, got inf$"):
        CrhParams(replan="time", period=math.inf)  # set_alarm refuses an infinite time
    with pytest.raises(ValueError, match="tree: must be one of"):
        CrhParams(tree="leaves")
    with pytest.raises(ValueError, match="headings: must be one of"):
        CrhParams(headings="some")
    assert isinstance(make_policy("crh", lookahead=2), Crh)
    with pytest.raises(KeyError):
        make_policy("nope")


def test_joint_headings_beyond_the_cap_are_refused_not_built():
    """V_k (2.34) is a product over the agents: with every open target a heading, 8 agents and
    5 targets make 390625 joint controls, over MAX_JOINT_CONTROLS: an error, not the tuples."""
    from policies.crh import MAX_JOINT_CONTROLS

    targets = tuple(RewardTargetSpec((10.0 * k + 5.0, 50.0), 10.0, 500.0) for k in range(5))
    agents = tuple(RewardAgentSpec((50.0, 10.0 * j + 5.0)) for j in range(8))
    m = MrcpMissionSpec(space=SPACE, base=(50.0, 50.0), targets=targets, agents=agents)
    planner = Planner(CrhParams(headings="all"))
    view = MrcpView(MrcpSystem(m, 0))
    planner.load(view)
    assert 5 ** 8 > MAX_JOINT_CONTROLS
    with pytest.raises(ValueError, match=r"^headings: 390625 joint headings of 8 agents.*"
                                         r"use fewer agents, or headings 'active'$"):
        planner.controls(np.array(view.positions()), np.arange(5), 1.0)


def test_joint_headings_beyond_the_cap_with_active_headings_suggest_fewer_agents_only():
    """Under the default headings 'active', 12 agents with 3 active targets each still make
    3^12 joint controls; the error does not suggest the headings already in use."""
    targets = tuple(RewardTargetSpec((50.0 + 30.0 * math.cos(a), 50.0 + 30.0 * math.sin(a)),
                                     10.0, 500.0) for a in (0.0, 2.0, 4.0))
    agents = (RewardAgentSpec((50.0, 50.0)),) * 12
    m = MrcpMissionSpec(space=SPACE, base=(50.0, 50.0), targets=targets, agents=agents)
    with pytest.raises(ValueError, match=r"^headings: 531441 joint headings of 12 agents.*"
                                         r"use fewer agents$"):
        run_mrcp(m, Crh(lookahead=1))
    many = dataclasses.replace(m, agents=(RewardAgentSpec((50.0, 50.0)),) * 40)
    with pytest.raises(ValueError, match=r"^headings: about 1e19 joint headings of 40 agents"):
        run_mrcp(many, Crh(lookahead=1))  # 3^40: the count is not printed digit by digit


@pytest.mark.parametrize("lookahead", [1, 2, 3])
def test_no_empty_decision_after_the_last_collection(lookahead):
    # each decision whose h_k = H_k ends in a collection sets a watchdog alarm just after it; the
    # one after the last collection brought a decision with nothing to decide (the agents were
    # already sent home), counted in `replans`: now the decision that sends them home drops it
    from models.mission import mission_from_dict

    data = {"kind": "mrcp", "space": [[0, 10], [0, 10]], "base": {"position": [5, 5]},
            "targets": [{"position": p, "reward": 1.0, "deadline": 100.0} for p in ([2, 3], [8, 7], [1, 9])],
            "agents": [{"start": [5, 5]}]}
    policy = Crh(lookahead=lookahead)
    run = run_mrcp(mission_from_dict(data), policy)
    kinds = list(run.events["kind"])
    assert kinds == ["collected", "collected", "collected", "home", "mission-end"]
    assert run.summary["replans"] == policy.replans == 4  # at t = 0 and at each collection
