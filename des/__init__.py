"""The hybrid discrete-event kernel (docs/kernel.md).

Small modules, one idea each: :mod:`des.events` (the immutable event record), :mod:`des.bus`
(synchronous dispatch to the model and listeners), :mod:`des.trace` (events to a DataFrame),
:mod:`des.rng` (SeedSequence streams), :mod:`des.roots` (exact event times),
:mod:`des.quadrature` (integrals of smooth flows over one mode), :mod:`des.kernel` (SimPy
processes that wait for their next event or a replan signal), :mod:`des.timestep` (the
fixed-step reference engine) and :mod:`des.errors` (a run that cannot go on). Nothing here
knows about targets or data.
"""

from des.events import Event

__all__ = ["Event"]
