"""The original CRH (thesis Section 2.3, ``policies/crh_original.py``) and its experiments:
closed forms of its objective, the search against dense grids, straight-line collection,
determinism, the symmetric oscillation of Figure 2.14, table-2.2's columns and the CLI."""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from analysis.cli import main
from analysis.experiments_crh_original import (
    compare,
    heading_reversals,
    symmetric_mission,
    table_2_2,
    table_2_2_mission,
)
from models.mission import load_mission
from models.mrcp import run_mrcp
from models.mrcp_spec import MrcpMissionSpec, RewardAgentSpec, RewardTargetSpec
from policies import make_policy
from policies.crh import Crh
from policies.crh_original import (
    MAX_ROUNDS,
    CrhOriginal,
    OriginalParams,
    Snapshot,
    heading_starts,
    maximize_headings,
    proximity,
)
from policies.crh_terms import planning_horizon

SPACE = ((0.0, 100.0), (0.0, 100.0))
EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "mrcp-random.toml"


def snapshot(P, Y, lam, D, t=0.0) -> Snapshot:
    P, Y = np.asarray(P, float), np.asarray(Y, float)
    V, s = np.ones(len(P)), np.zeros(len(Y))
    return Snapshot(t, planning_horizon(P, V, Y, s), P, V, Y, s, np.asarray(lam, float),
                    np.asarray(D, float), np.ones(len(Y)), np.zeros(len(Y)), 0.0)


def search(snap: Snapshot) -> tuple[np.ndarray, float]:
    """The controller's search (default parameters) on one decision's objective."""
    p = OriginalParams()
    return maximize_headings(lambda U: snap.expected_reward(U, p.delta, p.b),
                             heading_starts(snap, p.grid), math.pi / p.grid, p.tol, p.polish)


# -- the objective ------------------------------------------------------------------------------


def test_proximity_is_a_probability_over_the_two_nearest_agents():
    rng = np.random.default_rng(3)
    c = rng.uniform(1.0, 50.0, (2, 7))
    assert np.allclose(proximity(c, 0.0, 2).sum(0), 1.0)  # (2.10)-(2.11) with Delta = 0
    c3 = rng.uniform(1.0, 50.0, (3, 7))
    p = proximity(c3, 0.0, 2)
    far = np.argmax(c3, axis=0)
    assert np.all(p[far, np.arange(7)] == 0.0) and np.allclose(p.sum(0), 1.0)
    near = np.array([[1.0], [9.0]])  # delta = 0.1 <= Delta = 0.2: full responsibility
    assert proximity(near, 0.2, 2)[:, 0].tolist() == [1.0, 0.0]
    assert np.all(proximity(c[:1], 0.0, 2) == 1.0)  # one agent is responsible for everything


def test_expected_reward_is_the_lower_bound_closed_form():
    snap = snapshot([[10.0, 10.0]], [[40.0, 50.0], [80.0, 20.0]], [10.0, 4.0], [200.0, 150.0])
    u = 0.7
    x = np.array([10.0, 10.0]) + snap.H * np.array([math.cos(u), math.sin(u)])
    tau = snap.H + np.hypot(*(snap.Y - x).T)  # (2.13) at unit speed
    want = float((snap.lam * (1.0 - tau / snap.D)).sum())
    assert snap.expected_reward(np.array([[u]]), 0.0, 2)[0] == pytest.approx(want, rel=1e-12)


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 5))
def test_one_agent_search_beats_a_dense_heading_grid(seed, m):
    rng = np.random.default_rng(seed)
    snap = snapshot(rng.uniform(0, 100, (1, 2)), rng.uniform(0, 100, (m, 2)),
                    rng.uniform(1, 10, m), rng.uniform(100, 400, m))
    _, best = search(snap)
    grid = np.linspace(0.0, 2 * math.pi, 3600, endpoint=False)[:, None]
    assert best >= snap.expected_reward(grid, 0.0, 2).max() - 1e-9


@pytest.mark.parametrize("seed", range(6))
def test_two_agent_search_beats_a_coarse_joint_grid(seed):
    rng = np.random.default_rng(100 + seed)
    snap = snapshot(rng.uniform(0, 100, (2, 2)), rng.uniform(0, 100, (5, 2)),
                    rng.uniform(1, 10, 5), rng.uniform(100, 400, 5))
    _, best = search(snap)
    a = np.linspace(0.0, 2 * math.pi, 90, endpoint=False)
    grid = np.stack(np.meshgrid(a, a), -1).reshape(-1, 2)
    assert best >= snap.expected_reward(grid, 0.0, 2).max() - 1e-9


def test_the_search_is_deterministic_and_keeps_the_default_on_ties():
    # Every target is worthless (past its deadline): J = 0 everywhere, so the default start
    # (each agent toward its nearest free target) is kept.
    snap = snapshot([[0.0, 0.0], [1.0, 0.0]], [[0.0, 10.0], [1.0, -10.0]], [1.0, 1.0],
                    [1.0, 1.0], t=5.0)
    u, value = search(snap)
    assert value == 0.0
    assert u[0] == pytest.approx(math.pi / 2) and u[1] == pytest.approx(-math.pi / 2)



def test_the_search_stops_after_max_rounds_on_an_objective_that_keeps_rising():
    # a ridge along which the reward rose ~1e-9 a move kept one decision going for hours
    calls = []

    def rising(U):
        calls.append(len(U))
        assert len(calls) <= 5 * MAX_ROUNDS, "the search has no cap"
        return np.full(len(U), float(len(calls)))  # every later evaluation is better

    u, value = maximize_headings(rising, np.zeros((3, 2)), math.pi / 16, 1e-7, 2)
    assert len(calls) == MAX_ROUNDS + 1 and value == MAX_ROUNDS + 1


# -- the controller in the simulator -------------------------------------------------------------


def test_one_agent_flies_straight_to_one_target_and_collects_it_at_d_over_v():
    start, y = (10.0, 10.0), (70.0, 50.0)
    mission = MrcpMissionSpec(space=SPACE, base=start,
                              targets=(RewardTargetSpec(y, 10.0, 200.0),),
                              agents=(RewardAgentSpec(start, speed=2.0),))
    policy = CrhOriginal()
    run = run_mrcp(mission, policy)
    d = math.dist(start, y) - run.system.min_radius  # a point target's capture radius (1e-9 of the side)
    assert run.system.collected_at[0] == pytest.approx(d / 2.0, rel=1e-12)
    assert run.summary["total_reward"] == pytest.approx(10.0 * (1 - d / 2.0 / 200.0), rel=1e-9)
    heading = math.atan2(y[1] - start[1], y[0] - start[0])
    before = [k for k in policy.decisions if k.open == 1]
    assert all(k.headings[0] == pytest.approx(heading, abs=1e-6) for k in before)
    # action horizon h_k = H_k / 2 until H_k <= r: the horizons halve
    H = [k.H for k in before]
    assert all(b == pytest.approx(a / 2, rel=1e-6) for a, b in itertools.pairwise(H))
    assert H[-1] <= policy.r < H[-2]


def test_no_zeno_decisions_when_an_agent_hedges_beside_a_target():
    # Mission 11 of table-2.2: with the thesis's h_k = H_k for H_k <= r an agent hovered
    # within 1e-9 of a target, deciding thousands of times in 1e-9 time units.
    policy = CrhOriginal()
    run = run_mrcp(table_2_2_mission(11), policy)
    assert run.summary["complete"] and run.summary["replans"] < 500
    assert all(k.h >= min(k.H / 2, policy.r) for k in policy.decisions)


def test_a_run_is_a_pure_function_of_mission_and_seed():
    mission = symmetric_mission()
    a, b = run_mrcp(mission, CrhOriginal()), run_mrcp(mission, CrhOriginal())
    assert a.summary["total_reward"] == b.summary["total_reward"]
    assert all(np.array_equal(p, q) for p, q in zip(a.paths, b.paths))


def test_figure_2_14_the_original_oscillates_the_new_one_collects_all():
    table, runs = compare(symmetric_mission(), {"original": CrhOriginal(), "new": Crh()})
    orig, new = table.iloc[0], table.iloc[1]
    assert orig["collected"] == 0 and orig["reversals"] >= 10  # measured: 16 in 18 decisions
    assert new["collected"] == 3 and new["reversals"] == 0
    assert heading_reversals(runs[1][0]) == [0]


def test_time_driven_variant_re_solves_every_period():
    policy = CrhOriginal(replan="time", period=4.0)
    run = run_mrcp(symmetric_mission(), policy)
    times = [k.time for k in policy.decisions]
    assert np.allclose(np.diff(times), 4.0)
    assert run.summary["event_counts"]["collected"] == 0  # still trapped by the symmetry


def test_bad_parameters_name_the_field():
    with pytest.raises(ValueError, match="^lookahead: does not apply"):
        make_policy("crh-original", lookahead=2)
    with pytest.raises(ValueError, match="^delta: must be in"):
        CrhOriginal(delta=0.5)
    with pytest.raises(ValueError, match="^period: "):
        CrhOriginal(replan="time")
    for b in (1, 2.5, True):  # b = 1 would make every p (2.11) zero: no agent owns a target
        with pytest.raises(ValueError, match="^b: must be an integer >= 2"):
            CrhOriginal(b=b)
        with pytest.raises(ValueError, match="^b: must be an integer >= 2"):
            Crh(b=b)


# -- experiments and CLI ---------------------------------------------------------------------------


def test_table_2_2_quick_has_the_columns(tmp_path):
    out = table_2_2(tmp_path, quick=True)
    assert list(out.table.columns) == [
        "mission", "original_reward", "original_time", "crh3_reward", "crh3_time",
        "thesis_original_reward", "thesis_original_time", "thesis_crh3_reward",
        "thesis_crh3_time"]
    assert out.table["mission"].tolist() == [1, 2]
    assert "thesis 26.26 over its 10" in out.markdown and "(thesis 443 vs 479" in out.markdown
    assert (tmp_path / "table-2.2-200.csv").is_file()
    assert all((tmp_path / f).is_file() for f in out.figures)


def test_the_thesis_average_row_is_its_rows_mean_but_for_the_three_step_time():
    # the page quotes Table 2.2's printed Average row; only its 479 differs from its rows' mean
    from analysis.experiments_crh_original import THESIS_AVERAGE_2_2, THESIS_TABLE_2_2
    gap = np.abs(np.mean(THESIS_TABLE_2_2, axis=0) - THESIS_AVERAGE_2_2)
    assert np.all(gap[:3] < [0.01, 1.0, 0.01])  # rewards printed to 0.01, times to 1
    assert gap[3] > 2.0


def test_cli_simulates_the_original_crh(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", str(EXAMPLE), "--out", str(out), "--policy", "crh-original",
                 "--delta", "0.1"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    for key in ("total_reward", "mission_time", "collected", "tours", "replans"):
        assert key in summary
    assert summary["policy"] == "crh-original" and summary["params"] == {"delta": 0.1}
    assert summary["collected"] == sum(len(t) for t in summary["tours"])
    bad = tmp_path / "bad"
    assert main(["simulate", str(EXAMPLE), "--out", str(bad), "--policy", "crh-original",
                 "--lookahead", "2"]) == 2
    err = capsys.readouterr().err
    assert "--lookahead: does not apply to the original CRH" in err and err.count("\n") == 1
    assert not bad.exists()


def test_a_threshold_longer_than_a_crossing_of_the_space_is_refused():
    """h_k = r when H_k <= r: an r beyond the time to cross the space flies past every target
    (a run with r = inf stopped with 2 of 11 targets collected)."""
    m = load_mission(EXAMPLE)
    with pytest.raises(ValueError, match=r"^threshold: at most .* 66\.6667, got 100"):
        run_mrcp(m, CrhOriginal(threshold=100.0))
    with pytest.raises(ValueError, match=r"^threshold: must be finite"):
        CrhOriginal(threshold=math.inf)
    assert run_mrcp(m, CrhOriginal(threshold=60.0)).summary["replans"] > 0
