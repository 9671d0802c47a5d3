"""Convex hull of the mission and the inverse-distance moments of the event-excitation term.

The event-excitation term of the thesis (Section 3.3.1, eqs. (3.46)-(3.48); Section 4.1.5,
eqs. (4.17)-(4.20)) is

    J4(t) = (1/M_R) sum_j  int_C (R(w,t) + R_Bj(w,t)) P_j(w,t) dw,                  (4.20)

    R(w,t)    = sum_i alpha_i X_i(t) / d_i^+(w),   d_i^+(w) = max(||w - w_i||, r_i),  (4.17)
    R_Bj(w,t) = (sum_i alpha_i Z_ij(t)) / d_B^+(w), d_B^+(w) = max(||w - w_B||, r_B), (4.18)
    P_j(w,t)  = ||s_j(t) - w||^2,                                                    (4.19)

with ``C`` the convex hull of the targets and the base. Only the scalar weights X_i(t),
Z_ij(t) and the agent positions s_j(t) depend on time; the densities 1/d^+ do not. Because
P_j is quadratic in w,

    int_C ||s - w||^2 / d^+(w) dw = |s|^2 m0 - 2 s . m1 + m2,

    m0 = int_C 1/d^+(w) dw,   m1 = int_C w/d^+(w) dw,   m2 = int_C |w|^2/d^+(w) dw,

so the three moments of every target (and of the base) are computed ONCE per mission and
J4(t) becomes a finite sum of quadratics in the agent positions: no 2-D quadrature is ever
done while simulating or differentiating (the IPA estimators need dJ4/ds_j, which is
2 (s m0 - m1) per density, again closed form).

How the moments are computed (:func:`inverse_distance_moments`)
-----------------------------------------------------------------
The polygon is split into the signed triangles (c, v_k, v_{k+1}) around the density center
``c``; their signed sum is the polygon for ``c`` inside, on the boundary or outside the hull
(the parts outside cancel). In polar coordinates w = c + rho e_theta around ``c``, the edge
(v_k, v_{k+1}) lies on the line at distance h from ``c`` with foot direction theta_n, so the
radial extent of the triangle is Lambda(theta) = h / cos(theta - theta_n) (Figure 3.3) and

    int_tri rho^m / d^+ dw = int dtheta F_m(Lambda(theta)),
    F_m(L) = int_0^L rho^(m+1) / max(rho, r) drho
           = L^(m+2) / ((m+2) r)                          if L <= r,
           = L^(m+1)/(m+1) - r^(m+1) / ((m+1)(m+2))       if L >= r.

The thesis evaluates the same integral for m = 0 in (3.51)-(3.57) but drops the polar area
element rho (its disk result 2 pi (1 + log(Lambda/r_i)) is int dtheta int drho / max(rho, r));
the true area integral over a disk of radius Lambda is 2 pi (Lambda - r/2), which is what
this module computes (the constants c_i of Proposition 3.2 are still positive, so the
proposition itself is unaffected).

The angular integral is done in closed form by default (``method="exact"``): with y the
coordinate along the edge (so tan(theta - theta_n) = y/h and L = sqrt(h^2 + y^2)) every
piece reduces to sec^k antiderivatives (tan, asinh(tan), sec tan, ...), split at the
points where Lambda(theta) = r, i.e. theta = theta_n +- arccos(h/r) when h < r. This is
accurate to round-off (~1e-14 relative) for every geometry, including centers almost
collinear with an edge. ``method="gauss"`` does the angular integral with Gauss-Legendre
nodes on the same smooth sub-intervals instead (split where Lambda(theta) = r), in the
variable sigma = asinh(tan(theta - theta_n)): plain Gauss-Legendre in theta converges slowly
when the center is nearly on the line of an edge (Lambda = h/cos has its pole next to the
interval; errors ~1e-7 were observed with 48 nodes), in sigma the integrands are analytic in
a fixed strip and pieces of length <= 1 reach round-off. It is an independent cross-check
of the closed form (same decomposition, different angular integration).

With the local integrals I0 = int F0 dtheta, I1 = int e_theta F1 dtheta, I2 = int F2 dtheta,

    m0 = I0,   m1 = c m0 + I1,   m2 = |c|^2 m0 + 2 c . I1 + I2.

A hull of zero area (fewer than 3 distinct points, or all collinear) is a null set: all
moments are 0 (the J4 term then vanishes identically).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError

__all__ = [
    "InverseDistanceMoments",
    "convex_hull",
    "polygon_area",
    "inverse_distance_moments",
    "mission_moments",
]


# --------------------------------------------------------------------------------------
# Hull
# --------------------------------------------------------------------------------------


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Vertices of the convex hull ``C`` of ``points`` (shape (n, 2)) in counter-clockwise order.

    ``C`` is the mission region of (3.48)/(4.20): the convex hull of the targets (and base).
    Uses :class:`scipy.spatial.ConvexHull` (whose 2-D ``vertices`` are counter-clockwise).

    Degenerate inputs do not raise; they return the extreme points, which have zero area:
    no points -> shape (0, 2); all points equal -> that single point (1, 2); all collinear ->
    the two end points of the segment (2, 2). :func:`inverse_distance_moments` treats such a
    zero-area hull as a null set and returns all moments 0.
    """
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"points must have shape (n, 2), got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("points must be finite")
    uniq = np.unique(pts, axis=0)
    if len(uniq) <= 1:
        return uniq.copy()
    if len(uniq) >= 3:
        try:
            hull = ConvexHull(uniq)
        except QhullError:
            pass  # (numerically) collinear: fall through to the segment case
        else:
            verts = uniq[hull.vertices]
            if polygon_area(verts) > 0.0:
                return verts
    # Collinear: the two extreme points along the principal direction.
    centered = uniq - uniq.mean(axis=0)
    _, _, vt = np.linalg.svd(centered, full_matrices=False)
    proj = centered @ vt[0]
    return uniq[[int(np.argmin(proj)), int(np.argmax(proj))]].copy()


def polygon_area(vertices: np.ndarray) -> float:
    """Signed shoelace area of a polygon (positive for counter-clockwise vertices)."""
    v = np.asarray(vertices, dtype=float)
    if len(v) < 3:
        return 0.0
    # Shift to the first vertex to limit cancellation for far-from-origin polygons.
    d = v - v[0]
    x, y = d[:, 0], d[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


# --------------------------------------------------------------------------------------
# Moments
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class InverseDistanceMoments:
    """Moments of a density 1/d^+(w) over the hull ``C`` (one target or the base).

    ``m0 = int_C 1/d^+ dw``, ``m1 = int_C w/d^+ dw`` (shape (2,)), ``m2 = int_C |w|^2/d^+ dw``,
    with d^+(w) = max(||w - center||, r) as in (4.17)/(4.18). They are computed once per
    mission so that every evaluation of J4 (4.20) is closed form (see :meth:`quadratic`).
    """

    m0: float
    m1: np.ndarray
    m2: float

    def __post_init__(self) -> None:
        m1 = np.array(self.m1, dtype=float).reshape(2)
        m1.setflags(write=False)
        object.__setattr__(self, "m0", float(self.m0))
        object.__setattr__(self, "m1", m1)
        object.__setattr__(self, "m2", float(self.m2))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, InverseDistanceMoments):
            return NotImplemented
        return (
            self.m0 == other.m0 and bool(np.array_equal(self.m1, other.m1)) and self.m2 == other.m2
        )

    def __hash__(self) -> int:
        return hash((self.m0, float(self.m1[0]), float(self.m1[1]), self.m2))

    @classmethod
    def zero(cls) -> "InverseDistanceMoments":
        """Moments over a null set (zero-area hull)."""
        return cls(0.0, np.zeros(2), 0.0)

    def quadratic(self, s: np.ndarray) -> np.ndarray:
        """``int_C ||s - w||^2 / d^+(w) dw = |s|^2 m0 - 2 s.m1 + m2`` for ``s`` of shape (..., 2).

        This is the per-agent factor of (4.20) (times X_i or sum_i Z_ij); returns shape ``s.shape[:-1]``
        (a 0-d array for a single point). Exact given the moments; note the usual cancellation
        when |s| is much larger than the hull size.
        """
        s = np.asarray(s, dtype=float)
        if s.shape[-1] != 2:
            raise ValueError(f"s must have shape (..., 2), got {s.shape}")
        return np.einsum("...k,...k->...", s, s) * self.m0 - 2.0 * (s @ self.m1) + self.m2

    def gradient(self, s: np.ndarray) -> np.ndarray:
        """d/ds of :meth:`quadratic`: ``2 (s m0 - m1)``, shape like ``s``."""
        s = np.asarray(s, dtype=float)
        return 2.0 * (s * self.m0 - self.m1)


def _local_exact(h: float, y0: float, y1: float, r: float) -> tuple[float, float, float, float]:
    """Closed-form angular integrals over one positively oriented triangle (c, a, b).

    Local frame: the edge is the line x = h > 0, points on it are (h, y) for y in [y0, y1]
    (y0 < y1). Returns (I0, I1x, I1y, I2) with I1 in the (normal, tangent) frame.
    """
    # Break points where Lambda = sqrt(h^2 + y^2) = r.
    bps = [y0]
    if h < r:
        yr = math.sqrt((r - h) * (r + h))
        for yb in (-yr, yr):
            if y0 < yb < y1:
                bps.append(yb)
    bps.append(y1)

    def inner(y: float) -> tuple[float, float, float, float]:
        # F_m(L) = L^(m+2)/((m+2) r), integrated with dtheta = h dy / L^2.
        return (
            h * y / (2.0 * r),
            h * h * y / (3.0 * r),
            h * y * y / (6.0 * r),
            (h**3 * y + h * y**3 / 3.0) / (4.0 * r),
        )

    def outer(y: float) -> tuple[float, float, float, float]:
        # F_m(L) = L^(m+1)/(m+1) - r^(m+1)/((m+1)(m+2)).
        L = math.hypot(h, y)
        ash = math.asinh(y / h)
        psi = math.atan2(y, h)
        return (
            h * ash - 0.5 * r * psi,
            0.5 * h * h * ash - r * r * y / (6.0 * L),
            0.5 * h * L + r * r * h / (6.0 * L),
            h * L * y / 6.0 + h**3 * ash / 6.0 - r**3 * psi / 12.0,
        )

    acc = [0.0, 0.0, 0.0, 0.0]
    for ya, yb in zip(bps[:-1], bps[1:]):
        if yb <= ya:
            continue
        ym = 0.5 * (ya + yb)
        g = inner if h * h + ym * ym < r * r else outer
        ga, gb = g(ya), g(yb)
        for k in range(4):
            acc[k] += gb[k] - ga[k]
    return acc[0], acc[1], acc[2], acc[3]


def _radial(L: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """F_m(L) = int_0^L rho^(m+1)/max(rho, r) drho for m = 0, 1, 2 (vectorized)."""
    inside = L <= r
    Lc = np.where(inside, L, r)  # avoid overflow in the unused branch
    f0 = np.where(inside, Lc**2 / (2 * r), L - r / 2)
    f1 = np.where(inside, Lc**3 / (3 * r), L**2 / 2 - r**2 / 6)
    f2 = np.where(inside, Lc**4 / (4 * r), L**3 / 3 - r**3 / 12)
    return f0, f1, f2


def _local_gauss(
    h: float, y0: float, y1: float, r: float, nodes: np.ndarray, weights: np.ndarray
) -> tuple[float, float, float, float]:
    """Same as :func:`_local_exact` but the angular integral by Gauss-Legendre.

    The angle psi = theta - theta_n is parametrized by sigma = asinh(tan psi) (so
    Lambda = h cosh sigma, dtheta = dsigma / cosh sigma, e_theta = (1/cosh, tanh) in the
    (normal, tangent) frame). In sigma every integrand is analytic in the strip
    |Im sigma| < pi/2 whatever h is, whereas in psi the pole of h/cos(psi) at psi = +-pi/2
    comes arbitrarily close when the center is nearly on the line of the edge. The
    sigma-interval is split where Lambda = r (sigma = +-acosh(r/h), i.e.
    theta = theta_n +- arccos(h/r), when h < r) and into pieces of length <= 1, so each
    piece converges like rho^(-2n) with rho > 4 (round-off for n >= 24).
    """
    s0, s1 = math.asinh(y0 / h), math.asinh(y1 / h)
    bps = [s0, s1]
    if h < r:
        sr = math.acosh(r / h)
        bps += [sb for sb in (-sr, sr) if s0 < sb < s1]
    bps.sort()
    acc = np.zeros(4)
    for a, b in zip(bps[:-1], bps[1:]):
        if b <= a:
            continue
        npiece = max(1, math.ceil(b - a))
        edges = np.linspace(a, b, npiece + 1)
        half = 0.5 * np.diff(edges)
        sig = (half[:, None] * nodes[None, :] + 0.5 * (edges[:-1] + edges[1:])[:, None]).ravel()
        w = (half[:, None] * weights[None, :]).ravel()
        ch = np.cosh(sig)
        f0, f1, f2 = _radial(h * ch, r)
        wc = w / ch
        acc += [wc @ f0, wc @ (f1 / ch), wc @ (f1 * np.tanh(sig)), wc @ f2]
    return float(acc[0]), float(acc[1]), float(acc[2]), float(acc[3])


def inverse_distance_moments(
    hull: np.ndarray,
    center,
    r: float,
    *,
    method: str = "exact",
    n_nodes: int = 32,
) -> InverseDistanceMoments:
    """Moments of 1/d^+(w), d^+(w) = max(||w - center||, r), over the polygon ``hull``.

    Returns m0 = int 1/d^+, m1 = int w/d^+, m2 = int |w|^2/d^+ (eqs. (4.17)-(4.18) integrated
    against the quadratic P_j of (4.19)), so that the J4 integral (4.20) is
    ``moments.quadratic(s_j)``; computed once per mission.

    ``hull``: polygon vertices (n, 2), e.g. from :func:`convex_hull`; either orientation is
    accepted (the decomposition into signed triangles (center, v_k, v_{k+1}) is in fact exact for
    any simple polygon). ``center`` may be inside, on the boundary of, or outside the polygon.
    A zero-area polygon (n < 3 or collinear) is a null set and gives all moments 0.

    ``method="exact"`` (default): closed-form angular integrals, ~1e-14 relative.
    ``method="gauss"``: Gauss-Legendre with ``n_nodes`` nodes on each smooth angular piece
    (split where Lambda(theta) = r, in sigma = asinh(tan(theta - theta_n)), see the module
    docstring); ~1e-14 relative for n_nodes >= 24. Both are exact in the radial direction.
    """
    if not (r > 0 and math.isfinite(r)):
        raise ValueError(f"r must be positive and finite, got {r!r}")
    if method not in ("exact", "gauss"):
        raise ValueError(f"unknown method {method!r}")
    c = np.asarray(center, dtype=float).reshape(2)
    v = np.asarray(hull, dtype=float)
    if v.ndim != 2 or (len(v) and v.shape[1] != 2):
        raise ValueError(f"hull must have shape (n, 2), got {v.shape}")
    if len(v) < 3:
        return InverseDistanceMoments.zero()
    area = polygon_area(v)
    scale = float(np.max(np.ptp(v, axis=0)))
    if not abs(area) > 1e-14 * scale * scale:  # collinear (or all-equal) vertices
        return InverseDistanceMoments.zero()
    if area < 0:
        v = v[::-1]
    if method == "gauss":
        nodes, weights = np.polynomial.legendre.leggauss(int(n_nodes))

    rel = v - c  # vertices relative to the center
    I0 = 0.0
    I1 = np.zeros(2)
    I2 = 0.0
    tiny = 1e-15 * max(scale, float(np.max(np.abs(rel))))
    for k in range(len(rel)):
        a = rel[k]
        b = rel[(k + 1) % len(rel)]
        e = b - a
        le = math.hypot(e[0], e[1])
        if le == 0.0:
            continue  # repeated vertex
        t = e / le
        n = np.array([t[1], -t[0]])  # t = rot90(n)
        h = float(a @ n)  # signed distance from the center to the edge line
        if abs(h) <= tiny:
            continue  # center on the edge line: the triangle has zero area
        ya, yb = float(a @ t), float(b @ t)
        sign = 1.0
        if h < 0:  # negatively oriented triangle: flip to positive, subtract
            sign, h, n, t, ya, yb = -1.0, -h, -n, -t, -yb, -ya
            # after flipping t, the edge runs from b to a with y increasing
        if method == "exact":
            j0, j1n, j1t, j2 = _local_exact(h, ya, yb, float(r))
        else:
            j0, j1n, j1t, j2 = _local_gauss(h, ya, yb, float(r), nodes, weights)
        I0 += sign * j0
        I1 += sign * (j1n * n + j1t * t)
        I2 += sign * j2
    m0 = I0
    m1 = c * m0 + I1
    m2 = float(c @ c) * m0 + 2.0 * float(c @ I1) + I2
    return InverseDistanceMoments(m0, m1, m2)


def mission_moments(
    target_positions: np.ndarray,
    target_r: np.ndarray,
    base_position=None,
    base_r: float | None = None,
    *,
    method: str = "exact",
) -> tuple[list[InverseDistanceMoments], InverseDistanceMoments | None, np.ndarray]:
    """Per-mission moments of the J4 densities (4.17)-(4.18) over ``C`` = hull(targets, base).

    ``target_positions`` (M, 2) and ``target_r`` (M,) give w_i and r_i = min_j r_ij of (4.17);
    ``base_position``/``base_r`` give w_B and r_B = min_j r_Bj of (4.18) (both or neither).
    Returns ``(target_moments, base_moments or None, hull_vertices)``; with them
    J4(t) = (1/M_R) sum_j [ sum_i alpha_i X_i(t) T_i.quadratic(s_j)
                            + (sum_i alpha_i Z_ij(t)) B.quadratic(s_j) ]          (4.20)
    exactly, with no quadrature in time. A zero-area hull gives zero moments.
    """
    tp = np.asarray(target_positions, dtype=float).reshape(-1, 2)
    tr = np.broadcast_to(np.asarray(target_r, dtype=float), (len(tp),))
    if (base_position is None) != (base_r is None):
        raise ValueError("base_position and base_r must be given together")
    pts = tp
    if base_position is not None:
        bp = np.asarray(base_position, dtype=float).reshape(2)
        pts = np.vstack([tp, bp[None, :]])
    hull = convex_hull(pts)
    targets = [
        inverse_distance_moments(hull, tp[i], float(tr[i]), method=method) for i in range(len(tp))
    ]
    base = None
    if base_position is not None:
        base = inverse_distance_moments(hull, bp, float(base_r), method=method)
    return targets, base, hull
