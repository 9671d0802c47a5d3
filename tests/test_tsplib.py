"""TSPLIB reader and distances, reference tours, and the tours of table-2.1 (Section 2.6)."""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from analysis.experiments import ExperimentError
from analysis.experiments_mrcp import TABLE_2_1_INSTANCES, crh_tour, euclidean, tsplib_dir
from models.tsplib import (
    BUNDLED,
    TspInstance,
    collection_times,
    distance_matrix,
    is_closed_tour,
    read_tour,
    read_tsp,
    tour_length,
)
from policies.tsp_reference import latency_two_opt, nearest_neighbour, two_opt

FOLDER = tsplib_dir()
PUBLISHED = {"berlin52": 7542, "eil51": 426, "st70": 675, "kroA100": 21282, "pr76": 108159,
             "rd100": 7910, "eil76": 538, "kroC100": 20749, "att48": 10628}


def test_bundled_instances_are_tsplib_files_unchanged():
    """Every shipped file has the SHA-256 its README lists, and every Table 2.1 instance is there."""
    listed = dict((name, digest) for digest, name in
                  re.findall(r"^([0-9a-f]{64})  (\S+)$", (BUNDLED / "README.md").read_text(), re.M))
    shipped = {path.name for path in BUNDLED.iterdir()} - {"README.md"}
    assert shipped == set(listed)
    assert {f"{name}.tsp" for name in TABLE_2_1_INSTANCES} <= shipped
    for name, digest in listed.items():
        assert hashlib.sha256((BUNDLED / name).read_bytes()).hexdigest() == digest, name


def test_tsplib_folder_override(tmp_path: Path, monkeypatch):
    monkeypatch.delenv("EDMAS_TSPLIB", raising=False)
    assert tsplib_dir() == BUNDLED
    monkeypatch.setenv("EDMAS_TSPLIB", str(tmp_path))
    with pytest.raises(ExperimentError, match="^EDMAS_TSPLIB: .* has no att48.tsp"):
        tsplib_dir()
    (tmp_path / "att48.tsp").write_bytes((BUNDLED / "att48.tsp").read_bytes())
    assert tsplib_dir() == tmp_path


@pytest.mark.parametrize("name", sorted(PUBLISHED))
def test_opt_tour_lengths_match_tsplib(name):
    instance = read_tsp(FOLDER / f"{name}.tsp")
    tour = read_tour(FOLDER / f"{name}.opt.tour")
    assert is_closed_tour(tour, instance.dimension)
    assert tour_length(distance_matrix(instance), tour) == PUBLISHED[name]


def test_att48_under_euc_2d_is_the_thesis_number():
    instance = read_tsp(FOLDER / "att48.tsp")
    assert instance.edge_weight_type == "ATT"
    tour = read_tour(FOLDER / "att48.opt.tour")
    assert tour_length(distance_matrix(instance, "EUC_2D"), tour) == 33522


def test_distance_functions_round_as_tsplib_defines():
    inst = TspInstance("t", np.array([[0.0, 0.0], [3.0, 4.5], [0.0, 10.0]]), "EUC_2D")
    D = distance_matrix(inst)
    assert D[0, 1] == 5.0  # nint(5.408) = 5
    assert D[0, 2] == 10.0
    att = distance_matrix(inst, "ATT")
    # r = sqrt(100 / 10) = 3.1623, t = 3 < r -> 4 ; r = sqrt(29.25 / 10) = 1.71, t = 2 >= r -> 2
    assert att[0, 2] == 4.0 and att[0, 1] == 2.0
    assert np.array_equal(D, D.T) and np.all(np.diag(D) == 0)


def test_reader_reports_bad_files(tmp_path: Path):
    bad = tmp_path / "x.tsp"
    bad.write_text("NAME : x\nEDGE_WEIGHT_TYPE : GEO\nNODE_COORD_SECTION\n1 0 0\nEOF\n")
    with pytest.raises(ValueError, match="GEO"):
        read_tsp(bad)
    bad.write_text("NAME : x\n")
    with pytest.raises(ValueError, match="no NODE_COORD_SECTION"):
        read_tsp(bad)


def test_reference_tours_are_closed_and_2opt_only_improves():
    rng = np.random.default_rng(0)
    inst = TspInstance("r", rng.uniform(0, 1000, (60, 2)), "EUC_2D")
    D = distance_matrix(inst)
    nn = nearest_neighbour(D)
    better = two_opt(D, nn)
    assert is_closed_tour(nn, 60) and is_closed_tour(better, 60) and better[0] == 0
    assert tour_length(D, better) < tour_length(D, nn)
    # a 2-opt local optimum: no improving exchange is left
    n = len(better)
    for i in range(n - 1):
        for j in range(i + 2, n):
            a, b, c, d = better[i], better[i + 1], better[j], better[(j + 1) % n]
            assert D[a, b] + D[c, d] <= D[a, c] + D[b, d] + 1e-9


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10**6), n=st.integers(3, 9))
def test_latency_two_opt_ends_at_a_local_optimum_of_the_collection_times(seed, n):
    # against brute force: a path through every node from node 0, no worse than its start, and
    # no segment reversal left that lowers the sum of collection times
    rng = np.random.default_rng(seed)
    E = euclidean(TspInstance("r", rng.uniform(0, 100, (n, 2)), "EUC_2D"))
    start = np.r_[0, 1 + rng.permutation(n - 1)]
    path = latency_two_opt(E, start)
    total = collection_times(E, path).sum()
    assert path[0] == 0 and is_closed_tour(path, n)
    assert total <= collection_times(E, start).sum() + 1e-9
    for a in range(n - 2):
        for b in range(a + 2, n):
            moved = np.r_[path[:a + 1], path[a + 1:b + 1][::-1], path[b + 1:]]
            assert collection_times(E, moved).sum() >= total * (1 - 1e-12)


@pytest.mark.parametrize("name", TABLE_2_1_INSTANCES)
def test_table_2_1_tours_are_closed_tours_through_every_city(name):
    instance = read_tsp(FOLDER / f"{name}.tsp")
    side = float(np.ptp(instance.coords, axis=0).max())
    for lookahead, sensing in ((3, None), (2, 0.2 * side)):
        tour, run = crh_tour(instance, lookahead, sensing)
        assert is_closed_tour(tour, instance.dimension), (lookahead, sensing)
        assert run.summary["complete"] and run.summary["event_counts"]["home"] == 1


def test_a_closed_loop_of_decisions_is_broken():
    # rat99, 2-opt-refined 2-step CRH: re-solving at multiple-immediate-target events used to
    # bounce between two targets and return to the same point every two decisions (8881
    # decisions, mission time 23222); holding the headings for H_k there ends the loop
    instance = read_tsp(FOLDER / "rat99.tsp")
    tour, run = crh_tour(instance, 2, refine="2opt")
    assert is_closed_tour(tour, instance.dimension)
    assert run.summary["cycles_broken"] >= 1
    assert run.summary["replans"] < 3 * instance.dimension
    assert run.summary["mission_time"] < 1.5 * 1211  # TSPLIB's optimum of rat99 (no .opt.tour given)


def test_collection_times_follow_the_straight_legs():
    E = np.array([[0.0, 3.0, 5.0], [3.0, 0.0, 4.0], [5.0, 4.0, 0.0]])
    assert collection_times(E, np.array([0, 1, 2])).tolist() == [3.0, 7.0]
    assert collection_times(E, np.array([0, 2, 1])).tolist() == [5.0, 9.0]


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10**6), n=st.integers(3, 9), lookahead=st.integers(1, 3))
def test_tsp_reward_is_set_by_the_sum_of_collection_times(seed, n, lookahead):
    # table-2.1's reading of the CRH objective: with unit rewards, alpha = 1 and every tau_i < D,
    # the reward (2.4) is n - 1 - sum(tau_i) / D; and no visit is earlier than along straight legs
    # (each capture is up to MIN_RADIUS of the space before the point: the legs start there)
    from models.mrcp import MIN_RADIUS
    from models.tsplib import tsp_mission

    instance = TspInstance("r", np.random.default_rng(seed).uniform(0, 100, (n, 2)), "EUC_2D")
    tour, run = crh_tour(instance, lookahead)
    tau = run.events.loc[run.events["kind"] == "collected", "time"].to_numpy()
    deadline = tsp_mission(instance).targets[0].deadline
    assert tau.size == n - 1 and tau.max() < deadline
    assert run.summary["total_reward"] == pytest.approx(n - 1 - tau.sum() / deadline, rel=1e-12)
    slack = 2 * np.arange(1, n) * MIN_RADIUS * float(np.ptp(instance.coords, axis=0).max())
    assert np.all(tau >= collection_times(euclidean(instance), tour) - slack)


def test_table_2_1_row_relations_on_eil51():
    # what the row's columns must satisfy whatever the CRH does: no closed tour is shorter than
    # the optimum, the latency-improved optimal tour is no worse than the optimal one at the sum
    # of collection times, and each minimum error is over its runs in its metric
    import math

    from analysis.experiments_mrcp import table_2_1_row

    (row,), figures = table_2_1_row("eil51", FOLDER)
    assert list(row)[:6] == ["instance", "optimal", "crh_2step", "crh_3step", "limited_range",
                             "min_error_pct"]  # the leading columns
    optimal = row["optimal"]
    assert optimal == PUBLISHED["eil51"]
    for key in ("crh_2step", "crh_3step", "limited_range", "crh_2opt", "limited_range_2opt",
                "nn_2opt", "optimal_latency_2opt"):
        assert row[key] >= optimal, key
    assert row["sum_tau_optimal_latency_2opt"] <= row["sum_tau_optimal"]
    best = min(row["crh_2step"], row["crh_3step"], row["limited_range"])
    assert row["min_error_pct"] == pytest.approx(100 * (best - optimal) / optimal)
    full = math.floor(min(row["crh_2step_exact"], row["crh_3step_exact"]))
    assert row["min_error_exact_pct"] <= 100 * (full - optimal) / optimal + 1e-12
    # the rounded EUC_2D and the unrounded length of a 51-city tour differ by at most 51 / 2,
    # and cutting to an integer takes off less than 1 more
    assert abs(row["min_error_exact_pct"] - row["min_error_pct"]) <= 100 * (51 / 2 + 1) / optimal
    # each tour figure shows the run of its column
    D = distance_matrix(read_tsp(FOLDER / "eil51.tsp"), "EUC_2D")
    for figure, column in (("table-2.1-tours.png", "crh_3step"),
                           ("table-2.1-limited-tours.png", "limited_range")):
        run, title = figures[figure]
        assert tour_length(D, [0] + [i + 1 for i in run.summary["tours"][0]]) == row[column]
        assert title.endswith(f", {row[column]:.0f}")


def test_table_2_1_notes_name_the_published_optima():
    import pandas as pd

    from analysis.experiments_mrcp import table_2_1_notes

    table = pd.DataFrame({"instance": ["eil51", "rat99", "kroB100"],
                          "optimal_from": ["opt.tour", "TSPLIB table", "TSPLIB table"]})
    notes = table_2_1_notes(table)
    assert "`optimal` of rat99, kroB100: TSPLIB's published optimum" in notes[-1] and "eil51" not in notes[-1]
    assert len(table_2_1_notes(table.iloc[:1])) == 1  # only measured optima: no published input
