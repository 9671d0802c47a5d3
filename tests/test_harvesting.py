"""Tests of the data-harvesting hybrid system (models/harvesting.py, models/simulate.py).

Section 4.1 of the thesis: target queues X_i, on-board queues Z_ij, base queues Y_i,
dynamics (4.5)-(4.9) with p(w, v) = max(0, 1 - d / r), the seven events of Table 4.1, A4 (one
agent connected to a target at a time) and A5 (no agent in range of a target and the base at
once). Reference values are computed here independently of the library: circle-line
intersections in closed form, the closed form of int sqrt(a^2 + v^2 s^2) ds (checked against
scipy's adaptive quadrature), brentq on our own X(t), arc length of an ellipse by quad.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.integrate import IntegrationWarning, quad
from scipy.optimize import brentq, minimize_scalar

from models.mission import MissionError, load_mission, mission_from_dict
from models.motion import CurveMotion, Ellipse, WaypointMotion
from models.spec import AgentSpec, ArrivalSpec, BaseSpec, EllipseSpec, MissionSpec, TargetSpec, WaypointsSpec
from models.simulate import simulate

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
KIND_NAMES = {"xi0", "xi+", "zeta0", "delta+", "delta0", "base+", "base0"}  # Table 4.1


# ---------------------------------------------------------------------------- helpers
class Recorder:
    """A listener keeping a snapshot of the state at every event."""

    def __init__(self) -> None:
        self.rows: list[dict] = []

    def on_event(self, event, view) -> None:
        self.rows.append(dict(event=event, time=view.time, X=view.X, Z=view.Z, Y=view.Y,
                              arrived=view.arrived))

    def of(self, kind: str, target=None, agent=None) -> list[dict]:
        return [r for r in self.rows if r["event"].kind == kind
                and (target is None or r["event"].target == target)
                and (agent is None or r["event"].agent == agent)]


def target(position, r=1.0, mu=10.0, initial=0.0, arrival=None) -> dict:
    return {"position": list(position), "range": r, "collect_rate": mu, "initial": initial,
            "arrival": arrival or {"kind": "constant", "rate": 0.5}}


def leg_agent(points, speed=1.0, beta=5.0, loop=False) -> dict:
    return {"speed": speed, "deliver_rate": beta,
            "motion": {"kind": "waypoints", "points": [list(p) for p in points], "loop": loop}}


def harvesting(targets, agents, base=((5.0, 9.0), 0.5), horizon=20.0, space=((-1, 11), (-1, 11)), **kw):
    return mission_from_dict({
        "kind": "harvesting", "horizon": horizon, "space": [list(space[0]), list(space[1])],
        "base": {"position": list(base[0]), "range": base[1]},
        "targets": list(targets), "agents": list(agents), **kw})


def int_dist(a: float, v: float, s: float) -> float:
    """Closed form of int_0^s sqrt(a^2 + v^2 u^2) du (a >= 0): the distance integral on a leg
    passing at distance a from the target, u measured from the closest approach."""
    if a == 0.0:
        return 0.5 * v * s * abs(s)
    return 0.5 * s * math.sqrt(a * a + v * v * s * s) + a * a / (2.0 * v) * math.asinh(v * s / a)


def int_p(a: float, v: float, r: float, tc: float, t0: float, t1: float) -> float:
    """int_{t0}^{t1} (1 - d(t)/r) dt with d(t) = sqrt(a^2 + v^2 (t - tc)^2) (inside the disk)."""
    return (t1 - t0) - (int_dist(a, v, t1 - tc) - int_dist(a, v, t0 - tc)) / r


def test_reference_integral_matches_adaptive_quadrature():
    # the closed form used as reference below, against scipy's adaptive quadrature
    a, v, r, tc = 0.3, 0.8, 1.0, 5.625
    half = math.sqrt(r * r - a * a) / v
    for t0, t1 in [(tc - half, tc + half), (tc - half, tc - 0.1), (tc + 0.2, tc + half)]:
        ref, err = quad(lambda t: 1 - math.sqrt(a * a + v * v * (t - tc) ** 2) / r, t0, t1,
                        epsabs=0.0, epsrel=1e-13, points=[tc] if t0 < tc < t1 else None)
        assert int_p(a, v, r, tc, t0, t1) == pytest.approx(ref, rel=1e-13, abs=1e-15)


# ---------------------------------------------------------------------------- 1. closed form
class TestClosedFormPass:
    """One agent on a straight leg (x_start, y0) -> (10, y0) through a target disk."""

    X_START, Y0, V, W, R, SIGMA, MU = 0.5, 2.3, 0.8, (5.0, 2.0), 1.0, 0.5, 10.0

    def geometry(self):
        a = abs(self.Y0 - self.W[1])
        half = math.sqrt(self.R**2 - a * a)
        tc = (self.W[0] - self.X_START) / self.V
        return a, tc, (self.W[0] - half - self.X_START) / self.V, (self.W[0] + half - self.X_START) / self.V

    def run(self, x0: float):
        m = harvesting([target(self.W, self.R, self.MU, x0, {"kind": "constant", "rate": self.SIGMA})],
                       [leg_agent([(self.X_START, self.Y0), (10.0, self.Y0)], speed=self.V)])
        rec = Recorder()
        return simulate(m, listeners=[rec]), rec

    def test_crossing_times_and_queues_at_exit(self):
        x0 = 100.0  # X stays positive during the pass
        res, rec = self.run(x0)
        a, tc, t_in, t_out = self.geometry()
        ev = res.events
        assert list(ev.kind) == ["delta0", "delta+"]
        assert list(ev.target) == [0, 0] and list(ev.agent) == [0, 0]
        assert ev.time[0] == pytest.approx(t_in, abs=1e-9)
        assert ev.time[1] == pytest.approx(t_out, abs=1e-9)

        collected = self.MU * int_p(a, self.V, self.R, tc, t_in, t_out)
        (exit_,) = rec.of("delta+")
        (entry,) = rec.of("delta0")
        assert exit_["time"] == ev.time[1]
        # nothing collected before entering
        assert entry["X"][0] == pytest.approx(x0 + self.SIGMA * t_in, rel=1e-12)
        assert entry["Z"][0, 0] == 0.0
        assert exit_["X"][0] == pytest.approx(x0 + self.SIGMA * t_out - collected, rel=1e-9)
        assert exit_["Z"][0, 0] == pytest.approx(collected, rel=1e-9)
        assert exit_["Y"][0] == 0.0
        # after the exit X only grows at sigma, Z stays (the base is never reached)
        assert res.system.X[0] == pytest.approx(x0 + self.SIGMA * 20.0 - collected, rel=1e-9)
        assert res.system.Z[0, 0] == pytest.approx(collected, rel=1e-9)

    def test_queue_empties_during_the_pass(self):
        x0 = 0.3
        res, rec = self.run(x0)
        a, tc, t_in, t_out = self.geometry()
        V, R, S, MU = self.V, self.R, self.SIGMA, self.MU

        def X(t):  # our own X(t) while collecting and X > 0
            return x0 + S * t - MU * int_p(a, V, R, tc, t_in, t)

        assert X(t_in) > 0.0 and X(tc) < 0.0  # premise: X reaches 0 before the closest approach
        t_xi0 = brentq(X, t_in, tc, xtol=1e-15, rtol=1e-15)
        # X held at 0 until mu p(t) = sigma again: the distance reaches r (1 - sigma/mu)
        r_eff = R * (1.0 - S / MU)
        t_xi_plus = tc + math.sqrt(r_eff**2 - a * a) / V

        ev = res.events
        assert list(ev.kind) == ["delta0", "xi0", "xi+", "delta+"]
        assert list(ev.target) == [0, 0, 0, 0]
        assert list(ev.agent) == [0, 0, 0, 0]
        assert not ev.exogenous.any()
        assert ev.time[0] == pytest.approx(t_in, abs=1e-9)
        assert ev.time[1] == pytest.approx(t_xi0, abs=1e-9)
        assert ev.time[2] == pytest.approx(t_xi_plus, abs=1e-9)
        assert ev.time[3] == pytest.approx(t_out, abs=1e-9)

        (r0,) = rec.of("xi0")
        assert r0["X"][0] == 0.0
        assert r0["Z"][0, 0] == pytest.approx(x0 + S * t_xi0, rel=1e-9)  # everything is on board
        (rp,) = rec.of("xi+")
        # held at 0: the agent collected exactly the inflow in between
        assert rp["X"][0] == pytest.approx(0.0, abs=1e-12)
        assert rp["Z"][0, 0] == pytest.approx(x0 + S * t_xi_plus, rel=1e-9)
        # after xi+, X' = sigma - mu p > 0 until the exit
        x_exit = S * (t_out - t_xi_plus) - MU * int_p(a, V, R, tc, t_xi_plus, t_out)
        (re,) = rec.of("delta+")
        assert x_exit > 0.0
        assert re["X"][0] == pytest.approx(x_exit, rel=1e-7, abs=1e-12)
        assert re["Z"][0, 0] == pytest.approx(x0 + S * t_out - x_exit, rel=1e-9)


@pytest.mark.parametrize("off", [1e-3, 0.0])
def test_queue_empties_on_time_after_a_pass_by_the_centre(off):
    # a unit-speed circle passing `off` from the target's centre (d ~ sqrt(off^2 + (t - t_c)^2)
    # is nearly a kink): X_i is set to empty 0.2 after the closest approach; reference by quad
    # split at t_c. Without grading at t_c, Gauss-Legendre put xi0 6e-6 off for off = 1e-3
    R, C, angle, r, mu, S = 2.0, np.array([5.0, 5.0]), 1.0, 0.5, 10.0, 0.5
    w = C + (R + off) * np.array([np.cos(angle), np.sin(angle)])
    tc = R * angle  # rho = t / R on this circle

    def d(t: float) -> float:
        return float(np.hypot(*(C + R * np.array([np.cos(t / R), np.sin(t / R)]) - w)))

    t_in = brentq(lambda t: d(t) - r, tc - 1.0, tc)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IntegrationWarning)
        p_int = sum(quad(lambda u: 1.0 - d(u) / r, lo, hi, epsabs=1e-15, epsrel=1e-13, limit=200)[0]
                    for lo, hi in ((t_in, tc), (tc, tc + 0.2)))
    x0 = mu * p_int - S * (tc + 0.2)  # so that X_i(tc + 0.2) = 0
    m = harvesting([target(w, r, mu, x0, {"kind": "constant", "rate": S})],
                   [{"speed": 1.0, "deliver_rate": 5.0,
                     "motion": {"kind": "ellipse", "center": list(C), "axes": [R, R], "orientation": 0.0}}],
                   base=((9.5, 0.5), 0.3), horizon=3.0)
    ev = simulate(m).events
    assert list(ev.kind) == ["delta0", "xi0", "xi+", "delta+"]
    assert ev.time[1] == pytest.approx(tc + 0.2, abs=1e-11)


# ---------------------------------------------------------------------------- 2. conservation
SPACE = ((0.0, 20.0), (0.0, 20.0))


@st.composite
def arrivals(draw):
    kind = draw(st.sampled_from(["constant", "poisson", "piecewise-linear"]))
    if kind == "constant":
        return {"kind": "constant", "rate": draw(st.sampled_from([0.0, 0.5]) | st.floats(0.0, 2.0))}
    if kind == "poisson":
        return {"kind": "poisson", "rate": draw(st.floats(0.0, 3.0)), "size": draw(st.floats(0.05, 2.0))}
    mean = draw(st.floats(0.0, 2.0))
    return {"kind": "piecewise-linear", "mean": mean, "period": draw(st.floats(0.3, 5.0)),
            "spread": mean * draw(st.floats(0.0, 1.0))}


@st.composite
def random_missions(draw):
    """1-4 targets around a base, 1-3 agents flying waypoint tours, ellipses, sequences of
    ellipses through the base or Fourier curves through the base, any arrival kind."""
    n_t, n_a = draw(st.integers(1, 4)), draw(st.integers(1, 3))
    base = np.array([draw(st.floats(7.0, 13.0)), draw(st.floats(7.0, 13.0))])
    r_base = draw(st.floats(0.2, 1.0))
    targets = []
    for _ in range(n_t):
        per_agent = draw(st.booleans())
        ranges = draw(st.lists(st.floats(0.2, 1.5), min_size=n_a, max_size=n_a))
        r = ranges if per_agent else ranges[0]
        angle = draw(st.floats(0.0, 2 * math.pi))
        dist = max(ranges if per_agent else [r]) + r_base + draw(st.floats(0.01, 4.0))  # A5
        pos = base + dist * np.array([math.cos(angle), math.sin(angle)])
        mu = draw(st.lists(st.floats(0.5, 50.0), min_size=n_a, max_size=n_a)) if draw(st.booleans()) \
            else draw(st.floats(0.5, 50.0))
        # (no tiny positive X(0): see test_packet_on_a_tiny_positive_queue_is_not_an_event)
        initial = draw(st.sampled_from([0.0, 0.0, 1.0]) | st.floats(0.01, 5.0))
        targets.append({"position": pos.tolist(), "range": r, "collect_rate": mu, "initial": initial,
                        "weight": draw(st.floats(0.5, 2.0)), "arrival": draw(arrivals())})
    sites = [np.array(t["position"]) for t in targets] + [base]

    def near_site():
        k = draw(st.integers(0, len(sites) - 1))
        jitter = np.array([draw(st.floats(-1.0, 1.0)), draw(st.floats(-1.0, 1.0))])
        return np.clip(sites[k] + jitter, 0.0, 20.0).tolist()

    agents = []
    for _ in range(n_a):
        agent = {"speed": draw(st.floats(0.3, 2.0)), "deliver_rate": draw(st.floats(0.5, 50.0))}
        pick = draw(st.integers(0, 3))
        if pick == 1:  # a sequence of ellipses, each through (near) the base and one target
            ellipses = []
            for _ in range(draw(st.integers(1, 2))):
                k = draw(st.integers(0, n_t - 1))
                tw = np.array(targets[k]["position"])
                mid, half = 0.5 * (tw + base), 0.5 * float(np.linalg.norm(tw - base))
                ellipses.append({"center": (mid + draw(st.floats(-0.5, 0.5))).tolist(),
                                 "axes": [max(0.2, half + draw(st.floats(-0.5, 0.5))), draw(st.floats(0.2, 3.0))],
                                 "orientation": math.atan2(*(tw - base)[::-1]) + draw(st.floats(-0.3, 0.3))})
            agent["motion"] = {"kind": "ellipses", "ellipses": ellipses}
            agent["start"] = base.tolist()
        elif pick == 2 and draw(st.booleans()):  # a Fourier curve (4.77) through the base (4.78)
            n_x, n_y = draw(st.integers(1, 2)), draw(st.integers(1, 2))
            agent["motion"] = {"kind": "fourier", "frequency": draw(st.sampled_from([[1, 1], [1, 2], [2, 1]])),
                               "a": draw(st.lists(st.floats(0.2, 3.0), min_size=n_x, max_size=n_x)),
                               "b": draw(st.lists(st.floats(0.2, 3.0), min_size=n_y, max_size=n_y)),
                               "phase_x": draw(st.lists(st.floats(0.0, 6.3), min_size=n_x, max_size=n_x)),
                               "phase_y": draw(st.lists(st.floats(0.0, 6.3), min_size=n_y, max_size=n_y))}
            agent["start"] = base.tolist()
        elif pick == 0:  # an ellipse through (near) the base and one target
            k = draw(st.integers(0, n_t - 1))
            tw = np.array(targets[k]["position"])
            mid, half = 0.5 * (tw + base), 0.5 * float(np.linalg.norm(tw - base))
            agent["motion"] = {
                "kind": "ellipse", "center": (mid + draw(st.floats(-0.5, 0.5))).tolist(),
                "axes": [max(0.2, half + draw(st.floats(-0.5, 0.5))), draw(st.floats(0.2, 3.0))],
                "orientation": math.atan2(*(tw - base)[::-1]) + draw(st.floats(-0.3, 0.3))}
        else:
            n_p = draw(st.integers(1, 4))
            agent["motion"] = {"kind": "waypoints", "points": [near_site() for _ in range(n_p)],
                               "loop": draw(st.booleans())}
            if draw(st.booleans()):
                agent["start"] = near_site()
        agents.append(agent)
    data = {"kind": "harvesting", "horizon": draw(st.floats(8.0, 15.0)), "space": [[0.0, 20.0], [0.0, 20.0]],
            "base": {"position": base.tolist(), "range": r_base}, "targets": targets, "agents": agents}
    try:
        spec = mission_from_dict(data)
    except MissionError:
        assume(False)  # e.g. an ellipse leaving the space
    return spec


class Invariants:
    """At every event: conservation, no negative queue, and the logic of Table 4.1."""

    def __init__(self, spec) -> None:
        self.spec = spec
        self.X0 = sum(t.initial for t in spec.targets)
        self.failures: list[str] = []
        self.times: list[float] = []
        N = spec.N
        w = np.array([t.position for t in spec.targets])
        starts = np.array([a.start for a in spec.agents])
        r = np.array([[t.range_for(j) for j in range(N)] for t in spec.targets])
        # who is inside what at t = 0, from the geometry (an agent starting inside gives no
        # delta0); None where the start is on a boundary (either first event is then valid)
        d = np.linalg.norm(starts[None, :, :] - w[:, None, :], axis=-1)
        self.inside = np.where(np.abs(d - r) < 1e-9, None, d < r).astype(object)
        rB = np.array([spec.base.range_for(j) for j in range(N)])
        dB = np.linalg.norm(starts - np.array(spec.base.position), axis=-1)
        self.at_base = np.where(np.abs(dB - rB) < 1e-9, None, dB < rB).astype(object)
        self.empty = np.array([t.initial == 0.0 for t in spec.targets])

    def fail(self, msg: str) -> None:
        self.failures.append(msg)

    def on_event(self, e, view) -> None:
        self.times.append(e.time)
        if view.time != e.time:
            self.fail(f"{e}: view time {view.time}")
        X, Z, Y = view.X, view.Z, view.Y
        total = float(X.sum() + Z.sum() + Y.sum())
        expected = self.X0 + view.arrived
        if abs(total - expected) > 1e-9 * max(1.0, expected):
            self.fail(f"{e}: X+Z+Y = {total!r} != X(0) + arrivals = {expected!r}")
        tol = -1e-9 * max(1.0, expected)
        if X.min() < tol or Z.min() < tol or Y.min() < tol:
            self.fail(f"{e}: negative queue X={X} Z={Z} Y={Y}")
        if e.kind not in KIND_NAMES:
            self.fail(f"{e}: unknown kind")
            return
        i, j = e.target, e.agent
        if e.kind in ("delta0", "delta+"):
            want = e.kind == "delta+"
            if self.inside[i, j] not in (want, None):
                self.fail(f"{e}: inside={self.inside[i, j]} before it")
            self.inside[i, j] = not want
        elif e.kind in ("base0", "base+"):
            want = e.kind == "base+"
            if self.at_base[j] not in (want, None) or i is not None:
                self.fail(f"{e}: at_base={self.at_base[j]} before it")
            self.at_base[j] = not want
        elif e.kind == "xi0":
            if self.empty[i] or self.inside[i, j] is False or X[i] != 0.0:
                self.fail(f"{e}: empty={self.empty[i]} inside={self.inside[i, j]} X={X[i]}")
            self.empty[i] = True
        elif e.kind == "xi+":
            if not self.empty[i]:
                self.fail(f"{e}: queue was not empty")
            if j is not None and self.inside[i, j] is False:
                self.fail(f"{e}: tagged with agent {j}, which is out of range")
            self.empty[i] = False
        elif e.kind == "zeta0":
            if self.at_base[j] is False or Z[i, j] != 0.0:
                self.fail(f"{e}: at_base={self.at_base[j]} Z={Z[i, j]}")
        if e.exogenous and e.kind != "xi+":
            self.fail(f"{e}: only a packet's xi+ is exogenous")


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(spec=random_missions(), seed=st.integers(0, 2**31 - 1))
def test_conservation_and_event_logic_on_random_missions(spec, seed):
    check_invariants(spec, seed)


def _found_mission(arrivals, agent_motion, starts, targets_at, mu, r=1.0, speed=1.0):
    """A mission of the shape hypothesis generates (space 20 x 20, T = 8)."""
    targets = tuple(TargetSpec(position=p, range=r, collect_rate=mu, arrival=a, initial=0.0, weight=1.0)
                    for p, a in zip(targets_at, arrivals))
    agents = tuple(AgentSpec(start=s, speed=speed, motion=agent_motion, deliver_rate=1.0) for s in starts)
    return MissionSpec(kind="harvesting", horizon=8.0, space=((0.0, 20.0), (0.0, 20.0)), targets=targets,
                       agents=agents, base=BaseSpec(position=(7.0, 7.0), range=1.0), q=0.5)


_RAMP = ArrivalSpec(kind="piecewise-linear", size=1.0, mean=2.0, period=0.5, spread=2.0)
_AT_CENTRE = WaypointsSpec(points=((10.0, 7.0),), loop=False)


@pytest.mark.parametrize("spec, seed", [
    # an agent entering a disk tangentially just as X_i leaves 0 under a negligible inflow
    (_found_mission([ArrivalSpec(kind="constant", rate=0.0)] * 2
                    + [ArrivalSpec(kind="piecewise-linear", size=1.0, mean=5e-324, period=1.0, spread=0.0)],
                    EllipseSpec(center=(9.0, 7.0), axes=(2.0, 1.0), orientation=0.0),
                    [(11.0, 7.0)] * 3, [(11.0, 7.0), (10.0, 7.0), (10.0, 7.0)], 1.0), 0),
    # an agent parked on the target's centre (d = 0: no curvature bound) under a ramping sigma
    (_found_mission([_RAMP], _AT_CENTRE, [(10.0, 7.0)], [(10.0, 7.0)], 3.0), 0),
    (_found_mission([replace(_RAMP, period=1.0)], _AT_CENTRE, [(10.0, 7.0)], [(10.0, 7.0)], 3.0), 1),
    # X_i leaves 0 just before the agent turns at a waypoint and heads back in: the step past
    # the crossing must stop at the corner
    (_found_mission([replace(_RAMP, mean=1.4409266404264442, period=2.3722516729792202, spread=0.0)],
                    WaypointsSpec(points=((9.456420364528663, 7.159820465268244), (9.464658229429713, 6.525601396191993),
                                          (9.456420364528663, 7.159820465268244)), loop=True),
                    [(9.456420364528663, 7.159820465268244)], [(9.464658229429713, 6.982698067724138)], 12.0,
                    r=0.5, speed=0.5695136787260239), 0),
])
def test_conservation_on_missions_hypothesis_found(spec, seed):
    check_invariants(spec, seed)


def check_invariants(spec, seed):
    inv = Invariants(spec)
    res = simulate(spec, seed=seed, listeners=[inv], plot_samples=0)
    assert not inv.failures, inv.failures[:5]
    ev = res.events
    assert set(ev.kind) <= KIND_NAMES
    assert ev.time.is_monotonic_increasing
    assert ev.time.min() >= 0.0 if len(ev) else True
    assert (ev.time < spec.horizon).all()
    assert res.summary["conservation_error"] < 1e-9
    scale = max(1.0, res.summary["initial_total"] + res.summary["arrived_total"])
    sysm = res.system
    assert min(sysm.X.min(), sysm.Z.min(), sysm.Y.min()) >= -1e-9 * scale
    total = sysm.X.sum() + sysm.Z.sum() + sysm.Y.sum()
    assert total == pytest.approx(inv.X0 + sysm.arrived(spec.horizon), rel=1e-9, abs=1e-9)
    assert res.summary["events_total"] == len(ev)


# ---------------------------------------------------------------------------- 3. no missed crossing
def test_tiny_chord_on_a_leg_gives_both_crossings():
    w, r, v, h = (5.0, 5.0), 1.0, 1.0, 0.5e-4
    y0 = w[1] + math.sqrt(r * r - h * h)
    a = y0 - w[1]  # exact; the reference below uses this float offset
    half = math.sqrt((r - a) * (r + a))
    m = harvesting([target(w, r, initial=1.0)], [leg_agent([(0.0, y0), (10.0, y0)], speed=v)],
                   base=((5.0, 0.0), 0.5))
    ev = simulate(m).events
    assert list(ev.kind) == ["delta0", "delta+"]
    T = m.horizon
    # each time to the documented accuracy (about 1e-12 T)
    assert ev.time[0] == pytest.approx((w[0] - half) / v, abs=2e-12 * T)
    assert ev.time[1] == pytest.approx((w[0] + half) / v, abs=2e-12 * T)
    # the chord: 1e-4 / v. Relative 1e-6: a 1-ulp change of a coordinate of size 5 already
    # moves these crossings by ~1.8e-11 (the crossing is ill-conditioned, dt/dy0 = a / (v h) = 2e4)
    assert ev.time[1] - ev.time[0] == pytest.approx(2 * half / v, rel=1e-6)
    assert 2 * half == pytest.approx(1e-4, rel=1e-7)  # y0 itself carries a 1-ulp error


def test_tangent_leg_gives_no_crossing():
    # a zero-length contact is no event (docs/model.md)
    m = harvesting([target((5.0, 5.0), 1.0, initial=1.0)], [leg_agent([(0.0, 6.0), (10.0, 6.0)])],
                   base=((5.0, 0.0), 0.5))
    assert len(simulate(m).events) == 0


class _Ellipse:
    C, AXES, PHI = (5.0, 5.0), (3.0, 2.0), 0.3

    def point(self, rho):
        (A, B), (a, b), phi = self.C, self.AXES, self.PHI
        c, s = math.cos(rho), math.sin(rho)
        return np.array([A + a * c * math.cos(phi) - b * s * math.sin(phi),
                         B + a * c * math.sin(phi) + b * s * math.cos(phi)])

    def tangent(self, rho):
        (a, b), phi = self.AXES, self.PHI
        c, s = math.cos(rho), math.sin(rho)
        return np.array([-a * s * math.cos(phi) - b * c * math.sin(phi),
                         -a * s * math.sin(phi) + b * c * math.cos(phi)])

    def arc(self, rho):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", IntegrationWarning)
            return quad(lambda u: float(np.linalg.norm(self.tangent(u))), 0.0, rho,
                        epsabs=1e-14, epsrel=1e-14, limit=200)[0]


@pytest.mark.parametrize("depth", [1e-6, 1e-8])
def test_ellipse_grazing_a_disk_gives_both_crossings(depth):
    E, r, rho0, speed = _Ellipse(), 0.5, 1.0, 1.0
    p, t = E.point(rho0), E.tangent(rho0)
    n = np.array([t[1], -t[0]]) / np.linalg.norm(t)
    if n @ (p - np.array(E.C)) < 0:
        n = -n  # outward normal
    w = p + n * (r - depth)  # the disk (outside the ellipse) reaches depth into it: a tiny chord
    m = mission_from_dict({
        "kind": "harvesting", "horizon": 12.0, "space": [[0, 10], [0, 10]],
        "base": {"position": [5, 5], "range": 0.3},
        "targets": [target(w, r, initial=1.0)],
        "agents": [{"speed": speed, "deliver_rate": 5.0,
                    "motion": {"kind": "ellipse", "center": list(E.C), "axes": list(E.AXES),
                               "orientation": E.PHI}}]})
    ev = simulate(m).events
    assert list(ev.kind) == ["delta0", "delta+"]
    # independent: closest point, then the two boundary crossings in rho, then arc length / speed
    dist = lambda u: float(np.linalg.norm(E.point(u) - w))
    closest = minimize_scalar(dist, bracket=(rho0 - 0.01, rho0, rho0 + 0.01), tol=1e-12).x
    assert dist(closest) < r
    rho_in = brentq(lambda u: dist(u) - r, closest - 0.01, closest, xtol=1e-15)
    rho_out = brentq(lambda u: dist(u) - r, closest, closest + 0.01, xtol=1e-15)
    t_in, t_close, t_out = (E.arc(u) / speed for u in (rho_in, closest, rho_out))
    assert ev.time[0] < t_close < ev.time[1]
    assert ev.time[0] == pytest.approx(t_in, abs=1e-9)
    assert ev.time[1] == pytest.approx(t_out, abs=1e-9)
    assert 0.0 < ev.time[1] - ev.time[0] < 2e-3


@pytest.mark.parametrize("offset", [0.3, 1e-6, 0.0])
def test_closest_time_on_an_ellipse_and_at_a_waypoint_corner(offset):
    # ellipse: against scipy's bounded minimization of |s(t) - w|; corner: the waypoint itself
    E, speed = _Ellipse(), 0.7
    motion = CurveMotion(Ellipse(E.C, E.AXES, E.PHI), speed)
    t0 = 2.0
    p = motion.position(np.array([t0]))[0]
    w = p + offset * np.array([0.6, 0.8])
    t = motion.closest_time(w, t0 - 0.3, t0 + 0.4)
    want = t0 if offset == 0.0 else minimize_scalar(
        lambda u: float(np.linalg.norm(motion.position(np.array([u]))[0] - w)),
        bounds=(t0 - 0.3, t0 + 0.4), method="bounded", options={"xatol": 1e-12}).x
    d = float(np.linalg.norm(motion.position(np.array([t]))[0] - w))
    assert abs(t - want) <= max(1e-12, 0.05 * d / speed)  # to 5% of the time scale d / v it resolves
    corner = WaypointMotion(np.array([0.0, 0.0]), np.array([[2.0, 0.0], [2.0, 3.0]]), False, 1.0, 10.0)
    t = corner.closest_time(np.array([2.0 + offset, -offset]), 1.0, 3.0)
    assert abs(t - 2.0) <= max(1e-12, 0.05 * math.sqrt(2.0) * offset)
    assert corner.closest_time(np.array([5.0, 0.0]), 0.5, 1.5) == 1.5  # still approaching at the end


@pytest.mark.parametrize("rho0,depth", [(1.0, 0.5), (2.5, 0.79), (4.0, 0.2)])
def test_ellipse_pass_collects_the_integral_of_p(rho0, depth):
    # Z at the exit of a pass on an ellipse = mu int p dt, computed here in rho with the arc-length
    # speed |x'(rho)| / v (scipy quad), independent of the library's lap table and quadrature
    E, r, speed, mu = _Ellipse(), 0.8, 0.7, 10.0
    p, t = E.point(rho0), E.tangent(rho0)
    n = np.array([t[1], -t[0]]) / np.linalg.norm(t)
    if n @ (p - np.array(E.C)) < 0:
        n = -n
    w = p + n * (r - depth)
    m = mission_from_dict({
        "kind": "harvesting", "horizon": 30.0, "space": [[0, 10], [0, 10]],
        "base": {"position": [5, 5], "range": 0.3}, "targets": [target(w, r, mu, 100.0)],
        "agents": [{"speed": speed, "deliver_rate": 5.0,
                    "motion": {"kind": "ellipse", "center": list(E.C), "axes": list(E.AXES), "orientation": E.PHI}}]})
    rec = Recorder()
    simulate(m, listeners=[rec])
    dist = lambda u: float(np.linalg.norm(E.point(u) - w))
    rho_in = brentq(lambda u: dist(u) - r, rho0 - 1.5, rho0, xtol=1e-15)
    rho_out = brentq(lambda u: dist(u) - r, rho0, rho0 + 1.5, xtol=1e-15)
    collected = mu * quad(lambda u: (1 - dist(u) / r) * np.linalg.norm(E.tangent(u)) / speed, rho_in, rho_out,
                          epsabs=1e-14, epsrel=1e-13, limit=200)[0]
    entry, exit_ = rec.of("delta0")[0], rec.of("delta+")[0]
    assert entry["time"] == pytest.approx(E.arc(rho_in) / speed, abs=1e-9)
    assert exit_["time"] == pytest.approx(E.arc(rho_out) / speed, abs=1e-9)
    assert exit_["Z"][0, 0] == pytest.approx(collected, rel=1e-9)
    assert exit_["X"][0] == pytest.approx(100.0 + 0.5 * exit_["time"] - collected, rel=1e-9)


# ---------------------------------------------------------------------------- 4. event semantics
def test_a4_first_agent_collects_second_takes_over():
    # target (5, 5), r = 1. Agent 0 on y = 5 from x = 0: in range for t in [4, 6].
    # Agent 1 on y = 5.3 from x = -0.5: in range for t in [4.546, 6.454], and closer than agent 0
    # for part of [4.546, 6] -- A4 still keeps agent 0 connected until it leaves.
    mu, sig, x0 = 10.0, 0.5, 100.0
    m = harvesting([target((5.0, 5.0), 1.0, mu, x0, {"kind": "constant", "rate": sig})],
                   [leg_agent([(0.0, 5.0), (10.0, 5.0)]), leg_agent([(-0.5, 5.3), (10.0, 5.3)])],
                   base=((5.0, 10.0), 0.5), space=((-1, 11), (-1, 11)))
    rec = Recorder()
    res = simulate(m, listeners=[rec])
    ev = res.events
    assert [(k, a) for k, a in zip(ev.kind, ev.agent)] == [("delta0", 0), ("delta0", 1), ("delta+", 0), ("delta+", 1)]
    a1 = 0.3
    h1 = math.sqrt(1 - a1 * a1)
    t1_in, t1_out = 5.5 - h1, 5.5 + h1
    assert ev.time.tolist() == pytest.approx([4.0, t1_in, 6.0, t1_out], abs=1e-9)
    snap = {(r["event"].kind, r["event"].agent): r for r in rec.rows}
    assert snap["delta0", 1]["Z"][0, 1] == 0.0
    assert snap["delta+", 0]["Z"][0, 1] == 0.0  # agent 1 collected nothing while agent 0 was in range
    z0 = mu * int_p(0.0, 1.0, 1.0, 5.0, 4.0, 6.0)  # a = 0: int of 1 - |t - 5| over [4, 6] = 1
    assert z0 == pytest.approx(mu, rel=1e-12)
    assert snap["delta+", 0]["Z"][0, 0] == pytest.approx(z0, rel=1e-9)
    # then agent 1 takes over: its Z grows by mu int_6^t1_out p_1
    z1 = mu * int_p(a1, 1.0, 1.0, 5.5, 6.0, t1_out)
    assert snap["delta+", 1]["Z"][0, 1] == pytest.approx(z1, rel=1e-9)
    assert snap["delta+", 1]["Z"][0, 0] == snap["delta+", 0]["Z"][0, 0]  # agent 0 stopped
    # between the events (the plot samples): total on board = what agent 0 alone collects
    s = res.samples
    during = s[(s.time > t1_in) & (s.time < 6.0)]
    assert len(during) > 10
    alone = [mu * int_p(0.0, 1.0, 1.0, 5.0, 4.0, t) for t in during.time]
    np.testing.assert_allclose(during.Z_total, alone, rtol=1e-9)


def test_a4_reconnects_to_closest_remaining_agent():
    # three agents: 0 enters first and leaves first; at that moment agents 1 and 2 are both in
    # range and agent 2 is closer (relative to the range): the connection goes to agent 2.
    m = harvesting([target((5.0, 5.0), 1.0, 10.0, 100.0)],
                   [leg_agent([(0.0, 5.0), (10.0, 5.0)]),          # in range [4, 6]
                    leg_agent([(-0.6, 5.5), (10.0, 5.5)]),         # x = 5 +- 0.866 at t = 4.734 .. 6.466
                    leg_agent([(-0.9, 5.1), (10.0, 5.1)])],        # t = 4.905 .. 6.895
                   base=((5.0, 10.0), 0.5))
    rec = Recorder()
    simulate(m, listeners=[rec])
    leave0 = rec.of("delta+", 0, 0)[0]
    leave1 = rec.of("delta+", 0, 1)[0]
    leave2 = rec.of("delta+", 0, 2)[0]
    assert leave0["time"] == pytest.approx(6.0, abs=1e-9)
    assert leave0["Z"][0, 1] == 0.0 and leave0["Z"][0, 2] == 0.0
    # at t = 6: agent 1 at distance |(0.6, 0.5)| = 0.781, agent 2 at |(0.1, 0.1)| = 0.141
    assert leave1["Z"][0, 1] == 0.0  # never connected
    z2 = 10.0 * int_p(0.1, 1.0, 1.0, 5.9, 6.0, leave2["time"])
    assert leave2["Z"][0, 2] == pytest.approx(z2, rel=1e-9)


def test_poisson_packets_give_exogenous_xi_plus():
    size = 0.4
    m = harvesting([target((5.0, 5.0), 1.0, 10.0, 0.0, {"kind": "poisson", "rate": 1.5, "size": size})],
                   [leg_agent([(0.0, 5.0), (10.0, 5.0)], loop=True)],
                   base=((5.0, 10.0), 0.5), horizon=40.0)
    rec = Recorder()
    res = simulate(m, seed=11, listeners=[rec])
    ev = res.events
    packets = res.system.arrivals[0].times
    assert packets.size > 20
    # endogenous kinds are never exogenous; the only exogenous events are packet xi+'s
    assert not ev[ev.kind != "xi+"].exogenous.any()
    xi_plus = ev[ev.kind == "xi+"]
    assert xi_plus.exogenous.all()  # no smooth inflow: X can leave 0 only by a packet
    # independent bookkeeping: a packet reaching an empty queue (initially empty, emptied by the
    # last xi0) must be an exogenous xi+ at the packet time; other packets are silent
    xi_events = [(r["time"], r["event"].kind) for r in rec.rows if r["event"].kind in ("xi0", "xi+")]
    expected = []
    empty, k = True, 0
    for p in packets:
        while k < len(xi_events) and xi_events[k][0] < p:
            empty = xi_events[k][1] == "xi0"
            k += 1
        if empty:
            expected.append(p)
            empty = False
    assert len(expected) >= 3 and len(rec.of("xi0")) >= 3
    np.testing.assert_array_equal(xi_plus.time.to_numpy(), np.array(expected))
    for r in rec.of("xi+"):
        assert r["event"].exogenous
        assert r["X"][0] == pytest.approx(size, rel=1e-12)  # one packet into an empty queue
    for r in rec.of("xi0"):
        assert r["X"][0] == 0.0


def test_zeta0_delivers_everything_collected():
    # agent: (0, 5) -> through target (3, 5) (r = 1, on the centre line) -> stops at the base (8, 5)
    mu, beta, rB = 10.0, 5.0, 0.5
    m = harvesting([target((3.0, 5.0), 1.0, mu, 100.0)], [leg_agent([(0.0, 5.0), (8.0, 5.0)], beta=beta)],
                   base=((8.0, 5.0), rB))
    rec = Recorder()
    res = simulate(m, listeners=[rec])
    collected = mu * 1.0  # int over [2, 4] of 1 - |t - 3| = r / v = 1
    ev = res.events
    assert list(ev.kind) == ["delta0", "delta+", "base0", "zeta0"]
    assert ev.time[2] == pytest.approx(8.0 - rB, abs=1e-9)
    # int p_B: (t - 7.5)^2 on [7.5, 8] (p_B = 2t - 15), then 0.25 + (t - 8) at the centre
    t_zeta = 8.0 + collected / beta - 0.25
    assert ev.time[3] == pytest.approx(t_zeta, abs=1e-9)
    (z,) = rec.of("zeta0", 0, 0)
    assert z["Z"][0, 0] == 0.0
    assert z["Y"][0] == pytest.approx(collected, rel=1e-9)
    assert res.system.Y[0] == pytest.approx(collected, rel=1e-9)
    assert res.system.Z[0, 0] == 0.0


def test_zeta0_during_the_approach_and_two_queues_delivered_at_once():
    # two targets on the way, then the base; both on-board queues deliver at beta p_B each
    beta, rB = 2.0, 0.5
    m = harvesting([target((2.0, 5.0), 1.0, 10.0, 100.0), target((4.5, 5.0), 1.0, 4.0, 100.0)],
                   [leg_agent([(0.0, 5.0), (8.0, 5.0)], beta=beta)], base=((8.0, 5.0), rB))
    rec = Recorder()
    simulate(m, listeners=[rec])
    zetas = rec.of("zeta0")
    assert [r["event"].target for r in zetas] == [1, 0]
    # Z_1 = 4: 0.25 + (t - 8) = 4 / beta; Z_0 = 10: 0.25 + (t - 8) = 10 / beta
    assert zetas[0]["time"] == pytest.approx(8.0 + 4.0 / beta - 0.25, abs=1e-9)
    assert zetas[1]["time"] == pytest.approx(8.0 + 10.0 / beta - 0.25, abs=1e-9)
    assert zetas[0]["Y"] == pytest.approx([4.0 / beta * beta, 4.0], rel=1e-9)  # Y_0 grew as fast as Y_1
    assert zetas[1]["Y"] == pytest.approx([10.0, 4.0], rel=1e-9)
    # a fast delivery ends before the agent reaches the centre: int p_B = (t - 7.5)^2
    m2 = harvesting([target((3.0, 5.0), 1.0, 10.0, 100.0)], [leg_agent([(0.0, 5.0), (8.0, 5.0)], beta=100.0)],
                    base=((8.0, 5.0), rB))
    ev = simulate(m2).events
    assert ev.kind.tolist()[-1] == "zeta0"
    assert ev.time.iloc[-1] == pytest.approx(7.5 + math.sqrt(10.0 / 100.0), abs=1e-9)


def test_event_records_on_an_example():
    res = simulate(load_mission(EXAMPLES / "case-i.toml"))
    ev = res.events
    assert list(ev.columns) == ["time", "kind", "target", "agent", "exogenous"]
    assert set(ev.kind) <= KIND_NAMES
    assert ev.time.is_monotonic_increasing
    assert ((ev.time >= 0) & (ev.time < res.mission.horizon)).all()
    base_events = ev.kind.isin(["base0", "base+"])
    assert ev[base_events].target.isna().all() and ev[base_events].agent.notna().all()
    assert ev[~ev.kind.isin(["base0", "base+", "xi+"])].agent.notna().all()
    assert ev[~base_events].target.notna().all()
    assert not ev.exogenous.any()  # constant inflows only


# ---------------------------------------------------------------------------- 6. time-driven convergence
def _by_kind_target(df: pd.DataFrame) -> dict:
    out: dict = {}
    for kind, tgt, t in zip(df.kind, df.target.astype(object), df.time):
        out.setdefault((kind, None if pd.isna(tgt) else int(tgt)), []).append(t)
    return out


def _by_kind_target_agent(df: pd.DataFrame) -> dict:
    out: dict = {}
    for kind, tgt, ag, t in zip(df.kind, df.target.astype(object), df.agent.astype(object), df.time):
        key = (kind, None if pd.isna(tgt) else int(tgt), None if pd.isna(ag) else int(ag))
        out.setdefault(key, []).append(t)
    return out


def test_time_driven_engine_converges_to_event_driven():
    m = load_mission(EXAMPLES / "case-i.toml")
    ref = simulate(m)
    keys = ["J", "J1", "J2", "J3", "J4", "Jf"]
    errors = {k: [] for k in keys}
    time_errors = []
    ref_groups = _by_kind_target(ref.events)
    for dt in (0.1, 0.01, 0.001):
        run = simulate(m, engine="time", dt=dt, plot_samples=0)
        for k in keys:
            errors[k].append(abs(run.summary[k] - ref.summary[k]))
        # event times matched per (kind, target), in order (the agent of an xi+ stamped one
        # step late may differ at coarse dt: the agent has just left)
        groups = _by_kind_target(run.events)
        assert groups.keys() == ref_groups.keys()
        assert all(len(groups[g]) == len(ref_groups[g]) for g in groups)
        time_errors.append(max(np.max(np.abs(np.array(groups[g]) - np.array(ref_groups[g]))) for g in groups))
        assert time_errors[-1] <= 2.0 * dt + 1e-9, (dt, time_errors[-1])
        if dt == 0.001:
            assert run.summary["event_counts"] == ref.summary["event_counts"]
            fine = _by_kind_target_agent(run.events)
            exact = _by_kind_target_agent(ref.events)
            assert fine.keys() == exact.keys()
            assert all(len(fine[g]) == len(exact[g]) for g in fine)
            assert abs(run.summary["J"] - ref.summary["J"]) < 1e-4 * abs(ref.summary["J"])
            assert run.summary["conservation_error"] < 1e-9
    for k in keys:
        e = errors[k]
        assert e[0] > e[1] > e[2], (k, e)
    assert time_errors[0] > time_errors[1] > time_errors[2]


# ---------------------------------------------------------------------------- 7. determinism
def _stochastic_mission(extra_target: bool = False):
    targets = [target((8.0, 7.0), 0.5, 50.0, 0.0, {"kind": "poisson", "rate": 2.0, "size": 0.3}),
               target((2.0, 7.5), 0.5, 50.0, 1.0, {"kind": "piecewise-linear", "mean": 0.5, "period": 2.0})]
    if extra_target:
        targets.append(target((4.0, 1.5), 0.5, 50.0, 0.0, {"kind": "poisson", "rate": 1.0, "size": 1.0}))
    return mission_from_dict({
        "kind": "harvesting", "horizon": 20.0, "space": [[0, 10], [0, 10]],
        "base": {"position": [5, 5], "range": 0.5}, "targets": targets,
        "agents": [leg_agent([(5, 5), (8, 7), (2, 7.5)], beta=500.0, loop=True),
                   {"speed": 1.0, "deliver_rate": 500.0,
                    "motion": {"kind": "ellipse", "center": [3.5, 6.25], "axes": [1.9, 0.8], "orientation": 2.45}}]})


def _without_wall_time(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k != "wall_time_s"}


def test_same_seed_same_run():
    m = _stochastic_mission()
    a, b = simulate(m, seed=5), simulate(m, seed=5)
    pd.testing.assert_frame_equal(a.events, b.events)
    assert _without_wall_time(a.summary) == _without_wall_time(b.summary)
    assert a.events.exogenous.any()  # the Poisson target does produce exogenous events
    pd.testing.assert_frame_equal(a.samples, b.samples)


def test_different_seeds_differ():
    m = _stochastic_mission()
    a, b = simulate(m, seed=5), simulate(m, seed=6)
    assert not a.events.equals(b.events)
    assert a.summary["arrived_total"] != b.summary["arrived_total"]
    assert a.summary["J"] != b.summary["J"]


def test_arrivals_do_not_depend_on_other_targets():
    # streams are keyed by target: adding a target leaves the others' arrivals unchanged
    a = simulate(_stochastic_mission(), seed=9)
    b = simulate(_stochastic_mission(extra_target=True), seed=9)
    np.testing.assert_array_equal(a.system.arrivals[0].times, b.system.arrivals[0].times)
    np.testing.assert_array_equal(a.system.arrivals[1].values, b.system.arrivals[1].values)


# ---------------------------------------------------------------------------- more semantics
def test_packet_on_a_tiny_positive_queue_is_not_an_event():
    m = mission_from_dict({
        "kind": "harvesting", "horizon": 5.0, "space": [[0, 10], [0, 10]],
        "base": {"position": [1, 1], "range": 0.5},
        "targets": [target((8, 8), 0.5, 10.0, 1e-20, {"kind": "poisson", "rate": 1.0, "size": 1.0})],
        "agents": [leg_agent([(1, 5)])]})  # parked far away: nothing ever collects
    res = simulate(m, seed=0)
    assert res.system.arrivals[0].times.size > 0
    # X(0) = 1e-20 > 0 and nothing drains it: X never is 0, so no xi event at all
    assert len(res.events) == 0, res.events


def test_two_identical_agents_only_the_lower_index_collects():
    # simultaneous entries: A4 connects one agent (the lower index); the other collects nothing,
    # also in the instant between the two simultaneous exits
    mu = 10.0
    m = harvesting([target((5.0, 5.0), 1.0, mu, 100.0)],
                   [leg_agent([(0.0, 5.2), (10.0, 5.2)]), leg_agent([(0.0, 5.2), (10.0, 5.2)])],
                   base=((5.0, 10.0), 0.5))
    rec = Recorder()
    res = simulate(m, listeners=[rec])
    ev = res.events
    assert [(k, a) for k, a in zip(ev.kind, ev.agent)] == [("delta0", 0), ("delta0", 1), ("delta+", 0), ("delta+", 1)]
    h = math.sqrt(1 - 0.04)
    assert res.system.Z[0, 1] == 0.0
    assert res.system.Z[0, 0] == pytest.approx(mu * int_p(0.2, 1.0, 1.0, 5.0, 5.0 - h, 5.0 + h), rel=1e-9)


def test_event_at_the_horizon_is_not_reported():
    m = harvesting([target((5.0, 5.0), 1.0, 10.0, 1.0)], [leg_agent([(0.0, 5.0), (10.0, 5.0)])],
                   base=((5.0, 10.0), 0.5), horizon=4.0)  # delta0 would be at t = 4 = T
    assert len(simulate(m).events) == 0
    m = harvesting([target((5.0, 5.0), 1.0, 10.0, 1.0)], [leg_agent([(0.0, 5.0), (10.0, 5.0)])],
                   base=((5.0, 10.0), 0.5), horizon=4.001)
    assert simulate(m).events.kind.tolist() == ["delta0"]


def _independent_parked_run(sig_knots: np.ndarray, P: float, c: float, x0: float, T: float):
    """xi0 / xi+ times of X' = sigma(t) - c (held at 0 while sigma <= c), sigma linear between
    knots k P with values sig_knots[k]: solved segment by segment in closed form."""
    events, t, x, empty = [], 0.0, x0, x0 == 0.0
    k = 0
    while t < T:
        k = int(t // P)
        lo, hi = k * P, min((k + 1) * P, T)
        v0, s = sig_knots[k], (sig_knots[k + 1] - sig_knots[k]) / P
        g0 = v0 + s * (t - lo) - c  # X' at t (when not held)
        if empty:
            # leaves 0 where sigma(t) = c with sigma rising
            if s > 0 and g0 <= 0:
                tc = lo + (c - v0) / s
                if t < tc < hi:
                    events.append(("xi+", tc))
                    t, x, empty = tc, 0.0, False
                    continue
            t = hi
            continue
        # X(t + u) = x + g0 u + s u^2 / 2 on this segment: first root u > 0
        roots = np.roots([0.5 * s, g0, x]) if s != 0 else np.array([-x / g0]) if g0 != 0 else np.array([])
        roots = np.sort(roots[np.isreal(roots)].real)
        roots = roots[roots > 1e-12]
        if roots.size and t + roots[0] < hi:
            t = t + roots[0]
            events.append(("xi0", t))
            x, empty = 0.0, True
            continue
        x = x + g0 * (hi - t) + 0.5 * s * (hi - t) ** 2
        t = hi
    return events


@pytest.mark.parametrize("seed", [8, 14, 0, 2])
def test_piecewise_linear_inflow_against_independent_solution(seed):
    # agent parked at distance 0.5 from the target (r = 1): it collects at mu p = 2 * 0.5 = 1 for
    # the whole run; the random inflow crosses 1 repeatedly, so X empties and refills
    mu, P, T, x0 = 2.0, 1.0, 20.0, 0.5
    m = harvesting([target((5.0, 5.0), 1.0, mu, x0, {"kind": "piecewise-linear", "mean": 1.0, "period": P})],
                   [leg_agent([(5.0, 5.5)])], base=((5.0, 9.0), 0.5), horizon=T)
    rec = Recorder()
    res = simulate(m, seed=seed, listeners=[rec])
    arr = res.system.arrivals[0]
    knots = np.arange(int(T / P) + 2) * P
    sig = np.asarray(arr.rate(knots), dtype=float)
    # the sample path is linear between knots (checked at midpoints), in [0, 2]
    np.testing.assert_allclose(arr.rate(knots[:-1] + 0.5 * P), 0.5 * (sig[:-1] + sig[1:]), rtol=1e-12)
    assert sig.min() >= 0.0 and sig.max() <= 2.0
    expected = _independent_parked_run(sig, P, mu * 0.5, x0, T)
    got = [(k, t) for k, t in zip(res.events.kind, res.events.time)]
    assert len(expected) >= 2
    assert [k for k, _ in got] == [k for k, _ in expected]
    np.testing.assert_allclose([t for _, t in got], [t for _, t in expected], atol=1e-9)
    for r in rec.rows:
        assert r["X"][0] == pytest.approx(0.0, abs=1e-12)
        assert r["X"].sum() + r["Z"].sum() == pytest.approx(x0 + r["arrived"], rel=1e-12)


def test_agents_in_range_at_start_closest_is_connected():
    # no delta0 at t = 0 (initial conditions are not events); A4 at t = 0 picks the largest p:
    # agent 1 (distance 0.2) over agent 0 (distance 0.6), both parked
    x0, sig, mu = 5.0, 0.5, 10.0
    m = harvesting([target((5.0, 5.0), 1.0, mu, x0)],
                   [leg_agent([(5.6, 5.0)]), leg_agent([(5.0, 4.8)])], base=((5.0, 9.0), 0.5), horizon=5.0)
    rec = Recorder()
    res = simulate(m, listeners=[rec])
    # X' = sigma - mu p_1 = 0.5 - 10 * 0.8 = -7.5: xi0 at X(0) / 7.5, then X held at 0
    assert res.events.kind.tolist() == ["xi0"]
    assert res.events.agent.tolist() == [1]
    assert res.events.time[0] == pytest.approx(x0 / (mu * 0.8 - sig), abs=1e-9)
    assert res.system.Z[0, 0] == 0.0
    assert res.system.Z[0, 1] == pytest.approx(x0 + sig * 5.0, rel=1e-12)
    assert res.system.X[0] == pytest.approx(0.0, abs=1e-12)


def test_empty_target_with_inflow_leaves_zero_at_start():
    # docs/model.md: an empty target with inflow and no agent in range gives xi+ at t = 0
    m = harvesting([target((5.0, 5.0), 1.0, 10.0, 0.0), target((2.0, 2.0), 1.0, 10.0, 0.0, {"kind": "constant", "rate": 0.0}),
                    target((8.0, 2.0), 1.0, 10.0, 2.0)],
                   [leg_agent([(0.0, 9.5)])], base=((8.0, 8.0), 0.5), horizon=5.0)
    ev = simulate(m).events
    assert ev.kind.tolist() == ["xi+"]
    assert ev.time[0] == 0.0 and ev.target[0] == 0 and pd.isna(ev.agent[0])


def test_time_driven_engine_marks_packet_xi_plus_exogenous():
    m = harvesting([target((5.0, 5.0), 1.0, 10.0, 0.0, {"kind": "poisson", "rate": 1.5, "size": 0.4})],
                   [leg_agent([(0.0, 5.0), (10.0, 5.0)], loop=True)], base=((5.0, 10.0), 0.5), horizon=20.0)
    a = simulate(m, seed=11)
    b = simulate(m, engine="time", dt=0.002, seed=11, plot_samples=0)
    assert a.summary["event_counts"] == b.summary["event_counts"]
    assert a.events.exogenous.sum() == 5
    assert b.events.exogenous.tolist() == a.events.exogenous.tolist()


def test_tiny_on_board_queue_is_delivered_without_crash():
    h = 7.51213456130807e-06  # half-chord of a grazing pass
    y0 = 5.0 + math.sqrt(1 - h * h)
    m = harvesting([target((3.40512742427531, 5.0), 1.0, 0.302542451453023, 100.0)],
                   [leg_agent([(0.0, y0), (10.0, y0)], beta=1.0867808506975507, speed=1.0845836516350453)],
                   base=((8.93857476691907, 5.754748838493829), 0.4782970466785117), horizon=20.0)
    rec = Recorder()
    res = simulate(m, listeners=[rec])
    z_exit = rec.of("delta+")[0]["Z"][0, 0]
    assert 0.0 < z_exit < 1e-15  # the premise: a tiny positive amount on board
    assert res.events.kind.tolist() == ["delta0", "delta+", "base0", "zeta0", "base+"]
    assert res.system.Z[0, 0] == 0.0
    assert res.system.Y[0] == pytest.approx(z_exit, rel=1e-6)


def test_a_loop_too_short_for_the_horizon_is_refused_not_flown():
    # built in Python, without validate(): the motion itself refuses ~1e13 legs (it used to hang)
    spec = _found_mission([ArrivalSpec(kind="constant", rate=0.5)],
                          WaypointsSpec(points=((12.0, 10.0), (12.0, 10.000000000001)), loop=True),
                          [(12.0, 10.0)], [(15.0, 10.0)], 5.0)
    with pytest.raises(ValueError, match="too short to fly until the horizon"):
        simulate(spec)
