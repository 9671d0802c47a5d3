"""Integrals of smooth flows over one mode: fixed high-order Gauss-Legendre quadrature.

Within a mode of the hybrid system every integrand (p(t), the idling function (4.15), the J4
integrand (4.20)) is smooth, so composite Gauss-Legendre with a few panels is accurate to near
machine precision; no time step is involved (DESIGN section 2, "Lazy continuous state").
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache

import numpy as np

ORDER = 12


@lru_cache(maxsize=8)
def _reference(order: int) -> tuple[np.ndarray, np.ndarray]:
    x, w = np.polynomial.legendre.leggauss(order)
    return x, w


GRADING_RATIO = 0.15  # geometric mesh towards each end of a mode
GRADING_LEVELS = 8


Levels = int | tuple[int, int]
"""Grading levels towards both ends, or (towards a, towards b)."""


def _edges(a: float, b: float, max_panel: float, levels: Levels) -> np.ndarray:
    """Panel edges on [a, b]: uniform panels no longer than ``max_panel``, the two end panels
    refined geometrically (ratio 0.15, ``levels`` times) towards a and b."""
    la, lb = (levels, levels) if isinstance(levels, int) else levels
    panels = max(2, int(np.ceil((b - a) / max_panel)))
    uniform = np.linspace(a, b, panels + 1)
    h0, h1 = uniform[1] - a, b - uniform[-2]
    ga, gb = GRADING_RATIO ** np.arange(1, la + 1), GRADING_RATIO ** np.arange(1, lb + 1)
    return np.concatenate(([a], a + h0 * ga[::-1], uniform[1:-1], b - h1 * gb, [b]))


def levels_to_reach(scale: float, a: float, b: float, max_panel: float) -> int:
    """The fewest grading levels whose smallest panel at an end of [a, b] is below ``scale``."""
    h = (b - a) / max(2, int(np.ceil((b - a) / max_panel)))
    if not scale < h:
        return 0
    return int(np.ceil(np.log(scale / h) / np.log(GRADING_RATIO)))


def nodes(
    a: float, b: float, max_panel: float, order: int = ORDER, levels: Levels = GRADING_LEVELS
) -> tuple[np.ndarray, np.ndarray]:
    """Composite Gauss-Legendre nodes and weights on the panels of :func:`_edges`.

    A mode ends where a guard reaches zero, and integrands such as log(1 + d^+ prod d^+) (4.15)
    have an endpoint singularity there (d^+ -> 0); geometric grading integrates it to near
    machine precision where uniform panels would leave ~1e-4. Returns empty arrays if b <= a.
    """
    if b <= a:
        return np.empty(0), np.empty(0)
    edges = _edges(a, b, max_panel, levels)
    x, w = _reference(order)
    half = 0.5 * np.diff(edges)
    mid = 0.5 * (edges[:-1] + edges[1:])
    t = (mid[:, None] + half[:, None] * x[None, :]).ravel()
    weights = (half[:, None] * w[None, :]).ravel()
    return t, weights


@lru_cache(maxsize=8)
def _integral_coefficients(order: int) -> np.ndarray:
    """G, shape (order + 1, order): G f are the Legendre coefficients of y -> int_{-1}^{y} q
    for q the polynomial interpolating f at the Gauss-Legendre points (exact for degree < order)."""
    x, _ = _reference(order)
    V = np.polynomial.legendre.legvander(x, order - 1)  # V[k, m] = P_m(x_k)
    return np.polynomial.legendre.legint(np.eye(order), lbnd=-1.0) @ np.linalg.inv(V)


@lru_cache(maxsize=8)
def _integration_matrix(order: int) -> np.ndarray:
    """A with (A f)_k = int_{-1}^{x_k} q (q as in :func:`_integral_coefficients`): the
    spectral integration matrix."""
    x, _ = _reference(order)
    return np.polynomial.legendre.legvander(x, order) @ _integral_coefficients(order)


class CellTable:
    """The running integral F(x) = int_{edges[0]}^{x} f of a smooth f over fixed cells.

    f is evaluated once, at ``order`` Gauss-Legendre points per cell; F is tabulated at the cell
    edges and, inside a cell, is the exact integral of f's interpolant there, so F(x) and f(x)
    at any x cost a small polynomial evaluation and no new evaluation of f. On cells short
    against f's variation (as :class:`models.motion.CurveMotion` makes them) both are exact to
    rounding. f maps an array of points to values of shape ``points.shape + tail``.
    """

    def __init__(self, f: Callable[[np.ndarray], np.ndarray], edges: np.ndarray, order: int) -> None:
        x, w = _reference(order)
        self.edges, self.order = np.asarray(edges, float), order
        self.half = 0.5 * np.diff(self.edges)
        self.mid = 0.5 * (self.edges[:-1] + self.edges[1:])
        values = np.asarray(f(self.mid[:, None] + self.half[:, None] * x))  # (cells, order, ...)
        scale = self.half.reshape((-1, 1) + (1,) * (values.ndim - 2))
        whole = np.einsum("cl...,l->c...", values, w) * scale[:, 0]
        self.at_edges = np.concatenate((np.zeros((1,) + whole.shape[1:]), np.cumsum(whole, axis=0)))
        self._integral = np.einsum("ml,cl...->cm...", _integral_coefficients(order), values) * scale
        V = np.polynomial.legendre.legvander(x, order - 1)
        self._interpolant = np.einsum("ml,cl...->cm...", np.linalg.inv(V), values)

    def _locate(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cell index of each x and its reference coordinate in [-1, 1]."""
        k = np.clip(np.searchsorted(self.edges, x, side="right") - 1, 0, self.half.size - 1)
        return k, (x - self.mid[k]) / self.half[k]

    def both(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """F(x) and f(x) as interpolated in its cell (F's derivative), each of shape
        ``x.shape + tail``, from one evaluation of the Legendre basis."""
        x = np.asarray(x, float)
        k, y = self._locate(x.ravel())
        basis = legendre_basis(y, self.order)
        F = self.at_edges[k] + np.einsum("nm,nm...->n...", basis, self._integral[k])
        f = np.einsum("nm,nm...->n...", basis[:, :-1], self._interpolant[k])
        return F.reshape(x.shape + F.shape[1:]), f.reshape(x.shape + f.shape[1:])

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """F(x), shape ``x.shape + tail``."""
        x = np.asarray(x, float)
        k, y = self._locate(x.ravel())
        out = self.at_edges[k] + np.einsum("nm,nm...->n...", legendre_basis(y, self.order), self._integral[k])
        return out.reshape(x.shape + out.shape[1:])


def legendre_basis(y: np.ndarray, degree: int) -> np.ndarray:
    """P_0(y), ..., P_degree(y) by the three-term recurrence, shape (len(y), degree + 1) (what
    numpy's legvander returns, without its per-call overhead)."""
    out = np.empty((degree + 1, y.size))  # rows contiguous for the recurrence
    out[0] = 1.0
    if degree:
        out[1] = y
    for n in range(1, degree):
        out[n + 1] = ((2 * n + 1) / (n + 1)) * y * out[n] - (n / (n + 1)) * out[n - 1]
    return out.T


def running(
    values: np.ndarray, a: float, b: float, max_panel: float, order: int = ORDER, levels: Levels = GRADING_LEVELS
) -> np.ndarray:
    """Integrals from a to each node of :func:`nodes` (a, b, ...) and to b, from the integrand's
    ``values`` at those nodes (shape (n, ...)); returns shape (n + 1, ...).

    Within a panel the integrand is replaced by its interpolant at the panel's nodes, so the
    cost is the n evaluations the rule already needs, where :func:`cumulative` on the same
    points would evaluate ``order`` times more; the accuracy is that of the panel's rule.
    """
    values = np.asarray(values, dtype=float)
    if b <= a:
        return np.zeros((1,) + values.shape[1:])
    half = 0.5 * np.diff(_edges(a, b, max_panel, levels))
    f = values.reshape((half.size, order) + values.shape[1:])
    scale = half.reshape((-1, 1) + (1,) * (values.ndim - 1))
    inside = np.einsum("kl,pl...->pk...", _integration_matrix(order), f) * scale
    whole = np.einsum("l,pl...->p...", _reference(order)[1], f) * scale[:, 0]
    before = np.concatenate((np.zeros((1,) + whole.shape[1:]), np.cumsum(whole, axis=0)))
    out = (inside + before[:-1, None]).reshape(values.shape)
    return np.concatenate((out, before[-1:]))


def cumulative(f: Callable[[np.ndarray], np.ndarray], a: float, ts: np.ndarray, order: int = ORDER) -> np.ndarray:
    """The integrals of ``f`` from ``a`` to each of the ``ts`` (any order, all >= a).

    ``f`` maps n times to an array of shape (n, ...); the result has shape (len(ts), ...).
    One Gauss-Legendre rule per gap between consecutive sorted points, then a running sum, so
    the cost is linear in ``len(ts)``.
    """
    ts = np.asarray(ts, dtype=float)
    order_idx = np.argsort(ts, kind="stable")
    pts = np.concatenate(([a], ts[order_idx]))
    x, w = _reference(order)
    half = 0.5 * np.diff(pts)
    mid = 0.5 * (pts[:-1] + pts[1:])
    nodes_ = mid[:, None] + half[:, None] * x[None, :]
    values = f(nodes_.ravel())
    values = values.reshape(nodes_.shape + values.shape[1:])
    pieces = np.einsum("gk...,k->g...", values, w) * half.reshape((-1,) + (1,) * (values.ndim - 2))
    out = np.empty((ts.size,) + pieces.shape[1:])
    out[order_idx] = np.cumsum(pieces, axis=0)
    return out
