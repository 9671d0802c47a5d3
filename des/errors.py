"""The error of a sample path that cannot go on (docs/kernel.md).

Validation rejects the missions it can recognise as numerically hopeless; what it cannot see
shows up during the run as a :class:`SimulationError`: events that pile up at one instant (Zeno
behaviour, e.g. an agent so fast that its next event is within rounding of now), or a guard too
steep for floating point to locate its root. The command line reports it on one line.
"""

from __future__ import annotations


class SimulationError(RuntimeError):
    """A run stopped because its next event cannot be resolved in floating point."""
