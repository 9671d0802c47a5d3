"""The maximum reward collection problem (thesis Chapter 2) as a hybrid system on the kernel.

Agents fly straight at constant speed V_j along a heading a policy sets; target i, once it has
appeared, is worth lambda_i phi_i(t - appears_i) with the discount (2.1) and is collected by
the first agent within its capture radius s_i. Every event time is exact: a straight leg's entry
into a capture or sensing disk is a closed form (:func:`des.roots.disk_entries`), arrivals are
drawn from named random streams, the rest are given times. Events (``docs/mrcp.md``):

========================== ========== ======================================================
kind                       exogenous  meaning
========================== ========== ======================================================
``agent-failed``           yes        agent j fails at its ``fails`` time: it stops for good
``arrived``                yes        target i appears (its ``appears`` time, or a Poisson
                                      arrival of ``[arrivals]``)
``sensed``                 no         target i comes within agent j's sensing range: it
                                      becomes known to the controller
``collected``              no         agent j comes within s_i of target i and collects it
``home``                   no         agent j, sent home, reaches the base and stops there
``multiple-immediate-      no         the controller's action horizon ends at a
target``                              multiple-immediate-target event (2.24)
``horizon``                no         the controller's action horizon ends with no such event
                                      (h_k = H_k), or the period of a time-driven controller
``mission-end``            no         the deadline T, or the mission is complete (no target
                                      left or to come, every working agent at the base)
========================== ========== ======================================================

Simultaneous events fire in the order of that table (then target, then agent index). Policies
command agents only through :meth:`MrcpSystem.set_heading`, :meth:`MrcpSystem.go_home` and
:meth:`MrcpSystem.set_alarm`; each command re-predicts the components it affects.
"""

from __future__ import annotations

import math
import time as wallclock
from collections.abc import Hashable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import pandas as pd

from des.events import Event
from des.kernel import Simulation
from des.rng import RandomStreams
from des.roots import disk_entries
from models.mrcp_spec import COVERAGE_CELLS, MrcpMissionSpec, discount

KINDS = ("agent-failed", "arrived", "sensed", "collected", "home", "multiple-immediate-target",
         "horizon", "mission-end")
EXOGENOUS = frozenset({"agent-failed", "arrived"})
ALARM_KINDS = ("multiple-immediate-target", "horizon")
_KIND_RANK = {kind: k for k, kind in enumerate(KINDS)}

MIN_RADIUS = 1e-9
"""A target of a smaller capture radius (a point target, s_i = 0) is collected when an agent comes
within this fraction of the space's larger side, so that a leg aimed at it reaches it despite
rounding (a zero radius is a zero-length contact); the agent is then placed on the point, as
s_i = 0 means, and policies see the mission's radius."""
MIN_ALARM = 1e-9
"""An alarm fires no sooner than the time to fly this fraction of the space (a temporal
regularization of the action horizon (2.24)). A target within rounding of its capture circle
that the controller does not head for (not active, or passed tangentially) keeps H_k (2.12)
near 1e-15, and an alarm at H_k, or at now (coincident targets: H_k below the clock's float
spacing), would bring decision after decision without time advancing (a Zeno execution)."""


def crossing_time(mission: MrcpMissionSpec) -> float:
    """The time ``mission``'s fastest agent takes to fly the space's larger side."""
    (x0, x1), (y0, y1) = mission.space
    return max(x1 - x0, y1 - y0) / max(agent.speed for agent in mission.agents)


def shortest_alarm(mission: MrcpMissionSpec) -> float:
    """The shortest action horizon of ``mission``: the time its fastest agent takes to fly
    :data:`MIN_ALARM` of the space's larger side."""
    return MIN_ALARM * crossing_time(mission)


MAX_PERIOD_FLIGHT = 1e12
"""A time-driven controller's period is at most the time the fastest agent takes to fly this
many times the space's larger side: held on one heading for longer, an agent's coordinates
grow until their squares overflow (1e154 and up) and the event times become NaN."""


def longest_period(mission: MrcpMissionSpec) -> float:
    """The longest re-solving period of a time-driven controller on ``mission``
    (:data:`MAX_PERIOD_FLIGHT`)."""
    return MAX_PERIOD_FLIGHT * crossing_time(mission)


def rank(event: Event) -> int:
    """Order of simultaneous events: kind (the order of :data:`KINDS`), then target, agent."""
    target = -1 if event.target is None else event.target
    agent = -1 if event.agent is None else event.agent
    return (_KIND_RANK[event.kind] << 40) + ((target + 1) << 16) + agent + 1


class MrcpView:
    """What a policy may read: the state at the current event time (arrays are read-only)."""

    def __init__(self, system: MrcpSystem) -> None:
        self._s = system

    @property
    def time(self) -> float:
        return self._s.now

    def positions(self) -> np.ndarray:
        return _frozen(self._s.positions(self._s.now))

    @property
    def speeds(self) -> np.ndarray:
        return _frozen(self._s.V)

    @property
    def sensing(self) -> np.ndarray:
        """Sensing range of each agent (inf: it knows every target that has appeared)."""
        return _frozen(self._s.R)

    @property
    def base(self) -> np.ndarray:
        return _frozen(self._s.base)

    @property
    def beta(self) -> float:
        return self._s.mission.beta

    def working(self) -> np.ndarray:
        """Indexes of the agents that have not failed."""
        return np.flatnonzero(self._s.mode != _FAILED)

    def open_targets(self) -> np.ndarray:
        """Global indexes of the targets known to the controller and not yet collected."""
        s = self._s
        return np.flatnonzero(s.known[: s.n] & (s.collector[: s.n] < 0))

    def targets(self) -> dict[str, np.ndarray]:
        """The targets by global index: ``position`` (n, 2), ``reward`` lambda, ``deadline`` D,
        ``alpha``, ``radius`` (the mission's s_i, see :data:`MIN_RADIUS`), ``appears``; NaN in the rows
        of the targets the controller does not know (yet to appear, or not sensed by any
        agent): a policy cannot read what its agents could not have seen."""
        s, n = self._s, self._s.n
        hidden = ~s.known[:n]

        def known(a: np.ndarray) -> np.ndarray:
            if not hidden.any():
                return _frozen(a[:n])
            out = a[:n].astype(float)
            out[hidden] = np.nan
            return _frozen(out)

        return {"position": known(s.Y), "reward": known(s.lam), "deadline": known(s.D),
                "alpha": known(s.alpha), "radius": known(s.radius), "appears": known(s.appears)}

    def expecting(self) -> bool:
        """True while a target of the mission is still to appear or random arrivals may still
        bring one, i.e. before their end (``[arrivals] until`` or the horizon); whether the next
        one will come in time is not told (what a controller waiting for targets needs to know
        to stop waiting)."""
        s = self._s
        return bool(not s.appeared[: s.n].all() or s.now < s._arrivals_until)

    def alarm(self) -> float | None:
        """The time of the controller's pending alarm (:meth:`MrcpSystem.set_alarm`), None when
        none is set: whether a decision is due."""
        alarm = self._s._alarm
        return None if alarm is None else alarm[0]

    def unexplored(self) -> np.ndarray:
        """Centres of the cells of the space no limited-range agent has sensed yet in the
        current sweep ((k, 2); empty when every agent senses everything). Once every cell is
        sensed, those last sensed before a target could still appear (random arrivals before
        their end, a target's later ``appears``) are open again: one may have appeared there
        unsensed. So the cells stay empty only once each was sensed after the last appearance."""
        s = self._s
        if s.cells is None:
            return np.empty((0, 2))
        return _frozen(s.cells[~s.covered])


def _frozen(a: np.ndarray) -> np.ndarray:
    v = a.view()
    v.flags.writeable = False
    return v


_MOVING, _HOME, _AT_BASE, _IDLE, _FAILED = 0, 1, 2, 3, 4


class MrcpSystem:
    """State and bookkeeping of one MRCP run; the components' predictions and the commands."""

    def __init__(self, mission: MrcpMissionSpec, seed: int) -> None:
        self.mission = mission
        (x0, x1), (y0, y1) = mission.space
        self.scale = max(x1 - x0, y1 - y0)
        self.min_radius = MIN_RADIUS * self.scale  # the capture radius of a point target
        self.base = np.array(mission.base, float)
        self.T = math.inf if mission.horizon is None else mission.horizon
        N = mission.N
        self.V = np.array([a.speed for a in mission.agents], float)
        self._shortest_alarm = shortest_alarm(mission)
        self.R = np.array([math.inf if a.sensing is None else a.sensing for a in mission.agents])
        self.fails = np.array([math.inf if a.fails is None else a.fails for a in mission.agents])
        self.p0 = np.array([a.start for a in mission.agents], float)
        self.t0 = np.zeros(N)
        self.vel = np.zeros((N, 2))
        self.mode = np.full(N, _IDLE)
        self.now = 0.0
        self.ended = False
        self.total_reward = 0.0
        self.tours: list[list[int]] = [[] for _ in range(N)]
        self.paths: list[list[tuple[float, float, float]]] = [[(0.0, *a.start)] for a in mission.agents]
        self._commanded: set[Hashable] = set()
        self.replan: Any = lambda keys: None  # set by run_mrcp to Simulation.replan
        # targets: capacity grows on arrival
        cap = max(mission.M, 1) + 16
        self.n = 0
        self.Y = np.zeros((cap, 2))
        self.lam, self.D, self.alpha, self.radius, self.appears = (np.zeros(cap) for _ in range(5))
        self.appeared = np.zeros(cap, bool)
        self.known = np.zeros(cap, bool)
        self.collector = np.full(cap, -1)
        self.collected_at = np.full(cap, math.nan)
        for t in mission.targets:
            self._add_target(t.position, t.reward, t.deadline, t.alpha, t.radius, t.appears)
        # random arrivals
        self._rng = RandomStreams(seed).stream("arrivals")
        arr = mission.arrivals
        self._arrivals_until = (min(self.T, arr.until if arr.until is not None else self.T)
                                if arr is not None and arr.rate > 0.0 else 0.0)
        self._next_arrival = self._draw_arrival(0.0)
        # sensing coverage of limited-range agents
        self.cells = self.covered = None
        if np.isfinite(self.R).any():
            h = self.scale / COVERAGE_CELLS
            xs = np.arange(x0 + h / 2, x1, h)
            ys = np.arange(y0 + h / 2, y1, h)
            self.cells = np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2)
            self.covered = np.zeros(len(self.cells), bool)
            self.sensed_at = np.full(len(self.cells), -math.inf)  # the last time each was sensed
            self._cell_margin = h / math.sqrt(2.0)
        # a cell sensed before this may hold a target that appeared since (_renew_sweep)
        self._last_appearance = max(self._arrivals_until, max((t.appears for t in mission.targets), default=0.0))
        self._reopened_until = 0.0  # the cells sensed before this were last opened again
        for i in range(self.n):
            if self.appears[i] == 0.0:
                self._appear(i)
        for j in range(N):
            self._cover(j, self.p0[j], self.p0[j], 0.0)

    # -- targets --------------------------------------------------------------------------------

    def _add_target(self, position, reward, deadline, alpha, radius, appears) -> int:
        if self.n == len(self.lam):
            grow = len(self.lam)
            self.Y = np.vstack((self.Y, np.zeros((grow, 2))))
            for name in ("lam", "D", "alpha", "radius", "appears", "collected_at"):
                setattr(self, name, np.concatenate((getattr(self, name), np.full(grow, math.nan))))
            self.appeared = np.concatenate((self.appeared, np.zeros(grow, bool)))
            self.known = np.concatenate((self.known, np.zeros(grow, bool)))
            self.collector = np.concatenate((self.collector, np.full(grow, -1)))
        i = self.n
        self.Y[i] = position
        self.lam[i], self.D[i], self.alpha[i] = reward, deadline, alpha
        self.radius[i] = radius
        self.appears[i] = appears
        self.collected_at[i] = math.nan
        self.n += 1
        return i

    def _appear(self, i: int) -> None:
        self.appeared[i] = True
        p = self.positions(self.now)
        working = self.mode != _FAILED
        near = np.linalg.norm(p - self.Y[i], axis=1) <= self.R
        self.known[i] = bool((working & near).any())

    def _draw_arrival(self, after: float) -> float:
        arr = self.mission.arrivals
        if after >= self._arrivals_until:  # none, at rate 0, or past their end
            return math.inf
        t = after + self._rng.exponential(1.0 / arr.rate)
        return t if t <= self._arrivals_until else math.inf

    def value(self, i: int, t: float) -> float:
        """lambda_i phi_i(t - appears_i), the reward target i pays if collected at t (2.1)."""
        return float(self.lam[i] * discount(t - self.appears[i], self.alpha[i], self.D[i],
                                            self.mission.beta))

    # -- agents ---------------------------------------------------------------------------------

    def positions(self, t: float) -> np.ndarray:
        return self.p0 + self.vel * (t - self.t0)[:, None]

    def _advance(self, t: float) -> None:
        p = self.positions(t)
        for j in np.flatnonzero(np.any(self.vel != 0.0, axis=1)):
            self._cover(j, self.p0[j], p[j], self.t0[j], t)
        self.p0, self.t0[:] = p, t
        self.now = t
        self._renew_sweep()

    def _cover(self, j: int, a: np.ndarray, b: np.ndarray, t_a: float, t_b: float | None = None) -> None:
        """Mark the cells every point of which was within agent j's sensing range on the leg
        a -> b, flown from t_a to t_b (limited-range agents only); a cell's ``sensed_at`` is
        the time of the leg's closest pass, when it was last in range or before."""
        if self.cells is None or self.mode[j] == _FAILED or not np.isfinite(self.R[j]):
            return
        seg = b - a
        L2 = float(seg @ seg)
        rel = self.cells - a
        s = np.clip(rel @ seg / L2, 0.0, 1.0) if L2 > 0 else np.zeros(len(rel))
        dist = np.linalg.norm(rel - s[:, None] * seg, axis=1)
        inside = dist <= self.R[j] - self._cell_margin
        self.covered |= inside
        t = t_a + s * ((t_a if t_b is None else t_b) - t_a)
        self.sensed_at[inside] = np.maximum(self.sensed_at[inside], t[inside])

    def _renew_sweep(self) -> None:
        """Once every cell is sensed, open again those last sensed before a target could
        still appear (random arrivals before their end, a later ``appears``): one may have
        appeared there unsensed, so a limited-range agent does not go home while it may be
        left (docs/mrcp.md). Not while an agent of unlimited range has worked since: it knew
        every target as it appeared."""
        seen_until = min(self.now, self._last_appearance)
        # every cell sensed since the last reopening was sensed at or after its threshold
        if self.cells is None or seen_until <= self._reopened_until or not self.covered.all():
            return
        unlimited = ~np.isfinite(self.R)
        # while an agent of unlimited range works, every target is known as it appears
        watched = float(self.fails[unlimited].max()) if unlimited.any() else -math.inf
        if watched >= seen_until:
            return
        self._reopened_until = seen_until
        self.covered = self.sensed_at >= seen_until
        p = self.positions(self.now)
        for j in range(len(self.V)):
            self._cover(j, p[j], p[j], self.now)

    def _set_velocity(self, j: int, velocity: np.ndarray, mode: int) -> None:
        if self.mode[j] == _FAILED or self.ended:
            return
        self._advance_one(j)
        self.vel[j] = velocity
        self.mode[j] = mode
        self.paths[j].append((self.now, *self.p0[j]))
        self.replan({("agent", j), "mission"})

    def _advance_one(self, j: int) -> None:
        p = self.p0[j] + self.vel[j] * (self.now - self.t0[j])
        self._cover(j, self.p0[j], p, self.t0[j], self.now)
        self.p0[j], self.t0[j] = p, self.now
        self._renew_sweep()

    def _agent(self, j: int) -> int:
        """``j`` checked to be an agent's index."""
        if not (isinstance(j, (int, np.integer)) and 0 <= j < len(self.V)):
            raise ValueError(f"agent: must be an index in 0..{len(self.V) - 1}, got {j!r}")
        return int(j)

    def set_heading(self, j: int, u: float) -> None:
        """Command: agent j flies at heading u (radians) at its speed V_j (Section 2.1); it may
        leave the mission space. A failed agent ignores commands."""
        j = self._agent(j)
        if not math.isfinite(u):
            raise ValueError(f"heading: must be finite, got {u}")
        self._set_velocity(j, self.V[j] * np.array([math.cos(u), math.sin(u)]), _MOVING)

    def go_home(self, j: int) -> None:
        """Command: agent j flies straight to the base and stops there (event ``home``). A
        failed agent ignores commands."""
        j = self._agent(j)
        self._advance_one(j)
        d = self.base - self.p0[j]
        dist = float(np.hypot(*d))
        if dist == 0.0:
            self._set_velocity(j, np.zeros(2), _AT_BASE)
        else:
            self._set_velocity(j, self.V[j] * d / dist, _HOME)

    def set_alarm(self, t: float, kind: str) -> None:
        """Command: publish an event ``kind`` (one of :data:`ALARM_KINDS`) at time t, replacing
        any pending alarm; the controller's action horizon. It fires no sooner than the fastest
        agent takes to fly :data:`MIN_ALARM` of the space, and after now in any case."""
        if kind not in ALARM_KINDS:
            raise ValueError(f"alarm kind: must be one of {ALARM_KINDS}, got {kind!r}")
        real = isinstance(t, (int, float, np.integer, np.floating))
        if not (real and math.isfinite(t) and t >= self.now):
            # moved forward, an alarm in the past would re-fire at once, forever
            got = repr(float(t)) if real else repr(t)
            raise ValueError(f"alarm time: must be a finite time >= now ({self.now:g}), got {got}")
        soonest = self.now + self._shortest_alarm
        self._alarm = (max(t, soonest, math.nextafter(self.now, math.inf)), kind)
        self.replan({"alarm"})

    def cancel_alarm(self) -> None:
        """Command: drop the pending alarm, if any: a decision that sets none supersedes the
        last one's (which would otherwise bring a decision with nothing to decide)."""
        if self._alarm is not None:
            self._alarm = None
            self.replan({"alarm"})

    _alarm: tuple[float, str] | None = None

    # -- predictions ------------------------------------------------------------------------------

    def predict_agent(self, j: int) -> tuple[float, Event] | None:
        if self.ended or self.mode[j] == _FAILED:
            return None
        best: tuple[float, Event] | None = None
        if np.isfinite(self.fails[j]):
            best = (max(self.fails[j], self.now),
                    Event(max(self.fails[j], self.now), "agent-failed", None, j, True))
        n, p, u = self.n, self.p0[j] + self.vel[j] * (self.now - self.t0[j]), self.vel[j]
        open_ = np.flatnonzero(self.appeared[:n] & (self.collector[:n] < 0))
        candidates = []
        if open_.size:
            entry = disk_entries(p, u, self.Y[open_], np.maximum(self.radius[open_], self.min_radius))
            k = int(np.argmin(entry))
            candidates.append((entry[k], "collected", int(open_[k])))
            unknown = open_[~self.known[open_]]
            if unknown.size and np.isfinite(self.R[j]):
                entry = disk_entries(p, u, self.Y[unknown], np.full(unknown.size, self.R[j]))
                k = int(np.argmin(entry))
                candidates.append((entry[k], "sensed", int(unknown[k])))
        if self.mode[j] == _HOME:
            candidates.append((float(np.hypot(*(self.base - p))) / self.V[j], "home", None))
        for dt, kind, i in candidates:
            if np.isfinite(dt):
                event = Event(self.now + dt, kind, i, j, False)
                if best is None or (event.time, rank(event)) < (best[0], rank(best[1])):
                    best = (event.time, event)
        return best

    def predict_arrival(self) -> tuple[float, Event] | None:
        if self.ended:
            return None
        pending = np.flatnonzero(~self.appeared[: self.n])
        t_sched = float(self.appears[pending].min()) if pending.size else math.inf
        if t_sched <= self._next_arrival and pending.size:
            i = int(pending[np.argmin(self.appears[pending])])
            return (t_sched, Event(t_sched, "arrived", i, None, True))
        if np.isfinite(self._next_arrival):
            return (self._next_arrival, Event(self._next_arrival, "arrived", self.n, None, True))
        return None

    def predict_alarm(self) -> tuple[float, Event] | None:
        if self.ended or self._alarm is None:
            return None
        t, kind = self._alarm
        return (t, Event(t, kind, None, None, False))

    def complete(self) -> bool:
        """No target left or to come, and every working agent at the base."""
        n = self.n
        left = (self.collector[:n] < 0).any()
        to_come = not self.appeared[:n].all() or np.isfinite(self._next_arrival)
        working = self.mode != _FAILED
        return not left and not to_come and bool((self.mode[working] == _AT_BASE).all())

    def predict_mission(self) -> tuple[float, Event] | None:
        if self.ended:
            return None
        # also over when every agent has failed: nothing more can be collected (and a
        # time-driven controller's alarms would run an open-ended mission forever)
        t = self.now if self.complete() or (self.mode == _FAILED).all() else self.T
        return (t, Event(t, "mission-end", None, None, False)) if np.isfinite(t) else None

    # -- bookkeeping ------------------------------------------------------------------------------

    def apply(self, event: Event) -> set[Hashable]:
        """Bring the state to the event time and apply it; return the components to re-predict."""
        self._advance(event.time)
        keys: set[Hashable] = {"mission"}
        agents = {("agent", j) for j in range(self.mission.N)}
        kind, i, j = event.kind, event.target, event.agent
        if kind == "collected":
            self.collector[i], self.collected_at[i] = j, event.time
            if self.radius[i] < self.min_radius:  # a point target: collected at its point
                self.p0[j] = self.Y[i]
            self.known[i] = True
            self.total_reward += self.value(i, event.time)
            self.tours[j].append(i)
            keys |= agents
        elif kind == "sensed":
            self.known[i] = True
            keys |= agents
        elif kind == "arrived":
            if i == self.n:  # a random arrival: draw its target
                arr = self.mission.arrivals
                (x0, x1), (y0, y1) = self.mission.space
                r = self._rng
                self._add_target((r.uniform(x0, x1), r.uniform(y0, y1)), r.uniform(*arr.reward),
                                 r.uniform(*arr.deadline), arr.alpha, arr.radius, event.time)
                self._next_arrival = self._draw_arrival(event.time)
            self._appear(i)
            keys |= agents | {"arrivals"}
        elif kind == "agent-failed":
            self.vel[j] = 0.0
            self.mode[j] = _FAILED
            self.paths[j].append((event.time, *self.p0[j]))
            keys.add(("agent", j))
        elif kind == "home":
            self.p0[j] = self.base
            self.vel[j] = 0.0
            self.mode[j] = _AT_BASE
            self.paths[j].append((event.time, *self.base))
            keys.add(("agent", j))
        elif kind in ALARM_KINDS:
            self._alarm = None
            keys.add("alarm")
        elif kind == "mission-end":
            self.ended = True
            keys |= agents | {"arrivals", "alarm"}
        return keys

    def finish(self) -> None:
        """Close the agents' paths at the end time (for plots)."""
        for j in range(self.mission.N):
            p = self.p0[j] + self.vel[j] * (self.now - self.t0[j])
            self.paths[j].append((self.now, *p))


class _Component:
    def __init__(self, predict) -> None:
        self.predict = predict

    def wake(self, time: float) -> Event | None:
        return None


class MrcpPolicy(Protocol):
    """A controller of an MRCP run: ``attach`` subscribes it to the bus and makes its decision
    at t = 0; ``replans`` counts its decisions."""

    replans: int

    def attach(self, system: MrcpSystem, sim: Simulation) -> None: ...


def _attach(policy: MrcpPolicy, system: MrcpSystem, sim: Simulation) -> None:
    """Attach ``policy`` after checking it has the protocol's ``attach`` and, once attached,
    ``replans``: a policy missing one would otherwise fail only after the whole run."""
    name = type(policy).__name__
    if not callable(getattr(policy, "attach", None)):
        raise TypeError(f"policy: {name} has no attach(system, sim) method (docs/policies.md)")
    policy.attach(system, sim)
    if not hasattr(policy, "replans"):
        raise TypeError(f"policy: {name} has no replans attribute (the number of decisions "
                        "it makes, reported in summary.json; docs/policies.md)")


@dataclass
class MrcpResult:
    """One MRCP run: events, a JSON-ready summary, each agent's path breakpoints (t, x, y)."""

    mission: MrcpMissionSpec
    events: pd.DataFrame
    summary: dict
    paths: list[np.ndarray]
    system: MrcpSystem


def run_mrcp(mission: MrcpMissionSpec, policy: MrcpPolicy | None = None,
             seed: int | None = None) -> MrcpResult:
    """Simulate ``mission`` under ``policy`` until ``mission-end`` (or until nothing more can
    happen) and score it: ``total_reward`` is the sum of lambda_i phi_i(tau_i) (2.4)."""
    seed = (mission.seed if mission.seed is not None else 0) if seed is None else int(seed)
    started = wallclock.perf_counter()
    system = MrcpSystem(mission, seed)
    view = MrcpView(system)
    sim = Simulation(math.inf, system.apply, view, rank, KINDS)
    system.replan = sim.replan
    for j in range(mission.N):
        sim.add(("agent", j), _Component(lambda j=j: system.predict_agent(j)))
    sim.add("arrivals", _Component(system.predict_arrival))
    sim.add("alarm", _Component(system.predict_alarm))
    sim.add("mission", _Component(system.predict_mission))
    if policy is not None:
        _attach(policy, system, sim)
    sim.run()
    system.finish()
    counts = {kind: 0 for kind in KINDS}
    counts.update(sim.trace.counts())
    summary = {
        "total_reward": system.total_reward,
        "mission_time": system.now,
        "collected": int((system.collector[: system.n] >= 0).sum()),
        "targets": system.n,
        "tours": [list(t) for t in system.tours],
        "replans": 0 if policy is None else policy.replans,
        "cycles_broken": getattr(policy, "cycles_broken", 0),
        "complete": system.complete(),
        # no mission-end: the policy left agents flying with nothing ahead of them to happen
        "ended_by": "mission-end" if system.ended else "no event left",
        "in_flight": [j for j in range(mission.N) if system.vel[j].any()],
        "event_counts": counts,
        "events_total": len(sim.trace.events),
        "seed": seed,
        "horizon": mission.horizon,
        "mission": mission.name,
        "kind": mission.kind,
        "wall_time_s": wallclock.perf_counter() - started,
    }
    paths = [np.array(p, float) for p in system.paths]
    return MrcpResult(mission, sim.trace.to_frame(), summary, paths, system)
