"""Sequences of E_j ellipses through the base (thesis Section 4.3, (4.72)-(4.76)):
the mission format, the motion (positions, crossings, ds/dTheta), the penalty M_C C_j and its
gradient (A.34)-(A.41), the IPA gradient against finite differences, the optimizer's search
over E_j and ``edmas optimize --family ellipses``.

Evidence is independent of the code under test: brute-force sampling of positions for the
range crossings, finite differences of positions and of whole re-simulated sample paths for
the derivatives, the implicit equation of the ellipse for the penalty.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from analysis.cli import main
from models.mission import MissionError, dump_toml, load_mission, mission_from_dict
from models.motion import CurveMotion, Ellipse, EllipseSequenceMotion, base_penalty
from models.simulate import simulate
from models.spec import EllipseSequenceSpec
from policies.ipa import simulate_with_gradient
from policies.optimize import ellipse_mask, optimize, search_ellipses, starting_mission
from policies.trajectories import theta_of, with_theta
from test_ipa import _finite_differences

BASE = np.array([5.0, 5.0])
TWO = np.array([[5.0, 6.6, 1.7, 0.9, 1.4], [3.4, 5.2, 1.6, 0.7, 0.1]])  # both pass near BASE


def sequence(theta: np.ndarray, base: np.ndarray = BASE) -> EllipseSequenceMotion:
    return EllipseSequenceMotion([Ellipse(t[:2], t[2:4], t[4]) for t in np.reshape(theta, (-1, 5))],
                                 base, 1.0, 1.0)


def mission_data(ellipses: list[dict], horizon: float = 8.0, **motion) -> dict:
    return {
        "kind": "harvesting", "horizon": horizon, "space": [[0, 10], [0, 10]],
        "base": {"position": BASE.tolist(), "range": 0.6},
        "targets": [{"position": [6.2, 8.1], "range": 0.6, "collect_rate": 5.0, "initial": 1.0,
                     "arrival": {"kind": "constant", "rate": 0.5}},
                    {"position": [2.0, 5.5], "range": 0.6, "collect_rate": 5.0,
                     "arrival": {"kind": "constant", "rate": 0.5}}],
        "agents": [{"deliver_rate": 20.0, "motion": {"kind": "ellipses", "ellipses": ellipses, **motion}}],
    }


TWO_TABLES = [{"center": t[:2].tolist(), "axes": t[2:4].tolist(), "orientation": float(t[4])} for t in TWO]


# ------------------------------------------------------------------------------ mission format


def test_format_round_trip_and_defaults():
    spec = mission_from_dict(mission_data(TWO_TABLES))
    motion = spec.agents[0].motion
    assert isinstance(motion, EllipseSequenceSpec) and len(motion.ellipses) == 2
    assert motion.multiplier == 1.0 and spec.agents[0].start == (5.0, 5.0)  # anchored at the base
    assert mission_from_dict(tomllib.loads(dump_toml(spec))) == spec
    assert theta_of(spec).tolist() == TWO.ravel().tolist()
    assert theta_of(with_theta(spec, theta_of(spec) + 0.01)).tolist() == (TWO.ravel() + 0.01).tolist()
    assert ellipse_mask(spec).tolist() == [False, False, True, True, False] * 2


@pytest.mark.parametrize("motion, field", [
    ({"ellipses": []}, "agents[0].motion.ellipses"),
    ({"ellipses": [{"center": [5, 6], "axes": [1, 0]}]}, "agents[0].motion.ellipses[0].axes[1]"),
    ({"ellipses": [{"center": [5, 6], "axes": [1, 1], "orient": 0}]}, "agents[0].motion.ellipses[0].orient"),
    ({"ellipses": [{"center": [5, 9.5], "axes": [1, 1]}]}, "agents[0].motion.ellipses[0]"),
    ({"ellipses": TWO_TABLES, "multiplier": -1}, "agents[0].motion.multiplier"),
    ({"ellipses": TWO_TABLES, "multiplier": 1e308}, "agents[0].motion.multiplier"),  # J was inf
    ({"ellipses": TWO_TABLES * 26}, "agents[0].motion.ellipses"),  # 52 > MAX_SEQUENCE_ELLIPSES
    ({"ellipses": [{"center": [5, 6], "axes": [1, 1], "orientation": 1e308}]},
     "agents[0].motion.ellipses[0].orientation"),  # sin(2 phi) was nan
    ({"ellipses": TWO_TABLES, "harmonics": 2}, "agents[0].motion.harmonics"),
])
def test_format_errors_name_the_field(motion, field):
    data = mission_data([])
    data["agents"][0]["motion"] = {"kind": "ellipses", **motion}
    with pytest.raises(MissionError) as err:
        mission_from_dict(data)
    assert err.value.field == field and "\n" not in str(err.value)


def test_start_must_be_the_base():
    data = mission_data(TWO_TABLES)
    data["agents"][0]["start"] = [5.5, 5.0]
    with pytest.raises(MissionError, match=r"agents\[0\]\.start"):
        mission_from_dict(data)


# ------------------------------------------------------------------------------ the penalty


@settings(deadline=None, max_examples=40)
@given(st.floats(2, 8), st.floats(2, 8), st.floats(0.3, 3), st.floats(0.3, 3), st.floats(0, np.pi))
def test_penalty_is_the_implicit_equation_and_its_gradient_is_exact(A, B, a, b, phi):
    e = Ellipse((A, B), (a, b), phi)
    C, grad = e.base_constraint(BASE)
    u = e.R.T @ (BASE - e.center)  # the base in the ellipse's frame
    assert C == pytest.approx((1 - (u[0] / a) ** 2 - (u[1] / b) ** 2) ** 2, rel=1e-9, abs=1e-12)
    theta = np.array([A, B, a, b, phi])
    for k in range(5):
        h = 1e-6 * max(1.0, abs(theta[k]))
        up, down = theta.copy(), theta.copy()
        up[k] += h
        down[k] -= h
        fd = (Ellipse(up[:2], up[2:4], up[4]).base_constraint(BASE)[0]
              - Ellipse(down[:2], down[2:4], down[4]).base_constraint(BASE)[0]) / (2 * h)
        assert grad[k] == pytest.approx(fd, rel=1e-5, abs=1e-6 * max(1.0, C))


def test_penalty_vanishes_through_the_base_and_enters_J_only():
    through = Ellipse((6.5, 5.0), (1.5, 0.8), np.pi)  # rho = 0 point at the base
    assert through.base_constraint(BASE)[0] == pytest.approx(0.0, abs=1e-28)
    spec = mission_from_dict(mission_data(TWO_TABLES, multiplier=3.0))
    s = simulate(spec, plot_samples=0).summary
    expected = 3.0 * sum(Ellipse(t[:2], t[2:4], t[4]).base_constraint(BASE)[0] for t in TWO)
    assert s["penalty"] == pytest.approx(expected) == base_penalty(spec) and expected > 0
    assert s["J"] == pytest.approx(0.5 * s["J1"] - 0.5 * s["J2"] + s["J3"] + s["J4"] + s["Jf"] + s["penalty"])


# ------------------------------------------------------------------------------ the motion


def test_one_ellipse_through_the_base_is_the_plain_ellipse():
    e = Ellipse((6.5, 5.0), (1.5, 0.8), np.pi)
    t = np.linspace(0.0, 30.0, 3001)
    one, plain = EllipseSequenceMotion([e], BASE, 1.0, 1.0), CurveMotion(e, 1.0)
    assert one.leg[0] == 0.0 and one.cycle == pytest.approx(plain.lap_time)
    np.testing.assert_allclose(one.position(t), plain.position(t), atol=1e-12)


SAMPLES = np.linspace(0.0, 40.0, 40001)


@pytest.fixture(scope="module")
def path():
    """Positions of the two-ellipse sequence at SAMPLES (computed once: curves are not cheap)."""
    return sequence(TWO).position(SAMPLES)


def test_path_is_continuous_at_unit_speed_and_switches_at_the_base(path):
    m, t, p = sequence(TWO), SAMPLES, path
    assert np.allclose(p[0], BASE)
    assert np.abs(np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(t)).max() == pytest.approx(1.0, abs=1e-6)
    cuts = m.breakpoints(0.0, 40.0)
    back = m.start[2::3] + m.duration[2::3]  # the end of every ellipse's return leg: T_j^kappa
    assert np.allclose(m.position(np.concatenate([back, back + m.cycle])), BASE)
    assert cuts.size > 0 and np.all(np.isin(np.round(back[:1] + m.cycle, 9), np.round(cuts, 9)))
    v = m.velocity(t[1:-1])
    fd = (p[2:] - p[:-2]) / (2 * (t[1] - t[0]))
    far = np.min(np.abs(t[1:-1, None] - cuts[None, :]), axis=1) > 1e-3
    np.testing.assert_allclose(v[far], fd[far], atol=1e-3)


@pytest.mark.parametrize("center, r", [((6.2, 8.1), 0.6), ((5.0, 5.0), 0.65), ((3.0, 5.6), 0.5), ((9, 9), 0.3)])
def test_range_intervals_match_brute_force(path, center, r):
    m, t = sequence(TWO), SAMPLES
    inside = np.linalg.norm(path - center, axis=1) < r
    found = np.zeros_like(inside)
    for a, b in m.intervals(np.array(center), r, 0.0, 40.0):
        found |= (t > a) & (t < b)
    assert np.sum(found != inside) <= 2 * len(m.intervals(np.array(center), r, 0.0, 40.0))  # edge samples


def test_distance_integral_matches_dense_trapezoid(path):
    m, t = sequence(TWO), SAMPLES
    d = np.linalg.norm(path - [6.2, 8.1], axis=1)
    sel = (t >= 3.0) & (t <= 37.0)
    assert m.distance_integral(np.array([6.2, 8.1]), 3.0, np.array([37.0]))[0] == pytest.approx(
        np.trapezoid(d[sel], t[sel]), rel=1e-6)


def _circle_distance_integral(R: float, off: float, tau0: float, tau1: float) -> float:
    """int |s - w| dt over [t_c - tau0, t_c + tau1] for a unit-speed circle of radius R and w
    at distance R + off from its centre, t_c the closest approach: in closed form through w
    (|s - w| = 2 R |sin(tau / 2R)|), else by adaptive quadrature split at t_c."""
    if off == 0.0:
        return sum(4.0 * R * R * (1.0 - np.cos(tau / (2.0 * R))) for tau in (tau0, tau1))
    from scipy.integrate import quad

    def d(tau: float) -> float:
        return float(np.sqrt(R * R + (R + off) ** 2 - 2.0 * R * (R + off) * np.cos(tau / R)))
    return sum(quad(d, 0.0, tau, epsabs=1e-14, epsrel=1e-13, limit=400)[0] for tau in (tau0, tau1))


@settings(max_examples=40, deadline=None)
@given(off=st.one_of(st.just(0.0), st.floats(1e-8, 0.05)), angle=st.floats(0.3, 5.5),
       tau0=st.floats(0.0, 3.0), tau1=st.floats(0.01, 3.0))
def test_distance_integral_resolves_a_pass_by_or_through_the_point(off, angle, tau0, tau1):
    # d(t) ~ sqrt(delta^2 + (t - t_c)^2) near the closest approach: without grading towards it
    # Gauss-Legendre on 0.02-lap gaps missed the integral by ~1e-5 for delta <= 1e-3
    R = 2.0
    m = CurveMotion(Ellipse((5.0, 5.0), (R, R), 0.0), 1.0)
    w = np.array([5.0, 5.0]) + (R + off) * np.array([np.cos(angle), np.sin(angle)])
    t_c = R * angle  # rho = t / R on this circle
    got = m.distance_integral(w, t_c - tau0, np.array([t_c + tau1]))[0]
    assert got == pytest.approx(_circle_distance_integral(R, off, tau0, tau1), rel=1e-11, abs=1e-13)


@pytest.mark.parametrize("laps", [0, 1, 3])
def test_distance_integral_resolves_an_exact_pass_through_a_vertex(laps):
    # w = s(0) bitwise, at the vertex of the ellipse where each lap starts (as for the start
    # curves through the base): trig_roots returned that root three times, the sign test
    # then saw no minimum, the pass was not graded and the integral was 4e-5 off
    from scipy.integrate import quad
    m = CurveMotion(Ellipse((5.0, 5.0), (2.0, 1.0), 0.3), 1.0)
    t_c = laps * m.lap_time
    w = m.position(np.array([t_c]))[0]
    times, delta = m.close_passes(w, t_c - 1.0, t_c + 1.0)
    assert times.size == 1 and times[0] == pytest.approx(t_c, abs=1e-12) and delta[0] == 0.0

    def d(t: float) -> float:
        return float(np.linalg.norm(m.position(np.array([t]))[0] - w))
    ref = sum(quad(d, lo, hi, epsabs=1e-15, epsrel=1e-13)[0] for lo, hi in ((t_c - 0.7, t_c), (t_c, t_c + 1.3)))
    assert m.distance_integral(w, t_c - 0.7, np.array([t_c + 1.3]))[0] == pytest.approx(ref, rel=1e-12)


@pytest.mark.parametrize("e", [0.0, 1e-8, 1e-4])
def test_distance_integral_resolves_a_pass_at_a_centre_of_curvature(e):
    # w at (about) the centre of curvature of a thin ellipse's vertex: the minimum of |s - w|
    # there merges with a maximum, a cluster of near-double roots of (x - w) . x_rho that
    # trig_roots' default tolerance dropped (1e-5 off for e <= 1e-8)
    from scipy.integrate import quad
    m = CurveMotion(Ellipse((0.0, 0.0), (4.0, 0.1), 0.0), 1.0)
    w = np.array([4.0 - 0.1**2 / 4.0 * (1.0 + e), 0.0])

    def d(t: float) -> float:
        return float(np.linalg.norm(m.position(np.array([t]))[0] - w))
    ref = sum(quad(d, lo, hi, epsabs=1e-15, epsrel=1e-13, limit=2000)[0] for lo, hi in ((-2.0, 0.0), (0.0, 2.0)))
    assert m.distance_integral(w, -2.0, np.array([2.0]))[0] == pytest.approx(ref, rel=1e-11)


@pytest.mark.parametrize("t_pass, off", [(7.3, 1e-3), (7.3, 0.0), (21.0, 1e-4), (8.52, 1e-4), (0.0, 0.0)])
def test_sequence_distance_integral_resolves_close_passes(t_pass, off):
    # w 1e-3 or 1e-4 beside the path (laps at 7.3 and 21.0, a leg at 8.52) or on it (the base at 0)
    from scipy.integrate import quad
    m = sequence(TWO)
    v = m.velocity(np.array([t_pass]))[0]
    w = m.position(np.array([t_pass]))[0] + off * np.array([-v[1], v[0]]) / np.linalg.norm(v)
    a, b = max(t_pass - 4.0, 0.0), t_pass + 5.0
    points = np.concatenate((m.breakpoints(a, b), [t_pass]))

    def d(t: float) -> float:
        return float(np.linalg.norm(m.position(np.array([t]))[0] - w))
    cuts = np.unique(np.concatenate(([a], points[(points > a) & (points < b)], [b])))
    ref = sum(quad(d, lo, hi, epsabs=1e-14, epsrel=1e-13, limit=400)[0] for lo, hi in zip(cuts[:-1], cuts[1:]))
    assert m.distance_integral(w, a, np.array([b]))[0] == pytest.approx(ref, rel=1e-11)


@pytest.mark.parametrize("exact", [True, False])
def test_dposition_includes_the_switch_time_derivatives(exact):
    m = sequence(TWO)
    ts = np.random.default_rng(3).uniform(0.0, 40.0, 200)
    ts = ts[np.min(np.abs(ts[:, None] - m.breakpoints(0.0, 40.0)[None, :]), axis=1) > 1e-3]
    D = m.dposition(ts, exact=exact)
    theta = TWO.ravel()
    errors = []
    for k in range(theta.size):
        up, down = theta.copy(), theta.copy()
        up[k] += 1e-6
        down[k] -= 1e-6
        fd = (sequence(up).position(ts) - sequence(down).position(ts)) / 2e-6
        errors.append(np.abs(fd - D[:, :, k]).max())
    if exact:
        assert max(errors) < 1e-6
    else:  # the phase held fixed (as (A.31)) misses how the arc lengths move the agent
        assert max(errors) > 1e-2


# ------------------------------------------------------------------------------ IPA vs finite differences

PAIRS = 10


def _random_mission(rng: np.random.Generator):
    base = rng.uniform(4.0, 6.0, size=2)
    agents, points = [], []
    for _ in range(1):  # one agent keeps the finite differences affordable (up to 10 coordinates)
        tables = []
        for _ in range(rng.integers(1, 3)):
            a, b, phi, u = rng.uniform(1.0, 2.2), rng.uniform(0.5, 1.2), rng.uniform(0, np.pi), rng.uniform(0, 2 * np.pi)
            R = np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])
            center = base - R @ [a * np.cos(u), b * np.sin(u)] + rng.uniform(-0.15, 0.15, 2)  # near the base
            tables.append({"center": center.tolist(), "axes": [a, b], "orientation": phi})
            rho = np.linspace(0, 2 * np.pi, 200)
            points.append(center + np.stack((a * np.cos(rho), b * np.sin(rho)), -1) @ R.T)
        agents.append({"deliver_rate": 20.0, "motion": {"kind": "ellipses", "ellipses": tables,
                                                        "multiplier": float(rng.uniform(0, 2))}})
    pts = np.vstack(points)
    targets = []
    for _ in range(rng.integers(1, 4)):
        p = pts[rng.integers(pts.shape[0])] + rng.uniform(-0.25, 0.25, 2)
        if np.linalg.norm(p - base) > 1.6:
            targets.append({"position": p.tolist(), "range": 0.6, "collect_rate": 5.0,
                            "initial": float(rng.uniform(0, 2)), "arrival": {"kind": "constant", "rate": 0.5}})
    if not targets:
        return None
    try:
        return mission_from_dict({"kind": "harvesting", "horizon": 7.0, "space": [[0, 10], [0, 10]],
                                  "base": {"position": base.tolist(), "range": 0.6},
                                  "targets": targets, "agents": agents})
    except MissionError:  # A5 or an ellipse outside the space: draw again
        return None


@pytest.fixture(scope="module")
def ipa_pairs():
    rng = np.random.default_rng(44)
    rows = []
    while len(rows) < PAIRS:
        mission = _random_mission(rng)
        if mission is None:
            continue
        result, estimator = simulate_with_gradient(mission)
        if result.summary["event_counts"]["delta0"] == 0:
            continue
        rows.append((mission, result, estimator.gradient(), _finite_differences(mission)))
    return rows


def test_ipa_equals_finite_differences(ipa_pairs):
    errors = []
    for _, _, g, fd in ipa_pairs:
        scale = np.maximum(np.abs(fd), 1e-3 * np.abs(fd).max() + 1e-12)
        errors.append(np.abs(g - fd) / scale)
    errors = np.concatenate(errors)
    share = float(np.mean(errors <= 1e-3))
    assert share >= 0.95, f"only {share:.1%} of {errors.size} coordinates within 1e-3"
    assert any(r.summary["penalty"] > 0 for _, r, _, _ in ipa_pairs)
    assert any(len(a.motion.ellipses) == 2 for m, *_ in ipa_pairs for a in m.agents)


# ------------------------------------------------------------------------------ optimizer and CLI

SMALL = mission_data([], horizon=6.0)
SMALL["agents"][0]["motion"] = {"kind": "waypoints", "points": [[5, 5], [6.2, 8.1]], "loop": True}


def test_start_curves_pass_through_the_base_one_per_group():
    mission = starting_mission(mission_from_dict(SMALL), "ellipses", ellipses=2)
    motion = mission.agents[0].motion
    assert len(motion.ellipses) == 2 and base_penalty(mission) < 1e-20
    assert np.allclose(sequence(theta_of(mission)).leg, 0.0, atol=1e-12)
    kept = starting_mission(mission, "ellipses", ellipses=2)
    assert kept == mission
    assert len(starting_mission(mission, "ellipses", ellipses=3).agents[0].motion.ellipses) == 3


def test_optimize_ellipses_lowers_J_and_search_stops_when_no_better():
    start = starting_mission(mission_from_dict({**SMALL, "horizon": 10.0}), "ellipses", ellipses=1)
    result = optimize(start, iterations=4, tol=0.0)
    assert result.J_best < result.J_start and "penalty" in result.history
    second = {"deliver_rate": 20.0, "motion": {"kind": "waypoints", "points": [[5, 5], [2.0, 5.5]], "loop": True}}
    mission = mission_from_dict({**SMALL, "agents": SMALL["agents"] + [second]})
    tried, best = search_ellipses(mission, iterations=2, tol=0.0, max_ellipses=3)
    counts = [e for e, _ in tried]
    J = [r.J_best for _, r in tried]
    assert counts[0] == (1,) * mission.N and len(set(counts)) == len(counts)  # none twice
    assert best == int(np.argmin(J))
    for (e, r), (prev, _) in zip(tried[1:], tried):  # each trial: one agent gets one more ellipse
        assert sum(e) == sum(counts[int(np.argmin(J[: counts.index(e)]))]) + 1
        assert [len(a.motion.ellipses) for a in r.mission.agents] == list(e)
    kept = counts[best]  # stopped: E_j + 1 no better than E_j for every agent
    for j in range(mission.N):
        more = kept[:j] + (kept[j] + 1,) + kept[j + 1:]
        assert kept[j] == 3 or (more in counts and J[counts.index(more)] >= J[best])


def test_search_ellipses_optimizes_each_count_vector_once(monkeypatch):
    """After (2, 1) wins and (2, 2) loses, the next round would try (2, 2) again from the same
    best: it is skipped (its J cannot have become better than the best)."""
    import policies.optimize as module

    J = {(1, 1): 1.0, (2, 1): 0.9, (2, 2): 0.95, (3, 1): 0.97}
    calls = []

    def fake_optimize(start, **options):
        counts = tuple(len(a.motion.ellipses) for a in start.agents)
        calls.append(counts)
        return SimpleNamespace(J_best=J[counts])

    monkeypatch.setattr(module, "optimize", fake_optimize)
    second = {"deliver_rate": 20.0, "motion": {"kind": "waypoints", "points": [[5, 5], [2.0, 5.5]], "loop": True}}
    mission = mission_from_dict({**SMALL, "agents": SMALL["agents"] + [second]})
    tried, best = search_ellipses(mission)
    assert calls == [(1, 1), (2, 1), (2, 2), (3, 1)]
    assert [counts for counts, _ in tried] == calls and tried[best][0] == (2, 1)


def test_search_progress_rows_name_the_trial(monkeypatch):
    """Each trial's history rows reach ``progress`` with its count vector, so a listener can
    tell the trials apart (each restarts at iteration 0)."""
    import policies.optimize as module

    def fake_optimize(start, progress=None, **options):
        counts = tuple(len(a.motion.ellipses) for a in start.agents)
        for l in range(2):
            progress({"iteration": l, "J": 1.0 / sum(counts)})
        return SimpleNamespace(J_best=1.0 / sum(counts))

    monkeypatch.setattr(module, "optimize", fake_optimize)
    rows = []
    tried, _ = search_ellipses(mission_from_dict(SMALL), max_ellipses=3, progress=rows.append)
    assert [(r["ellipses"], r["iteration"]) for r in rows] == [
        (counts, l) for counts, _ in tried for l in range(2)]
    assert [counts for counts, _ in tried] == [(1,), (2,), (3,)]


def _optimize_small(tmp_path, ellipses: str, iterations: str):
    """`edmas optimize` of SMALL with --family ellipses: the mission file, summary.json and
    the optimized mission it writes."""
    path = tmp_path / "small.toml"
    path.write_text(dump_toml(mission_from_dict(SMALL)), encoding="utf-8")
    out = tmp_path / "out"
    assert main(["optimize", str(path), "--family", "ellipses", "--ellipses", ellipses, "--iterations", iterations,
                 "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    return path, summary, mission_from_dict(tomllib.loads((out / "optimized.toml").read_text()))


def test_cli_optimize_ellipses_auto_records_the_search(tmp_path, capsys):
    _, summary, replay = _optimize_small(tmp_path, "auto", "1")
    opt = summary["optimize"]
    trials = opt["search"]
    assert trials[0]["ellipses"] == [1] and len(trials) >= 2
    assert opt["ellipses"] == min(trials, key=lambda r: r["J_best"])["ellipses"]
    assert len(replay.agents[0].motion.ellipses) == opt["ellipses"][0]
    capsys.readouterr()


def test_cli_optimize_ellipses(tmp_path, capsys):
    path, summary, replay = _optimize_small(tmp_path, "2", "2")
    assert summary["optimize"]["ellipses"] == 2 and "penalty" in summary
    assert len(replay.agents[0].motion.ellipses) == 2
    capsys.readouterr()
    assert main(["optimize", str(path), "--family", "ellipses", "--ellipses", "0", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("edmas: error: --ellipses:")
    assert main(["optimize", str(path), "--family", "fourier", "--ellipses", "2", "--out", str(tmp_path / "x")]) == 2
    assert not (tmp_path / "x").exists()


def test_table_4_3_quick(tmp_path):
    from analysis.experiments import get, run_experiment

    output = run_experiment(get("table-4.3"), tmp_path, quick=True)
    table = output.table.set_index("trajectory")
    assert list(table.index) == ["elliptical", "fourier", "at_base"]
    assert table.loc["elliptical", "thesis_J"] == 0.19 and table.loc["fourier", "thesis_J1"] == 0.069
    assert np.isfinite(table["J"]).all() and (table["penalty"] >= 0).all()
    assert all((tmp_path / f).is_file() for f in output.figures) and len(output.figures) == 6
    # at_base: the agents parked at the base, simulated here (nothing collected, no idling)
    parked = table.loc["at_base"]
    assert parked["J2"] == 0.0 and parked["J3"] == 0.0 and parked["J1"] == pytest.approx(0.5)
    assert parked["J"] == pytest.approx(0.5 * parked["J1"] + parked["J4"])
    assert pd.isna(parked["thesis_J"]) and parked["stopped"] == "not optimized"
    # quick mode: no row delivers data yet and both idle away from the base, so both are above
    assert (table.loc[["elliptical", "fourier"], "J"] > parked["J"]).all()
    assert len(output.notes) == 1 and output.notes[0].startswith("**Rows elliptical, fourier are above `at_base`**")
    assert f"against {parked['J']:.4f} for the agents parked at the base" in output.notes[0]
    md = output.markdown
    assert f"Staying at the base scores J = {parked['J']:.4f}" in md
    assert "**`elliptical` and `fourier` above it**" in md and "not evidence of reproduction" in md
    assert "`elliptical` used its whole budget of 1 iterations (best iterate 0)" in md
    assert '"a large multiplier" (after (4.76)): our M_C = 1' in md
    assert "the budget is short" not in md


def test_table_4_2_quick_has_a_tpbvp_row_from_the_better_parametric_row(tmp_path: Path) -> None:
    from analysis.experiments import get, run_experiment

    out = run_experiment(get("table-4.2"), tmp_path, quick=True)
    table = out.table.set_index("trajectory")
    assert list(table.index) == ["elliptical", "fourier", "tpbvp", "at_base"]
    tpbvp = table.loc["tpbvp"]
    first = tpbvp["tpbvp_start"]
    assert first == min(("elliptical", "fourier"), key=lambda r: table.loc[r, "J"])
    assert (tpbvp["thesis_J"], tpbvp["thesis_J1"], tpbvp["thesis_J2"]) == (0.272, 0.098, 0.038)
    assert tpbvp["J"] <= tpbvp["J_start"] and np.isfinite(tpbvp["J"])
    verdict = "**below**" if tpbvp["J"] < table.loc[first, "J"] else "**not below**"
    assert f"Its J is {verdict} row `{first}`'s" in out.markdown
    assert "600 controls" in out.markdown  # 300 steps, 2 agents
    assert all((tmp_path / f).is_file() for f in out.figures)
    assert "table-4.2-tpbvp-trajectories.png" in out.figures


def _chapter4_table(**rows):
    """A table of ``table-4.3``/``4.4`` rows: name -> (J, J2, J3, stopped, iterations, best)."""
    frame = pd.DataFrame([{"trajectory": name, "J": J, "J1": 0.5, "J2": J2, "J3": J3,
                           "stopped": stopped, "iterations": n, "best_iteration": best,
                           "thesis_J": 0.2, "J_fresh_paths": J}
                          for name, (J, J2, J3, stopped, n, best) in rows.items()])
    return frame


def test_table_4_3_messages_follow_the_rows():
    from analysis.experiments_optimized import _comparison, against_at_base, stop_phrase

    parked = (0.253, 0.0, 0.0, "not optimized", None, None)
    above = _chapter4_table(elliptical=(0.58, 0.16, 0.49, "iterations", 30, 28),
                            fourier=(0.32, 0.05, 0.12, "tolerance", 16, 10), at_base=parked)
    text = against_at_base(above)
    assert text.startswith("Staying at the base scores J = 0.2530") and "`fourier` above it" in text
    assert "not evidence of reproduction" in _comparison(above)
    good = _chapter4_table(elliptical=(0.19, 0.12, 0.05, "iterations", 30, 28),
                           fourier=(0.18, 0.12, 0.05, "tolerance", 16, 10), at_base=parked)
    assert "above it" not in against_at_base(good) and "`elliptical` and `fourier` below it" in against_at_base(good)
    assert "Fourier is at or below the elliptical row), thesis" in _comparison(good)
    with_tpbvp = pd.concat([good, pd.DataFrame([{"trajectory": "tpbvp", "J": float("nan")}])])
    assert against_at_base(with_tpbvp) == against_at_base(good)  # a row without J is not compared
    rows = above.set_index("trajectory")
    assert stop_phrase(rows.loc["elliptical"]) == "used its whole budget of 30 iterations (best iterate 28)"
    assert stop_phrase(rows.loc["fourier"]).startswith("stopped on the tolerance after 16 iterations "
                                                       "(best iterate 10;")
    assert "budget is not what limits it" in stop_phrase(rows.loc["fourier"])
    assert stop_phrase(pd.Series({"stopped": "no feasible step", "iterations": 3, "best_iteration": 1})) == (
        "stopped after 3 iterations (no feasible step; best iterate 1)")


def test_sequence_start_ellipses_reach_out_to_a_target():
    """Family ``ellipses`` aims each start ellipse at the farthest target of its group (its far
    vertex there, so it passes a target: events from the start), the other families at the
    centroid (``policies.optimize.DEFAULT_AIM``); an unknown aim is refused."""
    mission = load_mission(Path(__file__).resolve().parents[1] / "examples" / "case-ii.toml")
    targets = np.array([t.position for t in mission.targets])
    base = np.array(mission.base.position)
    for aim, at_target in (("farthest", True), ("centroid", False)):
        start = starting_mission(mission, "ellipses", ellipses=2, aim=aim)
        vertices = np.array([2.0 * np.array(e.center) - base for a in start.agents for e in a.motion.ellipses])
        gaps = np.linalg.norm(vertices[:, None, :] - targets[None], axis=-1).min(axis=1)
        assert np.all(gaps < 1e-9) if at_target else np.all(gaps > 0.1)
    assert starting_mission(mission, "ellipses", ellipses=2) == starting_mission(mission, "ellipses", ellipses=2,
                                                                                 aim="farthest")
    with pytest.raises(ValueError, match="aim: must be one of centroid, farthest"):
        starting_mission(mission, "fourier", aim="middle")
