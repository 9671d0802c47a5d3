"""The data-harvesting hybrid system of Chapter 4 (and the collection system of Chapter 3).

State (4.1): target queues X_i, on-board queues Z_ij, base queues Y_i, agent positions s_j.
Dynamics (4.5)-(4.9) with p(w, v) = max(0, 1 - d / r). Modes switch only at the seven events
of Table 4.1:

=========  ==========================================  ==========
kind       what happens                                exogenous
=========  ==========================================  ==========
``xi0``    X_i hits 0 while agent j collects           no
``xi+``    X_i leaves 0 (sigma > mu p, or a packet)    no / yes (packet)
``zeta0``  Z_ij hits 0 while agent j delivers          no
``delta+`` agent j leaves target i's range             no
``delta0`` agent j enters target i's range             no
``base+``  agent j leaves the base's range             no
``base0``  agent j enters the base's range             no
=========  ==========================================  ==========

Assumption A4: one agent is connected to a target at a time. The connected agent is the one
that entered first; it stays connected until it leaves the range (``delta+``); the connection
then moves to the in-range agent with the largest p_ij (the closest, relative to its range),
lowest index on ties. At t = 0 the same rule picks among the agents already in range.

Between events the state is lazy: every quantity is its value at the last event plus a closed
form or Gauss-Legendre integral of its flow (:meth:`HarvestingSystem.values`). Collected data
are moved, never created: the amount leaving X_i is the amount entering Z_ij, so the
conservation law X + Z + Y = X(0) + arrivals holds to rounding.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from des import quadrature
from des.events import Event
from des.roots import first_root
from des.rng import RandomStreams
from models.arrivals import Arrivals, PoissonArrivals, build_arrivals
from models.motion import Motion, build_motion
from models.objective import Objective
from models.spec import MissionSpec

KINDS = ("delta+", "base+", "xi0", "zeta0", "xi+", "delta0", "base0")
KIND_RANK = {kind: k for k, kind in enumerate(KINDS)}
"""Order of simultaneous events: leaving before emptying before entering (then target, agent)."""

QUAD_PANEL = 0.25  # longest Gauss-Legendre panel for the objective, in time units
MAX_SEGMENT = 4096 * QUAD_PANEL  # longest stretch integrated at once: bounds its nodes' memory
PASS_CUT = 0.1
"""In panels of flight: a pass this close over the centre of a disk an agent draws from (a
collection or a delivery) cuts the objective's rule at its closest approach (:meth:`HarvestingSystem.cuts`)."""


@dataclass(frozen=True)
class Mode:
    """The discrete state between two events: who collects from whom, which queues are held
    at 0, who delivers. With the positions it fixes every flow of (4.5)-(4.9)."""

    connected: np.ndarray  # (M,) agent collecting from target i, -1 for none
    empty: np.ndarray  # (M,) X_i held at 0
    at_base: np.ndarray  # (N,) agent j in the base's range
    z_positive: np.ndarray  # (M, N) Z_ij > 0 (delivered while at the base)

    def changes(self, other: "Mode") -> tuple[np.ndarray, np.ndarray]:
        """The targets whose collection and the agents whose delivery differ in ``other``:
        the only flows (:meth:`HarvestingSystem.flows`) that can differ between the two."""
        targets = np.flatnonzero((self.connected != other.connected) | (self.empty != other.empty))
        agents = np.flatnonzero((self.at_base != other.at_base) | (self.z_positive != other.z_positive).any(axis=0))
        return targets, agents


@dataclass(frozen=True)
class Segment:
    """A stretch of one mode of a sample path (at most :data:`MAX_SEGMENT` long; a longer mode
    comes in several), as integrated by :meth:`HarvestingSystem.advance`:
    Gauss-Legendre ``nodes`` and ``weights`` on [start, end] (the rule of
    ``quadrature.nodes(start, end, QUAD_PANEL)``), the agents' positions at the nodes, the state
    at the nodes and at ``end`` (last column), the mode that held throughout, and the idling
    product's distances at the nodes (:meth:`models.objective.Objective.disk_distances`; None
    without a base)."""

    start: float
    end: float
    nodes: np.ndarray
    weights: np.ndarray
    S: np.ndarray  # (N, n, 2)
    X: np.ndarray  # (M, n + 1)
    Z: np.ndarray  # (M, N, n + 1)
    Y: np.ndarray  # (M, n + 1)
    mode: Mode
    disks: tuple[np.ndarray, np.ndarray] | None


def rank(event: Event) -> int:
    """Tie-break key for events at the same instant: kind, then target, then agent."""
    target = -1 if event.target is None else event.target
    agent = -1 if event.agent is None else event.agent
    return KIND_RANK[event.kind] * 10**9 + (target + 1) * 10**4 + (agent + 1)


class HarvestingView:
    """Read-only view of the current state for listeners (policies, estimators, monitors):
    one live object for the run; its arrays are copies taken when read."""

    def __init__(self, system: HarvestingSystem) -> None:
        self._s = system

    @property
    def time(self) -> float:
        return self._s.time

    @property
    def X(self) -> np.ndarray:
        return self._s.X.copy()

    @property
    def Z(self) -> np.ndarray:
        return self._s.Z.copy()

    @property
    def Y(self) -> np.ndarray:
        return self._s.Y.copy()

    @property
    def connected(self) -> tuple[int, ...]:
        """Agent connected to each target (-1: none)."""
        return tuple(int(c) for c in self._s.connected)

    @property
    def mode(self) -> Mode:
        return self._s.mode()

    def on_segment(self, callback: Callable[[Segment], None]) -> None:
        """Have ``callback`` receive every integrated :class:`Segment` (e.g. an estimator that
        integrates along the path); it only reads."""
        self._s.segment_listeners.append(callback)

    def positions(self) -> np.ndarray:
        return self._s.positions(np.array([self._s.time]))[:, 0, :]

    @property
    def arrived(self) -> float:
        return self._s.arrived(self._s.time)


class HarvestingSystem:
    """One sample path of the harvesting (or collection) hybrid system."""

    # sigma - mu p within RATE_TOL * mu of 0 counts as 0: the resolution of the xi events
    RATE_TOL = 1e-13

    def __init__(self, spec: MissionSpec, seed: int) -> None:
        self.spec = spec
        self.T = spec.horizon
        self.M, self.N = spec.M, spec.N
        self.delivers = spec.delivers
        streams = RandomStreams(seed)
        self.w = np.array([t.position for t in spec.targets], dtype=float)
        self.r = np.array([[t.range_for(j) for j in range(self.N)] for t in spec.targets], dtype=float)
        self.mu = np.array([[t.rate_for(j) for j in range(self.N)] for t in spec.targets], dtype=float)
        self.beta = np.array([a.deliver_rate for a in spec.agents], dtype=float)
        self.wB = np.asarray(spec.base.position, float) if self.delivers else None
        self.rB = np.array([spec.base.range_for(j) for j in range(self.N)], float) if self.delivers else None
        self.motions: list[Motion] = [build_motion(a, spec) for a in spec.agents]
        self.arrivals: list[Arrivals] = [
            build_arrivals(t.arrival, self.T, streams.stream(f"arrival/{i}")) for i, t in enumerate(spec.targets)
        ]
        rates = [arr.constant_rate for arr in self.arrivals]
        self._constant = np.array([r is not None for r in rates])
        self._rates = np.array([r for r in rates if r is not None], dtype=float)
        self._varying = [i for i, r in enumerate(rates) if r is None]
        self._packets = [i for i, arr in enumerate(self.arrivals) if isinstance(arr, PoissonArrivals)]
        self.objective = Objective(spec)
        self.view = HarvestingView(self)
        self.segment_listeners: list[Callable[[Segment], None]] = []

        self.time = 0.0
        self.X = np.array([t.initial for t in spec.targets], dtype=float)
        self.X0_total = float(self.X.sum())
        self.Z = np.zeros((self.M, self.N))
        self.Y = np.zeros(self.M)
        self.integrals = np.zeros(4)  # int J1..J4 dt so far
        self.z_positive = np.zeros((self.M, self.N), dtype=bool)
        self._build_schedules()
        self.connected = np.full(self.M, -1)
        for i in range(self.M):
            self._reconnect(i)
        # X_i held at 0: either collected at exactly the inflow rate (4.6), or with no inflow.
        # An empty queue with inflow and no collector leaves 0 at once: xi+ at t = 0.
        self.empty = self.X == 0.0

    # ------------------------------------------------------------------ geometry
    def _build_schedules(self) -> None:
        """Every range crossing of every agent over [0, T], from its motion, in closed form."""
        self.inside = np.zeros((self.M, self.N), dtype=bool)
        self.at_base = np.zeros(self.N, dtype=bool)
        self.schedule: list[list[tuple[float, str, int | None]]] = []
        self.exits = {}
        for j, motion in enumerate(self.motions):
            entries: list[tuple[float, str, int | None]] = []
            disks = [(i, self.w[i], self.r[i, j]) for i in range(self.M)]
            if self.delivers:
                disks.append((None, self.wB, self.rB[j]))
            for i, w, r in disks:
                leaving = []
                for start, end in motion.intervals(w, r, 0.0, self.T):
                    if start <= 0.0:
                        if i is None:
                            self.at_base[j] = True
                        else:
                            self.inside[i, j] = True
                    else:
                        entries.append((start, "delta0" if i is not None else "base0", i))
                    if end < self.T:
                        entries.append((end, "delta+" if i is not None else "base+", i))
                        leaving.append(end)
                if i is not None:
                    self.exits[i, j] = np.array(leaving)
            entries.sort(key=lambda e: (e[0], KIND_RANK[e[1]], -1 if e[2] is None else e[2]))
            self.schedule.append(entries)
        self.cursor = [0] * self.N

    def positions(self, ts: np.ndarray) -> np.ndarray:
        """Agent positions, shape (N, len(ts), 2)."""
        return np.stack([m.position(ts) for m in self.motions])

    def _at(self, j: int, t: float) -> np.ndarray:
        """s_j(t) for one time, asked as a 1-element array so that position, velocity and ds/dTheta
        at the same instant share one phase solve (:meth:`models.motion.CurveMotion.rho`)."""
        return self.motions[j].position(np.array([t]))[0]

    def _p(self, i: int, j: int, t: float, s: np.ndarray | None = None) -> float:
        """p_ij(t) (4.3), from agent j's position s at t if known."""
        d = float(np.linalg.norm((self._at(j, t) if s is None else s) - self.w[i]))
        return max(0.0, 1.0 - d / self.r[i, j])

    def sigma(self, i: int, t: float) -> float:
        """sigma_i(t), the smooth inflow of target i (4.5)."""
        return float(self.arrivals[i].rate(t))

    def _reconnect(self, i: int) -> None:
        """A4: connect target i to the in-range agent with the largest p_ij (lowest index on ties)."""
        candidates = np.flatnonzero(self.inside[i])
        if candidates.size == 0:
            self.connected[i] = -1
            return
        p = [self._p(i, j, self.time) for j in candidates]
        self.connected[i] = int(candidates[int(np.argmax(p))])

    def _exit_time(self, i: int, j: int) -> float:
        leaving = self.exits[i, j]
        k = np.searchsorted(leaving, self.time, side="right")
        return float(leaving[k]) if k < leaving.size else self.T

    def mode(self) -> Mode:
        return Mode(self.connected.copy(), self.empty.copy(), self.at_base.copy(), self.z_positive.copy())

    def flows(self, t: float, mode: Mode, targets: np.ndarray, agents: np.ndarray,
              positions: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The flows that move data at time t under ``mode``: the right-hand sides of (4.5),
        (4.7), (4.9) without the inflow sigma_i (packets are jumps), as X' (M,), Z' (M, N),
        Y' (M,), from the collections at ``targets`` and the deliveries of ``agents`` only (all
        of them give the whole flow; the entries an event changes give what it changes).
        ``positions``: the agents' positions at t (N, 2), if known."""
        at = (lambda j: self._at(j, t)) if positions is None else positions.__getitem__
        dX, dZ, dY = np.zeros(self.M), np.zeros((self.M, self.N)), np.zeros(self.M)
        for i in targets[mode.connected[targets] >= 0]:
            c = mode.connected[i]
            collect = self.sigma(i, t) if mode.empty[i] else self.mu[i, c] * self._p(i, c, t, at(c))
            dX[i] -= collect
            dZ[i, c] += collect
        if self.delivers:
            for j in agents[mode.at_base[agents]]:
                d = float(np.linalg.norm(at(j) - self.wB))
                out = self.beta[j] * max(0.0, 1.0 - d / self.rB[j])
                rows = np.flatnonzero(mode.z_positive[:, j])
                dZ[rows, j] -= out
                dY[rows] += out
        return dX, dZ, dY

    # ------------------------------------------------------------------ lazy state
    def values(self, ts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """X (M, n), Z (M, N, n), Y (M, n) at times ``ts`` >= now within the current mode."""
        a = self.time
        ts = np.asarray(ts, dtype=float)
        smooth = np.empty((self.M, ts.size))
        smooth[self._constant] = self._rates[:, None] * (ts - a)
        for i in self._varying:
            smooth[i] = self.arrivals[i].cumulative(a, ts)
        X = np.repeat(self.X[:, None], ts.size, axis=1)
        for i in self._packets:
            X[i] += self.arrivals[i].packets(a, ts)
        Z = np.repeat(self.Z[:, :, None], ts.size, axis=2)
        Y = np.repeat(self.Y[:, None], ts.size, axis=1)
        for i in np.flatnonzero(self.connected >= 0):
            c = self.connected[i]
            if self.empty[i]:  # (4.6): mu~ p = sigma, everything arriving goes on board
                Z[i, c] += smooth[i]
                smooth[i] = 0.0
            else:
                moved = self.mu[i, c] * self.motions[c].integral_p(self.w[i], self.r[i, c], a, ts)
                smooth[i] -= moved
                Z[i, c] += moved
        X += smooth
        if self.delivers:
            for j in np.flatnonzero(self.at_base):
                rows = np.flatnonzero(self.z_positive[:, j])
                if rows.size:
                    delivered = self.beta[j] * self.motions[j].integral_p(self.wB, self.rB[j], a, ts)
                    Z[rows, j] -= delivered
                    Y[rows] += delivered
        return X, Z, Y

    def advance(self, t: float) -> None:
        """Bring the state to time t (within the current mode), integrating the objective in
        stretches of at most :data:`MAX_SEGMENT`, each cut where :meth:`cuts` says and handed
        to the segment listeners."""
        while t > self.time:
            self._integrate(min(t, self.time + MAX_SEGMENT))

    def _integrate(self, t: float, cut: bool = True) -> None:
        nodes, weights = quadrature.nodes(self.time, t, QUAD_PANEL)
        S = self.positions(nodes)
        if cut and (cuts := self.cuts(nodes, S, t)).size:
            for end in (*cuts, t):
                self._integrate(float(end), cut=False)
            return
        ts = np.append(nodes, t)
        X, Z, Y = self.values(ts)
        disks = self.objective.disk_distances(S) if self.delivers else None
        f = self.objective.integrand(X[:, :-1], Z[:, :, :-1], Y[:, :-1], S, disks)
        integrals = f @ weights
        if self.delivers:  # J3 on panels refined where the rule does not resolve it
            integrals[2] += self.objective.idling_refinement(self.motions, self.time, t, QUAD_PANEL, weights, disks,
                                                             f[2])
        self.integrals += integrals
        if self.segment_listeners:
            segment = Segment(self.time, t, nodes, weights, S, X, Z, Y, self.mode(), disks)
            for callback in self.segment_listeners:
                callback(segment)
        self.X, self.Z, self.Y = X[:, -1], Z[:, :, -1], Y[:, -1]
        self.z_positive |= self.Z > 0.0
        self.time = t

    def cuts(self, nodes: np.ndarray, S: np.ndarray, t: float) -> np.ndarray:
        """Times in (now, t) where a flow of the current mode, mu p or beta p_B with
        p = 1 - d / r (4.3), is not smooth on the objective's panels ``nodes`` (positions
        ``S``): kinks of the drawing agent's path (``Motion.breakpoints``) and its passes within
        :data:`PASS_CUT` panels' flight of the disk's centre, where d has its apex (a kink if the
        pass is exact). There X, Z, Y (the closed forms of :meth:`values`) and their
        derivatives in Theta ((4.39)'s X', Z', Y') bend, which one polynomial per panel of J's
        rule does not follow; on each side of a cut the rule is graded towards it."""
        drawing = [(int(self.connected[i]), self.w[i]) for i in np.flatnonzero((self.connected >= 0) & ~self.empty)]
        if self.delivers:
            drawing += [(int(j), self.wB) for j in np.flatnonzero(self.at_base) if self.z_positive[:, j].any()]
        if not drawing or nodes.size == 0:
            return np.empty(0)
        found = []
        for j, w in drawing:
            motion = self.motions[j]
            found.append(motion.breakpoints(self.time, t))
            d = np.hypot(S[j][:, 0] - w[0], S[j][:, 1] - w[1])
            near = d <= (PASS_CUT + 1.0 / quadrature.ORDER) * motion.speed * QUAD_PANEL  # a pass is < 1/16 panel from a node
            for k in np.flatnonzero(near & (d <= np.append(np.inf, d[:-1])) & (d < np.append(d[1:], np.inf))):
                lo = self.time if k == 0 else nodes[k - 1]
                hi = t if k == nodes.size - 1 else nodes[k + 1]
                t_close = motion.closest_time(w, lo, hi)
                if np.linalg.norm(self._at(j, t_close) - w) <= PASS_CUT * motion.speed * QUAD_PANEL:
                    found.append([t_close])
        cuts = np.unique(np.concatenate(found))
        margin = quadrature.RESOLUTION * max(1.0, abs(t))
        cuts = cuts[(cuts > self.time + margin) & (cuts < t - margin)]
        return cuts[np.diff(cuts, prepend=-np.inf) > margin]

    def arrived(self, t: float) -> float:
        """Total data arrived over [0, t] (for the conservation law)."""
        return sum(float(a.cumulative(0.0, np.array([t]))[0] + a.packets(0.0, np.array([t]))[0]) for a in self.arrivals)

    # ------------------------------------------------------------------ events
    def apply(self, event: Event) -> set[Hashable]:
        """Bookkeeping for one event; returns the components whose predictions it changes."""
        self.advance(event.time)
        i, j, kind = event.target, event.agent, event.kind
        if kind in ("delta0", "delta+", "base0", "base+"):
            self.cursor[j] += 1
        if kind == "delta0":
            self.inside[i, j] = True
            if self.connected[i] < 0:
                self.connected[i] = j
            return {("target", i)}
        if kind == "delta+":
            self.inside[i, j] = False
            if self.connected[i] == j:
                self._reconnect(i)
            return {("target", i)}
        if kind == "xi0":
            c = self.connected[i]
            self.Z[i, c] += self.X[i]  # the root's residual, so that nothing is lost
            self.X[i] = 0.0
            self.empty[i] = True
            return {("target", i)}
        if kind == "xi+":
            self.empty[i] = False
            return {("target", i)}
        if kind == "base0":
            self.at_base[j] = True
            self.z_positive[:, j] = self.Z[:, j] > 0.0
            return {("agent", j)}
        if kind == "base+":
            self.at_base[j] = False
            return {("agent", j)}
        if kind == "zeta0":
            self.Y[i] += self.Z[i, j]
            self.Z[i, j] = 0.0
            self.z_positive[i, j] = False
            return {("agent", j)}
        raise ValueError(f"unknown event kind {kind!r}")

    # ------------------------------------------------------------------ predictions
    def predict_agent(self, j: int) -> tuple[float, Event | None] | None:
        """Agent j's next event: its next range crossing, or ``zeta0`` while delivering."""
        best: tuple[float, Event] | None = None
        if self.cursor[j] < len(self.schedule[j]):
            t, kind, i = self.schedule[j][self.cursor[j]]
            best = (t, Event(t, kind, i, j, False))
        if self.delivers and self.at_base[j]:
            rows = np.flatnonzero(self.z_positive[:, j])
            if rows.size:
                i = int(rows[np.argmin(self.Z[rows, j])])
                t_end = best[0] if best is not None else self.T
                t = self._zeta0_time(i, j, t_end)
                if t is not None and (best is None or t < best[0]):
                    best = (t, Event(float(t), "zeta0", i, j, False))
        return best

    def _zeta0_time(self, i: int, j: int, t_end: float) -> float | None:
        """Z_ij(t) = Z_ij - beta_j int p_Bj decreases monotonically (4.7): bracket and brentq."""
        z0, a = self.Z[i, j], self.time
        rate = self.beta[j]
        motion = self.motions[j]

        def Z(t: float) -> float:
            return z0 - rate * float(motion.integral_p(self.wB, self.rB[j], a, np.array([t]))[0])

        if z0 <= 0.0 or Z(a) <= 0.0:
            return a
        if Z(t_end) > 0.0:
            return None
        return brentq(Z, a, t_end, xtol=1e-12 * max(1.0, self.T), rtol=4 * np.finfo(float).eps)

    def predict_target(self, i: int) -> tuple[float, Event | None] | None:
        """Target i's next event: ``xi0`` or ``xi+`` under its connection, or a packet."""
        packet = self.arrivals[i].next_packet(self.time)
        packet_wake = (packet, None) if packet < self.T else None
        c = self.connected[i]
        if c < 0:
            if self.empty[i] and self.sigma(i, self.time) > 0.0:
                return (self.time, Event(self.time, "xi+", i, None, False))
            return packet_wake
        t_end = min(self._exit_time(i, c), packet, self.T)
        if self.empty[i]:
            t = self._xi_plus_time(i, c, t_end)
            if t is not None:
                return (t, Event(float(t), "xi+", i, int(c), False))
        else:
            t = self._xi0_time(i, c, t_end)
            if t is not None:
                return (t, Event(float(t), "xi0", i, int(c), False))
        return packet_wake

    def _xi0_time(self, i: int, c: int, t_end: float) -> float | None:
        """First root of X_i(t) = X_i + int sigma - mu int p (4.5) on [now, t_end].

        |X''| = |sigma' + (mu / r) d'| <= |sigma'|max + mu v / r bounds the curvature, so the
        conservative-advancement root finder cannot step over the crossing. From X_i = 0 (just
        after ``xi+``, or an entry with X_i = 0) X_i rises until sigma - mu p turns negative, so
        the search starts there, where X_i is clearly positive.
        """
        a, x0 = self.time, self.X[i]
        arr, motion = self.arrivals[i], self.motions[c]
        mu, r, w = self.mu[i, c], self.r[i, c], self.w[i]

        def X(t: float) -> float:
            ts = np.array([t])
            return x0 + float(arr.cumulative(a, ts)[0]) - mu * float(motion.integral_p(w, r, a, ts)[0])

        def dX(t: float) -> float:
            return self.sigma(i, t) - mu * self._p(i, c, t)

        start = a
        if x0 <= 0.0:
            start = self._rate_crossing(i, c, t_end, rising=False)
            if start is None:
                return None
        x_start = X(start)
        if x_start <= 0.0:
            return start
        K = arr.slope_bound() + mu * motion.speed / r
        gtol = 1e-13 * max(1.0, x0, x_start)
        return first_root(X, dX, start, t_end, K, gtol=gtol, xtol=1e-12 * max(1.0, self.T))

    def _xi_plus_time(self, i: int, c: int, t_end: float) -> float | None:
        """When X_i = 0 stops being held: the first t with sigma_i(t) > mu p_ic(t) (4.5)."""
        t = self._rate_crossing(i, c, t_end, rising=True)
        if t is None or self.sigma(i, t) <= self.RATE_TOL * self.mu[i, c]:  # X_i stays at 0
            return None
        return t

    def _rate_crossing(self, i: int, c: int, t_end: float, rising: bool) -> float | None:
        """The first time in [now, t_end) where sigma_i - mu p_ic turns positive (``rising``:
        a held X_i leaves 0) or negative (X_i starts to fall), or None.

        Constant sigma: the agent leaves (enters) the disk of radius r (1 - sigma / mu), a
        closed-form crossing. Otherwise conservative advancement on g = +-(mu p - sigma) >= 0
        in windows where the distance stays above half its value, so that
        |g''| <= (mu / r)(2 v^2 / d + a_max); a crossing under way at ``now`` is stepped over
        first, by the lower bound g(now + s) >= g'(now) s - K s^2 / 2.
        """
        arr, motion = self.arrivals[i], self.motions[c]
        mu, r, w, a = self.mu[i, c], self.r[i, c], self.w[i], self.time
        eps = 1e-12 * max(1.0, self.T)
        if arr.constant_rate is not None:
            r_eff = r * (1.0 - arr.constant_rate / mu)
            if r_eff <= 0.0:
                return a if rising else None
            spans = [(s0, s1) for s0, s1 in motion.intervals(w, r_eff, a, t_end) if s1 > a + eps]
            inside_now = bool(spans) and spans[0][0] <= a + eps
            if rising:  # sigma > mu p outside the disk
                if not inside_now:
                    return a
                return spans[0][1] if spans[0][1] < t_end else None
            if inside_now:  # sigma < mu p inside it
                return a
            return spans[0][0] if spans else None

        sign = 1.0 if rising else -1.0
        v, acc = motion.speed, motion.max_acceleration

        def g(t: float) -> float:
            return sign * (mu * self._p(i, c, t) - self.sigma(i, t))

        def dg(t: float, right: bool = False) -> float:
            """g'(t); p's term is kept outside the disk (a conservative slope for the
            advancement) unless ``right`` asks for the true right derivative."""
            rel, vel = motion.position(t) - w, motion.velocity(t)
            d = float(np.linalg.norm(rel))
            if d > 0.0:
                ddist = float(rel @ vel) / d
            else:  # at the centre d grows at the speed flown
                ddist = float(np.linalg.norm(vel)) if right else -v
            if right and (d > r or (d == r and ddist >= 0.0)):
                ddist = 0.0  # p stays 0 just after t
            return sign * (-(mu / r) * ddist - arr.slope(t))

        def bound(t: float) -> tuple[float, float]:
            """A window from t and the curvature bound valid in it."""
            d = float(np.linalg.norm(motion.position(t) - w))
            return (t + d / (2.0 * v), (mu / r) * (2.0 * v * v / d + acc)) if d > 0.0 else (t, np.inf)

        gtol, xtol = self.RATE_TOL * mu, 1e-12 * max(1.0, self.T)
        lipschitz = mu * v / r + arr.slope_bound()
        t = a
        if g(a) <= gtol:  # on a crossing now: where g falls, it is this one; else skip it
            window, K = bound(a)
            slope = dg(a, right=True)
            if slope == 0.0:  # a tangency: the sign of g' just after it decides
                slope = dg(min(a + eps, t_end), right=True)
            if slope < 0.0:
                return a
            if slope == 0.0:
                return a if rising else None
            # the bounds hold only up to the next kink of the motion or of sigma
            kink = float(np.concatenate((motion.breakpoints(a, t_end), arr.breakpoints(a, t_end), [t_end])).min())
            if np.isfinite(K):
                t = min(a + slope / K, window, kink)
            else:  # at the target's centre there is no curvature bound: step until g clears gtol
                s = eps
                while a + s < kink and g(a + s) <= gtol:
                    s *= 2.0
                t = min(a + s, kink)
        cuts = np.unique(np.concatenate(([t], motion.breakpoints(t, t_end), arr.breakpoints(t, t_end), [t_end])))
        for lo, hi in zip(cuts[:-1], cuts[1:]):
            t = lo
            while t < hi:
                gt = g(t)
                if gt <= gtol:
                    return t
                window, K = bound(t)
                window = min(hi, window)
                if window > t:
                    root = first_root(g, dg, t, window, K, gtol, xtol)
                    if root is not None:
                        return root
                t = max(window, t + gt / lipschitz)
        return None

    # ------------------------------------------------------------------ time-driven step
    def step(self, t: float, h: float) -> list[Event]:
        """One explicit step of (4.5)-(4.9) from t to t + h (the reference engine).

        Positions and p are taken at t; inflow over the step is exact; transfers are capped
        by the queue they drain, so no queue goes negative. Events are detected as mode
        changes between consecutive steps and stamped at t + h.
        """
        S = self.positions(np.array([t]))[:, 0, :]  # (N, 2)
        d = np.linalg.norm(S[None, :, :] - self.w[:, None, :], axis=-1)  # (M, N)
        p = np.maximum(0.0, 1.0 - d / self.r)
        inside = d < self.r
        tn = t + h
        X, Z, Y = self.X.copy(), self.Z.copy(), self.Y.copy()
        f = self.objective.integrand(X[:, None], Z[:, :, None], Y[:, None], S[:, None, :])[:, 0]
        self.integrals += h * f
        events: list[Event] = []
        for j in range(self.N):
            for i in np.flatnonzero(inside[:, j] != self.inside[:, j]):
                events.append(Event(tn, "delta0" if inside[i, j] else "delta+", int(i), j))
        self.inside = inside
        for i, arr in enumerate(self.arrivals):
            prev = self.connected[i]
            if prev < 0 or not inside[i, prev]:
                cand = np.flatnonzero(inside[i])
                self.connected[i] = int(cand[np.argmax(p[i, cand])]) if cand.size else -1
            c = self.connected[i]
            packets = float(arr.packets(t, np.array([tn]))[0])
            inflow = float(arr.cumulative(t, np.array([tn]))[0]) + packets
            moved = min(X[i] + inflow, h * self.mu[i, c] * p[i, c]) if c >= 0 else 0.0
            X[i] += inflow - moved
            if c >= 0:
                Z[i, c] += moved
            if self.X[i] > 0.0 and X[i] <= 0.0:
                events.append(Event(tn, "xi0", i, c))
            elif self.X[i] <= 0.0 and X[i] > 0.0:  # a packet makes it exogenous
                events.append(Event(tn, "xi+", i, None if c < 0 else c, packets > 0.0))
        if self.delivers:
            dB = np.linalg.norm(S - self.wB, axis=-1)
            at_base = dB < self.rB
            pB = np.maximum(0.0, 1.0 - dB / self.rB)
            for j in range(self.N):
                if at_base[j] != self.at_base[j]:
                    events.append(Event(tn, "base0" if at_base[j] else "base+", None, j))
                if at_base[j]:
                    for i in np.flatnonzero(Z[:, j] > 0.0):
                        out = min(Z[i, j], h * self.beta[j] * pB[j])
                        Z[i, j] -= out
                        Y[i] += out
                        if Z[i, j] <= 0.0:
                            events.append(Event(tn, "zeta0", int(i), j))
            self.at_base = at_base
        self.X, self.Z, self.Y = X, Z, Y
        self.time = tn
        return sorted(events, key=rank)

    def packet_wake(self, i: int, t: float) -> Event | None:
        """A packet reaches target i at t: sync the state; X_i leaving 0 is an exogenous xi+."""
        if self.empty[i]:  # held at 0 until this packet
            c = self.connected[i]
            return Event(t, "xi+", i, None if c < 0 else int(c), True)
        self.advance(t)
        return None

    def finish(self) -> None:
        """Bring the event-driven state to the horizon T."""
        self.advance(self.T)

    def score(self) -> dict[str, float]:
        return self.objective.score(self.integrals, self.Z)
