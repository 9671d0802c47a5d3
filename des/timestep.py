"""The time-driven reference engine: the same model stepped with a fixed dt.

It exists to validate the event-driven engine (results converge as dt -> 0) and to measure
what event-driven buys (thesis Figure 1.1). The model supplies ``step(t, h)``, which advances
its state by one explicit step using its own flow functions and returns the events it detected
in that step (stamped at the step's end); nothing about the model is re-implemented here.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from des.events import Event
from des.trace import Trace


MAX_STEPS = 10**7
"""Steps of one run at most (about ten minutes here): a smaller dt is an error, not a hang."""


def steps(horizon: float, dt: float) -> int:
    """The number of steps of :func:`run_fixed_step` over [0, horizon]; ValueError if dt is not
    positive, is longer than the horizon (one step, or none once dt > 1e9 horizon), or the steps
    are more than :data:`MAX_STEPS`."""
    if not dt > 0.0:
        raise ValueError(f"dt: must be positive, got {dt}")
    if dt > horizon:
        raise ValueError(f"dt: {dt!r} is longer than the mission's horizon {horizon!r}")
    ratio = horizon / dt  # inf for a subnormal dt
    if not ratio - 1e-9 <= MAX_STEPS:
        raise ValueError(f"dt: {dt!r} takes {ratio:.3g} steps over the horizon {horizon!r}, "
                         f"more than {MAX_STEPS:.0e}")
    return int(np.ceil(ratio - 1e-9))


class Steppable(Protocol):
    def step(self, t: float, h: float) -> list[Event]: ...


def run_fixed_step(
    model: Steppable, horizon: float, dt: float, on_step: Callable[[float], None] | None = None
) -> Trace:
    """Step ``model`` over [0, horizon] with steps of ``dt`` (the last one shortened);
    ``on_step(t)`` is called before each step (e.g. to sample the state for plots)."""
    n = steps(horizon, dt)
    trace = Trace()
    for k in range(n):
        t = k * dt
        h = min(dt, horizon - t)
        if on_step is not None:
            on_step(t)
        for event in model.step(t, h):
            trace.on_event(event, None)
    return trace
