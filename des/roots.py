"""Exact event times: closed forms where they exist, safe bracketing otherwise.

No guard is ever sampled on a fixed step. Three tools (and :func:`disk_entries`, the vectorized
entry times of one straight leg into many disks):

* :func:`disk_interval` solves a straight leg's distance guard ``|p + u t - w| = r`` in closed
  form (a quadratic), so even a chord 1e-4 long through a disk gives both crossings.
* :func:`trig_roots` finds every real root of a trigonometric polynomial (a closed curve's
  distance guard (4.72), (4.77) is one) from the companion matrix of its Laurent polynomial.
* :func:`first_root` finds the first zero of a guard with a known bound on its second
  derivative by conservative advancement: from g(t) > 0 it steps by the largest h for which
  g(t) + g'(t) h - K h^2 / 2 > 0, a lower bound of g, so it can never step over a crossing;
  once a Newton probe brackets a sign change it finishes with ``brentq``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.optimize import brentq

from des.errors import SimulationError


def disk_interval(p: np.ndarray, u: np.ndarray, w: np.ndarray, r: float) -> tuple[float, float] | None:
    """The times (t_in, t_out) when ``p + u t`` is inside the disk (w, r), or None.

    Returns None when the line misses the disk or only touches it (zero-length contact).
    Uses the numerically stable quadratic formula.
    """
    d = p - w
    a = float(u @ u)
    b = float(d @ u)
    c = float(d @ d) - r * r
    if a == 0.0:
        return None
    disc = b * b - a * c
    if disc <= 0.0:
        return None
    sq = np.sqrt(disc)
    # roots of a t^2 + 2 b t + c: (-b -+ sq) / a, computed without cancellation
    q = -(b + np.copysign(sq, b))
    t1, t2 = q / a, c / q if q != 0.0 else -b / a
    return (min(t1, t2), max(t1, t2))



def disk_entries(p: np.ndarray, u: np.ndarray, w: np.ndarray, r: np.ndarray) -> np.ndarray:
    """For each disk (w[k], r[k]), the first time t >= 0 at which ``p + u t`` is in it, or inf.

    The vectorized entry half of :func:`disk_interval`: 0 for a point already inside (or on the
    boundary), otherwise the smaller root of |p + u t - w|^2 = r^2 in the cancellation-free form
    c / (-b + sqrt(b^2 - a c)) (product of the roots c / a), for a line that approaches the disk
    (b < 0) and cuts it (b^2 > a c). The discriminant is computed as a r^2 - (d x u)^2, which is
    the same number without cancellation, so a leg aimed at a disk of radius 1e-9 of the
    distance still hits it. ``w`` is (m, 2), ``r`` is (m,).
    """
    d = p[None, :] - w
    c = np.einsum("ij,ij->i", d, d) - r * r
    a = float(u @ u)
    b = d @ u
    cross = d[:, 0] * u[1] - d[:, 1] * u[0]
    disc = a * r * r - cross * cross
    out = np.full(c.shape, np.inf)
    hit = (c > 0.0) & (b < 0.0) & (disc > 0.0) if a > 0.0 else np.zeros(c.shape, bool)
    out[hit] = c[hit] / (-b[hit] + np.sqrt(disc[hit]))
    out[c <= 0.0] = 0.0
    return out


ROOT_MERGE = 1e-12
"""Roots of :func:`trig_roots` closer than this fraction of the period are one root."""


def trig_roots(coef: np.ndarray, period: float = 2.0 * np.pi, tol: float = 1e-7) -> np.ndarray:
    """Real roots in [0, period) of g(u) = sum_k coef[k] e^{i k (2 pi u / period)}, k = -K..K.

    ``coef`` holds the complex coefficients for k = -K..K (length 2K+1, Hermitian so g is real).
    Roots of z^K g(z) on the unit circle are the real roots; each is polished by Newton steps
    on g itself. Roots closer than :data:`ROOT_MERGE` of the period are returned once, so a
    double (tangent) root comes out as a close pair or as one root where g keeps its sign;
    either way the caller's sign test drops it, which is what a zero-length contact should
    give. A root counts when
    its modulus is within ``tol`` (times K) of 1; ``tol = inf`` keeps every root's angle, for
    a caller to whom an extra angle costs nothing but a missed one does (a cluster of
    near-tangent roots lies off the circle by more than rounding).
    """
    coef = np.asarray(coef, dtype=complex)
    K = (coef.size - 1) // 2
    poly = coef[::-1]  # highest power first: z^{2K} ... z^0 of z^K g(z)
    nz = np.flatnonzero(np.abs(poly) > 1e-14 * np.abs(poly).max())
    if nz.size == 0:
        return np.empty(0)
    z = np.roots(poly[nz[0] : nz[-1] + 1])
    z = z[np.abs(np.abs(z) - 1.0) < tol * max(1.0, K)]
    theta = np.mod(np.angle(z), 2.0 * np.pi)
    k = np.arange(-K, K + 1)
    for _ in range(3):  # Newton polish on the real function
        e = np.exp(1j * np.outer(theta, k))
        g = (e @ coef).real
        dg = (e @ (1j * k * coef)).real
        step = np.where(dg != 0.0, g / np.where(dg != 0.0, dg, 1.0), 0.0)
        theta = np.mod(theta - step, 2.0 * np.pi)
    theta = np.sort(np.where(theta >= 2.0 * np.pi, 0.0, theta))  # mod of a tiny negative angle rounds up to 2 pi
    # several of np.roots' values polished onto one root (tol = inf keeps off-circle ones) count once:
    # a copy would leave a zero-length gap between roots that the callers' sign tests read as no change
    gaps = np.diff(theta, append=theta[:1] + 2.0 * np.pi)
    theta = theta[gaps > ROOT_MERGE * 2.0 * np.pi]  # the last of each cluster
    return theta * period / (2.0 * np.pi)


def trig_coefficients(samples: np.ndarray) -> np.ndarray:
    """Coefficients k = -K..K of the trigonometric polynomial interpolating ``samples`` taken at
    u_n = 2 pi n / N (exact when the degree K satisfies 2K + 1 <= N)."""
    N = samples.size
    c = np.fft.fft(samples) / N
    K = (N - 1) // 2
    return np.concatenate((c[N - K :], c[: K + 1]))


def first_root(
    g: Callable[[float], float],
    dg: Callable[[float], float],
    a: float,
    b: float,
    curvature_bound: float,
    gtol: float,
    xtol: float,
    max_steps: int = 100_000,
) -> float | None:
    """The first t in [a, b] with g(t) = 0 for g(a) > 0, or None if g stays positive.

    ``curvature_bound`` K must bound |g''| on [a, b]. With d = g'(t) < 0, g lies between
    L(s) = g + d s - K s^2/2 and U(s) = g + d s + K s^2/2; if U has a root s1 then g is strictly
    decreasing on [0, s1] (s1 < |d|/K), so the first root is the only one in [s_L, s1], with s_L
    the root of L: ``brentq`` on that bracket. Otherwise step by s_L, which cannot skip a root.
    A touch (g within ``gtol`` of 0 without crossing) counts as a root, and so does a bracket
    narrower than ``xtol``: a steep guard can stay above ``gtol`` at every representable time
    before its root (|g'| times the spacing of floats near t exceeds ``gtol``). A step too
    short to move t is an error: the guard is too steep for floating point there. The steps
    are the roots of L and U in the form without cancellation.
    """
    K = max(curvature_bound, 1e-300)
    t, gt = a, g(a)
    for _ in range(max_steps):
        if gt <= gtol:
            return t
        d = dg(t)
        root_low = np.sqrt(d * d + 2.0 * K * gt)
        s_low = (d + root_low) / K if d >= 0.0 else 2.0 * gt / (root_low - d)
        if d < 0.0 and d * d > 2.0 * K * gt:
            s_up = 2.0 * gt / (np.sqrt(d * d - 2.0 * K * gt) - d)
            hi = min(b, t + s_up)
            lo = min(t + s_low, hi)
            g_hi = g(hi)
            if g_hi <= 0.0:
                g_lo = g(lo)
                return lo if g_lo <= 0.0 else brentq(g, lo, hi, xtol=xtol, rtol=4 * np.finfo(float).eps)
            if hi == b:  # strictly decreasing up to b and still positive
                return None
            if s_up <= xtol:  # g(hi) > 0 by rounding only: the root is within xtol
                return hi
        if t + s_low >= b:
            return b if g(b) <= gtol else None
        if t + s_low == t:
            raise SimulationError(f"first_root: the guard is too steep to resolve at t = {t!r} "
                               f"(g = {gt:.3g}, g' = {d:.3g}, curvature bound {K:.3g})")
        t += s_low
        gt = g(t)
    raise RuntimeError("first_root: no convergence (is the curvature bound right?)")
