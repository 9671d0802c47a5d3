"""Infinitesimal Perturbation Analysis of the data-harvesting objective (Section 4.3).

:class:`IPAEstimator` only listens. Along one sample path it keeps the state derivatives
X'_i, Z'_ij, Y'_i with respect to the trajectory parameters Theta (every agent flying an ellipse
(4.72), an ellipse sequence, a Fourier curve (4.77) or headings (the TPBVP's discretized control,
Section 4.2) contributes its Theta_j), and accumulates the gradient of J, so one run yields J and
dJ/dTheta together.

Between events no flow depends on the state itself, so by (3.15) the derivatives integrate the
parameter sensitivity of the flows: while agent c collects from target i,
d/dt X'_i = -mu d p_ic / dTheta = (mu / r) grad d_ic . s'_c, and Z'_ic the opposite; while
agent j delivers, Z'_ij and Y'_i move by (beta / r_B) grad d_Bj . s'_j. At an event every
state jumps by (3.16), x'(tau+) = x'(tau-) + [f(tau-) - f(tau+)] tau', with tau' from (3.19)
for the event's guard: distance guards d - r for `delta`/`base` events, X_i for `xi0` (4.40),
Z_ij for `zeta0` (4.55), mu p - sigma for an endogenous `xi+`, and 0 for exogenous events.
This reproduces Propositions 4.1-4.3 (e.g. X'_i(tau+) = 0 at `xi0`, and at `delta+` with a
hand-over X'_i jumps by mu_il p_il tau').

Since every state is continuous the boundary terms of (3.21) cancel and (4.39) holds:
dJ/dTheta = (1/T) int (q dJ1 - (1 - q) dJ2 + dJ3 + dJ4) dt + dJf, integrated on the same
Gauss-Legendre nodes as J itself (the model hands each integrated segment to the estimator).

s'_j(t) is exact: the phase rho_j solves rho-dot = v / |x_rho| whose right side depends on
Theta, so ds/dTheta includes x_rho drho/dTheta (:meth:`models.motion.CurveMotion.dposition`).
``exact=False`` is the thesis's form (A.31), rho held fixed.

:class:`policies.ipa_adjoint.AdjointIPAEstimator` computes the same gradient backwards, one
adjoint number per state instead of P columns; :func:`simulate_with_gradient` uses it unless
``sweep="forward"``. What both share (Theta's layout, the dJ3 mesh, J4's parts, the close-pass
grading, the flow jumps and guard rates) is :class:`PathGradient`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from des import quadrature
from des.events import Event
from models.arguments import harvesting_mission
from models.harvesting import QUAD_PANEL, HarvestingSystem, HarvestingView, Mode, Segment
from models.motion import Motion
from models.simulate import simulate
from policies.trajectories import theta_of

DISTANCE_GUARDS = ("delta0", "delta+", "base0", "base+")  # events whose guard is d - r
IDLING_LEVELS = 24  # at most this many graded levels for dJ3: 0.15^24 ~ 1e-20 of a panel
# dJ3's meshes (PathGradient._idling_meshes): a panel's estimated error in the integral of G or
# of the velocity, against that of |G| or |v| over the horizon (des.quadrature.adaptive_nodes).
# Looser than J3's INTEGRAL_TOL: near a range crossing at a mode's end G ~ Q grad d / (1 + Q d^+),
# which the graded ends integrate to about 1e-9 of that only, and chasing it (at 1e-9 the
# bisection ran in most idle modes) moved the gradient by 1e-10 to 1e-8; a sharp turn errs by 2e-3
IDLING_TOL = 1e-7
CLOSE_PASS = 2.0  # in panels of flight: closer passes integrate grad d between the nodes too


@dataclass
class IdleStretch:
    """One agent out of every range for a whole mode, as dJ3's mesh needs it
    (:meth:`PathGradient._idling_meshes`): the mode's ends and nodes, the agent, the grading levels of dJ3's
    rule on it (:meth:`PathGradient._idling_levels`), that rule's nodes and weights, and the
    weights G (n, 2) of dI_j/dTheta (4.15)-(4.16) on ds_j/dTheta at its nodes, for a rule
    weight of 1 (:meth:`PathGradient._idling_weights`)."""

    start: float
    end: float
    mode_nodes: np.ndarray  # the objective's rule on the mode
    agent: int
    levels: tuple[int, int]
    nodes: np.ndarray
    weights: np.ndarray
    G: np.ndarray


class PathGradient(ABC):
    """What the IPA estimators share: Theta's layout over the agents (each agent flying an
    ellipse, an ellipse sequence, a Fourier curve or headings contributes its Theta_j), and the pieces of
    dJ/dTheta that are the same whichever way the derivatives are carried: the modes' idling
    meshes (dJ3), J4's parts, the close-pass grading of the flows' integrals, the flow jumps and
    guard rates at events. Subclasses listen (``on_event``, the segments) and give ``gradient()``.
    """

    def __init__(self, system: HarvestingSystem, exact: bool = True) -> None:
        self.system = system
        self.exact = exact
        self.slices: list[slice | None] = []
        size = 0
        for motion in system.motions:
            if motion.parameters:
                n = len(motion.parameters)
                self.slices.append(slice(size, size + n))
                size += n
            else:
                self.slices.append(None)  # waypoints carry no parameters
        self.P = size
        self.mode: Mode = system.mode()
        if system.delivers:
            self._speeds = np.array([motion.speed for motion in system.motions])
        system.view.on_segment(self._segment)

    @abstractmethod
    def _segment(self, seg: Segment) -> None:
        """Take in one integrated stretch of a mode."""

    @abstractmethod
    def on_event(self, event: Event, view: HarvestingView) -> None: ...

    @abstractmethod
    def gradient(self) -> np.ndarray:
        """dJ/dTheta over the whole run (call after the run): (4.39) plus dJf of (4.21) and the
        penalty of (4.76), the terms weighted as in the score (:func:`models.objective.weights`:
        P4.2, P3.1 or P3.2)."""

    # ---------------------------------------------------------------- geometry
    def _idle(self, seg: Segment) -> list[int]:
        """The agents with parameters that are out of every range for the whole mode (dI_j is 0
        while in some range; the mode fixes who is in range, so the middle node tells: there
        the idling product's sum log d^+ is finite)."""
        if seg.disks is None:
            return []
        out_of_ranges = np.isfinite(seg.disks[1][:, seg.nodes.size // 2])
        return [j for j in np.flatnonzero(out_of_ranges).tolist() if self.slices[j] is not None]

    def _idling_levels(self, seg: Segment, idle: list[int]) -> tuple[int, int]:
        """Grading levels towards each end of the mode for dJ3. With d_k^+ the smallest of
        agent j's d^+ (4.15) at an end and Q the product of the others, dI_j there behaves like
        Q grad d_k . s' / (1 + Q d_k^+): a feature of width max(d_k^+, 1 / Q) / v in time (1 / Q
        where the mode starts or ends on a range's boundary), which the panels must reach. The
        end nodes stand for the ends: d^+ changes by at most v times their offset."""
        radii = self.system.objective.disk_radii[:, idle]
        dplus = seg.disks[0][:, idle][:, :, [0, -1]] - radii[:, :, None]  # (M + 1, J, 2): at the end nodes
        d_k = dplus.min(axis=0)  # (J, 2)
        log_q = np.log(np.maximum(dplus, 1e-300)).sum(axis=0) - np.log(np.maximum(d_k, 1e-300))
        v = self._speeds[idle][:, None]
        offsets = np.array([seg.nodes[0] - seg.start, seg.end - seg.nodes[-1]])
        widths = np.maximum(d_k / v - offsets, np.exp(-np.minimum(log_q, 700.0)) / v)
        # the narrowest feature over the idle agents sets each end's levels (fewer for wider)
        return tuple(max(quadrature.GRADING_LEVELS,
                         min(quadrature.levels_to_reach(float(w), seg.start, seg.end, QUAD_PANEL) + 1, IDLING_LEVELS))
                     for w in widths.min(axis=0))

    def _idle_stretches(self, seg: Segment) -> list[IdleStretch]:
        """The mode's idle agents (:meth:`_idle`) with dJ3's rule on it, graded as deep as
        :meth:`_idling_levels` says, and the weights of dI_j/dTheta (4.15)-(4.16) on ds_j/dTheta
        at its nodes (:meth:`_idling_weights`). On a rule graded deeper than the objective's,
        positions at its new nodes (on the deepest end panel) are interpolated from the
        nodes' (:func:`_on_finer_mesh`)."""
        idle = self._idle(seg)
        if not idle:
            return []
        levels = self._idling_levels(seg, idle)
        if levels == (quadrature.GRADING_LEVELS,) * 2:
            t3, w3 = seg.nodes, seg.weights
            S, (d, log_p) = seg.S[idle], (seg.disks[0][:, idle], seg.disks[1][idle])
        else:
            t3, w3 = quadrature.nodes(seg.start, seg.end, QUAD_PANEL, levels=levels)
            positions = seg.S[idle].transpose(1, 0, 2).reshape(seg.nodes.size, -1)
            at = _on_finer_mesh(seg.start, seg.end, seg.nodes, positions, t3)
            S = at.reshape(t3.size, -1, 2).transpose(1, 0, 2)
            d, log_p = self.system.objective.disk_distances(S, idle)
        return [IdleStretch(seg.start, seg.end, seg.nodes, j, levels, t3, w3,
                            self._idling_weights(j, S[k], 1.0, d[:, k], log_p[k]))
                for k, j in enumerate(idle)]

    def _idling_meshes(self, stretches: list[IdleStretch], velocities: list[np.ndarray]
                       ) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
        """For each idle stretch (:meth:`_idle_stretches`), with its agent's ``velocities``
        (n, 2) at its mode's nodes: the nodes t (m,) on which its dI_j/dTheta (4.15)-(4.16) is
        integrated over the mode, the weights G (m, 2) that dJ3's sum puts on ds_j/dTheta there
        (the rule's weight times :meth:`_idling_weights`), each node's index among the nodes of
        the stretch's rule, or -1 for a new time, and those nodes.

        dI_j = G . s' has features narrower than a panel inside a mode too: where the path
        grazes a range circle G spikes (its d^+ / (1 + Q d^+) has a singularity off the real
        axis, as I_j itself does: :meth:`models.objective.Objective.idling_refinement`), and
        where a curve turns sharply ds/dTheta does (the phase rate v / |x_rho| peaks). So the
        mesh is the rule's, cut at the path's kinks and bisected where the Legendre tail of G
        or of the velocity (whose turning has the singularities of rho(t), hence of ds/dTheta)
        is large (:func:`des.quadrature.adaptive_nodes`). Both are functions of positions and
        times only, so both sweeps refine alike. The rules' panels are tested for all the
        stretches at once (:func:`des.quadrature.unresolved_stretches`: the forward sweep
        passes one mode's, the adjoint the run's); mostly they resolve both, and the mesh is
        the rule. On a rule graded deeper than the objective's the velocities at its new nodes
        are interpolated from the nodes' (:func:`_on_finer_mesh`); only the refinement's new
        times are evaluated."""
        if not stretches:
            return []
        obj, motions = self.system.objective, self.system.motions
        values = [np.concatenate((st.G, V if st.nodes is st.mode_nodes
                                  else _on_finer_mesh(st.start, st.end, st.mode_nodes, V, st.nodes)), axis=1)
                  for st, V in zip(stretches, velocities)]  # per stretch: G and the velocity
        coarse = quadrature.unresolved_stretches(values, [(st.start, st.end, st.levels) for st in stretches],
                                                 QUAD_PANEL, span=self.system.T, tol=IDLING_TOL).any(axis=1)
        meshes = []
        for st, vals, bad in zip(stretches, values, coarse.tolist()):
            j, motion = st.agent, motions[st.agent]
            cuts = motion.breakpoints(st.start, st.end)
            if not (bad or cuts.size):
                meshes.append((st.nodes, st.weights[:, None] * st.G, np.arange(st.nodes.size), st.nodes))
                continue

            def integrand(u: np.ndarray, j: int = j, motion: Motion = motion) -> np.ndarray:
                S = motion.position(u)
                d, log_p = obj.disk_distances(S[None], [j])
                return np.column_stack((self._idling_weights(j, S, 1.0, d[:, 0], log_p[0]), motion.velocity(u)))

            t, w, refined, source = quadrature.adaptive_nodes(vals, integrand, st.start, st.end, QUAD_PANEL,
                                                              cuts=cuts, levels=st.levels, span=self.system.T,
                                                              tol=IDLING_TOL)
            meshes.append((t, w[:, None] * refined[:, :2], source, st.nodes))
        return meshes

    def _pass_grading(self, j: int, seg: Segment, w: np.ndarray, dist: np.ndarray) -> dict:
        """How the running integral of grad d . s'_j towards w over the segment is refined
        (:func:`des.quadrature.adaptive_panels`): cut at the path's kinks and, where agent j
        passes w within CLOSE_PASS panels' flight (``dist`` at the nodes), graded towards the
        closest approach, since grad d turns on the time scale delta / v there (delta the
        closest distance)."""
        motion, n = self.system.motions[j], seg.nodes.size
        grading = {"cuts": motion.breakpoints(seg.start, seg.end)}
        if dist.min() <= CLOSE_PASS * motion.speed * QUAD_PANEL:
            k = int(np.argmin(dist))
            t_close = motion.closest_time(w, seg.start if k == 0 else seg.nodes[k - 1],
                                          seg.end if k == n - 1 else seg.nodes[k + 1])
            delta = float(np.linalg.norm(motion.position(np.array([t_close]))[0] - w))
            grading.update(point=t_close, width=delta / motion.speed, reach=CLOSE_PASS * QUAD_PANEL)
        return grading

    # ---------------------------------------------------------------- integrands
    def _j4_parts(self, seg: Segment) -> tuple[np.ndarray, Callable[[int], np.ndarray], np.ndarray | None, np.ndarray]:
        """J4 (4.20) = sum_i alpha_i X_i sum_j Q_ij + sum_j (sum_i alpha_i Z_ij) Q_Bj at the
        segment's nodes, with Q_ij = |s_j|^2 m0_i - 2 s_j . m1_i + m2_i (the stacked hull moments
        of the objective), taken apart for its derivative: the rule's sums of sum_j Q_ij (M,),
        sum_j Q_ij at the nodes (n,) for a target i (the function), Q_Bj (N, n; None without a
        base) and d/ds_j of the integrand (N, n, 2), where grad_s sum_i alpha_i X_i Q_ij =
        2 s_j (sum_i alpha_i X_i m0_i) - 2 sum_i alpha_i X_i m1_i."""
        s, obj, w = self.system, self.system.objective, seg.weights
        n, Sj = seg.nodes.size, seg.S  # (N, n, 2)
        s2, s1 = np.einsum("jnk,jnk->n", Sj, Sj), Sj.sum(axis=0)  # sum_j |s_j|^2, sum_j s_j
        Qw = obj._m0 * (s2 @ w) - 2.0 * obj._m1 @ (w @ s1) + s.N * w.sum() * obj._m2

        def Q(i: int) -> np.ndarray:
            return obj._m0[i] * s2 - 2.0 * s1 @ obj._m1[i] + s.N * obj._m2[i]

        aX = obj.alpha[:, None] * seg.X[:, :n]
        c0, c1 = obj._m0 @ aX, aX.T @ obj._m1  # (n,), (n, 2)
        grad_s = 2.0 * (Sj * c0[:, None] - c1)  # (N, n, 2): d/ds_j of the targets' part
        QB = None
        if obj.base_moments is not None:
            QB = obj.base_moments.quadratic(Sj)  # (N, n)
            grad_s += np.einsum("i,ijn->jn", obj.alpha, seg.Z[:, :, :n])[:, :, None] * obj.base_moments.gradient(Sj)
        return Qw, Q, QB, grad_s

    def _idling_weights(self, j: int, S: np.ndarray, weights: np.ndarray, d: np.ndarray, log_p: np.ndarray
                        ) -> np.ndarray:
        """G (n, 2) with G[n] . ds_j/dTheta summed over the nodes the quadrature sum of
        dI_j/dTheta with the rule's ``weights`` at the nodes where agent j is at S, its distances
        d (M + 1, n) to the disks and log P_j (n,) (:meth:`models.objective.Objective.disk_distances`),
        for I_j = log(1 + P_j), P_j = d_Bj^+ prod_i d_ij^+ (4.15): dI_j/dTheta = P/(1+P)
        sum_k grad d_k . s' / d_k^+ while every d^+ > 0 (log P finite), else 0 (the max is flat)."""
        obj = self.system.objective
        dplus = d - obj.disk_radii[:, j, None]
        idle = np.isfinite(log_p)  # (n,)
        weight = np.where(idle, weights / (1.0 + np.exp(-log_p)), 0.0)  # P / (1 + P) times the rule's weight
        # sum_k grad d_k / d_k^+ = sum_k c_k (s - w_k) with c_k = 1 / (d_k d_k^+): (n, 2)
        c = 1.0 / (np.where(d > 0.0, d, 1.0) * np.where(dplus > 0.0, dplus, 1.0))
        pull = S * c.sum(axis=0)[:, None] - c.T @ obj.disk_centers
        return weight[:, None] * pull

    # ---------------------------------------------------------------- at events
    def _flow_jumps(self, t: float, old: Mode, new: Mode, positions: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """f(tau-) - f(tau+) of (3.16) for X, Z, Y: nonzero only where the mode changed
        (``positions``: the agents' at t, if known)."""
        targets, agents = old.changes(new)
        fX0, fZ0, fY0 = self.system.flows(t, old, targets, agents, positions)
        fX1, fZ1, fY1 = self.system.flows(t, new, targets, agents, positions)
        return fX0 - fX1, fZ0 - fZ1, fY0 - fY1

    def _queue_rate(self, event: Event, mode: Mode, positions: np.ndarray | None = None) -> float:
        """The time derivative of an emptying queue's guard under ``mode`` (the one before the
        event): X_i' = sigma_i - what leaves it at `xi0` (4.40), Z_ij' = what target i and agent
        j move at `zeta0` (4.55)."""
        s, t, i, j = self.system, event.time, event.target, event.agent
        if event.kind == "xi0":
            return s.sigma(i, t) + s.flows(t, mode, np.array([i]), np.empty(0, int), positions)[0][i]
        return s.flows(t, mode, np.array([i]), np.array([j]), positions)[1][i, j]

    # ---------------------------------------------------------------- result
    def by_agent(self) -> list[dict | None]:
        """The gradient shaped like each agent's ``motion`` table in the mission file."""
        g = self.gradient()
        out: list[dict | None] = []
        for j, sl in enumerate(self.slices):
            if sl is None:
                out.append(None)
                continue
            gj = g[sl].tolist()
            names = self.system.motions[j].parameters
            if names[0] == "A":  # ellipse (4.72)
                out.append({"center": gj[0:2], "axes": gj[2:4], "orientation": gj[4]})
            elif names[0].startswith("ellipses["):  # a sequence of ellipses, 5 entries each
                out.append({"ellipses": [{"center": gj[k:k + 2], "axes": gj[k + 2:k + 4], "orientation": gj[k + 4]}
                                         for k in range(0, len(gj), 5)]})
            elif names[0].startswith("heading["):  # headings, one per step
                out.append({"headings": gj})
            else:  # Fourier (4.77): a, b, phase_x, phase_y
                na = sum(1 for name in names if name.startswith("a["))
                nb = sum(1 for name in names if name.startswith("b["))
                out.append({
                    "a": gj[:na], "b": gj[na : na + nb],
                    "phase_x": gj[na + nb : 2 * na + nb], "phase_y": gj[2 * na + nb :],
                })
        return out


class IPAEstimator(PathGradient):
    """Listener accumulating dJ/dTheta along one sample path of a harvesting system: X', Z',
    Y' carried forward (P columns each) as the module docstring says."""

    def __init__(self, system: HarvestingSystem, exact: bool = True) -> None:
        super().__init__(system, exact)
        M, N, size = system.M, system.N, self.P
        self.dX = np.zeros((M, size))
        self.dZ = np.zeros((M, N, size))
        self.dY = np.zeros((M, size))
        self.integrals = np.zeros((4, size))  # int dJ1..dJ4 dt
        self._last: tuple[float, np.ndarray] = (-1.0, np.zeros(size))  # (time, tau') of the last event

    # ---------------------------------------------------------------- geometry
    def ds(self, j: int, ts: np.ndarray) -> np.ndarray:
        """ds_j/dTheta at times ts in the global parameter layout, shape (n, 2, P)."""
        out = np.zeros((np.size(ts), 2, self.P))
        sl = self.slices[j]
        if sl is not None:
            out[:, :, sl] = self.system.motions[j].dposition(ts, exact=self.exact)
        return out

    @staticmethod
    def _distance_gradient(S: np.ndarray, D: np.ndarray, w: np.ndarray, dist: np.ndarray | None = None
                           ) -> np.ndarray:
        """d |s_j(t) - w| / dTheta from positions S (n, 2) and ds/dTheta D (n, 2, P): (n, P)
        (``dist``: |S - w| if known)."""
        return np.einsum("nk,nkp->np", distance_gradient(S - w, dist), D)

    def _paths(self, seg: Segment, meshes: dict) -> tuple[list, list, list]:
        """Per agent: positions (the segment's) and ds/dTheta (None for waypoints) at the
        segment's nodes, and for the idle agents ds/dTheta on their dJ3 meshes
        (:meth:`_idling_meshes`; None for the others): kept from the nodes where the mesh's node
        is one of the rule's, evaluated at its new times. If the rule is graded deeper than the
        objective's (rarely), its new nodes are on the deepest end panel (0.15^8 of a panel
        wide), where s' is interpolated from that panel's nodes, which is exact to rounding
        there (no new evaluation: a call with no times still costs one)."""
        s, nodes = self.system, seg.nodes
        S = list(seg.S)
        D = [None if self.slices[j] is None else self.ds(j, nodes) for j in range(s.N)]
        D3 = [None] * s.N
        for j, (t, _, source, t3) in meshes.items():
            on_rule = D[j] if t3 is nodes else _on_finer_mesh(
                seg.start, seg.end, nodes, D[j].reshape(nodes.size, -1), t3).reshape(t3.size, 2, self.P)
            if t is t3:  # the mesh is the rule
                D3[j] = on_rule
                continue
            kept = source >= 0
            if kept.all():
                D3[j] = on_rule[source]
                continue
            D3[j] = np.empty((t.size, 2, self.P))
            D3[j][kept] = on_rule[source[kept]]
            D3[j][~kept] = self.ds(j, t[~kept])
        return S, D, D3

    # ---------------------------------------------------------------- between events
    def _segment(self, seg: Segment) -> None:
        """Integrate X', Z', Y' and dJ1, dJ2, dJ3, dJ4 over one mode. Only the states some
        flow depends on change, so X', Z', Y' at the nodes are kept as the values at the
        mode's start plus increments (``dX``: target -> increment; ``dZ``, ``dY``: lists of
        (rows, agent, increment) and (rows, increment)), each of shape (n + 1, P): the nodes,
        then the end."""
        s, mode = self.system, seg.mode
        n = seg.nodes.size
        dX: dict[int, np.ndarray] = {}
        dZ: list[tuple[np.ndarray, int, np.ndarray]] = []
        dY: list[tuple[np.ndarray, np.ndarray]] = []
        if self.P and n:
            # dJ3: dI_j ~ grad d / d^+ rises like 1 / (t - tau) until d^+ ~ 1 / prod(other d^+)
            # near the mode's ends, often closer than the objective's grading reaches: it depends
            # on positions only, so it is integrated on a mesh graded as deep as needed
            stretches = self._idle_stretches(seg)
            meshes = dict(zip([st.agent for st in stretches], self._idling_meshes(
                stretches, [s.motions[st.agent].velocity(seg.nodes) for st in stretches])))
            S, D, D3 = self._paths(seg, meshes)

            def moved(j: int, w: np.ndarray) -> np.ndarray:
                """int grad d . s'_j from the segment's start to each node and to its end, from
                the values at the nodes where one polynomial per panel resolves them (the panels
                are bisected where not: a sharp turn of the curve, a kink; and graded towards a
                close pass, :meth:`_pass_grading`)."""
                motion = s.motions[j]
                dist = np.hypot(S[j][:, 0] - w[0], S[j][:, 1] - w[1])
                values = self._distance_gradient(S[j], D[j], w, dist)
                return quadrature.running_adaptive(
                    values, lambda u: self._distance_gradient(motion.position(u), self.ds(j, u), w),
                    seg.start, seg.end, QUAD_PANEL, **self._pass_grading(j, seg, w, dist))

            for i in np.flatnonzero(mode.connected >= 0):
                c = mode.connected[i]
                if mode.empty[i] or self.slices[c] is None:
                    continue
                collected = (s.mu[i, c] / s.r[i, c]) * moved(c, s.w[i])
                dX[int(i)] = collected
                dZ.append((np.array([i]), int(c), -collected))
            if s.delivers:
                for j in np.flatnonzero(mode.at_base):
                    rows = np.flatnonzero(mode.z_positive[:, j])
                    if rows.size == 0 or self.slices[j] is None:
                        continue
                    delivered = (s.beta[j] / s.rB[j]) * moved(j, s.wB)
                    dZ.append((rows, int(j), delivered))
                    dY.append((rows, -delivered))
            self.integrals += self._integrals(seg, D, dX, dZ, dY)
            for j, (_, G, _, _) in meshes.items():
                self.integrals[2] += _contract(G, D3[j]) / s.objective.norm.M_I
        self.dX, self.dZ, self.dY = self.dX.copy(), self.dZ.copy(), self.dY.copy()
        for i, inc in dX.items():
            self.dX[i] += inc[-1]
        for rows, j, inc in dZ:
            self.dZ[rows, j] += inc[-1]
        for rows, inc in dY:
            self.dY[rows] += inc[-1]
        self.mode = mode

    def _integrals(self, seg: Segment, D, dX, dZ, dY) -> np.ndarray:
        """int dJ1, dJ2, 0, dJ4 dt over the segment (shape (4, P); dJ3 is integrated apart),
        from the agents' positions at the nodes, their ds/dTheta D there (see :meth:`_paths`) and
        the increments of :meth:`_segment`, on the segment's rule (J4's parts: :meth:`_j4_parts`)."""
        s, obj = self.system, self.system.objective
        nz, a, w = obj.norm, obj.alpha, seg.weights
        n, T = w.size, w.sum()
        out = np.zeros((4, self.P))
        out[0] = (a @ self.dX) * T + sum(a[i] * (w @ inc[:n]) for i, inc in dX.items())
        if s.delivers:
            out[1] = (a @ self.dY) * T + sum(a[rows].sum() * (w @ inc[:n]) for rows, inc in dY)
        Qw, Q, QB, grad_s = self._j4_parts(seg)
        g4 = (a[:, None] * self.dX).T @ Qw + sum(a[i] * ((w * Q(i)) @ inc[:n]) for i, inc in dX.items())
        if QB is not None:
            g4 += np.einsum("i,ijp->jp", a, self.dZ).T @ (QB @ w)
            g4 += sum(a[rows].sum() * ((w * QB[j]) @ inc[:n]) for rows, j, inc in dZ)
        for j in range(s.N):
            if D[j] is not None:
                g4 += _contract(w[:, None] * grad_s[j], D[j])
        out[3] = g4
        return out / np.array([nz.M_X, nz.M_X, 1.0, nz.M_R])[:, None]

    # ---------------------------------------------------------------- at events
    def on_event(self, event: Event, view: HarvestingView) -> None:
        t = event.time
        new = view.mode
        tau = self._tau_prime(event)
        if tau.any():  # (3.16): the jumps vanish with tau' (exogenous events, waypoint agents)
            fX, fZ, fY = self._flow_jumps(t, self.mode, new)
            for d, f in ((self.dX, fX[:, None]), (self.dZ, fZ[:, :, None]), (self.dY, fY[:, None])):
                with np.errstate(invalid="ignore"):  # an infinite tau' (_per_rate) moves no flow that does not jump
                    d += np.where(f == 0.0, 0.0, f * tau)
        if event.kind == "xi0":  # Proposition 4.1: X'_i(tau+) = 0 exactly
            self.dX[event.target] = 0.0
        if event.kind == "zeta0":
            self.dZ[event.target, event.agent] = 0.0
        self.mode = new
        self._last = (t, tau)

    def _tau_prime(self, event: Event) -> np.ndarray:
        """d tau_k / dTheta by (3.19) for the event's guard."""
        s, t, i, j = self.system, event.time, event.target, event.agent
        if event.exogenous or self.P == 0:
            return np.zeros(self.P)
        if event.kind in DISTANCE_GUARDS:
            d_theta, d_t = self._distance_rates(j, s.w[i] if event.kind.startswith("delta") else s.wB, t)
            return -d_theta / d_t
        if event.kind == "xi0":  # guard X_i (4.40)
            return -_per_rate(self.dX[i], self._queue_rate(event, self.mode))
        if event.kind == "zeta0":  # guard Z_ij (4.55)
            return -_per_rate(self.dZ[i, j], self._queue_rate(event, self.mode))
        if event.kind == "xi+":
            if t == self._last[0]:  # induced by the event just before it (a hand-over)
                return self._last[1]
            c = self.mode.connected[i]
            if c < 0 or self.slices[c] is None:
                return np.zeros(self.P)
            # guard mu p - sigma: d/dTheta = -(mu/r) grad d . s', d/dt = -(mu/r) grad d . v - sigma'
            k = s.mu[i, c] / s.r[i, c]
            d_theta, d_t = self._distance_rates(c, s.w[i], t)
            dg, rate = -k * d_theta, -k * d_t - s.arrivals[i].slope(t)
            return -dg / rate
        raise ValueError(f"unknown event kind {event.kind!r}")

    def _distance_rates(self, j: int, w: np.ndarray, t: float) -> tuple[np.ndarray, float]:
        """d|s_j - w|/dTheta (P,) and d|s_j - w|/dt at time t: what the guards of (3.19) need."""
        motion, at = self.system.motions[j], np.array([t])  # one array: the phase is solved once
        unit, d_t = _direction_at(motion.position(at)[0], motion.velocity(at)[0], w)
        return unit @ self.ds(j, at)[0], d_t

    # ---------------------------------------------------------------- result
    def gradient(self) -> np.ndarray:
        """dJ/dTheta over the whole run (call after the run): (4.39) plus dJf of (4.21), the
        terms weighted as in the score (:func:`models.objective.weights`: P4.2, P3.1 or P3.2)."""
        s, obj = self.system, self.system.objective
        T = s.T
        grad = obj.weights @ (self.integrals / T)
        if s.delivers:
            grad = grad + obj.final_weight * np.einsum("i,ijp->p", obj.alpha, self.dZ) / (T * obj.norm.M_X)
        for motion, sl in zip(s.motions, self.slices):
            if sl is not None:
                grad[sl] += motion.penalty_gradient()  # the penalty of (4.76), 0 but for ellipses
        return grad


def _per_rate(d_guard: np.ndarray, rate: float) -> np.ndarray:
    """d_guard / rate, the queue guard's tau' = -X_i' / rate (4.40) or -Z_ij' / rate (4.55) up
    to its sign, but 0 where d_guard is 0: a queue of ~1e-300 (a collect rate near 0) empties
    at the instant the agent enters the range, where the rate is 0 too, and 0/0 would make
    the whole gradient NaN. A nonzero d_guard over a zero rate stays infinite (a true kink)."""
    d_guard = np.asarray(d_guard, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(d_guard == 0.0, 0.0, d_guard / rate)


def distance_gradient(rel: np.ndarray, dist: np.ndarray | None = None) -> np.ndarray:
    """grad |x| at the rows x of ``rel`` (n, 2): x / |x| (``dist``: |x| if known), and 0 where
    x = 0, the symmetric subgradient at the cone's apex. An agent passing exactly over a
    centre has no gradient of d there, at one instant of no weight in the integrals; a
    quadrature node that falls on it (a pass centred in a one-panel mode) was NaN."""
    dist = np.hypot(rel[:, 0], rel[:, 1]) if dist is None else dist
    positive = dist > 0.0
    return np.divide(rel, np.where(positive, dist, 1.0)[:, None]) * positive[:, None]


def _direction_at(s: np.ndarray, v: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, float]:
    """The unit vector from w to an agent at s moving with velocity v, and d|s - w|/dt."""
    rel = s - w
    unit = rel / np.linalg.norm(rel)
    return unit, float(unit @ v)


def _on_finer_mesh(start: float, end: float, nodes: np.ndarray, values: np.ndarray, t3: np.ndarray) -> np.ndarray:
    """Values (n, k) at the nodes of a mode's rule on [start, end], at the times t3 of a mesh
    graded deeper (:meth:`IPAEstimator._paths`): kept where t3 is a node, else interpolated on
    its panel."""
    idx = np.minimum(np.searchsorted(nodes, t3), nodes.size - 1)
    shared = nodes[idx] == t3
    at = np.empty((t3.size, values.shape[1]))
    at[shared] = values[idx[shared]]
    at[~shared] = quadrature.interpolate(values, start, end, QUAD_PANEL, t3[~shared])
    return at


def _contract(G: np.ndarray, D: np.ndarray) -> np.ndarray:
    """sum_n G[n] . D[n] for G (n, 2) and D (n, 2, P): one matrix-vector product."""
    return G.ravel() @ D.reshape(-1, D.shape[-1])


SWEEPS = ("adjoint", "forward")
"""How the estimator carries the derivatives: backwards (:mod:`policies.ipa_adjoint`, the
default: the same gradient at a cost independent of P) or forwards (:class:`IPAEstimator`)."""


MAX_FORWARD_PARAMETERS = 2000
"""Parameters the forward sweep takes at most: it carries one column per parameter for every
state, so its memory and time grow with them (Case I on 1000 headings: 0.76 GB and 18 s; on 2000:
1.4 GB and 42 s; on 10,000: 15 GB and 218 s), where the adjoint sweep's do not (0.1 s)."""


def check_forward_sweep(parameters: int) -> None:
    """Refuse a forward sweep over more than :data:`MAX_FORWARD_PARAMETERS` parameters."""
    if parameters > MAX_FORWARD_PARAMETERS:
        raise ValueError(f"sweep: the forward sweep carries one column per parameter, {parameters} here, at "
                         f"most {MAX_FORWARD_PARAMETERS} (its memory grows with them); use the adjoint sweep")


def simulate_with_gradient(mission, *, seed: int | None = None, exact: bool = True, plot_samples: int = 0,
                           sweep: str = "adjoint"):
    """Run ``mission`` on the event engine with an IPA estimator attached (``sweep``: one of
    :data:`SWEEPS`); returns the :class:`models.simulate.RunResult` and the estimator
    (``.gradient()``, ``.by_agent()``)."""
    from policies.ipa_adjoint import AdjointIPAEstimator  # it builds on this module

    if sweep not in SWEEPS:
        raise ValueError(f"sweep: must be one of {', '.join(SWEEPS)}, got {sweep!r}")
    if sweep == "forward":
        check_forward_sweep(theta_of(harvesting_mission(mission, "simulate_with_gradient")).size)
    estimator = AdjointIPAEstimator if sweep == "adjoint" else IPAEstimator
    result = simulate(mission, seed=seed, plot_samples=plot_samples, attach=[lambda system: estimator(system, exact)])
    return result, result.attached[0]
