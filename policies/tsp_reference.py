"""Reference TSP tours computed beside the CRH (thesis Section 2.6): nearest neighbour, and
nearest neighbour improved by 2-opt. Both start at node 0 and keep it first."""

from __future__ import annotations

import numpy as np


def nearest_neighbour(D: np.ndarray, start: int = 0) -> np.ndarray:
    """Greedy tour: from ``start``, always to the nearest unvisited node (ties: lowest index)."""
    n = len(D)
    penalty = np.zeros(n)
    penalty[start] = np.inf
    tour = [start]
    for _ in range(n - 1):
        nxt = int(np.argmin(D[tour[-1]] + penalty))
        penalty[nxt] = np.inf
        tour.append(nxt)
    return np.array(tour)


def two_opt(D: np.ndarray, tour: np.ndarray) -> np.ndarray:
    """2-opt local search to a local optimum: replace edges (a, b), (c, d) by (a, c), (b, d)
    whenever that shortens the closed tour (first improvement, scanning i then the best j
    vectorized). The first node stays first."""
    tour = np.array(tour)
    n = len(tour)
    improved = True
    while improved:
        improved = False
        for i in range(n - 2):
            a, b = tour[i], tour[i + 1]
            c = tour[i + 2:]
            d = np.roll(tour, -1)[i + 2:]
            gain = D[a, b] + D[c, d] - D[a, c] - D[b, d]
            if i == 0:
                gain = gain[:-1]  # j = n - 1 would reuse node 0's edge
            k = int(np.argmax(gain)) if gain.size else 0
            if gain.size and gain[k] > 1e-9:
                j = i + 2 + k
                tour[i + 1:j + 1] = tour[i + 1:j + 1][::-1]
                improved = True
    return tour
