"""Data arrival generators sigma_i(t) (Section 4.1.1; Case III's stochastic rate, Section 4.4).

Each generator splits its inflow into a smooth part (a rate, integrated in closed form) and
packets (jumps at exogenous times). Randomness is drawn once, at construction, from the
target's own stream, so a sample path is fixed before the run starts and the same seed gives
the same arrivals under any policy (common random numbers).
"""

from __future__ import annotations

import numpy as np

from models.spec import ArrivalSpec


class Arrivals:
    """sigma_i(t) = rate(t) + sum of packets. Subclasses override what they have."""

    constant_rate: float | None = None  # set when rate(t) is one constant

    def rate(self, t: np.ndarray | float) -> np.ndarray:
        return np.zeros_like(np.asarray(t, dtype=float))

    def cumulative(self, a: float, ts: np.ndarray) -> np.ndarray:
        """Integrals of the smooth rate from a to each t."""
        return np.zeros_like(np.asarray(ts, dtype=float))

    def slope(self, t: float) -> float:
        """d rate / dt at t (right derivative at a breakpoint)."""
        return 0.0

    def slope_bound(self) -> float:
        """A bound on |d rate / dt| (between breakpoints)."""
        return 0.0

    def breakpoints(self, t0: float, t1: float) -> np.ndarray:
        """Times in (t0, t1) where the rate's slope jumps."""
        return np.empty(0)

    def next_packet(self, after: float) -> float:
        """Time of the first packet strictly after ``after`` (inf if none)."""
        return np.inf

    def packets(self, a: float, ts: np.ndarray) -> np.ndarray:
        """Total packet size arriving in (a, t] for each t."""
        return np.zeros_like(np.asarray(ts, dtype=float))


class ConstantArrivals(Arrivals):
    def __init__(self, rate: float) -> None:
        self.constant_rate = float(rate)

    def rate(self, t):
        return np.full_like(np.asarray(t, dtype=float), self.constant_rate)

    def cumulative(self, a, ts):
        return self.constant_rate * (np.asarray(ts, dtype=float) - a)


class PoissonArrivals(Arrivals):
    """Packets of fixed ``size`` at the times of a Poisson process of ``rate`` on [0, horizon]."""

    def __init__(self, rate: float, size: float, horizon: float, rng: np.random.Generator) -> None:
        self.size = float(size)
        self.constant_rate = 0.0  # no smooth inflow: everything comes in packets
        times = []
        if rate > 0.0:
            expected = rate * horizon
            count = int(expected + 10.0 * np.sqrt(expected) + 20.0)
            gaps = rng.exponential(1.0 / rate, size=count)
            with np.errstate(over="ignore"):  # a rate near the smallest float: times overflow to inf > horizon
                times = np.cumsum(gaps)
            while times[-1] <= horizon:  # extremely unlikely: draw more
                times = np.concatenate((times, times[-1] + np.cumsum(rng.exponential(1.0 / rate, size=count))))
            times = times[times <= horizon]
        self.times = np.asarray(times, dtype=float)

    def next_packet(self, after):
        k = np.searchsorted(self.times, after, side="right")
        return float(self.times[k]) if k < self.times.size else np.inf

    def packets(self, a, ts):
        n = np.searchsorted(self.times, ts, side="right") - np.searchsorted(self.times, a, side="right")
        return self.size * n.astype(float)


class PiecewiseLinearArrivals(Arrivals):
    """A random rate, linear between breakpoints k * period, with breakpoint values i.i.d.
    uniform on [mean - spread, mean + spread]: E[sigma(t)] = mean at every t."""

    def __init__(self, mean: float, spread: float, period: float, horizon: float, rng: np.random.Generator) -> None:
        n = int(np.ceil(horizon / period)) + 2
        self.period = float(period)
        self.knots = np.arange(n) * self.period
        self.values = mean + spread * rng.uniform(-1.0, 1.0, size=n)
        self.slopes = np.diff(self.values) / self.period
        # integral of the rate from 0 to each knot
        self._prefix = np.concatenate(([0.0], np.cumsum(0.5 * (self.values[:-1] + self.values[1:]) * self.period)))

    def _segment(self, t: np.ndarray) -> np.ndarray:
        return np.clip((np.asarray(t, float) // self.period).astype(int), 0, self.slopes.size - 1)

    def rate(self, t):
        t = np.asarray(t, dtype=float)
        k = self._segment(t)
        return self.values[k] + self.slopes[k] * (t - self.knots[k])

    def _integral_from_zero(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        k = self._segment(t)
        tau = t - self.knots[k]
        return self._prefix[k] + self.values[k] * tau + 0.5 * self.slopes[k] * tau * tau

    def cumulative(self, a, ts):
        return self._integral_from_zero(ts) - self._integral_from_zero(np.float64(a))

    def slope(self, t):
        return float(self.slopes[self._segment(np.float64(t))])

    def slope_bound(self):
        return float(np.abs(self.slopes).max())

    def breakpoints(self, t0, t1):
        return self.knots[(self.knots > t0) & (self.knots < t1)]


def build_arrivals(spec: ArrivalSpec, horizon: float, rng: np.random.Generator) -> Arrivals:
    if spec.kind == "constant":
        return ConstantArrivals(spec.rate)
    if spec.kind == "poisson":
        return PoissonArrivals(spec.rate, spec.size, horizon, rng)
    if spec.kind == "piecewise-linear":
        spread = spec.mean if spec.spread is None else spec.spread
        return PiecewiseLinearArrivals(spec.mean, spread, spec.period, horizon, rng)
    raise ValueError(f"arrival.kind: unknown kind {spec.kind!r}")
