"""The exact optimum of a one-agent MRCP (thesis Chapter 2): the visiting order of every target
that maximizes the total reward (2.4), sum_i lambda_i phi_i(tau_i), with the discount (2.1);
and, over every assignment of the targets, of a small team (:func:`optimal_team`).

The reference of Figure 2.13 ("the optimal path ... obtained through an exhaustive search") and
of the look-ahead checks. Dynamic programming over (set of visited targets, last target), as
Held-Karp does for the TSP, but keeping per state the **Pareto set** of labels (arrival time,
reward so far) instead of one best value: the reward depends on the arrival times, so the
earliest arrival and the largest reward so far can belong to different paths, and keeping
only one of them is not exact in general. Keeping every non-dominated label is exact: each
phi_i is non-increasing, so the best completion from (set, last) is a non-increasing function of
the arrival time, and a label that arrives no earlier with no more reward can never beat the one
dominating it. The optimum over all orders of all targets equals the optimum over orders of any
subset (a skipped target is worth at least 0 when appended last).

Model: point targets (capture radius 0), straight legs at the agent's speed V from its start x,
every target known at t = 0 (the time since it appeared is tau_i).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from models.mrcp_spec import discount
from policies.crh_terms import distances


@dataclass(frozen=True)
class Optimum:
    """The optimal order (target indexes), its total reward, collection times and the number of
    Pareto labels the search kept (its size)."""

    order: tuple[int, ...]
    reward: float
    times: tuple[float, ...]
    labels: int


def _per_target(m: int, *values: np.ndarray | float) -> list[np.ndarray]:
    """lambda, D, alpha given per target or as one number, as arrays of length m."""
    return [np.broadcast_to(np.asarray(v, float), (m,)) for v in values]


def order_reward(x: np.ndarray, Y: np.ndarray, lam: np.ndarray | float, D: np.ndarray | float,
                 alpha: np.ndarray | float, beta: float, order: tuple[int, ...] | list[int],
                 V: float = 1.0) -> float:
    """The total reward (2.4) of visiting ``order`` from x at speed V (point targets)."""
    lam, D, alpha = _per_target(len(Y), lam, D, alpha)
    o = np.asarray(order, int)
    path = np.vstack([x, Y[o]])
    t = np.cumsum(np.hypot(*np.diff(path, axis=0).T)) / V
    return float((lam[o] * discount(t, alpha[o], D[o], beta)).sum())


State = tuple[int, int]
"""(bit mask of the visited targets, last target)."""
Label = tuple[float, float, State | None, int]


def _pareto(labels: list[Label]) -> list[Label]:
    """The non-dominated labels sorted by time: a label is dropped when another arrives no later
    with at least its reward."""
    labels.sort(key=lambda a: (a[0], -a[1]))
    kept: list[Label] = []
    for label in labels:
        if not kept or label[1] > kept[-1][1]:
            kept.append(label)
    return kept


def optimal_order(x: np.ndarray, Y: np.ndarray, lam: np.ndarray | float, D: np.ndarray | float,
                  alpha: np.ndarray | float = 1.0, beta: float = 0.0,
                  V: float = 1.0) -> Optimum:
    """The exact optimum over all visiting orders of the m targets (Pareto-label dynamic
    programming; 2^m m states, practical up to about 14 targets)."""
    Y = np.asarray(Y, float)
    m = len(Y)
    if m == 0:
        return Optimum((), 0.0, (), 0)
    x = np.asarray(x, float)
    lam, D, alpha = _per_target(m, lam, D, alpha)
    leg = distances(Y, Y) / V
    start = np.hypot(*(Y - x).T) / V

    # a label is (arrival time, reward so far, previous state, its label there)
    first = lam * discount(start, alpha, D, beta)
    states: dict[State, list[Label]] = {
        (1 << i, i): [(float(start[i]), float(first[i]), None, -1)] for i in range(m)}
    layer = list(states)
    for _ in range(m - 1):
        grown: dict[State, list[Label]] = {}
        for key in layer:
            mask, last = key
            nxt = np.array([i for i in range(m) if not mask >> i & 1])
            T = np.array([label[0] for label in states[key]])
            R = np.array([label[1] for label in states[key]])
            arrive = T[:, None] + leg[last, nxt][None, :]
            reward = R[:, None] + lam[nxt] * discount(arrive, alpha[nxt], D[nxt], beta)
            for c, i in enumerate(nxt.tolist()):
                grown.setdefault((mask | 1 << i, i), []).extend(
                    (float(arrive[k, c]), float(reward[k, c]), key, k) for k in range(len(T)))
        for key, labels in grown.items():
            states[key] = _pareto(labels)
        layer = list(grown)
    best, k, key = max((label[1], k, key) for key in layer
                       for k, label in enumerate(states[key]))
    order, times = [], []
    at: State | None = key
    while at is not None:
        t, _, parent, parent_label = states[at][k]
        order.append(at[1])
        times.append(t)
        at, k = parent, parent_label
    return Optimum(tuple(order[::-1]), float(best), tuple(times[::-1]),
                   sum(len(v) for v in states.values()))


@dataclass(frozen=True)
class TeamOptimum:
    """The optimal assignment of the targets to a team: each agent's visiting order (target
    indexes) and the total reward."""

    orders: tuple[tuple[int, ...], ...]
    reward: float


def optimal_team(starts: np.ndarray, Y: np.ndarray, lam: np.ndarray | float,
                 D: np.ndarray | float, alpha: np.ndarray | float = 1.0, beta: float = 0.0,
                 V: np.ndarray | float = 1.0) -> TeamOptimum:
    """The exact optimum of n agents (starts (n, 2), speeds V) over every assignment of the m
    targets to the agents (n^m of them) with each agent's part in its :func:`optimal_order`:
    once assigned, the agents' rewards are independent, and between targets a straight leg is
    the fastest path. For small teams and missions only (about n^m (2^m m) work)."""
    starts, Y = np.asarray(starts, float), np.asarray(Y, float)
    n, m = len(starts), len(Y)
    lam, D, alpha = _per_target(m, lam, D, alpha)
    speeds = np.broadcast_to(np.asarray(V, float), (n,))
    parts: dict[tuple[int, int], Optimum] = {}

    def part(agent: int, mask: int) -> Optimum:
        if (agent, mask) not in parts:
            idx = [i for i in range(m) if mask >> i & 1]
            best = optimal_order(starts[agent], Y[idx], lam[idx], D[idx], alpha[idx], beta,
                                 float(speeds[agent]))
            parts[agent, mask] = Optimum(tuple(idx[i] for i in best.order), best.reward,
                                         best.times, best.labels)
        return parts[agent, mask]

    best = TeamOptimum((), -np.inf)  # every assignment beats it, the empty one of m = 0 too
    for assign in itertools.product(range(n), repeat=m):
        masks = [sum(1 << i for i in range(m) if assign[i] == a) for a in range(n)]
        reward = sum(part(a, masks[a]).reward for a in range(n))
        if reward > best.reward:
            best = TeamOptimum(tuple(part(a, masks[a]).order for a in range(n)), float(reward))
    return best
