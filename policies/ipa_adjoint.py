"""The IPA gradient of :mod:`policies.ipa` in reverse mode: the same derivative, at a cost that
does not grow with the number of parameters.

:class:`policies.ipa.IPAEstimator` carries X', Z', Y' forward, P columns each, and so forms
ds/dTheta (n, 2, P) at every node of every mode. Yet everything it does is linear in ds/dTheta:
the flows' increments integrate grad d . s' (4.39); the event-time derivatives tau' of (3.19)
are ratios with ds/dTheta at the event or with the state derivatives themselves (4.40), (4.55);
the jumps (3.16) and the resets of Propositions 4.1-4.3 are linear maps of the state
derivatives. So dJ/dTheta = sum_j sum_n G_jn . ds_j/dTheta(t_n) for weights G that do not
depend on Theta's layout, and they follow from one backward sweep over the run with the
adjoint lambda = dJ/d(X', Z', Y') (one number per state, not P):

* at the end, lambda_Z = (final weight) alpha_i / (T M_X) from Jf (4.21), lambda_X = lambda_Y = 0;
* over a mode [a, b] (backwards), X'(b) = X'(a) + increments: lambda(a) = lambda(b) plus what
  the mode's integrals of dJ1, dJ2, dJ4 weigh X'(a), Z'(a), Y'(a) with, and each flow's
  increment k int_a^t grad d . s' is met by its weights omega at the nodes and lambda(b) at b:
  the running integral's transpose (:func:`des.quadrature.running_adjoint`) turns them into
  weights on grad d . s' at the panels' points, i.e. G = k W grad d there;
* at an event, x'(tau+) = R (x'(tau-) + df tau') with R the resets: lambda(tau-) = R^T
  lambda(tau+), and beta = lambda(tau+) . R df weighs tau': a distance guard adds
  G = -beta grad d / d_t at the event time, `xi0` adds -beta / rate to lambda_X_i (tau' =
  -X_i' / rate), `zeta0` likewise to lambda_Z_ij, and an `xi+` that an event at the same time
  induced passes beta on to that event (tau' is its tau').

dJ3's and dJ4's direct terms are weights at the nodes from the start. The events' positions,
velocities, flow jumps and guard rates are taken in the sweep, one evaluation per agent for
all event times. The contraction with ds/dTheta is one call per agent at the end
(:meth:`models.motion.Motion.dposition_weighted`), on the phases kept while the run evaluated
the motion. Where a forward running integral refines its panels by the tail of grad d . s'
(P columns), this one refines them by that of (grad d, d-dot) at the same tolerance, the
direction's turning and the path's: the two meshes could differ, and with them the gradients
by about the quadrature's tolerance (on the missions of the tests they agree to rounding).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from des import quadrature
from des.events import Event
from models.harvesting import QUAD_PANEL, HarvestingSystem, HarvestingView, Mode, Segment
from policies.ipa import DISTANCE_GUARDS, IdleStretch, PathGradient, _direction_at, _per_rate, distance_gradient


@dataclass
class _Flow:
    """One flow's increment over a mode, k int_a^t grad d . s'_agent, as the sweep needs it:
    the states it moves (a collection adds it to X'_i and takes it from Z'_i,agent; a delivery
    adds it to Z'_rows,agent and takes it from Y'_rows), its weights at the nodes, and the
    refined panels with grad d at their points."""

    agent: int
    k: float
    x_rows: np.ndarray  # X' rows the increment is added to
    z_rows: np.ndarray  # Z'[., agent] rows it moves, by z_sign
    z_sign: float
    y_rows: np.ndarray  # Y' rows it is taken from
    omega: np.ndarray  # (n,) weights on the increment at the nodes
    edges: np.ndarray
    times: np.ndarray | None  # (panels * order,) of refined panels; None: the mode's nodes
    unit: np.ndarray  # (panels * order, 2): grad d at those times


@dataclass
class _Mode:
    """What a mode contributes to lambda at its start, its flows, and the weights on ds/dTheta
    at its nodes known from the start (dJ3, dJ4), per agent, with the nodes' phases: the
    sweep adds the flows' weights there where their panels are the rule's own."""

    lam: tuple[np.ndarray, np.ndarray, np.ndarray]  # added to lambda_X, lambda_Z, lambda_Y
    flows: list[_Flow]
    nodes: np.ndarray
    end: float
    at_nodes: dict[int, np.ndarray]  # agent -> G (n, 2)
    phases: dict[int, object]


@dataclass
class _Jump:
    """An event as the sweep needs it: the modes around it, and its guard's kind ("distance",
    "inflow" for an endogenous xi+, "state" for xi0 and zeta0, "induced" for an xi+ that the
    event before it at the same time caused, "" when tau' = 0), with the agent whose ds/dTheta
    the guard meets, the disk's centre and, for "inflow", sigma_i'(t). The positions and
    velocities there are taken in the sweep, for all events at once."""

    event: Event
    old: Mode
    new: Mode
    guard: str
    agent: int | None = None
    center: np.ndarray | None = None
    slope: float = 0.0


class AdjointIPAEstimator(PathGradient):
    """:class:`policies.ipa.IPAEstimator`'s gradient by a backward sweep (module docstring):
    the same ``gradient()`` and ``by_agent()``, but no X', Z', Y' along the way."""

    def __init__(self, system: HarvestingSystem, exact: bool = True) -> None:
        super().__init__(system, exact)
        T, obj = system.T, system.objective
        nz = obj.norm
        # the coefficient of each integral of (4.39) in dJ/dTheta (IPAEstimator.gradient)
        self._c = obj.weights / (T * np.array([nz.M_X, nz.M_X, nz.M_I, nz.M_R]))
        self._c_final = obj.final_weight / (T * nz.M_X) if system.delivers else 0.0
        self._tape: list[_Mode | _Jump] = []
        self._idling: list[tuple[int, IdleStretch]] = []  # dJ3's idle stretches, with their modes' places on the tape
        self._last_time = -1.0
        self._swept: tuple[int, np.ndarray] | None = None

    # ---------------------------------------------------------------- recording
    def _segment(self, seg: Segment) -> None:
        """Record what the mode's stretch weighs the state derivatives at its start and
        ds/dTheta at its nodes with, and its flows (:meth:`_flow`)."""
        s, mode, obj = self.system, seg.mode, self.system.objective
        n = seg.nodes.size
        self.mode = mode
        if not (self.P and n):
            return
        M, N = s.M, s.N
        a, w = obj.alpha, seg.weights
        c1, c2, _, c4 = self._c
        Qw, Q, QB, grad_s = self._j4_parts(seg)
        agents = [j for j, sl in enumerate(self.slices) if sl is not None]
        at_nodes = {j: (c4 * w)[:, None] * grad_s[j] for j in agents}
        phases = {j: s.motions[j].phase(seg.nodes) for j in agents}
        lam_X = c1 * w.sum() * a + c4 * a * Qw
        lam_Y = c2 * w.sum() * a if s.delivers else np.zeros(M)
        lam_Z = c4 * np.outer(a, QB @ w) if QB is not None else np.zeros((M, N))
        flows = []
        for i in np.flatnonzero(mode.connected >= 0):
            c = int(mode.connected[i])
            if mode.empty[i] or self.slices[c] is None:
                continue
            omega = c1 * a[i] * w + c4 * a[i] * w * Q(i) - (c4 * a[i] * w * QB[c] if QB is not None else 0.0)
            rows = np.array([i])
            flows.append(self._flow(seg, c, s.w[i], s.mu[i, c] / s.r[i, c], (rows, rows, -1.0, rows[:0]), omega))
        if s.delivers:
            for j in np.flatnonzero(mode.at_base):
                rows = np.flatnonzero(mode.z_positive[:, j])
                if rows.size == 0 or self.slices[j] is None:
                    continue
                alpha = a[rows].sum()
                omega = (c4 * alpha * w * QB[j] if QB is not None else 0.0) - c2 * alpha * w
                flows.append(self._flow(seg, int(j), s.wB, s.beta[j] / s.rB[j], (rows[:0], rows, 1.0, rows), omega))
        # dJ3's meshes are made in the sweep, for all the run's idle stretches at once
        self._idling.extend((len(self._tape), st) for st in self._idle_stretches(seg))
        self._tape.append(_Mode((lam_X, lam_Z, lam_Y), flows, seg.nodes, seg.end, at_nodes, phases))

    def _flow(self, seg: Segment, j: int, target: np.ndarray, k: float,
              moves: tuple[np.ndarray, np.ndarray, float, np.ndarray], omega: np.ndarray) -> _Flow:
        """The panels on which grad d . s'_j towards ``target`` is resolved over the segment,
        judged by (grad d, d-dot) at the forward run's tolerance, and grad d at their points
        (``moves``: the states the increment moves, as :class:`_Flow` keeps them)."""
        motion = self.system.motions[j]

        def direction(u: np.ndarray, S: np.ndarray | None = None) -> np.ndarray:
            unit = distance_gradient((motion.position(u) if S is None else S) - target)
            return np.column_stack((unit, np.einsum("nk,nk->n", unit, motion.velocity(u))))

        values = direction(seg.nodes, seg.S[j])  # the nodes' phase is memoized: no new solve
        dist = np.einsum("nk,nk->n", seg.S[j] - target, values[:, :2])
        edges, vals, refined = quadrature.adaptive_panels(
            values, direction, seg.start, seg.end, QUAD_PANEL, **self._pass_grading(j, seg, target, dist))
        # on refined panels, new times: their phase is solved with the others' at the end
        times = quadrature.panel_points(edges).ravel() if refined else None
        return _Flow(j, k, *moves, omega, edges, times, vals.reshape(-1, 3)[:, :2])

    def on_event(self, event: Event, view: HarvestingView) -> None:
        s, t, i, j, kind = self.system, event.time, event.target, event.agent, event.kind
        new = view.mode
        jump = _Jump(event, self.mode, new, "")
        if not (event.exogenous or self.P == 0):
            if kind in DISTANCE_GUARDS:
                if self.slices[j] is not None:
                    jump.guard, jump.agent, jump.center = "distance", j, s.w[i] if kind.startswith("delta") else s.wB
            elif kind in ("xi0", "zeta0"):
                jump.guard = "state"
            elif kind == "xi+" and t == self._last_time:
                jump.guard = "induced"
            elif kind == "xi+":
                c = int(self.mode.connected[i])
                if c >= 0 and self.slices[c] is not None:
                    jump.guard, jump.agent, jump.center, jump.slope = "inflow", c, s.w[i], s.arrivals[i].slope(t)
            else:
                raise ValueError(f"unknown event kind {kind!r}")
        self._tape.append(jump)
        self.mode = new
        self._last_time = t

    # ---------------------------------------------------------------- the sweep
    def gradient(self) -> np.ndarray:
        if self._swept is None or self._swept[0] != len(self._tape):  # once per recorded run
            self._swept = (len(self._tape), self._sweep())
        return self._swept[1].copy()

    def _idling_weights_of_run(self) -> tuple[dict[int, dict[int, tuple[np.ndarray | slice, np.ndarray]]],
                                              list[list[tuple[np.ndarray, np.ndarray]]]]:
        """dJ3's weights on ds/dTheta (4.15)-(4.16) over the run, on the meshes of
        :meth:`policies.ipa.PathGradient._idling_meshes`, made for all the recorded idle
        stretches at once: per mode (its place on the tape) and agent, the nodes' rows and
        the weights there where the mesh's node is one of the mode's nodes, and per agent the
        new times and their weights. Each agent's velocities at the nodes, which the meshes'
        test needs, are one evaluation over all its stretches, from the nodes' kept phases."""
        s, c3 = self.system, self._c[2]
        velocities: list[np.ndarray | None] = [None] * len(self._idling)
        for j in {st.agent for _, st in self._idling}:
            mine = [k for k, (_, st) in enumerate(self._idling) if st.agent == j]
            motion = s.motions[j]
            times = [self._idling[k][1].mode_nodes for k in mine]
            phase = motion.join_phases([self._tape[self._idling[k][0]].phases[j] for k in mine])
            V = motion.velocity(np.concatenate(times), phase)
            for k, part in zip(mine, np.split(V, np.cumsum([t.size for t in times[:-1]]))):
                velocities[k] = part
        meshes = self._idling_meshes([st for _, st in self._idling], velocities)
        on_nodes: dict[int, dict[int, tuple[np.ndarray | slice, np.ndarray]]] = {}
        deeper: list[list[tuple[np.ndarray, np.ndarray]]] = [[] for _ in range(s.N)]
        for (place, st), (t, G, source, t3) in zip(self._idling, meshes):
            j, nodes = st.agent, st.mode_nodes
            if t is nodes:  # the mesh is the rule
                on_nodes.setdefault(place, {})[j] = (slice(None), c3 * G)
                continue
            fresh = source < 0 if t3 is nodes else np.ones(t.size, bool)
            if not fresh.all():
                on_nodes.setdefault(place, {})[j] = (source[~fresh], c3 * G[~fresh])
            if fresh.any():
                deeper[j].append((t[fresh], c3 * G[fresh]))
        return on_nodes, deeper

    def _sweep(self) -> np.ndarray:
        """The backward sweep over the tape, then the contraction with ds/dTheta per agent."""
        s, obj = self.system, self.system.objective
        lam_X, lam_Y = np.zeros(s.M), np.zeros(s.M)
        lam_Z = np.broadcast_to(self._c_final * obj.alpha[:, None], (s.M, s.N)).copy()
        on_nodes, deeper = self._idling_weights_of_run()
        blocks = [[(t, G, None) for t, G in fresh] for fresh in deeper]  # (times, G, phase or None)
        # every event's positions and velocities, one evaluation per agent; tau' weights G there
        jumps = [item for item in self._tape if isinstance(item, _Jump)]
        event_times = np.array([jump.event.time for jump in jumps])
        positions = np.stack([motion.position(event_times) for motion in s.motions], axis=1)  # (events, N, 2)
        guarded = {jump.agent for jump in jumps if jump.agent is not None}
        velocities = {j: s.motions[j].velocity(event_times) for j in guarded}
        at_events = {j: (np.zeros((event_times.size, 2)), s.motions[j].phase(event_times)) for j in guarded}
        e = len(jumps)
        carry = 0.0  # beta handed back by an induced xi+
        for place in range(len(self._tape) - 1, -1, -1):
            item = self._tape[place]
            if isinstance(item, _Mode):
                at_nodes = dict(item.at_nodes)  # the tape stays as recorded: gradient() may be asked again
                for j, (rows, G) in on_nodes.get(place, {}).items():  # dJ3's
                    at_nodes[j] = at_nodes[j].copy()
                    at_nodes[j][rows] += G
                for f in item.flows:  # lambda(end) . (the states the increment moves)
                    end = lam_X[f.x_rows].sum() + f.z_sign * lam_Z[f.z_rows, f.agent].sum() - lam_Y[f.y_rows].sum()
                    omega = np.append(f.omega, end)
                    W = quadrature.running_adjoint(f.edges, omega, np.append(item.nodes, item.end))
                    G = (f.k * W.ravel())[:, None] * f.unit
                    if f.times is None:
                        at_nodes[f.agent] = at_nodes[f.agent] + G
                    else:
                        blocks[f.agent].append((f.times, G, None))
                for j, G in at_nodes.items():
                    blocks[j].append((item.nodes, G, item.phases[j]))
                lam_X += item.lam[0]
                lam_Z += item.lam[1]
                lam_Y += item.lam[2]
                continue
            e -= 1
            event, S = item.event, positions[e]
            beta, carry = carry, 0.0
            if event.kind == "xi0":  # R^T: X_i' is set to 0 at xi0, not carried (Proposition 4.1)
                lam_X[event.target] = 0.0
            if event.kind == "zeta0":
                lam_Z[event.target, event.agent] = 0.0
            if not item.guard:
                continue
            fX, fZ, fY = self._flow_jumps(event.time, item.old, item.new, S)
            beta += lam_X @ fX + (lam_Z * fZ).sum() + lam_Y @ fY  # lambda(tau+) . R df = (R^T lambda(tau+)) . df
            if item.guard == "induced":
                carry = beta
            elif item.guard == "state":
                rate = self._queue_rate(event, item.old, S)  # tau' = -(X_i' or Z_ij') / rate
                if event.kind == "xi0":
                    lam_X[event.target] -= _per_rate(beta, rate)
                else:
                    lam_Z[event.target, event.agent] -= _per_rate(beta, rate)
            else:
                j = item.agent
                unit, d_t = _direction_at(S[j], velocities[j][e], item.center)
                if item.guard == "distance":  # tau' = -grad d . s' / d_t
                    at_events[j][0][e] += -beta * unit / d_t
                else:  # xi+: guard mu p - sigma, tau' = k grad d . s' / (-k d_t - sigma'), k = mu / r
                    k = s.mu[event.target, j] / s.r[event.target, j]
                    at_events[j][0][e] += beta * k * unit / (-k * d_t - item.slope)
        for j, (G, phase) in at_events.items():
            blocks[j].append((event_times, G, phase))
        grad = np.zeros(self.P)
        for j, (motion, sl) in enumerate(zip(s.motions, self.slices)):
            if sl is None:
                continue
            if not blocks[j]:  # no stretch of any mode was recorded (an empty run)
                grad[sl] = motion.penalty_gradient()
                continue
            kept = [b for b in blocks[j] if b[2] is not None]
            fresh = [b for b in blocks[j] if b[2] is None]
            times = np.concatenate([b[0] for b in kept + fresh])
            G = np.concatenate([b[1] for b in kept + fresh])
            phases = [b[2] for b in kept]
            if fresh:  # one solve for all the times whose phase was not kept
                phases.append(motion.phase(np.concatenate([b[0] for b in fresh])))
            phase = motion.join_phases(phases) if all(p is not None for p in phases) else None
            grad[sl] = motion.dposition_weighted(times, G, exact=self.exact, phase=phase) + motion.penalty_gradient()
        return grad

