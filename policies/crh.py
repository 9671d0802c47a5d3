"""The new cooperative receding-horizon (CRH) controller of thesis Section 2.4.

At each decision time t_k the controller solves P_k (2.7) over the finite joint heading set V_k
(2.33)-(2.34): every working agent heads to the crossing point C_{l,j} (2.22) of one of its active
targets (2.19), found by Lemma 2.1 (or, with ``active = "exact"``, by (2.19) itself); joint
controls that send two agents to the same active target are skipped (Section 2.9). A control is
scored by its immediate reward J_I (2.15) plus the reward-to-go: the aggregate J_A (2.29) of each
agent's greedy travel-cost tour (2.26)-(2.28) over its relative-proximity partition (2.25), after
``lookahead`` levels of the look-ahead tree (Algorithms 1 and 2; ``lookahead = 1`` is the one-step
controller (2.35)).
With ``refine = "2opt"`` each greedy tour is improved by 2-opt on its travel cost before it is
scored (the better reward-to-go estimate the thesis suggests in 5.1.1; ``"2opt-oropt"`` adds
Or-opt moves). Beyond the thesis,
``tree = "visits"`` makes each look-ahead level run to the next collection, ``headings = "all"``
branches over every open target, and a bound prunes subtrees that cannot change the decision.

The chosen headings are held for the action horizon h_k (2.24): until the first
multiple-immediate-target event, or H_k, or an earlier event (a collection, a new or newly
sensed target, a failure), which all trigger a new decision (a newly sensed target only when no
decision is due yet, with ``sensed = "wait"``); a decision that finds the agents
back where an earlier one with the same open targets stood them holds its headings for H_k
instead (a loop of events, ``cycles_broken``). With ``replan = "time"`` the
controller instead re-solves every ``period`` time units and at no other event (the
time-driven variant). Reconstruction choices are listed in ``docs/mrcp.md``.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass

import numpy as np

from des.events import Event
from des.kernel import Simulation
from models.arguments import check_integer
from models.mrcp import MrcpSystem, MrcpView, longest_period
from models.mrcp_spec import discount
from policies.crh_terms import (
    active_targets,
    arc_targets,
    distances,
    multiple_immediate_target_time,
    partition,
    planning_horizon,
    sparsity,
    two_opt_or_opt_path,
    two_opt_path,
)

REPLAN_MODES = ("event", "time")
REFINERS = {"none": lambda C, order: order, "2opt": two_opt_path,
            "2opt-oropt": two_opt_or_opt_path}
TREES = ("hops", "visits")
HEADING_SETS = ("active", "all")
SENSED_MODES = ("replan", "wait")
ACTION_HORIZONS = ("mit", "planning")
ACTIVE_SETS = {"lemma": active_targets, "exact": arc_targets}
MAX_JOINT_CONTROLS = 100_000
"""V_k (2.34) at most, per tree node: it is the product of the agents' heading sets, so with
``headings = "all"`` (every open target) 8 agents and 11 targets already make 2e8 tuples."""


def check_replan(replan: str, period: float | None) -> None:
    """A controller's re-solving mode: at events, or (time-driven) every ``period`` > 0, which
    applies to that mode only."""
    if replan not in REPLAN_MODES:
        raise ValueError(f"replan: must be one of {REPLAN_MODES}, got {replan!r}")
    if replan == "time" and period is None:
        raise ValueError("period: required with replan 'time' (a period > 0)")
    if period is not None and replan != "time":
        raise ValueError(f"period: only applies to replan 'time', got replan {replan!r}")
    if period is not None and not (math.isfinite(period) and period > 0):
        raise ValueError(f"period: the time-driven controller needs a finite period > 0, got {period}")

EVENT_TRIGGERS = frozenset({"collected", "arrived", "sensed", "agent-failed",
                            "multiple-immediate-target", "horizon"})


@dataclass(frozen=True)
class CrhParams:
    """``lookahead`` K of Algorithm 2; ``gamma`` and ``neighbours`` (K nearest targets) of the
    sparsity factor (2.17); ``delta`` (Delta) and ``b`` of the relative proximity (2.9)-(2.11);
    ``replan`` "event" (default) or "time" with its ``period``; ``refine`` "none" (the greedy
    tours (2.26)-(2.27)), "2opt" (those tours improved by 2-opt, thesis 5.1.1) or "2opt-oropt"
    (by 2-opt and Or-opt alternated, a stronger estimate of the same kind); ``active``
    "lemma" (the active sets by Lemma 2.1 (2.23), as the thesis) or "exact" (by their
    definition (2.19), the lower envelope of the travel costs on F_j); ``tree`` "hops" (a
    look-ahead level moves the agents H_k toward their headings, Algorithm 2, as the thesis) or
    "visits" (a level runs until the next collection) and ``headings`` "active" (V_k from the
    active targets, (2.33)) or "all" (every open target): with "visits", "all" and a look-ahead
    as deep as the open targets, the one-agent tree holds every visit order (docs/mrcp.md);
    ``sensed`` "replan" (a newly sensed target triggers a decision, as every event of
    :data:`EVENT_TRIGGERS`) or "wait" (it is planned for at the next decision, unless none is
    due: the thesis's limited-range lengths of Table 2.1 are reproduced best so, docs/mrcp.md);
    ``action_horizon`` "mit" (h_k (2.24): the first multiple-immediate-target event, or H_k) or
    "planning" (h_k = H_k: no multiple-immediate-target events, what they buy)."""

    lookahead: int = 1
    gamma: float = 0.0
    neighbours: int = 3
    delta: float = 0.0
    b: int = 2
    replan: str = "event"
    period: float | None = None
    refine: str = "none"
    active: str = "lemma"
    tree: str = "hops"
    headings: str = "active"
    sensed: str = "replan"
    action_horizon: str = "mit"

    def __post_init__(self) -> None:
        if self.lookahead < 1:
            raise ValueError(f"lookahead: must be >= 1, got {self.lookahead}")
        if not 0.0 <= self.gamma <= 1.0:
            raise ValueError(f"gamma: must be in [0, 1], got {self.gamma}")
        if not 0.0 <= self.delta < 0.5:
            raise ValueError(f"delta: must be in [0, 0.5), got {self.delta}")
        check_integer("b", self.b, 2)  # b = 1: delta (2.10) is 1 and p (2.11) 0 for every agent
        check_integer("neighbours", self.neighbours, 1)
        check_replan(self.replan, self.period)
        if self.refine not in REFINERS:
            raise ValueError(f"refine: must be one of {tuple(REFINERS)}, got {self.refine!r}")
        if self.active not in ACTIVE_SETS:
            raise ValueError(f"active: must be one of {tuple(ACTIVE_SETS)}, got {self.active!r}")
        if self.tree not in TREES:
            raise ValueError(f"tree: must be one of {TREES}, got {self.tree!r}")
        if self.headings not in HEADING_SETS:
            raise ValueError(f"headings: must be one of {HEADING_SETS}, got {self.headings!r}")
        if self.sensed not in SENSED_MODES:
            raise ValueError(f"sensed: must be one of {SENSED_MODES}, got {self.sensed!r}")
        if self.action_horizon not in ACTION_HORIZONS:
            raise ValueError(f"action_horizon: must be one of {ACTION_HORIZONS}, "
                             f"got {self.action_horizon!r}")


@dataclass(frozen=True)
class Decision:
    """The solution of P_k at one decision time: the active target each working agent heads to
    (-1: none), the estimated total reward J*, H_k, the action horizon h_k, the immediate
    reward J_I of the chosen control and the number of open targets."""

    time: float
    agents: tuple[int, ...]
    targets: tuple[int, ...]
    value: float
    H: float
    h: float
    immediate: float
    open: int


class Planner:
    """Solves P_k for the state a view shows (no side effects on the simulation).

    It keeps the distances between all targets seen so far and, while the sparsity factors do
    not change, a memo of greedy tours keyed by (first target, set of targets): the order of a
    tour (2.26)-(2.27) depends only on these, so leaves of the look-ahead tree share it."""

    def __init__(self, params: CrhParams, prune: bool = True) -> None:
        """``prune = False`` expands every subtree (no branch and bound, see :meth:`best`)."""
        self.p = params
        self.prune = prune
        self._known = (-1, -1)  # (targets in the view, targets known): a change reloads them
        self._memo: dict[tuple[int, bytes], tuple[np.ndarray, np.ndarray]] = {}
        self._zeta_key: bytes | None = None

    # -- data of the decision ---------------------------------------------------------------

    @property
    def M(self) -> int:
        """The number of targets in the view (known or not): the length of its arrays."""
        return self._known[0]

    def load(self, view: MrcpView) -> None:
        t = view.targets()
        known = (len(t["reward"]), int(np.isfinite(t["reward"]).sum()))  # targets only become known
        if known != self._known:
            self._known = known
            self.Y, self.s = np.array(t["position"]), np.array(t["radius"])
            self.lam, self.Dl = np.array(t["reward"]), np.array(t["deadline"])
            self.alpha, self.appears = np.array(t["alpha"]), np.array(t["appears"])
            self.rho = self.lam / self.Dl
            self.dist = distances(self.Y, self.Y)
            self._memo.clear()
            self._zeta_key = None
        self.beta = view.beta
        self.V = np.array(view.speeds)
        self.working = view.working()
        self.open = view.open_targets()
        seen = self.Y[np.isfinite(self.Y[:, 0])]
        scale = float(np.ptp(np.vstack((seen, view.positions())), axis=0).max()) if self.M else 1.0
        self.tol = 1e-9 * max(scale, 1e-300)
        self.scale = max(scale, 1e-300)
        self._set_zeta()

    def _set_zeta(self) -> None:
        """zeta_i(t_k) (2.17) over the targets open at the decision time, then held for the whole
        look-ahead (reconstruction: the thesis writes zeta_i(t_k))."""
        key = b"" if self.p.gamma == 0.0 else self.open.tobytes()
        if key == self._zeta_key:
            return
        self.zeta = np.zeros(self.M)
        if self.open.size:
            sub = self.dist[np.ix_(self.open, self.open)]
            self.zeta[self.open] = sparsity(sub, self.rho[self.open], self.p.gamma,
                                            self.p.neighbours)
        self.cost = self.dist / self.rho[None, :] + self.zeta[None, :]
        self.cost[np.isnan(self.cost)] = np.inf  # to or from a target not known yet (NaN in the view)
        self._memo.clear()
        self._zeta_key = key

    def reward(self, targets: np.ndarray, times: np.ndarray) -> float:
        """sum lambda_i phi_i(tau_i) (2.1), (2.4) for targets collected at the given times."""
        return float((self.lam[targets] * discount(times - self.appears[targets],
                                                    self.alpha[targets], self.Dl[targets],
                                                    self.beta)).sum())

    # -- the reward-to-go ---------------------------------------------------------------------

    def tour(self, first: int, members: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Greedy travel-cost tour (2.26)-(2.27) through ``members`` (a boolean mask) from y_first,
        improved on the same travel costs as ``refine`` says: its order and the
        cumulative leg lengths from y_first (each leg ends at the capture circle of its
        target)."""
        key = (first, members.tobytes())
        hit = self._memo.get(key)
        if hit is not None:
            return hit
        penalty = np.where(members, 0.0, np.inf)
        penalty[first] = np.inf
        order = [first]
        cur = first
        for _ in range(int(members.sum()) - 1):
            cur = int(np.argmin(self.cost[cur] + penalty))
            penalty[cur] = np.inf
            order.append(cur)
        o = self.refined(np.array(order))
        legs = np.maximum(self.dist[o[:-1], o[1:]] - self.s[o[1:]], 0.0)
        out = (o, np.concatenate(([0.0], np.cumsum(legs))))
        self._memo[key] = out
        return out

    def refined(self, order: np.ndarray) -> np.ndarray:
        """A greedy tour's order as the reward-to-go uses it: itself, or improved on the travel
        costs by :data:`REFINERS` [``refine``] (a subclass may refine it otherwise)."""
        return REFINERS[self.p.refine](self.cost, order)

    def aggregate(self, t: float, P: np.ndarray, open_mask: np.ndarray) -> float:
        """J_A (2.29) at time t with the agents at P: each working agent's greedy tour over its
        partition (2.25), collection times (2.28) counted from its position (the first leg
        included) at its speed V_j."""
        idx = np.flatnonzero(open_mask)
        if idx.size == 0:
            return 0.0
        work = self.working
        owner = partition(self.Y[idx], P[work], self.p.delta, self.p.b)
        total = 0.0
        for k, j in enumerate(work):
            part = idx[owner == k]
            if part.size == 0:
                continue
            x = P[j]
            gap = np.hypot(*(self.Y[part] - x).T)
            first = int(part[np.argmin(gap / self.rho[part] + self.zeta[part])])
            members = np.zeros(self.M, bool)
            members[part] = True
            order, cum = self.tour(first, members)
            lead = max(float(np.hypot(*(self.Y[first] - x))) - self.s[first], 0.0)
            total += self.reward(order, t + (lead + cum) / self.V[j])
        return total

    # -- the look-ahead tree --------------------------------------------------------------------

    def controls(self, P: np.ndarray, open_idx: np.ndarray, H: float) -> list[tuple[int, ...]]:
        """The joint heading set V_k (2.34) as tuples of target indexes, one per working agent,
        from each agent's active targets (2.33) (or every open target, ``headings = "all"``);
        controls sending two agents to the same target are skipped unless no other exists."""
        if self.p.headings == "all":
            per_agent = [open_idx] * self.working.size
        else:
            Y, rho, zeta = self.Y[open_idx], self.rho[open_idx], self.zeta[open_idx]
            active = ACTIVE_SETS[self.p.active]
            per_agent = [open_idx[active(P[j], self.V[j] * H, Y, rho, zeta)]
                         for j in self.working]
        if any(a.size == 0 for a in per_agent):  # only by rounding: the circle always has one
            raise RuntimeError(f"CRH: an agent has no active target at H_k = {H!r}")
        count = math.prod(a.size for a in per_agent)
        if count > MAX_JOINT_CONTROLS:
            remedy = "fewer agents" + (", or headings 'active'" if self.p.headings == "all" else "")
            shown = str(count) if count < 10**9 else f"about 1e{len(str(count)) - 1}"
            raise ValueError(f"headings: {shown} joint headings of {len(per_agent)} agents, more "
                             f"than {MAX_JOINT_CONTROLS} (V_k (2.34) grows as a power of the "
                             f"agents); use {remedy}")
        joint = list(itertools.product(*per_agent))
        distinct = [c for c in joint if len(set(c)) == len(c)]
        return distinct or joint

    def step(self, t: float, P: np.ndarray, open_mask: np.ndarray, control: tuple[int, ...],
             H: float) -> tuple[float, np.ndarray, np.ndarray, float]:
        """One level of the tree: move every working agent toward its heading for H_k, to its
        C_{l,j} (2.22) (``tree = "hops"``), or until the first of them reaches its target
        (``tree = "visits"``); return the level's duration, the new positions, the open set
        after the targets collected at its end (every open target whose circle holds an agent, each
        counted once), and J_I (2.15) of those."""
        work, targets = self.working, np.array(control, int)
        gap = self.Y[targets] - P[work]
        d = np.hypot(gap[:, 0], gap[:, 1])
        if self.p.tree == "visits":
            H = float((np.maximum(d - self.s[targets], 0.0) / self.V[work]).min())
        move = np.minimum(self.V[work] * H, d)  # C_{l,j}: y_l itself when inside F_j
        P = P.copy()
        P[work] += gap * (move / np.where(d > 0.0, d, 1.0))[:, None]
        # q_l of (2.15) over every open target: a circle other than the heading's can hold C_{l,j}
        idx = np.flatnonzero(open_mask)
        near = distances(P[work], self.Y[idx]).min(axis=0)
        got = idx[near <= self.s[idx] + self.tol]
        mask = open_mask.copy()
        mask[got] = False
        return H, P, mask, self.reward(got, np.full(got.size, t + H))

    def bound(self, t: float, P: np.ndarray, open_mask: np.ndarray) -> float:
        """An upper bound on the value of every path of the tree from the agents at P at time t:
        each open target collected at the earliest time a working agent could reach its capture
        circle. Every phi_i (2.1) is non-increasing, the agents fly at most V_j, and the legs of
        a tour (2.28) are no shorter than the straight line less the capture radii passed."""
        idx = np.flatnonzero(open_mask)
        work = self.working
        slack = self.s[idx].sum() + idx.size * self.tol
        reach = (distances(P[work], self.Y[idx]) - slack) / self.V[work][:, None]
        return self.reward(idx, t + np.maximum(reach.min(axis=0), 0.0))

    def best(self, t: float, P: np.ndarray, open_mask: np.ndarray, steps: int,
             floor: float = -math.inf) -> tuple[float, tuple[int, ...] | None, float, float]:
        """max over V_k of J_I + (J_A, or the next level's maximum when steps > 1): Algorithm 2.
        Returns (value, best control, H_k, its J_I).

        Branch and bound: a subtree whose :meth:`bound` cannot beat the best control so far (or
        ``floor``, what the caller needs) is not expanded. A value returned below ``floor`` may
        then be short of the true maximum, but the caller discards it; at or above ``floor`` it
        is exact, so the decision is the one of the full tree."""
        idx = np.flatnonzero(open_mask)
        if idx.size == 0 or self.working.size == 0:
            return 0.0, None, 0.0, 0.0
        work = self.working
        H = planning_horizon(P[work], self.V[work], self.Y[idx], self.s[idx])
        best = (-math.inf, None, H, 0.0)
        for control in self.controls(P, idx, H):
            dt, Q, mask, J_I = self.step(t, P, open_mask, control, H)
            if steps == 1 or not mask.any():
                rest = self.aggregate(t + dt, Q, mask)
            else:
                need = max(best[0], floor) - J_I  # what the rest must exceed to matter
                if (self.prune and steps > 2
                        and self.bound(t + dt, Q, mask) < need - 1e-12 * max(1.0, abs(need))):
                    continue
                rest = self.best(t + dt, Q, mask, steps - 1, need)[0]
            if J_I + rest > best[0]:
                best = (J_I + rest, control, H, J_I)
        return best

    def solve(self, view: MrcpView) -> Decision | None:
        """P_k at the view's time, and its action horizon h_k (2.24)."""
        self.load(view)
        if self.open.size == 0 or self.working.size == 0:
            return None
        t, P = view.time, np.array(view.positions())
        mask = np.zeros(self.M, bool)
        mask[self.open] = True
        value, control, H, J_I = self.best(t, P, mask, self.p.lookahead)
        Y = self.Y[self.open]
        h = H
        for j, l in zip(self.working, control):
            e = self.Y[l] - P[j]
            norm = float(np.hypot(*e))
            if norm > 0.0 and self.p.action_horizon == "mit":
                h = min(h, multiple_immediate_target_time(P[j], e / norm, self.V[j], Y, self.scale))
        return Decision(t, tuple(int(j) for j in self.working), tuple(int(l) for l in control),
                        value, H, h, J_I, int(self.open.size))


class Crh:
    """The controller as a listener: it re-solves P_k at the events of :data:`EVENT_TRIGGERS`
    (or every ``period`` with ``replan = "time"``) and commands the agents' headings."""

    name = "crh"

    def __init__(self, params: CrhParams | None = None, **kwargs: object) -> None:
        self.params = params if params is not None else CrhParams(**kwargs)  # type: ignore[arg-type]
        self.planner = Planner(self.params)
        self.replans = 0
        self.decisions: list[Decision] = []
        self.cycles_broken = 0
        self._since_change: tuple[int, list[tuple[float, np.ndarray]]] = (-1, [])  # open count, (t, positions)

    def attach(self, system: MrcpSystem, sim: Simulation) -> None:
        if self.params.replan == "time" and self.params.period > longest_period(system.mission):
            raise ValueError(f"period: at most {longest_period(system.mission):.3g} on this mission "
                             f"(models.mrcp.MAX_PERIOD_FLIGHT), got {self.params.period!r}")
        self.system, self.sim = system, sim
        kinds = EVENT_TRIGGERS if self.params.replan == "event" else {"horizon"}
        sim.bus.subscribe(self, kinds=kinds)
        self.decide(MrcpView(system))  # the first decision, at t = 0

    def on_event(self, event: Event, view: MrcpView) -> None:
        if event.kind == "arrived" and event.target not in set(view.open_targets().tolist()):
            return  # a target that nobody senses yet changes nothing the controller knows
        if event.kind == "sensed" and self.params.sensed == "wait" and view.alarm() is not None:
            return  # planned for at the decision due
        decision = self.decide(view)
        if decision is not None:
            self.sim.trace.record(H_k=decision.H, h_k=decision.h, J=decision.value)

    def decide(self, view: MrcpView) -> Decision | None:
        self.replans += 1
        system, t = self.system, view.time
        decision = self.planner.solve(view)
        if decision is None:
            self._idle(view)
            return None
        P = view.positions()
        if self._cycling(decision, np.array(P, float)):
            # the agents are back where an earlier decision with the same open targets left
            # them: the multiple-immediate-target events would repeat the loop, so the
            # headings are held for H_k (see docs/mrcp.md, "Cycles")
            decision = dataclasses.replace(decision, h=decision.H)
            self.cycles_broken += 1
        for j, l in zip(decision.agents, decision.targets):
            e = self.planner.Y[l] - P[j]
            system.set_heading(j, math.atan2(e[1], e[0]))
        if self.params.replan == "time":
            system.set_alarm(t + self.params.period, "horizon")
        elif decision.h < decision.H * (1.0 - 1e-9):
            system.set_alarm(t + decision.h, "multiple-immediate-target")
        else:
            # h_k = H_k. When J_I > 0 a collection ends the horizon; the alarm just after it is a
            # watchdog that fires only if rounding made the collection miss.
            late = 1e-9 * max(decision.H, 1.0) if decision.immediate > 0.0 else 0.0
            system.set_alarm(t + decision.H + late, "horizon")
        self.decisions.append(decision)
        return decision

    def _cycling(self, decision: Decision, P: np.ndarray) -> bool:
        """True if the agents stand where an earlier decision (at an earlier time: decisions at
        one instant are not a loop) since the last change of the open targets stood them (to
        1e-9 of the space), i.e. event-driven re-solving has closed a loop."""
        if self.params.replan == "time":
            return False
        count, seen = self._since_change
        if count != decision.open:
            self._since_change = (decision.open, [(decision.time, P)])
            return False
        tol = 1e-9 * self.planner.scale
        looped = any(t < decision.time and q.shape == P.shape and np.abs(q - P).max() <= tol for t, q in seen)
        seen.append((decision.time, P))
        return looped

    def _idle(self, view: MrcpView) -> None:
        """No known target: limited-range agents search the nearest unsensed cell, the others
        (and all once the space is sensed, :meth:`MrcpView.unexplored`) head to the base
        (Section 2.1)."""
        cells = view.unexplored()
        P = view.positions()
        arrival = math.inf
        for j in view.working():
            if cells.size and np.isfinite(view.sensing[j]):
                gap = cells - P[j]
                k = int(np.argmin(np.einsum("ij,ij->i", gap, gap)))
                self.system.set_heading(j, math.atan2(gap[k, 1], gap[k, 0]))
                arrival = min(arrival, float(np.hypot(*gap[k])) / view.speeds[j])
            else:
                self.system.go_home(j)
        if self.params.replan == "time":
            # every period while something can still change: an agent searching or not yet
            # home (an agent at the base stands exactly on it), or a target to come; else
            # nothing can, and the alarms would never end
            away = (P[view.working()] != view.base).any(axis=1)
            if np.isfinite(arrival) or away.any() or view.expecting():
                self.system.set_alarm(view.time + self.params.period, "horizon")
        elif np.isfinite(arrival):
            self.system.set_alarm(view.time + arrival, "horizon")
        else:  # nothing to wait for: the last decision's watchdog (decide) would only repeat this one
            self.system.cancel_alarm()
