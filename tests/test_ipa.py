"""IPA gradient against central finite differences of the same sample path (Section 4.3).

Independent evidence: the finite differences re-simulate the perturbed missions from scratch
(new event times, new modes), the IPA estimator never does. The two sweeps (adjoint, the
default, and forward) are two computations of one derivative: each is checked against the
finite differences, and against the other.
"""

from __future__ import annotations

import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import IntegrationWarning, quad

from models.mission import mission_from_dict
from models.motion import CurveMotion, Ellipse, FourierCurve
from models.simulate import simulate
from policies.ipa import simulate_with_gradient
from policies.trajectories import theta_of, with_theta

PAIRS = 50


def _random_pair(rng: np.random.Generator) -> dict:
    """A harvesting mission whose curves cross some targets' disks and the base's."""
    base = rng.uniform(3.5, 6.5, size=2)
    agents, curve_points = [], []
    for _ in range(rng.integers(1, 3)):
        if rng.random() < 0.5:
            a, b = rng.uniform(1.2, 2.5), rng.uniform(0.5, 1.5)
            phi = rng.uniform(0.0, np.pi)
            u = rng.uniform(0.0, 2 * np.pi)  # the base lies near the ellipse at eccentric anomaly u
            R = np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])
            center = base - R @ np.array([a * np.cos(u), b * np.sin(u)]) + rng.uniform(-0.1, 0.1, 2)
            motion = {"kind": "ellipse", "center": center.tolist(), "axes": [a, b], "orientation": phi}
            rho = np.linspace(0, 2 * np.pi, 400)
            pts = center + (np.stack((a * np.cos(rho), b * np.sin(rho)), -1) @ R.T)
        else:
            na, nb = rng.integers(1, 3), rng.integers(1, 3)
            motion = {
                "kind": "fourier", "frequency": [1.0, 1.0],
                "a": rng.uniform(0.6, 2.0, na).tolist(), "b": rng.uniform(0.6, 2.0, nb).tolist(),
                "phase_x": rng.uniform(-np.pi, np.pi, na).tolist(), "phase_y": rng.uniform(-np.pi, np.pi, nb).tolist(),
            }
            rho = np.linspace(0, 1, 400)
            ax = base[0] - np.dot(motion["a"], np.sin(motion["phase_x"]))
            ay = base[1] - np.dot(motion["b"], np.sin(motion["phase_y"]))
            n_a, n_b = np.arange(1, na + 1), np.arange(1, nb + 1)
            x = ax + np.sin(2 * np.pi * np.outer(rho, n_a) + motion["phase_x"]) @ motion["a"]
            y = ay + np.sin(2 * np.pi * np.outer(rho, n_b) + motion["phase_y"]) @ motion["b"]
            pts = np.stack((x, y), -1)
        if np.any(pts < 0.2) or np.any(pts > 9.8):
            return {}
        agents.append({"speed": 1.0, "deliver_rate": 20.0, "motion": motion})
        curve_points.append(pts)
    targets = []
    pts = np.vstack(curve_points)
    for _ in range(rng.integers(1, 4)):
        p = pts[rng.integers(pts.shape[0])] + rng.uniform(-0.25, 0.25, 2)
        if np.linalg.norm(p - base) < 1.6:
            continue
        targets.append({"position": p.tolist(), "range": 0.6, "collect_rate": 5.0,
                        "initial": float(rng.uniform(0, 2)), "arrival": {"kind": "constant", "rate": 0.5}})
    if not targets:
        return {}
    return {"kind": "harvesting", "horizon": 8.0, "space": [[0, 10], [0, 10]],
            "base": {"position": base.tolist(), "range": 0.6}, "targets": targets, "agents": agents}


def _pairs():
    rng = np.random.default_rng(2026)
    out = []
    while len(out) < PAIRS:
        data = _random_pair(rng)
        if not data:
            continue
        try:
            mission = mission_from_dict(data)
        except ValueError:  # A5 or a curve outside the space: draw again
            continue
        if simulate(mission, plot_samples=0).summary["event_counts"]["delta0"] > 0:  # pairs with events
            out.append(mission)
    return out


def _finite_differences(mission) -> np.ndarray:
    theta = theta_of(mission)
    fd = np.empty_like(theta)
    for k in range(theta.size):
        h = 1e-6 * max(1.0, abs(theta[k]))
        up, down = theta.copy(), theta.copy()
        up[k] += h
        down[k] -= h
        fd[k] = (simulate(with_theta(mission, up), plot_samples=0).summary["J"]
                 - simulate(with_theta(mission, down), plot_samples=0).summary["J"]) / (2 * h)
    return fd


@pytest.fixture(scope="module")
def gradients():
    """Per pair: mission, run, the adjoint sweep's exact and thesis-form gradients, finite
    differences, then the forward sweep's exact and thesis-form gradients."""
    rows = []
    for mission in _pairs():
        result, exact = simulate_with_gradient(mission)
        _, thesis = simulate_with_gradient(mission, exact=False)
        forward = [simulate_with_gradient(mission, exact=e, sweep="forward")[1].gradient() for e in (True, False)]
        rows.append((mission, result, exact.gradient(), thesis.gradient(), _finite_differences(mission), *forward))
    return rows


def _relative(est: np.ndarray, fd: np.ndarray) -> np.ndarray:
    scale = np.maximum(np.abs(fd), 1e-3 * np.abs(fd).max() + 1e-12)
    return np.abs(est - fd) / scale


def test_pairs_have_events_and_both_families(gradients):
    kinds = {type(a.motion).__name__ for m, *_ in gradients for a in m.agents}
    assert kinds == {"EllipseSpec", "FourierSpec"}
    assert all(r.summary["event_counts"]["delta0"] > 0 for _, r, *_ in gradients)


@pytest.mark.parametrize("sweep", ["adjoint", "forward"])
def test_ipa_equals_finite_differences(gradients, sweep):
    errors = np.concatenate([_relative(row[2] if sweep == "adjoint" else row[5], row[4]) for row in gradients])
    share = float(np.mean(errors <= 1e-3))
    assert share >= 0.95, f"only {share:.1%} of {errors.size} coordinates within 1e-3"


def test_the_adjoint_and_forward_sweeps_agree_to_rounding(gradients):
    # the same linear functional of ds/dTheta, summed in another order (policies/ipa_adjoint.py)
    for _, _, exact, thesis, _, f_exact, f_thesis in gradients:
        for adjoint, forward in ((exact, f_exact), (thesis, f_thesis)):
            assert np.abs(adjoint - forward).max() <= 1e-12 * np.abs(forward).max()


def test_thesis_form_misses_the_phase_sensitivity(gradients):
    # (A.31) holds rho fixed: exact for translations, wrong for shape parameters that change
    # the arc length; it must be measurably worse than the exact form on the same pairs
    exact = np.concatenate([_relative(g, fd) for _, _, g, _, fd, *_ in gradients])
    thesis = np.concatenate([_relative(t, fd) for _, _, _, t, fd, *_ in gradients])
    assert np.median(thesis) > 100 * np.median(exact)
    assert np.mean(thesis <= 1e-3) < 0.95


def test_modes_in_stretches_change_neither_j_nor_the_gradient(gradients, monkeypatch):
    """A mode longer than MAX_SEGMENT is integrated in stretches (bounded memory). Cutting the
    modes of the first pairs into stretches of 1.3 time units changes J and dJ/dTheta only by
    the rule's quadrature error: to rounding on most pairs, and by up to 1e-7 in J and 2e-4
    of the gradient's scale where a path grazes a range circle (the cuts add graded nodes)."""
    import models.harvesting

    monkeypatch.setattr(models.harvesting, "MAX_SEGMENT", 1.3)
    exact = 0
    for mission, result, gradient, *_ in gradients[:6]:
        cut, ipa = simulate_with_gradient(mission)
        assert cut.summary["J"] == pytest.approx(result.summary["J"], rel=1e-6)
        error = np.abs(ipa.gradient() - gradient).max() / np.abs(gradient).max()
        assert error <= 1e-3
        exact += error <= 1e-12
    assert exact >= 3


def test_gradient_is_zero_without_events():
    # event excitation (Section 3.3): a curve that passes no target and never reaches the base
    # leaves X', Z', Y' at zero, so dJ1 = dJ2 = 0 (J3, J4 still give a gradient)
    mission = mission_from_dict({
        "kind": "harvesting", "horizon": 10.0, "space": [[0, 10], [0, 10]],
        "base": {"position": [5, 5], "range": 0.3},
        "targets": [{"position": [9, 9], "range": 0.3, "collect_rate": 5.0, "arrival": {"kind": "constant", "rate": 0.5}}],
        "agents": [{"deliver_rate": 5.0, "motion": {"kind": "fourier", "frequency": [1, 1], "a": [1.0], "b": [1.0],
                                                     "phase_x": [0.0], "phase_y": [1.5707963267948966]}}]})
    result, est = simulate_with_gradient(mission, sweep="forward")
    assert {e for e in result.events.kind} <= {"base+", "base0", "xi+"}
    assert np.all(est.integrals[0] == 0.0) and np.all(est.integrals[1] == 0.0)
    assert np.abs(est.gradient()).max() > 0.0
    assert np.array_equal(simulate_with_gradient(mission)[1].gradient() != 0.0, est.gradient() != 0.0)


def test_a_queue_that_empties_as_the_agent_enters_leaves_the_gradient_finite():
    # a collect rate of 1e-300 puts ~1e-300 on board: it is delivered at the instant the agent
    # enters the base's range, where the zeta0 guard's rate is 0 (and so is its sensitivity);
    # 0/0 made the whole gradient NaN (and edmas optimize stopped at its first iteration)
    from dataclasses import replace

    from models.mission import load_mission
    from policies.optimize import starting_mission
    case_i = load_mission(Path(__file__).resolve().parents[1] / "examples" / "case-i.toml")
    mission = starting_mission(replace(case_i, targets=tuple(replace(t, collect_rate=1e-300) for t in case_i.targets)),
                               "fourier")
    fd = _finite_differences(mission)
    for sweep in ("adjoint", "forward"):
        result, est = simulate_with_gradient(mission, sweep=sweep)
        assert (result.events.kind == "zeta0").any()
        assert np.all(_relative(est.gradient(), fd) <= 1e-5)


@pytest.mark.parametrize("shape", [
    Ellipse((5.0, 5.0), (3.0, 2.0), 0.3),
    Ellipse((5.0, 5.0), (4.0, 0.1), 1.0),  # eccentricity 0.9997: |x_rho| varies on a scale of 1/40
    FourierCurve((1.0, 1.5), (2.5, 0.6, 0.3), (2.2, 0.4, 0.5), (0.3, 1.1, 0.2), (2.0, 0.2, 0.1), (5.0, 5.0)),
], ids=["ellipse", "thin-ellipse", "fourier-3:2"])
def test_arc_length_and_its_gradient_match_adaptive_quadrature(shape):
    # the phase rho(t) and ds/dTheta rest on the lap tables S(rho), dS/dTheta(rho): check them
    # against scipy's adaptive quad of |x_rho| and of x_rho . dx_rho/dTheta / |x_rho|
    motion = CurveMotion(shape, 0.8)
    rhos = np.random.default_rng(3).uniform(0.0, shape.period, 8)
    P = len(shape.parameters)

    def dspeed(u, k):
        t = shape.tangent(u)
        return float(t @ shape.tangent_gradient(u)[:, k]) / float(np.linalg.norm(t))

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IntegrationWarning)
        S = [quad(lambda u: float(np.linalg.norm(shape.tangent(u))), 0.0, r, epsabs=1e-15, epsrel=1e-15,
                  limit=500)[0] for r in rhos]
        dS = [[quad(dspeed, 0.0, r, args=(k,), epsabs=1e-15, epsrel=1e-15, limit=500)[0] for k in range(P)]
              for r in rhos]
    np.testing.assert_allclose(motion._arc_to(rhos), S, rtol=0, atol=1e-13 * motion.length)
    scale = np.abs(motion.length_gradient).max()
    np.testing.assert_allclose(motion.arc_gradient_to(rhos), dS, rtol=0, atol=1e-13 * scale)
    t = np.random.default_rng(4).uniform(0.0, 3.0 * motion.lap_time, 40)  # rho(t) inverts S
    laps = np.floor(t / motion.lap_time)
    np.testing.assert_allclose(motion._arc_to(motion.rho(t)) + laps * motion.length, 0.8 * t, rtol=0, atol=1e-13 * motion.length)
    one = np.array([motion.rho(np.array([tk]))[0] for tk in t])  # one time at a time: the float path
    np.testing.assert_allclose(one, motion.rho(t), rtol=0, atol=1e-13 * shape.period)



def test_the_phase_memo_returns_what_a_fresh_solve_does():
    # more distinct time arrays than the memo holds, asked in an interleaved order, some of
    # them twice: every answer equals that of a new motion, which has nothing memoized
    shape = FourierCurve((1.0, 1.0), (2.5, 0.6), (2.2, 0.4), (0.3, 1.1), (2.0, 0.2), (5.0, 5.0))
    motion = CurveMotion(shape, 0.8)
    rng = np.random.default_rng(5)
    times = [rng.uniform(0.0, 50.0, n) for n in (1, 1, 3, 7, 1, 24, 2, 5, 1, 9, 4, 1)]
    order = list(range(len(times))) + [0, 11, 3, 0, 6, 10, 1, 1, 8]
    for k in order:
        np.testing.assert_array_equal(motion.rho(times[k]), CurveMotion(shape, 0.8).rho(times[k]))
    assert len(motion._rho_memo) <= CurveMotion.RHO_MEMO


SHARP_TURN = {  # docs/ipa.md: a Fourier curve turning by about 100 degrees in 0.03 time units inside a mode
    "kind": "harvesting", "horizon": 8.0, "space": [[0, 10], [0, 10]],
    "base": {"position": [5.610, 5.616], "range": 0.6},
    "targets": [{"position": [7.466, 5.457], "range": 0.6, "collect_rate": 5.0, "initial": 1.0,
                 "arrival": {"kind": "constant", "rate": 0.5}}],
    "agents": [{"speed": 1.0, "deliver_rate": 20.0, "motion": {
        "kind": "fourier", "frequency": [1.0, 1.0], "a": [1.01438], "b": [0.75932, 1.12171],
        "phase_x": [-0.57508], "phase_y": [-2.85712, -2.83524]}}],
}


def test_idling_integrals_resolve_a_sharp_turn_inside_a_mode():
    # J3 (4.16) and the forward sweep's integral of dJ3 against scipy's adaptive quad of I_j
    # (4.15) and of dI_j/dTheta = P / (1 + P) sum_k grad d_k . s' / d_k^+ (formed here from the
    # distances and ds/dTheta) over the stretches where the agent is out of every range. The
    # modes' Gauss rule alone was 1.5e-6 off in J3's integral and 2e-3 (relative) in dJ3's on
    # the mode of the turn; the refined panels (des.quadrature.adaptive_nodes) resolve both
    mission = mission_from_dict(SHARP_TURN)
    result, estimator = simulate_with_gradient(mission, sweep="forward")
    motion, T = estimator.system.motions[0], mission.horizon
    M_I = estimator.system.objective.norm.M_I
    centers = np.array([t.position for t in mission.targets] + [mission.base.position])
    radii = np.array([t.range for t in mission.targets] + [mission.base.range])
    inside = sorted(iv for w, r in zip(centers, radii) for iv in motion.intervals(w, r, 0.0, T))
    stretches, start = [], 0.0
    for lo, hi in inside:
        if lo > start:
            stretches.append((start, lo))
        start = max(start, hi)
    if start < T:
        stretches.append((start, T))

    def product(u):
        t = np.array([u])
        s = motion.position(t)[0]
        d = np.hypot(s[0] - centers[:, 0], s[1] - centers[:, 1])
        return t, s, d, np.prod(d - radii)

    def idling(u):
        return np.log1p(product(u)[3])

    def didling(u, p):
        t, s, d, P = product(u)
        pull = ((s - centers) / (d * (d - radii))[:, None]).sum(axis=0)
        return P / (1.0 + P) * float(pull @ motion.dposition(t)[0][:, p])

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IntegrationWarning)
        J3 = sum(quad(idling, a, b, epsabs=1e-14, epsrel=1e-14, limit=1000)[0] for a, b in stretches) / (T * M_I)
        dJ3 = np.array([sum(quad(didling, a, b, args=(p,), epsabs=1e-14, epsrel=1e-14, limit=1000)[0]
                            for a, b in stretches) for p in range(estimator.P)]) / M_I
    assert len(stretches) == 3
    assert abs(result.summary["J3"] - J3) <= 1e-12 * abs(J3)
    np.testing.assert_allclose(estimator.integrals[2], dJ3, rtol=0, atol=1e-10 * np.abs(dJ3).max())


@pytest.mark.parametrize("offset", [0.0, 1e-4])
def test_gradient_through_a_pass_over_the_base_centre_while_delivering(offset):
    """Case I's start ellipses with a base range of 0.01 pass exactly over the base's centre
    (offset 0) or 1e-4 beside it while still delivering, where p_B has its apex. Before, the
    exact pass was missed by the distance integral's grading (1.3e-8 off, a zeta0 event
    1.3e-6 late: 1.2e-4 off central differences by t = 17.6) and the pass beside it fell inside
    a panel of J's rule (1.5e-5 off); now within 1e-8, the differences' own error (measured
    1.7e-10 and 1.5e-9; |fd| 0.18)."""
    from models.mission import load_mission
    from policies.optimize import starting_mission

    data = load_mission(Path(__file__).resolve().parents[1] / "examples" / "case-i.toml")
    start = starting_mission(replace(data, base=replace(data.base, range=0.01), horizon=17.6), "ellipse")
    theta = theta_of(start)
    theta[[0, 5]] += offset  # both ellipses' centres, x
    mission = with_theta(start, theta)
    h = 1e-6
    fd = np.array([(simulate(with_theta(mission, theta + h * e), plot_samples=0).summary["J"]
                    - simulate(with_theta(mission, theta - h * e), plot_samples=0).summary["J"]) / (2 * h)
                   for e in np.eye(theta.size)])
    for sweep in ("adjoint", "forward"):
        gradient = simulate_with_gradient(mission, sweep=sweep)[1].gradient()
        assert np.abs(gradient - fd).max() < 1e-8, sweep


def test_a_pass_over_the_base_centre_at_a_node_has_a_finite_gradient():
    """With a base range of 1e-4 the ellipse start passes the base's centre in a mode shorter
    than a panel, whose middle Gauss node falls on the pass: grad d there was 0 / 0 and the
    whole gradient NaN (the optimizer stopped at once). It is now 0 at the cone's apex, and
    the gradient matches central differences (h = 1e-7, where they have converged)."""
    from models.mission import load_mission
    from policies.optimize import starting_mission

    data = load_mission(Path(__file__).resolve().parents[1] / "examples" / "case-i.toml")
    mission = starting_mission(replace(data, base=replace(data.base, range=1e-4)), "ellipse")
    theta = theta_of(mission)
    fd = np.empty_like(theta)
    for k in range(theta.size):
        step = np.eye(theta.size)[k] * 1e-7
        fd[k] = (simulate(with_theta(mission, theta + step), plot_samples=0).summary["J"]
                 - simulate(with_theta(mission, theta - step), plot_samples=0).summary["J"]) / 2e-7
    for sweep in ("adjoint", "forward"):
        gradient = simulate_with_gradient(mission, sweep=sweep)[1].gradient()
        assert np.isfinite(gradient).all(), sweep
        assert np.abs(gradient - fd).max() < 1e-6, sweep  # measured 1.1e-8; |fd| 0.12
