"""The reverse-mode IPA estimator (policies/ipa_adjoint.py) and the transposes it is built from.

Each transpose is checked against the forward operation it stands for (sum omega . A f =
sum (A^T omega) . f for random f); the estimator against the forward one on missions that
exercise what the 50 random pairs of test_ipa.py do not: ellipse sequences (kinks, the dJ3
mesh graded deeper), stochastic inflow (xi+ events with a sloped rate), Chapter 3's objective
without a base, and a waypoint agent beside a curve.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from analysis.experiments import with_stochastic_inflow
from analysis.experiments_optimized import HARMONICS, load_example
from des import quadrature
from models.motion import CurveMotion, Ellipse, FourierCurve
from policies.ipa import simulate_with_gradient
from policies.optimize import starting_mission


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), cuts=st.integers(0, 6), outputs=st.integers(1, 40))
def test_running_adjoint_is_the_transpose_of_the_running_integral(seed, cuts, outputs):
    rng = np.random.default_rng(seed)
    a, b = rng.uniform(-2.0, 2.0), rng.uniform(2.1, 6.0)
    edges = np.unique(np.concatenate((quadrature._edges(a, b, 1.0, 3), rng.uniform(a, b, cuts))))
    f = rng.normal(size=(edges.size - 1, quadrature.ORDER))
    ts = np.sort(np.append(rng.uniform(a, b, outputs), b))
    omega = rng.normal(size=ts.size)
    W = quadrature.running_adjoint(edges, omega, ts)
    F = quadrature.CellTable(f, edges, quadrature.ORDER)(ts)
    assert W.shape == f.shape
    assert (W * f).sum() == pytest.approx(omega @ F, rel=1e-12, abs=1e-12 * np.abs(omega).sum())


def test_running_adjoint_on_a_rules_own_panels_transposes_running():
    a, b = 0.5, 3.7
    t, _ = quadrature.nodes(a, b, 1.0)
    values = np.cos(2.0 * t) + t**2
    omega = np.random.default_rng(1).normal(size=t.size + 1)
    W = quadrature.running_adjoint(quadrature._edges(a, b, 1.0, quadrature.GRADING_LEVELS), omega, np.append(t, b))
    assert W.ravel() @ values == pytest.approx(omega @ quadrature.running(values, a, b, 1.0), rel=1e-13)


@pytest.mark.parametrize("shape", [
    Ellipse((5.0, 5.0), (3.0, 1.2), 0.4),
    FourierCurve((1.0, 1.0), (2.5, 0.6), (2.2, 0.4), (0.3, 1.1), (2.0, 0.2), (5.0, 5.0)),
])
@pytest.mark.parametrize("exact", [True, False])
def test_dposition_weighted_contracts_dposition(shape, exact):
    motion = CurveMotion(shape, 0.8)
    rng = np.random.default_rng(2)
    t = np.sort(rng.uniform(0.0, 3.0 * motion.lap_time, 300))  # over laps: the lap term of dS/dTheta
    G = rng.normal(size=(t.size, 2))
    expected = np.einsum("nk,nkp->p", G, motion.dposition(t, exact))
    scale = np.abs(expected).max()
    np.testing.assert_allclose(motion.dposition_weighted(t, G, exact), expected, rtol=0, atol=1e-13 * scale)
    halves = [motion.phase(t[:100]), motion.phase(t[100:])]  # kept phases, joined in order
    np.testing.assert_allclose(motion.dposition_weighted(t, G, exact, phase=CurveMotion.join_phases(halves)),
                               expected, rtol=0, atol=1e-13 * scale)


def test_weighted_sum_is_the_weighted_sum_of_the_table():
    table = quadrature.CellTable(lambda x: np.stack((np.sin(x), x * np.cos(3 * x)), axis=-1), np.linspace(0, 4, 33), 10)
    rng = np.random.default_rng(3)
    located = table.locate(rng.uniform(0.0, 4.0, 500))
    c = rng.normal(size=500)
    np.testing.assert_allclose(table.weighted_sum(located, c), c @ table.at(located), rtol=1e-13)


def _examples():
    case_i = load_example("case-i.toml")
    fourier = starting_mission(case_i, "fourier", HARMONICS)
    mixed = dataclasses.replace(fourier, agents=(fourier.agents[0], case_i.agents[1]))  # a curve and waypoints
    return {
        "ellipse sequences": starting_mission(load_example("case-iii.toml"), "ellipses", ellipses=2),
        "stochastic inflow": with_stochastic_inflow(starting_mission(load_example("case-iii.toml"), "fourier",
                                                                     HARMONICS)),
        "chapter 3 (P3.2, no base)": load_example("chapter3-case1.toml"),
        "waypoints beside a curve": mixed,
    }


@pytest.mark.parametrize("name", list(_examples()))
@pytest.mark.parametrize("exact", [True, False])
def test_the_sweeps_agree_on_the_examples(name, exact):
    mission = _examples()[name]
    run, adjoint = simulate_with_gradient(mission, seed=3, exact=exact)
    _, forward = simulate_with_gradient(mission, seed=3, exact=exact, sweep="forward")
    g = forward.gradient()
    assert len(run.events) > 5 and np.abs(g).max() > 0.0
    assert np.abs(adjoint.gradient() - g).max() <= 1e-12 * np.abs(g).max()
    assert np.array_equal(adjoint._sweep(), adjoint._sweep())  # the sweep leaves the tape as recorded


def test_an_unknown_sweep_is_refused():
    with pytest.raises(ValueError, match="sweep"):
        simulate_with_gradient(load_example("chapter3-case1.toml"), sweep="sideways")


@pytest.mark.parametrize("motion", [
    {"kind": "ellipse", "center": [5, 5], "axes": [1.0, 0.8], "orientation": 0.3},
    {"kind": "ellipses", "ellipses": [{"center": [5, 5], "axes": [1.0, 0.8], "orientation": 0.3}]},
])
def test_a_run_without_events_has_the_forward_gradient(motion):
    # no event at all (the queue starts full, the path meets no disk): the sweep evaluates
    # the motions at no time, which every motion must answer with empty arrays
    from models.mission import mission_from_dict
    mission = mission_from_dict({
        "kind": "harvesting", "horizon": 0.25, "space": [[0, 10], [0, 10]],
        "base": {"position": [1, 1], "range": 0.3},
        "targets": [{"position": [9, 9], "range": 0.3, "collect_rate": 5.0, "initial": 1.0,
                     "arrival": {"kind": "constant", "rate": 0.5}}],
        "agents": [{"deliver_rate": 5.0, "motion": motion}]})
    run, adjoint = simulate_with_gradient(mission)
    forward = simulate_with_gradient(mission, sweep="forward")[1].gradient()
    assert len(run.events) == 0 and np.abs(forward).max() > 0.0
    assert np.abs(adjoint.gradient() - forward).max() <= 1e-12 * np.abs(forward).max()
