"""Integrals of smooth flows over one mode: fixed high-order Gauss-Legendre quadrature.

Within a mode of the hybrid system every integrand (p(t), the idling function (4.15), the J4
integrand (4.20)) is smooth, so composite Gauss-Legendre with a few panels is accurate to near
machine precision; no time step is involved (docs/kernel.md).

Running integrals come from the values at the rule's nodes (each panel's interpolant,
integrated: :func:`running`, :class:`CellTable`); :func:`running_adaptive` refines the panels
where an integrand is not smooth on them (a close pass, a sharp turn, a kink).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cached_property, lru_cache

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


@lru_cache(maxsize=16)
def _edges(a: float, b: float, max_panel: float, levels: Levels) -> np.ndarray:
    """Panel edges on [a, b]: uniform panels no longer than ``max_panel``, the two end panels
    refined geometrically (ratio 0.15, ``levels`` times) towards a and b. Read-only and cached:
    a mode's rule, its running integrals and its interpolants all ask for the same edges."""
    la, lb = (levels, levels) if isinstance(levels, int) else levels
    uniform = np.linspace(a, b, _panels(a, b, max_panel) + 1)
    h0, h1 = uniform[1] - a, b - uniform[-2]
    ga, gb = GRADING_RATIO ** np.arange(1, la + 1), GRADING_RATIO ** np.arange(1, lb + 1)
    edges = np.concatenate(([a], a + h0 * ga[::-1], uniform[1:-1], b - h1 * gb, [b]))
    edges.setflags(write=False)
    return edges


def _panels(a: float, b: float, max_panel: float) -> int:
    """The number of uniform panels of :func:`_edges` on [a, b] (at least 2)."""
    return max(2, int(np.ceil((b - a) / max_panel)))


def levels_to_reach(scale: float, a: float, b: float, max_panel: float) -> int:
    """The fewest grading levels whose smallest panel at an end of [a, b] is below ``scale``."""
    h = (b - a) / _panels(a, b, max_panel)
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
    return np.polynomial.legendre.legint(np.eye(order), lbnd=-1.0) @ _to_legendre(order)


@lru_cache(maxsize=8)
def _to_legendre(order: int) -> np.ndarray:
    """The Legendre coefficients of the interpolant from its values at the Gauss-Legendre points."""
    return np.linalg.inv(np.polynomial.legendre.legvander(_reference(order)[0], order - 1))


@lru_cache(maxsize=8)
def _integration_matrix(order: int) -> np.ndarray:
    """A with (A f)_k = int_{-1}^{x_k} q (q as in :func:`_integral_coefficients`): the
    spectral integration matrix."""
    x, _ = _reference(order)
    return np.polynomial.legendre.legvander(x, order) @ _integral_coefficients(order)


def cell_of(starts: np.ndarray, x: np.ndarray | float, cells: int) -> np.ndarray:
    """Index k of the cell [starts[k], starts[k + 1]) holding each x, clamped to 0 .. cells - 1
    (a point before the first cell or past the last belongs to it). np.clip would do the
    clamping at several times the cost on the small arrays of a phase solve."""
    return np.minimum(np.maximum(np.searchsorted(starts, x, side="right") - 1, 0), cells - 1)


class CellTable:
    """The running integral F(x) = int_{edges[0]}^{x} f of a smooth f over fixed cells.

    f is evaluated once, at ``order`` Gauss-Legendre points per cell; F is tabulated at the cell
    edges and, inside a cell, is the exact integral of f's interpolant there, so F(x) and f(x)
    at any x cost a small polynomial evaluation and no new evaluation of f. On cells short
    against f's variation (as :class:`models.motion.CurveMotion` makes them) both are exact to
    rounding. f maps an array of points to values of shape ``points.shape + tail``.
    """

    def __init__(self, f: Callable[[np.ndarray], np.ndarray] | np.ndarray, edges: np.ndarray, order: int) -> None:
        """``f`` may also be its values at the nodes already, shape (cells, order, ...)."""
        x, w = _reference(order)
        self.edges, self.order = np.asarray(edges, float), order
        self.half = 0.5 * np.diff(self.edges)
        self.mid = 0.5 * (self.edges[:-1] + self.edges[1:])
        values = np.asarray(f if isinstance(f, np.ndarray) else f(self.mid[:, None] + self.half[:, None] * x))
        scale = self.half.reshape((-1, 1) + (1,) * (values.ndim - 2))
        whole = np.tensordot(values, w, axes=([1], [0])) * scale[:, 0]  # one matrix product each (einsum loops)
        self.at_edges = np.concatenate((np.zeros((1,) + whole.shape[1:]), np.cumsum(whole, axis=0)))
        self._integral = np.moveaxis(np.tensordot(_integral_coefficients(order), values, axes=([1], [1])), 0, 1) * scale
        self._values = values

    @cached_property
    def _interpolant(self) -> np.ndarray:
        """f's Legendre coefficients per cell (built on first use: many tables only integrate)."""
        return np.einsum("ml,cl...->cm...", _to_legendre(self.order), self._values)

    def locate(self, x: np.ndarray, cells: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The cell index of each x (flattened) and the Legendre basis at its reference
        coordinate in [-1, 1]: what :meth:`at` needs. Tables on the same edges and order share
        it, so one located set of points serves several of them. ``cells``: the cells, if known
        (a solve that keeps each x in one cell; an x on an edge may then use either cell)."""
        x = np.asarray(x, float).ravel()
        k = cell_of(self.edges, x, self.half.size) if cells is None else np.asarray(cells).ravel()
        return k, legendre_basis((x - self.mid[k]) / self.half[k], self.order)

    def at(self, located: tuple[np.ndarray, np.ndarray], derivative: bool = False) -> np.ndarray:
        """F (or, with ``derivative``, f as interpolated in its cell) at points from
        :meth:`locate`, shape (n,) + tail."""
        k, basis = located
        if derivative:
            return _expand(basis[:, :-1], self._interpolant, k)
        return self.at_edges[k] + _expand(basis, self._integral, k)

    def weighted_sum(self, located: tuple[np.ndarray, np.ndarray], c: np.ndarray) -> np.ndarray:
        """sum_n c[n] F(x_n) at points from :meth:`locate`, shape tail, without forming F at
        each point: the weights are summed per cell (first over runs of points in one cell, as
        times along a path come), then met with the cells' coefficients."""
        k, basis = located
        cells = self.half.size
        per_cell, per = _cell_sums(k, basis, c, cells)
        return (per @ self.at_edges[:-1].reshape(cells, -1)
                + per_cell.ravel() @ self._integral.reshape(per_cell.size, -1)).reshape(self.at_edges.shape[1:])

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """F(x), shape ``x.shape + tail``."""
        x = np.asarray(x, float)
        out = self.at(self.locate(x))
        return out.reshape(x.shape + out.shape[1:])


def _expand(basis: np.ndarray, coefficients: np.ndarray, k: np.ndarray) -> np.ndarray:
    """sum_m basis[n, m] coefficients[k[n], m, ...] for each point n, shape (n,) + tail: by
    matrix products where einsum's per-call cost would dominate (np.take gathers the cells'
    coefficients faster than fancy indexing)."""
    if coefficients.ndim <= 3 and k.size == 1:  # (1, m) @ (m,) or (m, P)
        return basis @ coefficients[k[0]]
    if coefficients.ndim == 3:
        return np.matmul(basis[:, None, :], np.take(coefficients, k, axis=0))[:, 0]
    return np.einsum("nm,nm...->n...", basis, np.take(coefficients, k, axis=0))


def legendre_basis(y: np.ndarray, degree: int) -> np.ndarray:
    """P_0(y), ..., P_degree(y) by the three-term recurrence, shape (len(y), degree + 1) (what
    numpy's legvander returns, without its per-call overhead)."""
    y = np.asarray(y, float).ravel()
    x = float(y[0]) if y.size == 1 else y  # one point: the recurrence on floats, not 1-arrays
    rows = [x * 0.0 + 1.0, x]
    for n in range(1, degree):
        rows.append(((2 * n + 1) / (n + 1)) * x * rows[n] - (n / (n + 1)) * rows[n - 1])
    return np.array(rows[: degree + 1], dtype=float).reshape(degree + 1, y.size).T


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


def interpolate(
    values: np.ndarray, a: float, b: float, max_panel: float, x: np.ndarray, order: int = ORDER,
    levels: Levels = GRADING_LEVELS,
) -> np.ndarray:
    """At the points ``x`` in [a, b], the interpolant of the panel of :func:`nodes` (a, b, ...)
    holding each point, through the ``values`` at that panel's nodes (shape (n, ...)); returns
    shape (len(x), ...). For a quantity smooth on the panels, as exact as the rule itself, with
    no new evaluation (e.g. at the nodes of a finer grading of the end panels). On a mode so
    short that an end panel rounds to zero width its nodes are one time: there y = 0."""
    values = np.asarray(values, dtype=float)
    edges = _edges(a, b, max_panel, levels)
    k, y = _on_panels(edges, x)
    cells, which = np.unique(k, return_inverse=True)
    f = values.reshape((edges.size - 1, order) + values.shape[1:])[cells]
    coef = np.einsum("ml,cl...->cm...", _to_legendre(order), f)
    return np.einsum("nm,nm...->n...", legendre_basis(y, order - 1), coef[which])


def _on_panels(edges: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The panel of ``edges`` holding each x and x's coordinate in [-1, 1] there (0 on a panel
    of zero width, where every point is one time)."""
    k = cell_of(edges, x, edges.size - 1)
    half = 0.5 * (edges[k + 1] - edges[k])
    return k, (x - 0.5 * (edges[k] + edges[k + 1])) / np.where(half > 0.0, half, np.inf)


def _cell_sums(k: np.ndarray, basis: np.ndarray, c: np.ndarray, cells: int) -> tuple[np.ndarray, np.ndarray]:
    """sum_n c_n basis_n (cells, m) and sum_n c_n (cells,) over the points n in each cell (points
    ``k`` with their Legendre ``basis``), first over runs of points in one cell, as times along
    a path come."""
    m = basis.shape[1]
    starts = np.flatnonzero(np.diff(k, prepend=-1))  # where a run begins (none without points)
    runs = np.add.reduceat(c[:, None] * basis, starts, axis=0)  # (runs, m)
    per_cell = np.bincount((k[starts, None] * m + np.arange(m)).ravel(), weights=runs.ravel(), minlength=cells * m)
    return per_cell.reshape(cells, m), np.bincount(k, weights=c, minlength=cells)


ADAPTIVE_TOL = 1e-11  # the last two Legendre coefficients of a panel, relative to the integrand
# a panel's estimated error in a definite integral, against that of |f| (:func:`adaptive_nodes`):
# J3's, for the score (4.16). At 1e-13 the bisection chased the graded ends' own error (1.1e-12 of
# J in all) in 37 of the 82 stretches of benchmarks/bench_ipa.py's mission; at 1e-12 in 1
INTEGRAL_TOL = 1e-12
ADAPTIVE_ROUNDS = 40  # bisection rounds at most
ADAPTIVE_GROWTH = 50  # and at most this many times the rule's panels (a noisy integrand stops there)
RESOLUTION = 1e-10  # panels are not refined below this fraction of max(1, |t|): their nodes see rounding


def graded_points(point: float, width: float, reach: float) -> np.ndarray:
    """Cuts for a feature of ``width`` at ``point`` (e.g. a branch point at point +- i width):
    the point and, on both sides, offsets reach * 0.15^k down to the first below the width (not
    below :data:`RESOLUTION` of the time): each panel they make lies 0.15 / 0.85 of its width
    from the point, and the innermost are no wider than the feature, so the Gauss rule converges
    geometrically on every one."""
    width = max(width, RESOLUTION * max(1.0, abs(point)))
    L = 0 if width >= reach else int(np.ceil(np.log(width / reach) / np.log(GRADING_RATIO)))
    offsets = reach * GRADING_RATIO ** np.arange(L + 1)
    return np.concatenate(([point], point - offsets, point + offsets))


def _kept(edges0: np.ndarray, edges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The panels of ``edges0`` that its refinement ``edges`` does not cut (a mask over
    edges0's panels) and where each of them is among the panels of ``edges`` (their indices)."""
    at = np.searchsorted(edges, edges0)
    kept = np.diff(at) == 1
    return kept, at[:-1][kept]


def _refill(edges0: np.ndarray, vals0: np.ndarray, edges: np.ndarray, f: Callable[[np.ndarray], np.ndarray],
            order: int) -> np.ndarray:
    """Node values on the panels of ``edges`` (a refinement of ``edges0``): kept from ``vals0``
    on the panels no new edge cuts, from ``f`` on the others."""
    kept, where = _kept(edges0, edges)
    vals = np.empty((edges.size - 1,) + vals0.shape[1:])
    vals[where] = vals0[kept]
    new = np.ones(edges.size - 1, bool)
    new[where] = False
    if new.any():
        out = np.asarray(f(panel_points(edges, order)[new].ravel()))
        vals[new] = out.reshape((int(new.sum()),) + vals0.shape[1:])
    return vals


def panel_points(edges: np.ndarray, order: int = ORDER) -> np.ndarray:
    """The Gauss-Legendre points of each panel of ``edges``, shape (panels, order)."""
    x, _ = _reference(order)
    half = 0.5 * np.diff(edges)
    return (edges[:-1] + half)[:, None] + half[:, None] * x


def _unresolved(vals: np.ndarray, order: int, tol: float, half: np.ndarray | None = None, span: float = 0.0,
                starts: np.ndarray | None = None) -> np.ndarray:
    """Whether the rule has not resolved the integrand on each panel, per component: shape
    (cells, k) for ``vals`` (cells, order, ...), k the size of its trailing shape. Without
    ``half``: where the interpolant's last two Legendre coefficients exceed ``tol`` times the
    component's largest value (what a running integral, read inside the panels, needs). With
    the panels' half widths: where the Gauss rule's error on the panel, estimated from those
    coefficients and the two before them (:func:`adaptive_nodes`), exceeds ``tol`` times the
    rule's integral of the component's |f| over its stretch, stretched to ``span`` if the
    stretch is shorter (what a definite integral needs); the panels are those of several
    stretches in a row if ``starts`` says where each stretch's first panel is (else one)."""
    vals = vals.reshape(vals.shape[0], order, -1)
    coefficients = np.abs(_to_legendre(order)[-4:] @ vals)  # (cells, 4, k): one matrix product
    tail = np.maximum(coefficients[:, 2], coefficients[:, 3])  # (cells, k)
    tiny = np.finfo(float).tiny
    size = np.abs(vals)
    if half is None:
        return tail > tol * np.maximum(size.max(axis=(0, 1)), tiny)
    head = np.maximum(coefficients[:, 0], coefficients[:, 1])
    decay = np.minimum(tail / np.maximum(head, tiny), 1.0)  # the fall per two degrees
    h = half[:, None]
    error = 2.0 * h * np.maximum(tail * decay ** ((order + 1) / 2), tail**2 / np.maximum(size.max(axis=1), tiny))
    total = h * (_reference(order)[1] @ size)  # (cells, k)
    if starts is None:
        return error > tol * total.sum(axis=0) * max(1.0, span / (2.0 * half.sum()))
    stretch = np.maximum(1.0, span / (2.0 * np.add.reduceat(half, starts)))
    limit = tol * np.add.reduceat(total, starts, axis=0) * stretch[:, None]  # (stretches, k)
    return error > np.repeat(limit, np.diff(np.append(starts, half.size)), axis=0)


def unresolved(values: np.ndarray, a: float, b: float, max_panel: float, *, span: float = 0.0,
               tol: float = INTEGRAL_TOL, order: int = ORDER, levels: Levels = GRADING_LEVELS) -> np.ndarray:
    """Which components of integrands known by their ``values`` (n, ...) at the nodes of
    :func:`nodes` (a, b, ...) the rule's panels do not resolve for a definite integral over
    [a, b]: :func:`adaptive_nodes`' first test, on all of them at once (bool, shape
    ``values.shape[1:]``). Where a component is resolved and its path has no kink inside,
    :func:`adaptive_nodes` would return the rule, so callers skip it (and the evaluations of
    the integrand it would need to be called with)."""
    return unresolved_stretches([np.asarray(values, dtype=float)], [(a, b, levels)], max_panel, span=span,
                                tol=tol, order=order)[0]


def unresolved_stretches(values: list[np.ndarray], stretches: list[tuple[float, float, Levels]], max_panel: float,
                         *, span: float = 0.0, tol: float = INTEGRAL_TOL, order: int = ORDER) -> np.ndarray:
    """:func:`unresolved` for several stretches (a, b, levels) at once, each with its
    ``values`` (n_k, ...), all of the same trailing shape: stacked (stretches, ...), each
    stretch's test as in its own call (to rounding: its integral of |f| is summed in another
    order), in a few numpy calls for all of them."""
    edges = [_edges(a, b, max_panel, levels) for a, b, levels in stretches]
    cells = np.array([e.size - 1 for e in edges])
    widths = np.concatenate([np.diff(e) for e in edges])
    starts = np.concatenate(([0], np.cumsum(cells[:-1])))
    shape = np.shape(values[0])[1:]
    vals = np.concatenate(values, axis=0).reshape((widths.size, order, -1))
    bad = _unresolved(vals, order, tol, 0.5 * widths, span, starts)
    finest = np.repeat([RESOLUTION * max(1.0, abs(a), abs(b)) for a, b, _ in stretches], cells)
    bad &= (widths > finest)[:, None]
    return np.logical_or.reduceat(bad, starts, axis=0).reshape((len(stretches),) + shape)


def running_adaptive(
    values: np.ndarray, f: Callable[[np.ndarray], np.ndarray], a: float, b: float, max_panel: float, *,
    cuts: np.ndarray = np.empty(0), point: float | None = None, width: float = 0.0, reach: float = 0.0,
    tol: float = ADAPTIVE_TOL, order: int = ORDER, levels: Levels = GRADING_LEVELS,
) -> np.ndarray:
    """:func:`running` for an integrand that may not be smooth on the rule's panels: the
    integrals from a to each node of :func:`nodes` (a, b, ...) and to b, shape (n + 1, ...),
    from the ``values`` at those nodes and ``f`` (as for :func:`cumulative`) where more are
    needed, on the panels of :func:`adaptive_panels` (same arguments). Where the rule's panels
    suffice this is :func:`running` and ``f`` is never called."""
    values = np.asarray(values, dtype=float)
    if b <= a:
        return np.zeros((1,) + values.shape[1:])
    edges, vals, refined = adaptive_panels(values, f, a, b, max_panel, cuts=cuts, point=point, width=width,
                                           reach=reach, tol=tol, order=order, levels=levels)
    if not refined:
        return running(values, a, b, max_panel, order, levels)
    return CellTable(vals, edges, order)(np.append(nodes(a, b, max_panel, order, levels)[0], b))


def adaptive_panels(
    values: np.ndarray, f: Callable[[np.ndarray], np.ndarray], a: float, b: float, max_panel: float, *,
    cuts: np.ndarray = np.empty(0), point: float | None = None, width: float = 0.0, reach: float = 0.0,
    tol: float = ADAPTIVE_TOL, order: int = ORDER, levels: Levels = GRADING_LEVELS, span: float | None = None,
) -> tuple[np.ndarray, np.ndarray, bool]:
    """The panels (edges) on which an integrand known by its ``values`` at the nodes of
    :func:`nodes` (a, b, ...) and by ``f`` elsewhere is resolved, its values at their Gauss
    points, shape (panels, order, ...), and whether they refine the rule's own panels (b > a).

    The panels are cut at ``cuts`` (kinks), and within ``reach`` of ``point`` (a feature of
    ``width``, e.g. the direction to a target an agent passes close by, which turns on the time
    scale distance / speed) cut there and graded geometrically towards it down to the width.
    Then every panel whose interpolant's Legendre tail exceeds ``tol`` is bisected, until none
    is (within :data:`ADAPTIVE_ROUNDS` rounds and :data:`ADAPTIVE_GROWTH` times the panels). No
    panel is refined below :data:`RESOLUTION` of the time: there a narrower feature acts as a
    jump at the cut, and rounding (positions differing by 1e-15) is all the tail shows."""
    values = np.asarray(values, dtype=float)
    edges0 = _edges(a, b, max_panel, levels)
    vals0 = values.reshape((edges0.size - 1, order) + values.shape[1:])
    smallest = RESOLUTION * max(1.0, abs(a), abs(b))
    extra = np.asarray(cuts, float)
    if point is not None:
        extra = np.concatenate((extra, graded_points(point, max(width, smallest), reach)))
    extra = extra[(extra > a) & (extra < b)]
    def coarse(vals: np.ndarray, edges: np.ndarray) -> np.ndarray:
        return _unresolved(vals, order, tol, None if span is None else 0.5 * np.diff(edges), span or 0.0).any(axis=1)

    bad = coarse(vals0, edges0) & (np.diff(edges0) > smallest)
    if extra.size == 0 and not bad.any():
        return edges0, vals0, False
    edges, vals = edges0, vals0
    if extra.size:
        edges = np.unique(np.concatenate((edges0, extra)))
        vals = _refill(edges0, vals0, edges, f, order)
    for _ in range(ADAPTIVE_ROUNDS):
        if edges is not edges0:  # the rule's own panels were tested above
            bad = coarse(vals, edges)
        bad &= np.diff(edges) > 2.0 * smallest
        if not bad.any() or edges.size + bad.sum() > ADAPTIVE_GROWTH * edges0.size:
            break
        finer = np.unique(np.concatenate((edges, 0.5 * (edges[:-1] + edges[1:])[bad])))
        vals, edges = _refill(edges, vals, finer, f, order), finer
    return edges, vals, True


def adaptive_nodes(
    values: np.ndarray, f: Callable[[np.ndarray], np.ndarray], a: float, b: float, max_panel: float, *,
    cuts: np.ndarray = np.empty(0), span: float = 0.0, tol: float = INTEGRAL_TOL, order: int = ORDER,
    levels: Levels = GRADING_LEVELS,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`nodes` for a definite integral whose integrand may not be smooth on the rule's
    panels: the nodes t (m,) and weights (m,) of the panels of :func:`adaptive_panels` (the
    rule's, cut at ``cuts`` and bisected where the integrand, known by its ``values`` at the
    nodes of :func:`nodes` (a, b, ...) and by ``f`` elsewhere, is not resolved), its values
    there (m, ...), and for each node its index among the rule's nodes, or -1 for a new time
    (where ``f`` was evaluated). On the panels the refinement keeps, nodes and weights are the
    rule's own, to the last bit; where the rule's panels suffice they are the rule.

    The test (:func:`adaptive_panels` with ``span``) estimates the Gauss rule's error on each
    panel from its interpolant's Legendre coefficients: where the integrand is analytic in the
    Bernstein ellipse of parameter rho about the panel they fall like rho^-k, the last two (the
    tail) against the two before them give the fall per two degrees, and the rule, exact to
    degree 2 ``order`` - 1, errs by about the panel's width times the tail times that fall to
    the power (``order`` + 1) / 2 (or times tail / max|f| where they do not fall: a kink, or
    rounding). A panel is bisected where that exceeds ``tol`` times the rule's integral of |f|
    over [a, b], stretched to ``span`` (the horizon: the mode's integral is one part of the
    score's). The geometric grading towards the ends (``levels``) keeps its role: towards a
    singularity just past an end the tails there fall with the distance to it. Callers test
    the rule's panels first, for several integrands at once (:func:`unresolved`), and call
    this only where that fails or the path has kinks."""
    values = np.asarray(values, dtype=float)
    t0, w0 = nodes(a, b, max_panel, order, levels)
    edges, vals, refined = adaptive_panels(values, f, a, b, max_panel, cuts=cuts, tol=tol, order=order,
                                           levels=levels, span=span)
    if not refined:
        return t0, w0, values, np.arange(t0.size)
    kept, where = _kept(_edges(a, b, max_panel, levels), edges)
    t = panel_points(edges, order)  # the times _refill evaluated f at
    weights = 0.5 * np.diff(edges)[:, None] * _reference(order)[1]
    source = np.full(t.shape, -1)
    t[where] = t0.reshape(-1, order)[kept]
    weights[where] = w0.reshape(-1, order)[kept]
    source[where] = np.arange(t0.size).reshape(-1, order)[kept]
    return t.ravel(), weights.ravel(), vals.reshape((-1,) + values.shape[1:]), source.ravel()


def running_adjoint(edges: np.ndarray, omega: np.ndarray, ts: np.ndarray, order: int = ORDER) -> np.ndarray:
    """The transpose of a running integral: the weights W at the Gauss points of the panels
    ``edges`` (shape (panels, order)) with sum_k omega[k] F(ts[k]) = sum W f for every f, where
    F is the running integral from edges[0] of f's interpolant on each panel (:class:`CellTable`
    on those panels, :func:`running` on a rule's own ones). With c(k) the panel of ts[k] and B_k
    its Legendre basis there, F(ts[k]) = sum_{p < c(k)} half_p w . f_p + half_c(k) B_k G f_c(k)
    (G of :func:`_integral_coefficients`), so W_p = half_p (w sum_{k: c(k) > p} omega_k +
    G^T sum_{k: c(k) = p} omega_k B_k)."""
    _, w = _reference(order)
    half = 0.5 * np.diff(edges)
    k, y = _on_panels(edges, ts)
    own, per_panel = _cell_sums(k, legendre_basis(y, order), omega, half.size)
    later = per_panel[::-1].cumsum()[::-1] - per_panel  # sum of omega over the panels after p
    return half[:, None] * (later[:, None] * w + own @ _integral_coefficients(order))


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
