"""Tests for models.hull: hull, inverse-distance moments (eqs. (4.17)-(4.20)).

Independent references (no triangles, no polar angles, nothing shared with the module):

* ``brute``: Cartesian slicing. The x-integral over each horizontal section of the polygon is
  elementary (antiderivatives of u^j / sqrt(u^2 + k^2)), the y-integral is adaptive
  Gauss-Kronrod (scipy ``quad_vec``, epsrel 1e-12) with break points wherever the slice
  integrand is not smooth (vertex heights, c_y, c_y +- r, and the heights where the circle
  |w - c| = r crosses an edge: without the last ones QUADPACK's error estimate is fooled by
  the kink and the reference is off by ~1e-9, which this suite caught).
* ``brute_nested``: fully numeric adaptive quadrature of the raw integrand (``quad_vec`` in x
  inside ``quad_vec`` in y, break points at the circle d = r), slow; it validates ``brute``.

Observed: the two references agree to ~1e-14; the module agrees with them to ~1e-15
typically and 3e-12 at worst over 3000 random cases (m2, center far outside a thin hull,
where m2 = |c|^2 m0 + 2 c.I1 + I2 cancels). Assertions use 1e-10 (the brief asks for 1e-6).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.integrate import quad_vec

from models.hull import (
    InverseDistanceMoments,
    convex_hull,
    inverse_distance_moments,
    mission_moments,
    polygon_area,
)

# ------------------------------------------------------------------------------------
# Brute-force reference
# ------------------------------------------------------------------------------------


def _x_section(poly: np.ndarray, y: float) -> tuple[float, float] | None:
    """x-interval of the convex polygon on the horizontal line at height y."""
    xs = []
    n = len(poly)
    for k in range(n):
        (x0, y0), (x1, y1) = poly[k], poly[(k + 1) % n]
        lo, hi = min(y0, y1), max(y0, y1)
        if lo <= y <= hi:
            if y1 == y0:
                xs += [x0, x1]
            else:
                xs.append(x0 + (x1 - x0) * (y - y0) / (y1 - y0))
    if not xs:
        return None
    return min(xs), max(xs)


def _y_breaks(poly, cx, cy, r):
    """Heights where the slice integral is not smooth: vertices, c_y, c_y +- r, and the points
    where the circle |w - c| = r crosses a polygon edge (a band end meets a section end)."""
    ys = list(poly[:, 1]) + [cy, cy - r, cy + r]
    c = np.array([cx, cy])
    for k in range(len(poly)):
        a, b = poly[k], poly[(k + 1) % len(poly)]
        e, f = b - a, a - c
        A, B, C = e @ e, 2 * e @ f, f @ f - r * r
        disc = B * B - 4 * A * C
        if A > 0 and disc >= 0:
            for t in ((-B - math.sqrt(disc)) / (2 * A), (-B + math.sqrt(disc)) / (2 * A)):
                if 0 <= t <= 1:
                    ys.append(a[1] + t * e[1])
    ymin, ymax = poly[:, 1].min(), poly[:, 1].max()
    return sorted({float(y) for y in ys if ymin < y < ymax})


def _g_coeffs(y, cx, sx, sy):
    """Integrands [1, x, y, x^2+y^2, |s-w|^2] as polynomials c0 + c1 u + c2 u^2 in u = x - cx."""
    return np.array(
        [
            [1.0, 0.0, 0.0],
            [cx, 1.0, 0.0],
            [y, 0.0, 0.0],
            [cx * cx + y * y, 2 * cx, 1.0],
            [(cx - sx) ** 2 + (y - sy) ** 2, 2 * (cx - sx), 1.0],
        ]
    )


def _slice_exact(u0, u1, k, r, coef):
    """int_{u0}^{u1} (c0 + c1 u + c2 u^2) / max(sqrt(u^2 + k^2), r) du, Cartesian closed form."""

    def band(u):  # |w - c| < r: integrand / r
        return np.array([u, u * u / 2, u**3 / 3]) / r

    def far(u):  # 1 / sqrt(u^2 + k^2)
        D = math.hypot(u, k)
        # asinh(u/k) up to a constant; for k < r the far pieces have |u| >= sqrt(r^2-k^2) > 0
        # of one sign, where sign(u) log(|u| + D) is an antiderivative that avoids u/k.
        A0 = math.asinh(u / k) if k >= r else math.log(abs(u) + D) * (1.0 if u > 0 else -1.0)
        return np.array([A0, D, 0.5 * (u * D - k * k * A0)])

    cuts = [u0, u1]
    if k < r:
        a = math.sqrt(r * r - k * k)
        cuts += [p for p in (-a, a) if u0 < p < u1]
    cuts = sorted(cuts)
    tot = np.zeros(3)
    for lo, hi in zip(cuts[:-1], cuts[1:]):
        mid = 0.5 * (lo + hi)
        G = band if mid * mid + k * k < r * r else far
        tot += G(hi) - G(lo)
    return coef @ tot


def brute(poly, center, r, s=None, epsrel=1e-12):
    """Reference for [m0, m1x, m1y, m2, int |s-w|^2/d^+] over the convex polygon ``poly``.

    Cartesian slicing: for each height y the x-integral over the polygon's section is done
    in closed form (elementary antiderivatives of 1/sqrt(u^2+k^2)), and the y-integral by
    adaptive Gauss-Kronrod (scipy quad_vec) with break points at every vertex height and at
    c_y, c_y +- r and circle/edge crossings (where the slice integrand is not smooth). No triangles, no polar angles.
    """
    poly = np.asarray(poly, float)
    cx, cy = map(float, center)
    sx, sy = (0.0, 0.0) if s is None else map(float, s)
    ymin, ymax = poly[:, 1].min(), poly[:, 1].max()
    scale = np.ptp(poly, axis=0).max()

    def slice_integral(y):
        sec = _x_section(poly, y)
        if sec is None or sec[1] <= sec[0]:
            return np.zeros(5)
        return _slice_exact(sec[0] - cx, sec[1] - cx, abs(y - cy), r, _g_coeffs(y, cx, sx, sy))

    ypts = _y_breaks(poly, cx, cy, r)
    val, _ = quad_vec(
        slice_integral,
        ymin,
        ymax,
        epsabs=1e-15 * scale**2,
        epsrel=epsrel,
        points=ypts or None,
        limit=1000,
    )
    return val


def brute_nested(poly, center, r, s=None, epsrel=1e-11):
    """Fully numeric reference: adaptive quad_vec in x inside adaptive quad_vec in y of the
    raw integrand, break points at the circle d = r, the center and the vertex heights.
    Slow; used to validate :func:`brute` itself."""
    poly = np.asarray(poly, float)
    cx, cy = map(float, center)
    sx, sy = (0.0, 0.0) if s is None else map(float, s)
    ymin, ymax = poly[:, 1].min(), poly[:, 1].max()
    scale = np.ptp(poly, axis=0).max()

    def f(x, y):
        d = max(math.hypot(x - cx, y - cy), r)
        return np.array([1.0, x, y, x * x + y * y, (x - sx) ** 2 + (y - sy) ** 2]) / d

    def inner(y):
        sec = _x_section(poly, y)
        if sec is None or sec[1] <= sec[0]:
            return np.zeros(5)
        xl, xr = sec
        pts = [cx]
        if abs(y - cy) < r:
            dx = math.sqrt(r * r - (y - cy) ** 2)
            pts += [cx - dx, cx + dx]
        pts = sorted(p for p in pts if xl < p < xr)
        val, _ = quad_vec(
            lambda x: f(x, y), xl, xr, epsabs=1e-14 * scale, epsrel=epsrel, points=pts or None
        )
        return val

    ypts = _y_breaks(poly, cx, cy, r)
    val, _ = quad_vec(
        inner, ymin, ymax, epsabs=1e-14 * scale**2, epsrel=epsrel, points=ypts or None, limit=400
    )
    return val


def rel_err(m: InverseDistanceMoments, ref: np.ndarray) -> dict[str, float]:
    """Relative errors; m1 relative to |c-free| scale m0 * max|w| so near-zero comps are fair."""
    return {
        "m0": abs(m.m0 - ref[0]) / abs(ref[0]),
        "m1": float(np.linalg.norm(m.m1 - ref[1:3]) / np.linalg.norm(ref[1:3])),
        "m2": abs(m.m2 - ref[3]) / abs(ref[3]),
    }


def square_inv_dist(cx, cy, L=1.0):
    """Closed form of int over [0,L]^2 of 1/|w - c| for c inside (four rectangles at c)."""

    def F(a, b):  # int_0^a int_0^b dx dy / sqrt(x^2 + y^2)
        return a * math.asinh(b / a) + b * math.asinh(a / b)

    return F(cx, cy) + F(L - cx, cy) + F(cx, L - cy) + F(L - cx, L - cy)


SQUARE = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])

# ------------------------------------------------------------------------------------
# convex_hull
# ------------------------------------------------------------------------------------


def test_convex_hull_ccw_and_contains_all_points():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(50, 2))
    v = convex_hull(pts)
    assert polygon_area(v) > 0  # counter-clockwise
    n = len(v)
    for k in range(n):  # every point left of (or on) every directed edge
        a, b = v[k], v[(k + 1) % n]
        cross = (b[0] - a[0]) * (pts[:, 1] - a[1]) - (b[1] - a[1]) * (pts[:, 0] - a[0])
        assert np.all(cross >= -1e-12)
    # the hull vertices are input points
    assert all(np.any(np.all(np.isclose(pts, p), axis=1)) for p in v)


def test_convex_hull_square_with_interior_points():
    pts = np.vstack([SQUARE, [[0.5, 0.5], [0.2, 0.7], [0.5, 0.0]]])
    v = convex_hull(pts)
    assert len(v) == 4
    assert polygon_area(v) == pytest.approx(1.0, rel=1e-15)


@pytest.mark.parametrize(
    "pts, nverts",
    [
        (np.zeros((0, 2)), 0),
        (np.array([[1.0, 2.0]]), 1),
        (np.array([[1.0, 2.0], [1.0, 2.0], [1.0, 2.0]]), 1),
        (np.array([[0.0, 0.0], [3.0, 1.0]]), 2),
        (np.array([[0.0, 0.0], [1.0, 1.0], [3.0, 3.0], [2.0, 2.0]]), 2),
    ],
)
def test_degenerate_hull_has_zero_moments(pts, nverts):
    v = convex_hull(pts)
    assert v.shape == (nverts, 2)
    assert polygon_area(v) == 0.0
    m = inverse_distance_moments(v, [0.5, 0.5], 0.1)
    assert m.m0 == 0.0 and m.m2 == 0.0 and np.all(m.m1 == 0.0)
    assert np.all(m.quadratic(np.ones((3, 2))) == 0.0)


def test_collinear_hull_endpoints():
    v = convex_hull(np.array([[0.0, 0.0], [1.0, 1.0], [3.0, 3.0], [2.0, 2.0]]))
    assert {tuple(p) for p in v} == {(0.0, 0.0), (3.0, 3.0)}
    # an explicitly passed collinear "polygon" is also a null set
    m = inverse_distance_moments(np.array([[0.0, 0.0], [1.0, 1.0], [3.0, 3.0]]), [0, 0], 1.0)
    assert m == InverseDistanceMoments.zero()


# ------------------------------------------------------------------------------------
# Moments against independent references
# ------------------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["exact", "gauss"])
def test_square_deep_center_tiny_r_analytic(method):
    # Disk of radius r fully inside: m0 = int_sq 1/|w-c| - int_disk 1/|w-c| + int_disk 1/r
    #                                   = closed form - 2 pi r + pi r.
    c, r = (0.37, 0.58), 1e-3
    exact = square_inv_dist(*c) - math.pi * r
    m = inverse_distance_moments(SQUARE, c, r, method=method)
    assert m.m0 == pytest.approx(exact, rel=1e-12)
    ref = brute(SQUARE, c, r)
    assert ref[0] == pytest.approx(exact, rel=1e-12)  # the reference itself is this good
    assert max(rel_err(m, ref).values()) < 1e-11


@pytest.mark.parametrize(
    "poly, c, r",
    [
        (SQUARE, (0.37, 0.58), 0.2),
        (SQUARE, (1.2, 0.5), 0.5),
        # center on a vertex, circle d = r crossing both adjacent edges (kinks inside slices)
        (np.array([[0.0, 0.0], [1.0, 0.3125], [0.0, 0.25]]), (1.0, 0.3125), 1.0),
        (np.array([[0.0, 0.0], [2.0, 0.3], [1.4, 1.5], [-0.3, 0.9]]), (-0.5, 2.0), 0.7),
    ],
)
def test_references_agree_with_each_other(poly, c, r):
    # Validates the semi-analytic reference against a fully numeric nested quadrature.
    s = (0.3, -0.4)
    a = brute(poly, c, r, s=s)
    b = brute_nested(poly, c, r, s=s)
    np.testing.assert_allclose(a, b, rtol=1e-10)
    m = inverse_distance_moments(poly, c, r)
    assert max(rel_err(m, b).values()) < 1e-10


def test_disk_formula_regular_polygon():
    # A regular 2000-gon of circumradius R about the center: m0 -> 2 pi (R - r/2) (the area
    # integral of (3.52) with the polar area element), with polygon error O(1/n^2).
    R, r, n = 2.0, 0.5, 2000
    th = 2 * np.pi * np.arange(n) / n
    poly = R * np.column_stack([np.cos(th), np.sin(th)])
    m = inverse_distance_moments(poly, [0.0, 0.0], r)
    # exact for the polygon: inside-disk part pi r, outside part sum over triangles
    assert m.m0 == pytest.approx(2 * np.pi * (R - r / 2), rel=1e-5)
    assert np.linalg.norm(m.m1) < 1e-12


def _polygon_strategy():
    pt = st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0))
    return st.lists(pt, min_size=3, max_size=8).map(np.array)


@st.composite
def polygon_center_r(draw):
    pts = draw(_polygon_strategy())
    v = convex_hull(pts)
    area = polygon_area(v)
    # reject near-degenerate polygons (would just make the reference slow, not wrong)
    assume(len(v) >= 3 and area > 0.05)
    kind = draw(st.sampled_from(["inside", "vertex", "edge", "outside", "edge_line"]))
    if kind == "inside":
        w = np.array(draw(st.lists(st.floats(0.05, 1.0), min_size=len(v), max_size=len(v))))
        c = (w / w.sum()) @ v
    elif kind == "vertex":
        c = v[draw(st.integers(0, len(v) - 1))]
    elif kind == "edge":
        k = draw(st.integers(0, len(v) - 1))
        t = draw(st.floats(0.1, 0.9))
        c = (1 - t) * v[k] + t * v[(k + 1) % len(v)]
    elif kind == "edge_line":  # outside, (nearly) on the extension of an edge's line
        k = draw(st.integers(0, len(v) - 1))
        t = draw(st.sampled_from([-1.5, -0.3, 1.3, 2.5]))
        a, b = v[k], v[(k + 1) % len(v)]
        nrm = np.array([b[1] - a[1], a[0] - b[0]])  # outward for a CCW hull
        eps = draw(st.sampled_from([0.0, 1e-9, 1e-6, 1e-3]))
        c = (1 - t) * a + t * b + eps * nrm
    else:
        c = np.array([draw(st.floats(-3.0, 3.0)), draw(st.floats(-3.0, 3.0))])
    r = draw(st.floats(0.01, 1.5))
    s = np.array([draw(st.floats(-2.0, 2.0)), draw(st.floats(-2.0, 2.0))])
    return v, c, r, s


@settings(
    max_examples=80,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow],
)
@given(polygon_center_r())
def test_moments_match_bruteforce(data):
    v, c, r, s = data
    ref = brute(v, c, r, s=s)
    m = inverse_distance_moments(v, c, r)
    err = rel_err(m, ref)
    assert max(err.values()) < 1e-10, err
    # J4 factor int ||s - w||^2 / d^+ directly (not via moments)
    assert float(m.quadratic(s)) == pytest.approx(ref[4], rel=1e-10)
    # the Gauss-Legendre variant (same triangles, numerical angular integral) agrees too
    g = inverse_distance_moments(v, c, r, method="gauss")
    assert max(rel_err(g, ref).values()) < 1e-10


@pytest.mark.parametrize(
    "c, r",
    [
        ((0.5, 0.5), 0.1),  # disk inside
        ((0.5, 0.5), 0.6),  # disk crosses all edges
        ((0.0, 0.0), 0.3),  # on a vertex
        ((1.0, 0.4), 0.2),  # on an edge
        ((2.5, -0.7), 0.4),  # outside, disk outside
        ((1.2, 0.5), 0.5),  # outside, disk overlaps
        ((1.0 + 1e-7, 3.0), 0.05),  # outside, almost on the line of an edge
    ],
)
def test_square_cases_bruteforce(c, r):
    ref = brute(SQUARE, c, r)
    m = inverse_distance_moments(SQUARE, c, r)
    err = rel_err(m, ref)
    assert max(err.values()) < 1e-10, err


def test_quadratic_vectorized_matches_bruteforce():
    rng = np.random.default_rng(3)
    v = convex_hull(rng.uniform(-1, 1, size=(10, 2)))
    c, r = np.array([0.1, -0.2]), 0.25
    m = inverse_distance_moments(v, c, r)
    S = rng.uniform(-2, 2, size=(2, 3, 2))
    q = m.quadratic(S)
    assert q.shape == (2, 3)
    for idx in np.ndindex(2, 3):
        assert q[idx] == pytest.approx(brute(v, c, r, s=S[idx])[4], rel=1e-10)
    assert m.quadratic(S[0, 0]).shape == ()
    # gradient is the derivative of the quadratic
    s0, eps = S[0, 0], 1e-6
    fd = [(m.quadratic(s0 + eps * e) - m.quadratic(s0 - eps * e)) / (2 * eps) for e in np.eye(2)]
    np.testing.assert_allclose(m.gradient(s0), fd, rtol=1e-7)


@pytest.mark.parametrize("seed", range(5))
def test_large_r_recovers_area_centroid_polar_moment(seed):
    # r > diameter => d^+ = r everywhere: m0 = A/r, m1 = A*centroid/r, m2 = J_origin/r.
    rng = np.random.default_rng(seed)
    v = convex_hull(rng.uniform(-1, 2, size=(12, 2)))
    c = rng.uniform(-1, 2, size=2)
    diam = max(np.linalg.norm(p - c) for p in v)
    r = 1.5 * diam + 0.1
    m = inverse_distance_moments(v, c, r)
    x, y = v[:, 0], v[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cr = x * yn - xn * y
    A = 0.5 * cr.sum()
    Cx = ((x + xn) * cr).sum() / (6 * A)
    Cy = ((y + yn) * cr).sum() / (6 * A)
    Ix = ((y * y + y * yn + yn * yn) * cr).sum() / 12
    Iy = ((x * x + x * xn + xn * xn) * cr).sum() / 12
    assert m.m0 == pytest.approx(A / r, rel=1e-13)
    np.testing.assert_allclose(m.m1, A * np.array([Cx, Cy]) / r, rtol=1e-12, atol=1e-15)
    assert m.m2 == pytest.approx((Ix + Iy) / r, rel=1e-12)


def test_orientation_and_center_on_every_vertex():
    rng = np.random.default_rng(7)
    v = convex_hull(rng.uniform(0, 1, size=(9, 2)))
    for p in v:
        a = inverse_distance_moments(v, p, 0.2)
        b = inverse_distance_moments(v[::-1], p, 0.2)  # clockwise input
        assert a.m0 == pytest.approx(b.m0, rel=1e-14)
        assert a.m0 > 0
    ref = brute(v, v[0], 0.2)
    assert max(rel_err(inverse_distance_moments(v, v[0], 0.2), ref).values()) < 1e-10


def test_translation_covariance():
    rng = np.random.default_rng(11)
    v = convex_hull(rng.uniform(0, 1, size=(8, 2)))
    c, r, d = np.array([0.4, 0.6]), 0.3, np.array([5.0, -3.0])
    a = inverse_distance_moments(v, c, r)
    b = inverse_distance_moments(v + d, c + d, r)
    assert b.m0 == pytest.approx(a.m0, rel=1e-13)
    np.testing.assert_allclose(b.m1, a.m1 + d * a.m0, rtol=1e-12)
    s = np.array([0.9, 0.1])
    assert float(b.quadratic(s + d)) == pytest.approx(float(a.quadratic(s)), rel=1e-10)


def test_invalid_inputs():
    with pytest.raises(ValueError):
        inverse_distance_moments(SQUARE, [0, 0], 0.0)
    with pytest.raises(ValueError):
        inverse_distance_moments(SQUARE, [0, 0], 1.0, method="simpson")
    with pytest.raises(ValueError):
        convex_hull(np.zeros((3, 3)))
    with pytest.raises(ValueError):
        mission_moments(SQUARE, [0.1] * 4, base_position=[0, 0])


# ------------------------------------------------------------------------------------
# mission_moments
# ------------------------------------------------------------------------------------


def test_mission_moments_hull_includes_base_and_matches_direct():
    targets = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 1.0], [0.5, 0.4]])
    r = np.array([0.1, 0.2, 0.05, 0.3])
    base = np.array([0.5, -1.0])
    tm, bm, hull = mission_moments(targets, r, base, 0.15)
    assert len(tm) == 4 and bm is not None
    assert polygon_area(hull) == pytest.approx(1.0, rel=1e-14)  # kite: diagonals 2 x 1
    assert any(np.allclose(p, base) for p in hull)
    for i in range(4):
        assert tm[i] == inverse_distance_moments(hull, targets[i], r[i])
    ref = brute(hull, base, 0.15)
    assert max(rel_err(bm, ref).values()) < 1e-10
    # J4 (4.20) for one agent, X = 1, Z = 0: sum_i T_i.quadratic(s) equals brute force of R P
    s = np.array([0.3, 0.2])
    total = sum(float(t.quadratic(s)) for t in tm)
    ref_total = sum(brute(hull, targets[i], r[i], s=s)[4] for i in range(4))
    assert total == pytest.approx(ref_total, rel=1e-10)


def test_mission_moments_without_base_and_collinear():
    tm, bm, hull = mission_moments(np.array([[0.0, 0.0], [1.0, 1.0]]), [0.1, 0.1])
    assert bm is None and len(hull) == 2
    assert all(t == InverseDistanceMoments.zero() for t in tm)
