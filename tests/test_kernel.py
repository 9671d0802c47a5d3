"""Unit tests of the hybrid discrete-event kernel (des/): exact event-time tools (roots),
Gauss-Legendre quadrature, named random streams, the SimPy kernel's tie order and the
fixed-step engine's steps.

Every reference value is computed independently of the code under test: hand solutions,
polynomials built from known roots, dense sampling + brentq, exact antiderivatives.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

from des import quadrature
from des.errors import SimulationError
from des.events import Event
from des.kernel import Simulation
from des.rng import RandomStreams
from des.roots import disk_interval, first_root, trig_coefficients, trig_roots
from des.timestep import run_fixed_step, steps
from des.trace import Trace
from models.harvesting import KINDS, rank as harvesting_rank
from models.mission import load_mission
from models.simulate import simulate


# ---------------------------------------------------------------------------- disk_interval
class TestDiskInterval:
    def test_hand_solution_crossing(self):
        # |(2t - 5, -3)| = 5  <=>  (2t - 5)^2 = 16  <=>  t = 1/2 or t = 9/2
        got = disk_interval(np.array([0.0, 0.0]), np.array([2.0, 0.0]), np.array([5.0, 3.0]), 5.0)
        assert got is not None
        assert got[0] == pytest.approx(0.5, abs=1e-14)
        assert got[1] == pytest.approx(4.5, abs=1e-14)

    def test_hand_solution_diagonal_start_inside(self):
        # p = (1, 1), u = (3, 4) (speed 5), w = (1, 1), r = 10: |(3t, 4t)| = 5|t| = 10 -> t = -+2
        got = disk_interval(np.array([1.0, 1.0]), np.array([3.0, 4.0]), np.array([1.0, 1.0]), 10.0)
        assert got == pytest.approx((-2.0, 2.0), abs=1e-14)

    def test_hand_solution_leaving_only(self):
        # start inside off-centre: p = (0, 0), u = (1, 0), w = (1, 0), r = 2: |t - 1| = 2 -> t = -1, 3
        got = disk_interval(np.array([0.0, 0.0]), np.array([1.0, 0.0]), np.array([1.0, 0.0]), 2.0)
        assert got == pytest.approx((-1.0, 3.0), abs=1e-14)

    def test_miss_and_tangent(self):
        p, u, w = np.array([0.0, 0.0]), np.array([1.0, 0.0]), np.array([5.0, 3.0])
        assert disk_interval(p, u, w, 3.0) is None  # tangent: zero-length contact
        assert disk_interval(p, u, w, 2.9) is None  # miss
        assert disk_interval(p, np.zeros(2), w, 10.0) is None  # not moving

    def test_tiny_chord_found(self):
        # chord of length 1e-4 (half-chord h = 5e-5) through the unit disk at (5, 5)
        h = 0.5e-4
        y0 = 5.0 + math.sqrt(1.0 - h * h)
        a = y0 - 5.0  # exact (Sterbenz); the reference uses this float offset exactly
        half = math.sqrt((1.0 - a) * (1.0 + a))
        got = disk_interval(np.array([0.0, y0]), np.array([1.0, 0.0]), np.array([5.0, 5.0]), 1.0)
        assert got is not None
        assert got[0] == pytest.approx(5.0 - half, abs=1e-10)
        assert got[1] == pytest.approx(5.0 + half, abs=1e-10)
        assert got[1] - got[0] == pytest.approx(2 * half, rel=1e-6)

    @settings(max_examples=100, deadline=None)
    @given(
        px=st.floats(-5, 5), py=st.floats(-5, 5), ux=st.floats(-3, 3), uy=st.floats(-3, 3),
        wx=st.floats(-5, 5), wy=st.floats(-5, 5), r=st.floats(0.1, 5),
    )
    def test_random_against_geometry(self, px, py, ux, uy, wx, wy, r):
        p, u, w = np.array([px, py]), np.array([ux, uy]), np.array([wx, wy])
        speed = math.hypot(ux, uy)
        assume(speed > 1e-3)
        # independent: distance of the line to w, foot of the perpendicular
        e = u / speed
        s_foot = float((w - p) @ e)  # arc length to the foot
        h = abs(float(e[0] * (w - p)[1] - e[1] * (w - p)[0]))
        got = disk_interval(p, u, w, r)
        if h >= r * (1 - 1e-9):
            if got is not None:  # near-tangent: only a vanishing interval is acceptable
                assert got[1] - got[0] < 1e-3
            return
        assume(r - h > 1e-6)
        half = math.sqrt((r - h) * (r + h))
        assert got is not None
        assert got[0] == pytest.approx((s_foot - half) / speed, abs=1e-8)
        assert got[1] == pytest.approx((s_foot + half) / speed, abs=1e-8)


# ---------------------------------------------------------------------------- trig_roots
def _sin_half_pair(a: float, b: float) -> np.ndarray:
    """Coefficients k = -1..1 of sin((u - a)/2) sin((u - b)/2) = [cos((a-b)/2) - cos(u - (a+b)/2)]/2."""
    m = 0.5 * (a + b)
    return np.array([-0.25 * np.exp(1j * m), 0.5 * math.cos(0.5 * (a - b)), -0.25 * np.exp(-1j * m)])


def _product_coefficients(roots: np.ndarray, scale: float) -> np.ndarray:
    """Laurent coefficients (k = -K..K) of scale * prod_k sin((u - u_k)/2), an even number of roots."""
    coef = np.array([scale], dtype=complex)
    for a, b in zip(roots[0::2], roots[1::2]):
        coef = np.convolve(coef, _sin_half_pair(a, b))
    return coef


@st.composite
def separated_roots(draw, min_sep=0.15):
    n = 2 * draw(st.integers(1, 4))
    pts = draw(st.lists(st.floats(0.0, 2 * math.pi, exclude_max=True), min_size=n, max_size=n))
    pts = np.sort(np.array(pts))
    gaps = np.diff(np.append(pts, pts[0] + 2 * math.pi))
    assume(gaps.min() > min_sep)
    return pts


def _assert_same_angles(got: np.ndarray, want: np.ndarray, period: float, tol: float) -> None:
    """Each wanted root has a distinct found root within tol, distance measured on the circle."""
    diff = np.abs(np.subtract.outer(want, got))
    diff = np.minimum(diff, period - diff)
    nearest = diff.argmin(axis=1)
    assert len(set(nearest.tolist())) == want.size, (got, want)
    assert diff.min(axis=1).max() <= tol, (got, want)


class TestTrigRoots:
    def test_product_coefficients_are_right(self):
        # the reference construction itself, against direct evaluation
        roots = np.array([0.3, 1.7, 2.9, 5.0])
        coef = _product_coefficients(roots, 2.0)
        u = np.linspace(0, 2 * np.pi, 37)
        k = np.arange(-2, 3)
        g = (np.exp(1j * np.outer(u, k)) @ coef).real
        direct = 2.0 * np.prod([np.sin((u - r) / 2) for r in roots], axis=0)
        np.testing.assert_allclose(g, direct, atol=1e-13)

    def test_hand_cosine(self):
        # cos(u) has roots pi/2, 3pi/2
        coef = np.array([0.5, 0.0, 0.5], dtype=complex)
        np.testing.assert_allclose(trig_roots(coef), [math.pi / 2, 3 * math.pi / 2], atol=1e-12)

    def test_no_real_roots(self):
        # 2 + cos(u) > 0
        coef = np.array([0.5, 2.0, 0.5], dtype=complex)
        assert trig_roots(coef).size == 0

    @settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
    @given(roots=separated_roots(), scale=st.floats(0.1, 10.0), sign=st.sampled_from([-1.0, 1.0]))
    def test_recovers_known_roots(self, roots, scale, sign):
        coef = _product_coefficients(roots, sign * scale)
        got = trig_roots(coef)
        assert got.size == roots.size
        _assert_same_angles(got, roots, 2 * math.pi, 1e-9)

    @settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
    @given(roots=separated_roots(), period=st.floats(0.5, 20.0))
    def test_recovers_known_roots_with_period(self, roots, period):
        coef = _product_coefficients(roots, 1.0)
        got = trig_roots(coef, period=period)
        assert got.size == roots.size
        _assert_same_angles(got, roots * period / (2 * math.pi), period, 1e-9 * period)

    def test_a_root_that_off_circle_values_polish_onto_counts_once(self):
        # sin u (2 + cos u): the off-circle pair z = -2 +- sqrt 3 has angle pi and, kept with
        # tol = inf, was polished onto the root pi, which came out three times; the copies'
        # zero-length gaps defeated the sign tests (an exact pass went unseen, see test_ellipses)
        coef = np.array([0.25j, 1j, 0.0, -1j, -0.25j])
        u = np.linspace(0.0, 2 * np.pi, 9)
        assert np.allclose((np.exp(1j * np.outer(u, np.arange(-2, 3))) @ coef).real, np.sin(u) * (2 + np.cos(u)))
        np.testing.assert_allclose(trig_roots(coef, tol=np.inf), [0.0, math.pi], atol=1e-12)
        np.testing.assert_allclose(trig_roots(coef), [0.0, math.pi], atol=1e-12)

    def test_roots_lie_in_half_open_period(self):
        # regression: np.mod of a tiny negative angle used to round up to 2 pi (fixed in f32381c)
        roots = np.array([0.0, 1.0, 2.0, 2.625])
        got = trig_roots(_product_coefficients(roots, -1.0))
        assert got.size == 4
        assert np.all((got >= 0.0) & (got < 2 * math.pi)), got

    def test_trig_coefficients_interpolate(self):
        # a degree-2 trigonometric polynomial sampled at 5 points is reproduced exactly
        N = 5
        u = 2 * np.pi * np.arange(N) / N
        f = lambda x: 1.0 + 2.0 * np.cos(x) - 0.5 * np.sin(2 * x) + 0.25 * np.cos(2 * x + 0.3)
        coef = trig_coefficients(f(u))
        x = np.linspace(0, 2 * np.pi, 50)
        k = np.arange(-2, 3)
        np.testing.assert_allclose((np.exp(1j * np.outer(x, k)) @ coef).real, f(x), atol=1e-13)


# ---------------------------------------------------------------------------- first_root
@st.composite
def cosine_sums(draw):
    """g(t) = c + sum a_k cos(w_k t + phi_k) with g(0) > 0, and |g''| <= sum |a_k| w_k^2."""
    n = draw(st.integers(1, 4))
    amps = draw(st.lists(st.floats(0.1, 2.0), min_size=n, max_size=n))
    freqs = draw(st.lists(st.floats(0.2, 6.0), min_size=n, max_size=n))
    phases = draw(st.lists(st.floats(0.0, 2 * math.pi), min_size=n, max_size=n))
    c = draw(st.floats(-1.5, 2.5))
    amps, freqs, phases = map(np.array, (amps, freqs, phases))
    g0 = c + float(amps @ np.cos(phases))
    assume(g0 > 1e-3)
    return c, amps, freqs, phases


def _reference_first_root(g, a: float, b: float, n: int = 200_001) -> float | None:
    """Dense sampling + brentq on the first sign change (the independent reference)."""
    t = np.linspace(a, b, n)
    v = g(t)
    neg = np.flatnonzero(v <= 0.0)
    if neg.size == 0:
        return None
    k = int(neg[0])
    if v[k] == 0.0:
        return float(t[k])
    return brentq(g, t[k - 1], t[k], xtol=1e-14, rtol=4 * np.finfo(float).eps)


class TestFirstRoot:
    def test_hand_linear(self):
        # g = 3 - 2t: root 1.5; g'' = 0 (any positive bound works)
        got = first_root(lambda t: 3 - 2 * t, lambda t: -2.0, 0.0, 10.0, 1.0, 1e-14, 1e-14)
        assert got == pytest.approx(1.5, abs=1e-12)

    def test_hand_first_of_several(self):
        # cos(t) + 0.5 on [0, 20]: roots 2pi/3, 4pi/3, ... first is 2pi/3
        got = first_root(lambda t: np.cos(t) + 0.5, lambda t: -np.sin(t), 0.0, 20.0, 1.0, 1e-14, 1e-14)
        assert got == pytest.approx(2 * math.pi / 3, abs=1e-10)

    def test_none_when_positive(self):
        assert first_root(lambda t: 2 + np.cos(t), lambda t: -np.sin(t), 0.0, 30.0, 1.0, 1e-14, 1e-14) is None

    def test_narrow_dip_is_not_skipped(self):
        # a dip below zero of width ~2e-3 at t = 7, far from the start
        g = lambda t: (t - 7.0) ** 2 - 1e-6
        dg = lambda t: 2 * (t - 7.0)
        got = first_root(g, dg, 0.0, 20.0, 2.0, 1e-16, 1e-14)
        assert got == pytest.approx(7.0 - 1e-3, abs=1e-10)

    def test_steep_guard_within_a_float_of_its_root(self):
        # |g'| times the spacing of floats near t0 (1.8e-15) exceeds gtol: g stays above gtol
        # at t0, so the bracket is narrower than any step; the root is within xtol of t0
        t0 = 15.505301762577
        g = lambda t: 2.8e-12 - 5309.0 * (t - t0) - 1e3 * (t - t0) ** 2
        dg = lambda t: -5309.0 - 2e3 * (t - t0)
        got = first_root(g, dg, t0, t0 + 1.0, 1.8e6, gtol=7.75e-13, xtol=5e-11)
        assert abs(got - t0) <= 5e-11

    def test_guard_too_steep_for_floats_is_an_error(self):
        # the first root is 1e-15 past t0, under the spacing of floats there, and no bracket
        # closes: an error, not 100000 steps that cannot move t
        t0 = 21.133773991121295
        with pytest.raises(SimulationError, match="too steep"):
            first_root(lambda t: 1.23 - 1e15 * (t - t0), lambda t: -1e15, t0, t0 + 1.0, 1.8e30,
                       gtol=1e-13, xtol=5e-11)

    @settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
    @given(f=cosine_sums(), b=st.floats(1.0, 15.0))
    def test_never_later_than_first_root(self, f, b):
        c, amps, freqs, phases = f

        def g(t):
            t = np.asarray(t, dtype=float)
            return c + np.cos(np.multiply.outer(t, freqs) + phases) @ amps

        def dg(t):
            return float(-(np.sin(freqs * t + phases) * freqs) @ amps)

        K = float(amps @ freqs**2)
        gtol = 1e-12
        got = first_root(lambda t: float(g(t)), dg, 0.0, b, K, gtol=gtol, xtol=1e-13)
        ref = _reference_first_root(g, 0.0, b)
        if ref is not None:
            assert got is not None, f"missed the root at {ref}"
            assert got <= ref + 1e-9, f"returned {got}, later than the first root {ref}"
        if got is not None:
            assert 0.0 <= got <= b
            # a genuine zero (or a touch within tolerance), and positive before it
            assert abs(float(g(got))) <= 1e-8
            before = np.linspace(0.0, got, 20_001)[:-1]
            before = before[before < got - 1e-7]
            assert np.all(g(before) > -1e-12)
            if ref is not None:
                # when the reference crossing is transversal, it is the same root
                slope = abs(dg(ref))
                if slope > 1e-3 and got > ref - 1e-3:
                    assert got == pytest.approx(ref, abs=1e-9)


# ---------------------------------------------------------------------------- quadrature
def _integrate(f, a, b, panel):
    t, w = quadrature.nodes(a, b, panel)
    return float(w @ f(t))


class TestQuadrature:
    @settings(max_examples=60, deadline=None)
    @given(
        coefs=st.lists(st.floats(-3, 3), min_size=1, max_size=21),
        a=st.floats(-3, 3), length=st.floats(0.01, 4), panel=st.floats(0.05, 5),
    )
    def test_nodes_integrate_polynomial(self, coefs, a, length, panel):
        b = a + length
        p = np.polynomial.Polynomial(coefs)
        P = p.integ()
        exact = P(b) - P(a)
        got = _integrate(p, a, b, panel)
        scale = np.polynomial.Polynomial(np.abs(coefs)).integ()
        bound = max(abs(a), abs(b))
        assert abs(got - exact) <= 1e-12 * max(1.0, float(scale(bound) * 2))

    @pytest.mark.parametrize("a,b,panel", [(0.0, 1.0, 0.25), (-2.0, 3.0, 10.0), (1.0, 7.0, 0.5)])
    def test_nodes_integrate_exp(self, a, b, panel):
        exact = math.exp(b) - math.exp(a)
        assert _integrate(np.exp, a, b, panel) == pytest.approx(exact, rel=1e-12)

    def test_nodes_of_an_empty_interval(self):
        assert quadrature.nodes(2.0, 2.0, 0.1)[0].size == 0
        assert quadrature.nodes(3.0, 2.0, 0.1)[0].size == 0

    @settings(max_examples=60, deadline=None)
    @given(
        coefs=st.lists(st.floats(-3, 3), min_size=1, max_size=21),
        a=st.floats(-2, 2),
        offsets=st.lists(st.floats(0.0, 3.0), min_size=1, max_size=30),
    )
    def test_cumulative_polynomial(self, coefs, a, offsets):
        p = np.polynomial.Polynomial(coefs)
        P = p.integ()
        ts = a + np.array(offsets)  # unsorted, possibly repeated, possibly == a
        got = quadrature.cumulative(lambda t: p(t), a, ts)
        exact = P(ts) - P(a)
        scale = np.polynomial.Polynomial(np.abs(coefs)).integ()(abs(a) + 3.0) * 2
        np.testing.assert_allclose(got, exact, rtol=0, atol=1e-12 * max(1.0, scale))

    @settings(max_examples=60, deadline=None)
    @given(
        coefs=st.lists(st.floats(-3, 3), min_size=1, max_size=quadrature.ORDER),
        a=st.floats(-3, 3), length=st.floats(0.01, 4), panel=st.floats(0.05, 5),
    )
    def test_running_is_exact_for_polynomials_below_the_order(self, coefs, a, length, panel):
        b = a + length
        p = np.polynomial.Polynomial(coefs)
        P = p.integ()
        t, _ = quadrature.nodes(a, b, panel)
        got = quadrature.running(np.stack((p(t), 2.0 * p(t)), axis=-1), a, b, panel)
        exact = np.append(P(t), P(b)) - P(a)
        scale = np.polynomial.Polynomial(np.abs(coefs)).integ()(max(abs(a), abs(b))) * 2
        np.testing.assert_allclose(got[:, 0], exact, rtol=0, atol=1e-12 * max(1.0, scale))
        np.testing.assert_allclose(got[:, 1], 2.0 * got[:, 0], rtol=1e-15, atol=1e-300)

    def test_running_matches_cumulative_on_a_graded_mesh(self):
        a, b = 0.5, 3.0
        t, _ = quadrature.nodes(a, b, 0.25, levels=24)
        f = lambda u: np.sqrt(u - 0.4) * np.cos(3 * u)  # noqa: E731
        want = quadrature.cumulative(f, a, np.append(t, b))
        np.testing.assert_allclose(quadrature.running(f(t), a, b, 0.25, levels=24), want, rtol=0, atol=1e-12)

    def test_interpolate_at_the_nodes_of_a_deeper_grading(self):
        """Values at the rule's nodes, interpolated at the nodes of a mesh graded to 24 levels
        (what the IPA's dJ3 mesh does): the function itself there, to rounding, and the rule's
        own values back at its nodes."""
        a, b = 0.5, 3.0
        f = lambda u: np.stack((np.cos(3 * u), np.exp(u) * np.sin(u)), axis=-1)  # noqa: E731
        t, _ = quadrature.nodes(a, b, 0.25)
        fine, _ = quadrature.nodes(a, b, 0.25, levels=24)
        np.testing.assert_allclose(quadrature.interpolate(f(t), a, b, 0.25, fine), f(fine), rtol=0, atol=1e-13)
        np.testing.assert_allclose(quadrature.interpolate(f(t), a, b, 0.25, t), f(t), rtol=0, atol=1e-13)
        mid = 0.5 * (a + b)  # a kink between panels is not smoothed over: each panel is its own
        g = lambda u: np.abs(u - mid)[:, None]  # noqa: E731
        panel = quadrature.nodes(a, b, 0.25)[0]
        np.testing.assert_allclose(quadrature.interpolate(g(panel), a, b, 0.25, fine), g(fine), rtol=0, atol=1e-12)

    def test_interpolate_on_a_mode_whose_end_panels_round_to_zero_width(self):
        """A mode 1e-9 long at t = 10: the deepest graded panels are narrower than a float's
        spacing there, so some edges coincide. The interpolant stays finite and exact (a
        zero-width panel's nodes are one time; an optimizer's iterate hit this and got NaN)."""
        a = 10.0
        b = a + 1e-9
        edges = quadrature._edges(a, b, 0.25, quadrature.GRADING_LEVELS)
        assert np.any(np.diff(edges) == 0.0)
        f = lambda u: np.stack((np.cos(u), np.sin(u)), axis=-1)  # noqa: E731  (a position, say)
        t, _ = quadrature.nodes(a, b, 0.25)
        x = np.append(quadrature.nodes(a, b, 0.25, levels=24)[0], [a, b])
        # (panels a few floats wide hold node times rounded together: the interpolant through
        # them is good to ~1e-12, not to rounding, which a time integral over them never sees)
        np.testing.assert_allclose(quadrature.interpolate(f(t), a, b, 0.25, x), f(x), rtol=0, atol=1e-11)

    @settings(max_examples=60, deadline=None)
    @given(
        coefs=st.lists(st.floats(-3, 3), min_size=1, max_size=8),
        cells=st.integers(1, 20), points=st.lists(st.floats(0.0, 1.0), min_size=1, max_size=20),
    )
    def test_cell_table_is_exact_for_polynomials_below_the_order(self, coefs, cells, points):
        p = np.polynomial.Polynomial(coefs)
        P = p.integ()
        edges = np.sort(np.append(np.linspace(-1.0, 2.0, cells + 1)[1:-1] + 0.01 * np.arange(cells - 1), [-1.0, 2.0]))
        table = quadrature.CellTable(lambda x: np.stack((p(x), -p(x)), axis=-1), edges, 8)
        x = -1.0 + 3.0 * np.array(points)
        scale = max(1.0, float(np.polynomial.Polynomial(np.abs(coefs)).integ()(2.0)) * 2)
        np.testing.assert_allclose(table(x)[:, 0], P(x) - P(-1.0), rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(table(x)[:, 1], -table(x)[:, 0], rtol=0, atol=1e-300)
        np.testing.assert_allclose(table.at(table.locate(x), derivative=True)[:, 0], p(x), rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(table.at_edges[:, 0], P(edges) - P(-1.0), rtol=0, atol=1e-12 * scale)

    @settings(max_examples=60, deadline=None)
    @given(y=st.lists(st.floats(-1.0, 1.0), min_size=1, max_size=12), degree=st.integers(0, 12))
    def test_legendre_basis_is_numpy_s_and_one_point_gives_the_same_bits(self, y, degree):
        y = np.array(y)
        basis = quadrature.legendre_basis(y, degree)
        np.testing.assert_allclose(basis, np.polynomial.legendre.legvander(y, degree), rtol=0, atol=1e-14)
        for k in range(y.size):  # the float recurrence of one point against the array one
            np.testing.assert_array_equal(quadrature.legendre_basis(y[k:k + 1], degree), basis[k:k + 1])

    def test_cell_table_of_a_smooth_function_is_exact_to_rounding(self):
        table = quadrature.CellTable(np.cos, np.linspace(0.0, 10.0, 201), 10)
        x = np.random.default_rng(2).uniform(0.0, 10.0, 500)
        np.testing.assert_allclose(table(x), np.sin(x), rtol=0, atol=5e-15)
        located = table.locate(x)
        np.testing.assert_allclose(table.at(located), table(x), rtol=0, atol=0)
        np.testing.assert_allclose(table.at(located, derivative=True), np.cos(x), rtol=0, atol=5e-15)

    def test_cell_tables_on_the_same_edges_share_located_points(self):
        # tables on the same edges and order read one located set; a known cell skips the
        # search; one point (a matrix product) agrees with the batch (matmul or einsum)
        edges = np.linspace(0.0, 10.0, 201)
        scalar = quadrature.CellTable(np.cos, edges, 10)
        vector = quadrature.CellTable(lambda x: np.stack((np.cos(x), np.sin(x), x), axis=-1), edges, 10)
        x = np.random.default_rng(3).uniform(0.0, 10.0, 300)
        located = scalar.locate(x)
        np.testing.assert_array_equal(vector.at(located), vector(x))
        np.testing.assert_allclose(vector.at(located)[:, :2], np.stack((np.sin(x), 1.0 - np.cos(x)), axis=-1),
                                   rtol=0, atol=5e-15)
        np.testing.assert_array_equal(scalar.locate(x, located[0])[1], located[1])
        for k in range(0, x.size, 37):
            one = scalar.locate(x[k:k + 1])
            np.testing.assert_allclose(vector.at(one), vector.at(located)[k:k + 1], rtol=1e-15, atol=1e-16)
            np.testing.assert_allclose(scalar.at(one), scalar.at(located)[k:k + 1], rtol=1e-15, atol=1e-16)
            np.testing.assert_allclose(scalar.at(one, derivative=True), np.cos(x[k:k + 1]), rtol=0, atol=5e-15)

    @pytest.mark.parametrize("delta", [1e-1, 1e-4, 1e-8, 0.0])
    @pytest.mark.parametrize("graded", [True, False])
    def test_running_adaptive_resolves_a_close_pass(self, delta, graded):
        # the direction to a point passed at distance delta, (t - p) / sqrt((t - p)^2 + delta^2),
        # turns on the scale delta; its integral is sqrt((t - p)^2 + delta^2) - sqrt((a - p)^2 + delta^2)
        a, b, p, panel = 0.3, 2.1, 1.234567, 0.25
        f = lambda t: np.stack([(t - p) / np.maximum(np.hypot(t - p, delta), 1e-300), np.ones_like(t)], -1)  # noqa: E731
        t, _ = quadrature.nodes(a, b, panel)
        exact = np.hypot(np.append(t, b) - p, delta) - np.hypot(a - p, delta)
        close = {"point": p, "width": delta, "reach": 0.5} if graded else {}
        got = quadrature.running_adaptive(f(t), f, a, b, panel, **close)
        np.testing.assert_allclose(got[:, 0], exact, rtol=0, atol=1e-12 if graded else 1e-9)
        np.testing.assert_allclose(got[:, 1], np.append(t, b) - a, rtol=0, atol=1e-13)
        if delta <= 1e-4:  # the rule alone does not resolve it
            assert np.abs(quadrature.running(f(t), a, b, panel)[:, 0] - exact).max() > 1e-6

    def test_running_adaptive_cuts_at_kinks_and_leaves_smooth_integrands_alone(self):
        a, b, c, panel = 0.0, 1.7, 0.61, 0.25
        t, _ = quadrature.nodes(a, b, panel)
        got = quadrature.running_adaptive(np.abs(t - c), lambda u: np.abs(u - c), a, b, panel, cuts=np.array([c]))
        tt = np.append(t, b)
        exact = np.where(tt < c, c * tt - tt**2 / 2, c**2 / 2 + (tt - c) ** 2 / 2)
        np.testing.assert_allclose(got, exact, rtol=0, atol=1e-14)

        def never(u):
            raise AssertionError("evaluated a smooth integrand again")

        np.testing.assert_allclose(quadrature.running_adaptive(np.cos(t), never, a, b, panel),
                                   quadrature.running(np.cos(t), a, b, panel), rtol=0, atol=0)

    def test_running_adaptive_stops_on_a_noisy_integrand(self):
        rng = np.random.default_rng(1)
        calls = []

        def noise(u):
            calls.append(u.size)
            return rng.standard_normal(u.size)

        a, b, panel = 0.0, 1.0, 0.25
        t, _ = quadrature.nodes(a, b, panel)
        out = quadrature.running_adaptive(noise(t), noise, a, b, panel)
        assert np.all(np.isfinite(out))
        assert sum(calls[1:]) <= 2 * quadrature.ADAPTIVE_GROWTH * t.size  # each bisection evaluates two panels

    def test_cumulative_exp(self):
        rng = np.random.default_rng(5)
        ts = rng.uniform(-1.0, 4.0, size=50)
        a = -1.0
        got = quadrature.cumulative(np.exp, a, ts)
        np.testing.assert_allclose(got, np.exp(ts) - np.exp(a), rtol=1e-12)
        # and at t == a
        assert quadrature.cumulative(np.exp, a, np.array([a]))[0] == 0.0


# ---------------------------------------------------------------------------- RandomStreams
class TestRandomStreams:
    def test_same_name_same_numbers(self):
        a = RandomStreams(42).stream("arrival/0").standard_normal(100)
        b = RandomStreams(42).stream("arrival/0").standard_normal(100)
        np.testing.assert_array_equal(a, b)
        # twice from the same object as well
        s = RandomStreams(42)
        np.testing.assert_array_equal(s.stream("arrival/0").random(10), s.stream("arrival/0").random(10))

    def test_different_names_differ(self):
        s = RandomStreams(42)
        names = [f"arrival/{i}" for i in range(20)] + ["agent/0", "policy"]
        draws = [s.stream(n).random(8) for n in names]
        for i in range(len(draws)):
            for j in range(i + 1, len(draws)):
                assert not np.array_equal(draws[i], draws[j]), (names[i], names[j])

    def test_different_seeds_differ(self):
        a = RandomStreams(1).stream("arrival/0").random(8)
        b = RandomStreams(2).stream("arrival/0").random(8)
        assert not np.array_equal(a, b)

    def test_independent_of_creation_order(self):
        s1 = RandomStreams(7)
        x1 = s1.stream("arrival/0").random(5)
        y1 = s1.stream("arrival/1").random(5)
        s2 = RandomStreams(7)
        y2 = s2.stream("arrival/1").random(5)
        _ = s2.stream("other").random(100)
        x2 = s2.stream("arrival/0").random(5)
        np.testing.assert_array_equal(x1, x2)
        np.testing.assert_array_equal(y1, y2)

    def test_streams_are_uncorrelated(self):
        s = RandomStreams(3)
        a = s.stream("arrival/0").standard_normal(20_000)
        b = s.stream("arrival/1").standard_normal(20_000)
        assert abs(np.corrcoef(a, b)[0, 1]) < 0.04  # ~ 5.6 sigma for independent streams

    def test_negative_seed_rejected(self):
        with pytest.raises(ValueError):
            RandomStreams(-1)


# ---------------------------------------------------------------------------- kernel tie order
class _Scripted:
    """A component that emits a fixed list of events (time order), one at a time."""

    def __init__(self, events: list[Event]) -> None:
        self.pending = list(events)

    def predict(self):
        if not self.pending:
            return None
        e = self.pending[0]
        return (e.time, e)

    def wake(self, time):
        return None


class _FakeModel:
    """apply() removes the fired event from its owner and asks nothing else to replan."""

    def __init__(self) -> None:
        self.components: dict[object, _Scripted] = {}
        self.applied: list[Event] = []

    def apply(self, event: Event):
        self.applied.append(event)
        for key, comp in self.components.items():
            if comp.pending and comp.pending[0] is event:
                comp.pending.pop(0)
                return {key}
        raise AssertionError(f"event {event} not owned by any component")


def _run(scripts: dict[object, list[Event]], rank, horizon: float = 10.0):
    model = _FakeModel()
    sim = Simulation(horizon, model.apply, None, rank)
    for key, events in scripts.items():
        comp = _Scripted(events)
        model.components[key] = comp
        sim.add(key, comp)
    sim.run()
    return sim.trace.events, model.applied


class TestKernelTieOrder:
    def test_rank_orders_simultaneous_events(self):
        order = {"alpha": 1, "beta": 0}
        rank = lambda e: order[e.kind]
        a = Event(1.0, "alpha", 0, None)
        b = Event(1.0, "beta", 1, None)
        # 'alpha' component added first: the rank still puts 'beta' first
        trace, applied = _run({"A": [a], "B": [b]}, rank)
        assert [e.kind for e in trace] == ["beta", "alpha"]
        assert applied == trace
        # reversing the rank reverses the order (it is the rank, not the insertion order)
        order.update(alpha=0, beta=1)
        trace, _ = _run({"A": [a], "B": [b]}, rank)
        assert [e.kind for e in trace] == ["alpha", "beta"]
        order.update(alpha=0, beta=1)
        trace, _ = _run({"B": [b], "A": [a]}, rank)
        assert [e.kind for e in trace] == ["alpha", "beta"]

    def test_time_before_rank(self):
        rank = lambda e: {"late": 0, "early": 5}[e.kind]
        trace, _ = _run({"A": [Event(2.0, "late")], "B": [Event(1.0, "early")]}, rank)
        assert [(e.time, e.kind) for e in trace] == [(1.0, "early"), (2.0, "late")]

    def test_harvesting_rank_on_all_kinds(self):
        # one component per kind, all at t = 3, added in reverse of the expected order
        events = [Event(3.0, k, 0 if k not in ("base+", "base0") else None, 0) for k in KINDS]
        scripts = {("c", k): [e] for k, e in zip(range(len(events)), reversed(events))}
        trace, _ = _run(scripts, harvesting_rank)
        assert [e.kind for e in trace] == list(KINDS)
        # the documented tie-break: leaving before emptying before entering
        kinds = [e.kind for e in trace]
        assert kinds.index("delta+") < kinds.index("xi0") < kinds.index("delta0")
        assert kinds.index("base+") < kinds.index("zeta0") < kinds.index("base0")

    def test_harvesting_rank_target_then_agent(self):
        evs = [Event(1.0, "delta0", 2, 0), Event(1.0, "delta0", 0, 1), Event(1.0, "delta0", 0, 0),
               Event(1.0, "delta0", 1, 3)]
        scripts = {k: [e] for k, e in enumerate(evs)}
        trace, _ = _run(scripts, harvesting_rank)
        assert [(e.target, e.agent) for e in trace] == [(0, 0), (0, 1), (1, 3), (2, 0)]

    def test_caused_event_comes_after_its_cause(self):
        # B has nothing to predict until A's event happens; then it predicts an event at the same
        # instant with a *smaller* rank: it still comes after its cause
        model = _FakeModel()
        a, b = _Scripted([Event(1.0, "cause")]), _Scripted([])
        model.components.update(A=a, B=b)

        def apply(event):
            keys = model.apply(event)
            if event.kind == "cause":
                b.pending.append(Event(1.0, "effect"))
                keys = keys | {"B"}
            return keys

        sim = Simulation(10.0, apply, None, lambda e: {"cause": 5, "effect": 0}[e.kind])
        sim.add("A", a)
        sim.add("B", b)
        sim.run()
        assert [(e.time, e.kind) for e in sim.trace.events] == [(1.0, "cause"), (1.0, "effect")]

    def test_events_at_or_after_horizon_are_dropped(self):
        rank = lambda e: 0
        trace, _ = _run({"A": [Event(1.0, "x"), Event(10.0, "x")], "B": [Event(12.0, "y")]}, rank, 10.0)
        assert [e.time for e in trace] == [1.0]


class _Zeno:
    """Predicts an event at the current time, forever."""

    def __init__(self, env_holder) -> None:
        self.env_holder = env_holder

    def predict(self):
        t = self.env_holder[0].env.now
        return (t, Event(t, "z"))

    def wake(self, time):
        return None


def test_zeno_behaviour_is_stopped():
    holder = []
    sim = Simulation(10.0, lambda e: {"Z"}, None, lambda e: 0)
    holder.append(sim)
    sim.add("Z", _Zeno(holder))
    with pytest.raises(SimulationError, match="Zeno"):
        sim.run()
    assert len(sim.trace.events) <= Simulation.MAX_EVENTS_AT_ONE_INSTANT + 1


class _Picky(Exception):
    """An error whose constructor does not take its own ``args``: SimPy cannot rebuild it."""

    def __init__(self, code: int, detail: str) -> None:
        super().__init__(f"{code}: {detail}")


def test_a_listeners_error_is_raised_as_itself_and_ends_the_run():
    """SimPy re-raises a process's error as ``type(e)(*e.args)``, a TypeError about _Picky's
    constructor here; the run raises the listener's own error, and no event follows it."""
    model = _FakeModel()
    model.components.update(A=_Scripted([Event(1.0, "x"), Event(2.0, "x")]))
    sim = Simulation(10.0, model.apply, None, lambda e: 0)
    sim.add("A", model.components["A"])
    raised = _Picky(7, "refused")

    class Refuses:
        def on_event(self, event, view):
            raise raised

    sim.bus.subscribe(Refuses())
    with pytest.raises(_Picky) as caught:
        sim.run()
    assert caught.value is raised and str(caught.value) == "7: refused"
    assert [e.time for e in sim.trace.events] == [1.0]


class TestFixedStep:
    def test_steps_cover_the_horizon_with_a_short_last_one(self):
        class Clock:
            def __init__(self):
                self.steps = []

            def step(self, t, h):
                self.steps.append((t, h))
                return []

        model = Clock()
        run_fixed_step(model, 1.0, 0.3)
        assert [round(t, 12) for t, _ in model.steps] == [0.0, 0.3, 0.6, 0.9]
        assert sum(h for _, h in model.steps) == pytest.approx(1.0, abs=1e-15)
        assert steps(1.0, 0.3) == 4 and steps(1.0, 0.25) == 4

    def test_a_step_longer_than_the_horizon_is_an_error(self):
        assert steps(1.0, 1.0) == 1  # one step over the whole horizon is the longest
        with pytest.raises(ValueError, match="longer than"):  # it ran none, and J = 0
            run_fixed_step(None, 1.0, 1e15)

    def test_too_many_steps_is_an_error_not_a_hang(self):
        with pytest.raises(ValueError, match="more than 1e\\+07"):
            run_fixed_step(None, 50.0, 1e-12)


# ---------------------------------------------------------------------------- plug-in protocol
class _Heard:
    """A listener that keeps what it hears."""

    def __init__(self) -> None:
        self.heard: list[str] = []

    def on_event(self, event, view) -> None:
        self.heard.append(event.kind)


class TestTraceRecord:
    def test_a_value_goes_on_the_row_of_the_event_being_dispatched(self):
        trace = Trace()
        trace.on_event(Event(1.0, "a"), None)
        trace.on_event(Event(2.0, "b"), None)
        trace.dispatching = True  # as the kernel sets it around each publish
        trace.record(H_k=np.float64(0.5), count=3)
        frame = trace.to_frame()
        assert frame["H_k"].isna().tolist() == [True, False] and frame["count"][1] == 3.0

    def test_before_the_first_event_says_where_to_record(self):
        with pytest.raises(RuntimeError, match=r"^record: no event is being dispatched .*"
                                               r"record from a listener's on_event$"):
            Trace().record(H_k=1.0)

    def test_a_value_that_is_not_a_number_names_its_column_and_records_nothing(self):
        trace = Trace()
        trace.on_event(Event(1.0, "a"), None)
        trace.dispatching = True
        with pytest.raises(TypeError,
                           match="^record: column 'assigned' must be a number, got str$"):
            trace.record(H_k=1.0, assigned=str([3, 2]))
        with pytest.raises(TypeError, match="^record: column 'flag' must be a number, got bool$"):
            trace.record(flag=True)
        with pytest.raises(ValueError, match="^record: column 'gap' must be finite, got nan$"):
            trace.record(H_k=1.0, gap=float("nan"))  # NaN would read as "not recorded"
        with pytest.raises(ValueError, match="^record: column 'time' is an event column"):
            trace.record(time=1.0)
        assert trace.records == {}


class TestBusSubscriptions:
    def test_kinds_are_checked_against_the_models_kinds(self):
        untold = Simulation(1.0, lambda e: set(), None, lambda e: 0)
        untold.bus.subscribe(_Heard(), kinds={"anything"})  # the model did not say its kinds
        sim = Simulation(1.0, lambda e: set(), None, lambda e: 0, KINDS)
        with pytest.raises(ValueError, match="^kinds: unknown event kind 'xi_0'; known: delta"):
            sim.bus.subscribe(_Heard(), kinds=["xi0", "xi_0"])
        with pytest.raises(TypeError, match="^kinds: must be a collection of event kinds, not "
                                            "the str 'xi0'$"):
            sim.bus.subscribe(_Heard(), kinds="xi0")
        with pytest.raises(TypeError, match=r"^listener: object has no on_event\(event, view\)$"):
            sim.bus.subscribe(object())
        heard = _Heard()
        sim.bus.subscribe(heard, kinds={"xi0"})
        with pytest.raises(ValueError, match="^listener: this _Heard is already subscribed; "
                                             "subscribe it once, to every kind it needs$"):
            sim.bus.subscribe(heard, kinds={"zeta0"})  # it would hear each event twice
        sim.bus.subscribe(_Heard())  # another listener of the same class is another listener


class TestSimulateListeners:
    MISSION = Path(__file__).resolve().parents[1] / "examples" / "case-i.toml"

    def test_the_time_engine_refuses_listeners(self):
        with pytest.raises(ValueError, match='^listeners: the time-driven engine publishes no '
                                             'events; use engine="event"$'):
            simulate(load_mission(self.MISSION), engine="time", dt=0.05, listeners=[_Heard()])

    def test_a_listener_with_attach_reaches_the_bus_and_the_trace(self):
        class QueuesAtEmpty:
            def attach(self, system, sim) -> None:
                self.sim = sim
                sim.bus.subscribe(self, kinds={"xi0"})

            def on_event(self, event, view) -> None:
                self.sim.trace.record(X_sum=view.X.sum())

        plain = _Heard()
        events = simulate(load_mission(self.MISSION), listeners=[plain, QueuesAtEmpty()],
                          plot_samples=0).events
        assert plain.heard == events.kind.tolist()
        assert set(events.dropna(subset=["X_sum"]).kind) == {"xi0"}
        assert (events.kind == "xi0").sum() == events.X_sum.notna().sum() > 0

    def test_recording_after_the_run_is_refused(self):
        """After the run no event is being dispatched: the value would land on the last row."""
        class Keeps:
            def attach(self, system, sim) -> None:
                self.sim = sim
                sim.bus.subscribe(self, kinds={"xi0"})

            def on_event(self, event, view) -> None: ...

        keeps = Keeps()
        simulate(load_mission(self.MISSION), listeners=[keeps], plot_samples=0)
        with pytest.raises(RuntimeError, match=r"^record: no event is being dispatched \(before "
                                               r"the first event, as in attach\(\), or after the run\)"):
            keeps.sim.trace.record(late=1.0)
        assert keeps.sim.trace.records == {}

    def test_a_harvesting_subscription_to_an_unknown_kind_is_refused(self):
        class Typo:
            def attach(self, system, sim) -> None:
                sim.bus.subscribe(self, kinds={"xi_0"})

            def on_event(self, event, view) -> None: ...

        with pytest.raises(ValueError, match="^kinds: unknown event kind 'xi_0'; known: "
                                             + ", ".join(KINDS).replace("+", r"\+") + "$"):
            simulate(load_mission(self.MISSION), attach=[lambda system: Typo()], plot_samples=0)
